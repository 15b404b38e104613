"""A smooth trajectory through annotated state vectors whose positions or velocities scatter
about the orbit (SPEC 9.8: a reader may prescribe the interpolation its product needs,
recorded in the scene).

RCM's annotated vectors are not all smooth, and not in the same way: on the fixture (QP26,
``PRED_ORBIT_SV``) the positions lie up to ~0.2 m off any smooth orbit while the velocities
agree with one to ~0.3 mm/s; on a public RCM-3 spotlight product (FSLCP27, Terradue/Stars)
the positions scatter by ~0.1 m and the velocities by ~0.2 m/s (their second differences
alternate in sign, by up to 1.4 m/s). Interpolating the vectors as they are (SPEC 2) moves
the range of a pixel by the position scatter (0.13 px on the fixture); trusting noisy
velocities bends the orbit (a drift of 35 lines across the spotlight image). Here the
trajectory is a polynomial of low degree over a window of neighbouring vectors, fitted by
least squares to three groups of observations, and sampled at the annotated spacing:

* the annotated positions and velocities, each group weighted by its own scatter, found by
  variance-component estimation (Helmert / Foerstner): the fit is repeated with each group's
  sigma set to sqrt(sum of its squared residuals / its redundancy), the redundancy being the
  group's share of the observations not used up by the fit (its part of the trace of I - H,
  H the hat matrix), pooled over the windows, until the sigmas change by less than 0.1 %.
  Each sigma has a floor (``POSITION_FLOOR_M``, ``VELOCITY_FLOOR_MPS``) so that a group the
  polynomial meets exactly does not take all the weight. A reader may fix either sigma
  instead (Capella does);
* the acceleration of an Earth-fixed orbit at each vector's time (:func:`gravity_ecef`:
  two-body and J2 gravity, centrifugal and Coriolis terms, taken at the fitted position and
  velocity), with ``acceleration_sigma_mps2`` (1e-4 m/s^2: about the size of the gravity
  terms the model leaves out at a LEO altitude; the Moon, the Sun and drag are smaller). The
  noisy vectors alone leave the polynomial's curvature loose by ~0.02 m/s^2, and that is
  what bent the spotlight orbit; on the products that are smooth the model agrees with the
  vectors' own dV/dt to 1e-4 m/s^2. None leaves the group out;
* the degree, unless the reader fixes it: the candidates start at the lowest degree whose
  remainder for a circular orbit over the window, r (w T)^(d+1) / (d+1)! (r the radius, w the
  angular rate |v| / r, T half the window's span), stays below the position floor -- a lower
  degree would drop a real term of the orbit -- and go up by ``extra_degrees`` while each axis
  keeps some redundancy when a vector is left out; the one chosen has the least
  leave-one-vector-out prediction error (positions and velocities, each over its sigma at the
  highest candidate degree, the least biased estimate of the scatter).

The samples may reach beyond the annotated span by at most ``max_extension_s`` (the fixture's
image ends 0.46 s after its last vector); the extension is logged, and so are the degree, the
sigmas and the misfits (:class:`OrbitFit`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..scene import Trajectory

log = logging.getLogger(__name__)

POSITION_FLOOR_M = 1e-3
VELOCITY_FLOOR_MPS = 1e-6
ACCELERATION_SIGMA_MPS2 = 1e-4
_START = (0.1, 1e-4)     # the first iteration's sigmas (m, m/s)
_MAX_ITERATIONS = 100

# EGM96 / WGS84
GM = 3.986004418e14
J2 = 1.08262668e-3
EQUATORIAL_RADIUS_M = 6378137.0
EARTH_RATE = 7.292115e-5


@dataclass(frozen=True)
class OrbitFit:
    """How the trajectory was made: polynomial degree, window of vectors, the weights (one
    sigma of the annotated positions and velocities; ``estimated`` says which of the two were
    estimated from the vectors' scatter rather than fixed by the reader), the largest misfit of
    each, how far the samples reach beyond the annotated vectors (s, before and after), the
    degrees tried with their leave-one-out scores (empty when the degree was fixed) and the
    sigma of the modelled acceleration (None: not used)."""

    degree: int
    window: int
    position_sigma_m: float
    velocity_sigma_mps: float
    position_misfit_m: float
    velocity_misfit_mps: float
    extension_s: tuple
    estimated: tuple = (False, False)
    degree_scores: tuple = ()
    acceleration_sigma_mps2: float | None = None


def gravity_ecef(pos, vel):
    """(n, 3) acceleration (m/s^2) in the Earth-fixed frame of satellites at ``pos`` (m) moving
    at ``vel`` (m/s): two-body and J2 gravity, centrifugal and Coriolis terms."""
    pos = np.atleast_2d(pos)
    vel = np.atleast_2d(vel)
    x, y, z = pos.T
    r2 = np.sum(pos * pos, axis=1)
    g = -GM / (r2 * np.sqrt(r2))
    k = 1.5 * J2 * EQUATORIAL_RADIUS_M ** 2 / r2
    zz = 5.0 * z * z / r2
    w = EARTH_RATE
    return np.c_[g * x * (1.0 + k * (1.0 - zz)) + w * w * x + 2.0 * w * vel[:, 1],
                 g * y * (1.0 + k * (1.0 - zz)) + w * w * y - 2.0 * w * vel[:, 0],
                 g * z * (1.0 + k * (3.0 - zz))]


def _design(x, degree, derivatives=1):
    """Vandermonde rows of value, first and (derivatives=2) second derivative."""
    a = np.vander(x, degree + 1, increasing=True)
    k = np.arange(degree + 1)
    d = np.zeros_like(a)
    d[:, 1:] = a[:, :-1] * k[1:]
    if derivatives == 1:
        return a, d
    dd = np.zeros_like(a)
    dd[:, 2:] = a[:, :-2] * k[2:] * (k[2:] - 1)
    return a, d, dd


class _Window:
    """One window of vectors and its weighted least-squares polynomial."""

    def __init__(self, t, pos, vel, degree, sa):
        self.tc = float(np.mean(t))
        self.scale = max(float(np.ptp(t)), 1.0)
        self.degree = degree
        a, d, dd = _design((t - self.tc) / self.scale, degree, 2)
        self.a, self.d, self.dd = a, d / self.scale, dd / self.scale ** 2
        self.pos, self.vel, self.sa = pos, vel, sa
        self.acc = gravity_ecef(pos, vel) if sa else None

    def solve(self, sp, sv):
        """Coefficients and, per group, (sum of squared residuals, redundancy). With the
        acceleration group, solved twice: the second time with the model taken at the first
        solution's positions and velocities."""
        n = self.a.shape[0]
        for _ in range(2 if self.sa else 1):
            rows = [self.a / sp, self.d / sv]
            rhs = [self.pos / sp, self.vel / sv]
            if self.sa:
                rows.append(self.dd / self.sa)
                rhs.append(self.acc / self.sa)
            q, r = np.linalg.qr(np.vstack(rows))
            coef = np.linalg.solve(r, q.T @ np.vstack(rhs))
            if self.sa:
                self.acc = gravity_ecef(self.a @ coef, self.d @ coef)
        h = np.sum(q * q, axis=1)          # the hat matrix's diagonal
        rp = self.pos - self.a @ coef
        rv = self.vel - self.d @ coef
        # three axes share the design: three times the redundancy of one
        return coef, ((float(np.sum(rp * rp)), 3.0 * (n - float(np.sum(h[:n])))),
                      (float(np.sum(rv * rv)), 3.0 * (n - float(np.sum(h[n:2 * n])))))

    def at(self, coef, tt):
        aa, dd = _design((np.atleast_1d(tt) - self.tc) / self.scale, self.degree)
        return aa @ coef, dd @ coef / self.scale


def _start(t, tk, w):
    return int(np.clip(np.searchsorted(t, tk) - w // 2, 0, t.size - w))


def _sigmas(windows, fixed):
    """Variance-component estimation over ``windows`` (module docstring): (sp, sv)."""
    s = [f if f is not None else s0 for f, s0 in zip(fixed, _START)]
    if all(f is not None for f in fixed):
        return tuple(s)
    floors = (POSITION_FLOOR_M, VELOCITY_FLOOR_MPS)
    for _ in range(_MAX_ITERATIONS):
        sums = np.zeros((2, 2))
        for win in windows:
            sums += np.array(win.solve(*s)[1])
        new = [f if f is not None else
               (max(float(np.sqrt(om / red)), floor) if red > 0.5 else old)
               for f, (om, red), floor, old in zip(fixed, sums, floors, s)]
        done = all(abs(np.log(a / b)) < 1e-3 for a, b in zip(new, s))
        s = new
        if done:
            break
    return tuple(s)


def _loo_score(t, pos, vel, w, degree, sp, sv, sa, ref):
    """Leave-one-vector-out prediction error of the fit of ``degree`` with weights (sp, sv):
    sum over the vectors of |dp|^2 / ref_p^2 + |dv|^2 / ref_v^2, each vector predicted from
    the window the sampling would use without it."""
    score = 0.0
    wk = min(w, t.size - 1)
    for k in range(t.size):
        keep = np.arange(t.size) != k
        tt, pp, vv = t[keep], pos[keep], vel[keep]
        j = _start(tt, t[k], wk)
        win = _Window(tt[j:j + wk], pp[j:j + wk], vv[j:j + wk], degree, sa)
        p, v = win.at(win.solve(sp, sv)[0], t[k])
        score += (float(np.sum((p[0] - pos[k]) ** 2)) / ref[0] ** 2
                  + float(np.sum((v[0] - vel[k]) ** 2)) / ref[1] ** 2)
    return score


def _lowest_degree(t, pos, vel, w):
    """The lowest degree whose circular-orbit remainder over the widest window stays below
    the position floor (module docstring)."""
    r = float(np.mean(np.linalg.norm(pos, axis=1)))
    rate = float(np.mean(np.linalg.norm(vel, axis=1))) / r
    half = 0.5 * max(float(t[k + w - 1] - t[k]) for k in range(t.size - w + 1))
    d, term = 0, r * rate * half
    while term > POSITION_FLOOR_M and d < 12:
        d += 1
        term *= rate * half / (d + 1)
    return d


def smooth_trajectory(source, times_s, positions_m, velocities_mps, cover_s,
                      degree: int | None = None, window: int = 11,
                      position_sigma_m: float | None = None,
                      velocity_sigma_mps: float | None = None, max_extension_s: float = 2.0,
                      extra_degrees: int = 2,
                      acceleration_sigma_mps2: float | None = ACCELERATION_SIGMA_MPS2):
    """(Trajectory, OrbitFit): the fitted orbit sampled at the annotated spacing over the
    annotated span and ``cover_s`` = (t0, t1). ``degree`` None: chosen, a sigma None:
    estimated from the vectors' scatter (module docstring). InputError naming ``source`` when
    the vectors are too few or ``cover_s`` lies farther than ``max_extension_s`` beyond them."""
    t = np.asarray(times_s, float)
    pos = np.asarray(positions_m, float)
    vel = np.asarray(velocities_mps, float)
    if t.size < 3:
        raise InputError(source, "stateVector", "at least 3 orbit state vectors", got=t.size)
    step = float(np.median(np.diff(t)))
    before = max(0.0, t[0] - cover_s[0])
    after = max(0.0, cover_s[1] - t[-1])
    if max(before, after) > max_extension_s:
        raise InputError(source, "stateVector/timeStamp",
                         f"state vectors within {max_extension_s:g} s of the image lines "
                         f"({cover_s[0]:.3f}..{cover_s[1]:.3f} s)",
                         got=f"{t[0]:.3f}..{t[-1]:.3f} s")
    n_before = int(np.ceil(before / step - 1e-9))
    n_after = int(np.ceil(after / step - 1e-9))
    out_t = np.concatenate([t[0] - step * np.arange(n_before, 0, -1), t,
                            t[-1] + step * np.arange(1, n_after + 1)])
    w = min(window, t.size)
    starts = sorted({_start(t, tk, w) for tk in out_t})
    fixed = (position_sigma_m, velocity_sigma_mps)
    sa = acceleration_sigma_mps2

    def windows(deg):
        return [_Window(t[j:j + w], pos[j:j + w], vel[j:j + w], deg, sa) for j in starts]

    scores = ()
    if degree is None:
        # each axis keeps an observation to spare without a vector
        top = (3 if sa else 2) * (w - 1) - 2
        low = min(_lowest_degree(t, pos, vel, w), top)
        cands = list(range(low, min(low + extra_degrees, top) + 1))
        sig = {d: _sigmas(windows(d), fixed) for d in cands}
        ref = sig[cands[-1]]
        scores = tuple((d, _loo_score(t, pos, vel, w, d, *sig[d], sa, ref)) for d in cands)
        degree = min(scores, key=lambda ds: ds[1])[0]
        sp, sv = sig[degree]
    else:
        degree = min(degree, 2 * w - 1)
        sp, sv = _sigmas(windows(degree), fixed)
    fits = {}
    out_p = np.empty((out_t.size, 3))
    out_v = np.empty((out_t.size, 3))
    for k, tk in enumerate(out_t):
        j = _start(t, tk, w)
        if j not in fits:
            win = _Window(t[j:j + w], pos[j:j + w], vel[j:j + w], degree, sa)
            fits[j] = (win, win.solve(sp, sv)[0])
        win, coef = fits[j]
        p, v = win.at(coef, tk)
        out_p[k], out_v[k] = p[0], v[0]
    inside = slice(n_before, n_before + t.size)
    fit = OrbitFit(degree, w, sp, sv,
                   float(np.max(np.abs(out_p[inside] - pos))),
                   float(np.max(np.abs(out_v[inside] - vel))), (before, after),
                   tuple(f is None for f in fixed), scores, sa)
    if before or after:
        log.info("%s: the fitted orbit reaches %.3f s before and %.3f s after the annotated "
                 "state vectors to cover the image", source, before, after)
    log.info("%s: orbit fit of degree %d (%s) over %d vectors, position sigma %.3g m (%s), "
             "velocity sigma %.3g m/s (%s), acceleration model %s: position misfit %.3f m, "
             "velocity misfit %.5f m/s", source, degree,
             "leave-one-out scores " + ", ".join(f"{d}: {s:.3g}" for d, s in scores)
             if scores else "fixed", w,
             sp, "estimated" if fit.estimated[0] else "fixed",
             sv, "estimated" if fit.estimated[1] else "fixed",
             f"{sa:g} m/s^2" if sa else "not used",
             fit.position_misfit_m, fit.velocity_misfit_mps)
    return Trajectory(out_t, out_p, out_v), fit
