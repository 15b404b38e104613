"""Compiled geometry kernels (numba): trajectory interpolation, flight frame and cocone axis,
the vectorized safeguarded Newton solution of the azimuth condition, and the batched
residuals and Jacobians of many scenes for the block adjuster. (Raster sampling and node
interpolation are in :mod:`sargeo.raster_kernels`, the adjuster's algebra in
:mod:`sargeo.adjustment.kernels`.)

These are the hot loops of sargeo. They take plain arrays only; :mod:`sargeo.sensors.rcd` binds a
scene and an orientation to them. Everything else calls the wrappers at the bottom of this module,
so there is one implementation of each formula.

State layout (one row per time, ``NS`` columns), all ECEF:

====== =====================================================================
0:3    S, sensor position with the Eq. 16 position correction applied (m)
3:6    dS/dt (m/s)
6:9    e, unit cocone axis (``i`` of SPEC 3; V/|V| for ``rd``/``leberl``)
9:12   de/dt (1/s), approximate (used only for Newton steps)
12     |V| used in the Doppler term (m/s)
13     d|V|/dt (m/s^2)
14:17  V, the velocity of the model (m/s), with the ``rd`` velocity offset
17:26  flight frame X_V, Y_V, Z_V (SPEC 3), zero in velocity-axis mode
26, 27 pitch phi and yaw kappa of the cocone axis (rad)
====== =====================================================================
"""

from __future__ import annotations

import contextlib
import math
import threading

import numba as nb
import numpy as np

from . import _kernel_cache  # noqa: F401 - the kernel cache, before any kernel

WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_B = WGS84_A * (1.0 - WGS84_F)
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)

NS = 28
#: Layout of the model parameter vector ``prm`` (see :func:`pack_params`).
P_TREF, P_E, P_N, P_U, P_A, P_F, P_DV, P_MODE, P_LAMBDA, P_RREF = 0, 1, 4, 7, 10, 16, 20, 23, 24, 25
NPRM = 26
MODE_VELOCITY, MODE_ANGLES = 0.0, 1.0

STATUS_OK, STATUS_OUT_OF_SPAN, STATUS_NOT_CONVERGED = 0, 1, 2

_jit = nb.njit(cache=True, fastmath=False, nogil=True)


@_jit
def geodetic(x, y, z):
    """WGS84 geodetic latitude, longitude (rad) and ellipsoidal height (m) of an ECEF point:
    Bowring's formula refined by two fixed-point steps (exact to < 1e-12 rad, 1e-6 m)."""
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    ep2 = WGS84_E2 / (1.0 - WGS84_E2)
    theta = math.atan2(z * WGS84_A, p * WGS84_B)
    st, ct = math.sin(theta), math.cos(theta)
    lat = math.atan2(z + ep2 * WGS84_B * st * st * st, p - WGS84_E2 * WGS84_A * ct * ct * ct)
    for _ in range(2):
        s = math.sin(lat)
        w = math.sqrt(1.0 - WGS84_E2 * s * s)
        n = WGS84_A / w
        h = p * math.cos(lat) + z * s - WGS84_A * w
        lat = math.atan2(z, p * (1.0 - WGS84_E2 * n / (n + h)))
    s = math.sin(lat)
    h = p * math.cos(lat) + z * s - WGS84_A * math.sqrt(1.0 - WGS84_E2 * s * s)
    return lat, lon, h


@_jit
def ellipsoid_normal(x, y, z):
    """Unit WGS84 ellipsoid normal at the geodetic position of an ECEF point, without
    trigonometry: Bowring's latitude refined once (agrees with :func:`geodetic` to 1e-12)."""
    p = math.hypot(x, y)
    if p < 1e-6:
        return 0.0, 0.0, (1.0 if z >= 0 else -1.0)
    ep2 = WGS84_E2 / (1.0 - WGS84_E2)
    tn = z * WGS84_A / (p * WGS84_B)
    ct = 1.0 / math.sqrt(1.0 + tn * tn)
    st = tn * ct
    num = z + ep2 * WGS84_B * st * st * st
    den = p - WGS84_E2 * WGS84_A * ct * ct * ct
    hyp = math.hypot(num, den)
    s, c = num / hyp, den / hyp
    w = math.sqrt(1.0 - WGS84_E2 * s * s)
    n = WGS84_A / w
    h = p * c + z * s - WGS84_A * w
    den = p * (1.0 - WGS84_E2 * n / (n + h))
    hyp = math.hypot(z, den)
    s, c = z / hyp, den / hyp
    return c * x / p, c * y / p, s


@_jit
def find_interval(tt, inv_dt, t):
    """j with tt[j] <= t < tt[j+1] (the last interval for t == tt[-1]); direct for uniform
    sampling (``inv_dt`` > 0), binary search otherwise."""
    n = tt.size
    if inv_dt > 0.0:
        j = int((t - tt[0]) * inv_dt)
        if j > n - 2:
            j = n - 2
        if j < 0:
            j = 0
        while j > 0 and tt[j] > t:
            j -= 1
        while j < n - 2 and tt[j + 1] <= t:
            j += 1
        return j
    j = np.searchsorted(tt, t, side="right") - 1
    if j > n - 2:
        j = n - 2
    return j


@_jit
def trajectory_state(tt, inv_dt, tmid, inv_h, base, coef, t):
    """Position, velocity (each interpolated on its own, SPEC 2) and acceleration (derivative
    of the velocity interpolant) at ``t``; NaN outside the sampled span.

    The 8-point Lagrange polynomial of each interval is held in Taylor form about the interval's
    centre (:func:`trajectory_tables`), so evaluation is a Horner scheme.
    """
    n = tt.size
    nan = math.nan
    if not (t >= tt[0] and t <= tt[n - 1]):
        return nan, nan, nan, nan, nan, nan, nan, nan, nan
    j = find_interval(tt, inv_dt, t)
    u = (t - tmid[j]) * inv_h[j]
    m = coef.shape[1]
    c = coef[j]
    p0 = c[m - 1, 0]
    p1 = c[m - 1, 1]
    p2 = c[m - 1, 2]
    v0 = c[m - 1, 3]
    v1 = c[m - 1, 4]
    v2 = c[m - 1, 5]
    a0 = a1 = a2 = 0.0
    for k in range(m - 2, -1, -1):
        a0 = a0 * u + v0
        a1 = a1 * u + v1
        a2 = a2 * u + v2
        p0 = p0 * u + c[k, 0]
        p1 = p1 * u + c[k, 1]
        p2 = p2 * u + c[k, 2]
        v0 = v0 * u + c[k, 3]
        v1 = v1 * u + c[k, 4]
        v2 = v2 * u + c[k, 5]
    b = base[j]
    s = inv_h[j]
    return (p0 + b[0], p1 + b[1], p2 + b[2], v0 + b[3], v1 + b[4], v2 + b[5],
            a0 * s, a1 * s, a2 * s)


@_jit
def _interp(xs, ys, x):
    n = xs.size
    if n == 0:
        return 0.0
    if n == 1 or x <= xs[0]:
        return ys[0]
    if x >= xs[n - 1]:
        return ys[n - 1]
    j = np.searchsorted(xs, x, side="right") - 1
    w = (x - xs[j]) / (xs[j + 1] - xs[j])
    return ys[j] * (1.0 - w) + ys[j + 1] * w


@_jit
def _slope(xs, ys, x):
    n = xs.size
    if n < 2 or x < xs[0] or x >= xs[n - 1]:
        return 0.0
    j = np.searchsorted(xs, x, side="right") - 1
    return (ys[j + 1] - ys[j]) / (xs[j + 1] - xs[j])


@_jit
def state_into(buf, tr, prm, att_t, att_p, att_y, t):
    """Fill ``buf`` (NS,) with the model state at time ``t``; returns False outside the span.
    ``tr`` is the tuple of :func:`trajectory_tables`."""
    px, py, pz, vx, vy, vz, ax, ay, az = trajectory_state(tr[0], tr[1], tr[2], tr[3], tr[4],
                                                          tr[5], t)
    if math.isnan(px):
        for q in range(NS):
            buf[q] = math.nan
        return False
    tau = t - prm[P_TREF]
    # Eq. 16: position correction in the ENU frame at S(t_ref)
    de = prm[P_A] + prm[P_A + 1] * tau
    dn = prm[P_A + 2] + prm[P_A + 3] * tau
    du = prm[P_A + 4] + prm[P_A + 5] * tau
    for q in range(3):
        buf[q] = (pos_q(px, py, pz, q) + prm[P_E + q] * de + prm[P_N + q] * dn
                  + prm[P_U + q] * du)
        buf[3 + q] = (pos_q(vx, vy, vz, q) + prm[P_E + q] * prm[P_A + 1]
                      + prm[P_N + q] * prm[P_A + 3] + prm[P_U + q] * prm[P_A + 5])
    for q in range(17, 28):
        buf[q] = 0.0
    if prm[P_MODE] == MODE_VELOCITY:
        wx = vx + prm[P_DV]
        wy = vy + prm[P_DV + 1]
        wz = vz + prm[P_DV + 2]
        speed = math.sqrt(wx * wx + wy * wy + wz * wz)
        ex, ey, ez = wx / speed, wy / speed, wz / speed
        ad = ax * ex + ay * ey + az * ez
        buf[6], buf[7], buf[8] = ex, ey, ez
        buf[9] = (ax - ad * ex) / speed
        buf[10] = (ay - ad * ey) / speed
        buf[11] = (az - ad * ez) / speed
        buf[12] = speed
        buf[13] = ad
        buf[14], buf[15], buf[16] = wx, wy, wz
        return True
    # SPEC 3 / Eq. 13: cocone axis from pitch and yaw in the flight frame of the uncorrected
    # trajectory.
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    xx, xy, xz = vx / speed, vy / speed, vz / speed
    ad = ax * xx + ay * xy + az * xz
    dxx, dxy, dxz = (ax - ad * xx) / speed, (ay - ad * xy) / speed, (az - ad * xz) / speed
    ux, uy, uz = ellipsoid_normal(px, py, pz)
    ud = ux * xx + uy * xy + uz * xz
    zx, zy, zz = ux - ud * xx, uy - ud * xy, uz - ud * xz
    zn = math.sqrt(zx * zx + zy * zy + zz * zz)
    zx, zy, zz = zx / zn, zy / zn, zz / zn
    yx = zy * xz - zz * xy
    yy = zz * xx - zx * xz
    yz = zx * xy - zy * xx
    phi = prm[P_F] + prm[P_F + 1] * tau + _interp(att_t, att_p, t)
    kap = prm[P_F + 2] + prm[P_F + 3] * tau + _interp(att_t, att_y, t)
    cp, sp = math.cos(phi), math.sin(phi)
    ck, sk = math.cos(kap), math.sin(kap)
    b0 = cp * ck
    b1 = sk
    b2 = -sp * ck
    buf[6] = xx * b0 + yx * b1 + zx * b2
    buf[7] = xy * b0 + yy * b1 + zy * b2
    buf[8] = xz * b0 + yz * b1 + zz * b2
    # de/dt: the frame turns with the velocity (dX/dt) and with the normal along the track
    # (du/dt ~ horizontal velocity / radius), and the angles drift (f1, g1, POS rates)
    vu = vx * ux + vy * uy + vz * uz
    rad = WGS84_A + (px * ux + py * uy + pz * uz) - WGS84_A * (1.0 - 0.5 * WGS84_E2)
    dux, duy, duz = (vx - vu * ux) / rad, (vy - vu * uy) / rad, (vz - vu * uz) / rad
    dud = dux * xx + duy * xy + duz * xz + ux * dxx + uy * dxy + uz * dxz
    gzx = dux - dud * xx - ud * dxx
    gzy = duy - dud * xy - ud * dxy
    gzz = duz - dud * xz - ud * dxz
    gzd = gzx * zx + gzy * zy + gzz * zz
    dzx, dzy, dzz = (gzx - gzd * zx) / zn, (gzy - gzd * zy) / zn, (gzz - gzd * zz) / zn
    dyx = dzy * xz - dzz * xy + zy * dxz - zz * dxy
    dyy = dzz * xx - dzx * xz + zz * dxx - zx * dxz
    dyz = dzx * xy - dzy * xx + zx * dxy - zy * dxx
    dphi = prm[P_F + 1] + _slope(att_t, att_p, t)
    dkap = prm[P_F + 3] + _slope(att_t, att_y, t)
    db0 = -sp * ck * dphi - cp * sk * dkap
    db1 = ck * dkap
    db2 = -cp * ck * dphi + sp * sk * dkap
    buf[9] = dxx * b0 + dyx * b1 + dzx * b2 + xx * db0 + yx * db1 + zx * db2
    buf[10] = dxy * b0 + dyy * b1 + dzy * b2 + xy * db0 + yy * db1 + zy * db2
    buf[11] = dxz * b0 + dyz * b1 + dzz * b2 + xz * db0 + yz * db1 + zz * db2
    buf[12] = speed
    buf[13] = ad
    buf[14], buf[15], buf[16] = vx, vy, vz
    buf[17], buf[18], buf[19] = xx, xy, xz
    buf[20], buf[21], buf[22] = yx, yy, yz
    buf[23], buf[24], buf[25] = zx, zy, zz
    buf[26] = phi
    buf[27] = kap
    return True


@_jit
def pos_q(x, y, z, q):
    if q == 0:
        return x
    if q == 1:
        return y
    return z


@_jit
def _hermite_root(a, b, fa, fb, da, db):
    """Root in [a, b] of the cubic Hermite interpolant of F (fa >= 0 >= fb)."""
    h = b - a
    den = fa - fb
    s = fa / den if den > 0.0 else 0.5
    ma, mb = da * h, db * h
    for _ in range(4):
        s2 = s * s
        s3 = s2 * s
        hv = ((2 * s3 - 3 * s2 + 1) * fa + (s3 - 2 * s2 + s) * ma + (-2 * s3 + 3 * s2) * fb
              + (s3 - s2) * mb)
        hd = (6 * s2 - 6 * s) * fa + (3 * s2 - 4 * s + 1) * ma + (-6 * s2 + 6 * s) * fb + (
            3 * s2 - 2 * s) * mb
        if hd >= 0.0:
            break
        s_new = s - hv / hd
        if not (s_new >= 0.0 and s_new <= 1.0):
            break
        s = s_new
    return a + s * h


@_jit
def azimuth_condition(p0, p1, p2, buf, wavelength, dop, rref):
    """Cocone azimuth condition F(t) = e.(P - S) - R lambda f_D(R) / (2|V|) (SPEC 5, in metres)
    and its time derivative, for the state in ``buf``; returns (F, dF/dt, R)."""
    dx = p0 - buf[0]
    dy = p1 - buf[1]
    dz = p2 - buf[2]
    r = math.sqrt(dx * dx + dy * dy + dz * dz)
    speed = buf[12]
    k = wavelength / (2.0 * speed)
    x = r - rref
    fd = 0.0
    fdp = 0.0
    for q in range(dop.size - 1, -1, -1):
        fdp = fdp * x + fd
        fd = fd * x + dop[q]
    f = buf[6] * dx + buf[7] * dy + buf[8] * dz - r * k * fd
    rdot = -(dx * buf[3] + dy * buf[4] + dz * buf[5]) / r
    df = (buf[9] * dx + buf[10] * dy + buf[11] * dz
          - (buf[6] * buf[3] + buf[7] * buf[4] + buf[8] * buf[5])
          - k * (fd + r * fdp) * rdot + r * k * fd * buf[13] / speed)
    return f, df, r


def _twins(fn):
    """(parallel, serial) compilations of the prange kernel ``fn``. Each gets its own copy of
    the function under its own name: numba's on-disk cache is keyed by the function's
    qualified name, so two compilations of one function would load each other's code (the
    parallel variant then runs serially)."""
    import types

    def copy(suffix):
        g = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__ + suffix,
                               fn.__defaults__, fn.__closure__)
        g.__qualname__ = fn.__qualname__ + suffix
        g.__doc__ = fn.__doc__
        return g
    return (nb.njit(cache=True, parallel=True, nogil=True)(copy("_parallel")),
            nb.njit(cache=True, nogil=True)(copy("_serial")))


def core_threads() -> int:
    """Threads for work spread over the cores by sargeo's own thread pools (tiles, block
    encoders): one per core, at most 4."""
    import os
    return max(1, min(4, os.cpu_count() or 1))


#: per thread: whether the prange kernels run serially (:func:`serial_kernels`)
_LOCAL = threading.local()


@contextlib.contextmanager
def serial_kernels():
    """Within: this thread's prange kernels run their serial twins (for threads that each
    compute their own tiles: one parallel team per tile would oversubscribe the cores)."""
    before = getattr(_LOCAL, "serial", False)
    _LOCAL.serial = True
    try:
        yield
    finally:
        _LOCAL.serial = before


def _sized(size_of, threshold: int = 20000):
    """Compile a prange kernel twice: parallel for batches above ``threshold`` items (by
    ``size_of`` of the arguments), serial below (thread start-up costs more than they do)
    and within :func:`serial_kernels`."""
    def wrap(fn):
        par, ser = _twins(fn)

        def call(*args):
            if getattr(_LOCAL, "serial", False):
                return ser(*args)
            return (par if size_of(*args) > threshold else ser)(*args)
        call.__doc__ = fn.__doc__
        call.__name__ = fn.__name__
        return call
    return wrap


@_sized(lambda points, *a: points.shape[0])
def solve_azimuth(points, tr, prm, att_t, att_p, att_y, dop,
                  node_t, node_state, tol_s, maxiter, out_t, out_r, out_status, out_iter,
                  out_side):
    """Azimuth time of every ground point (N, 3) and its range: a coarse solution on the
    uniformly spaced ``node_t`` (whose states are precomputed), the root of the cubic Hermite
    interpolant between the two bracketing nodes, then Newton steps kept inside the bracket
    (bisection when a step leaves it). Status 1 when no root lies inside the nodes' span."""
    n = points.shape[0]
    k_nodes = node_t.size
    lam = prm[P_LAMBDA]
    rref = prm[P_RREF]
    inv_dn = (k_nodes - 1) / (node_t[k_nodes - 1] - node_t[0])
    nchunk = min(n, 256)
    for c in nb.prange(nchunk):
        buf = np.empty(NS)
        i0 = c * n // nchunk
        i1 = (c + 1) * n // nchunk
        for i in range(i0, i1):
            p0, p1, p2 = points[i, 0], points[i, 1], points[i, 2]
            out_t[i] = math.nan
            out_r[i] = math.nan
            out_side[i] = math.nan
            out_iter[i] = 0
            if not (math.isfinite(p0) and math.isfinite(p1) and math.isfinite(p2)):
                out_status[i] = STATUS_NOT_CONVERGED
                continue
            # coarse solution: one Newton step from the middle node, then walk to the pair of
            # nodes that brackets the root (F decreases with time)
            km = k_nodes // 2
            fm, dm, _ = azimuth_condition(p0, p1, p2, node_state[km], lam, dop, rref)
            guess = node_t[km] - fm / dm if dm < 0.0 else node_t[km]
            lo = int((guess - node_t[0]) * inv_dn) if guess > node_t[0] else 0
            if lo > k_nodes - 2:
                lo = k_nodes - 2
            hi = lo + 1
            f_lo, _, _ = azimuth_condition(p0, p1, p2, node_state[lo], lam, dop, rref)
            f_hi, _, _ = azimuth_condition(p0, p1, p2, node_state[hi], lam, dop, rref)
            inside = True
            while f_lo < 0.0:
                if lo == 0:
                    inside = False
                    break
                hi = lo
                f_hi = f_lo
                lo -= 1
                f_lo, _, _ = azimuth_condition(p0, p1, p2, node_state[lo], lam, dop, rref)
            while inside and f_hi > 0.0:
                if hi == k_nodes - 1:
                    inside = False
                    break
                lo = hi
                f_lo = f_hi
                hi += 1
                f_hi, _, _ = azimuth_condition(p0, p1, p2, node_state[hi], lam, dop, rref)
            if not inside:
                out_status[i] = STATUS_OUT_OF_SPAN
                continue
            a = node_t[lo]
            b = node_t[hi]
            # start: root of the cubic Hermite interpolant of F between the bracket nodes
            f_lo, d_lo, _ = azimuth_condition(p0, p1, p2, node_state[lo], lam, dop, rref)
            f_hi, d_hi, _ = azimuth_condition(p0, p1, p2, node_state[hi], lam, dop, rref)
            t = _hermite_root(a, b, f_lo, f_hi, d_lo, d_hi)
            status = STATUS_NOT_CONVERGED
            r = math.nan
            it = 0
            for it in range(1, maxiter + 1):
                if not state_into(buf, tr, prm, att_t, att_p, att_y, t):
                    break
                f, df, r = azimuth_condition(p0, p1, p2, buf, lam, dop, rref)
                if f > 0.0:
                    a = t
                else:
                    b = t
                step = f / df if df < 0.0 else math.nan
                if abs(step) < tol_s:
                    # the remainder after this step is O(step^2 / T): take the step, and move
                    # the range along with it to first order
                    t = t - step
                    r = r + step * (((p0 - buf[0]) * buf[3] + (p1 - buf[1]) * buf[4]
                                     + (p2 - buf[2]) * buf[5]) / r)
                    status = STATUS_OK
                    break
                t_new = t - step
                if not (t_new > a and t_new < b):
                    t_new = 0.5 * (a + b)
                    if b - a < tol_s:
                        t = t_new
                        status = STATUS_OK
                        break
                t = t_new
            out_iter[i] = it
            out_status[i] = status
            if status == STATUS_OK:
                out_t[i] = t
                out_r[i] = r
                # cross-track side: (X x d) . up / R, positive when the point is left
                dx, dy, dz = p0 - buf[0], p1 - buf[1], p2 - buf[2]
                vx, vy, vz = buf[14], buf[15], buf[16]
                cx = vy * dz - vz * dy
                cy = vz * dx - vx * dz
                cz = vx * dy - vy * dx
                sn = math.sqrt(buf[0] * buf[0] + buf[1] * buf[1] + buf[2] * buf[2])
                out_side[i] = ((cx * buf[0] + cy * buf[1] + cz * buf[2])
                               / (sn * buf[12] * r))


def _states_impl(times, tr, prm, att_t, att_p, att_y):
    n = times.size
    out = np.empty((n, NS))
    nchunk = min(n, 256)
    for c in nb.prange(nchunk):
        buf = np.empty(NS)
        for i in range(c * n // nchunk, (c + 1) * n // nchunk):
            state_into(buf, tr, prm, att_t, att_p, att_y, times[i])
            out[i] = buf
    return out


_states_parallel, _states_serial = _twins(_states_impl)


def states(times, tr, prm, att_t, att_p, att_y):
    """Model state rows (N, NS) at ``times``; NaN rows outside the trajectory span. Small
    batches run on one thread (thread start-up costs more than they do)."""
    fn = _states_parallel if times.size > 20000 else _states_serial
    return fn(times, tr, prm, att_t, att_p, att_y)


def _geodetic_impl(xyz):
    n = xyz.shape[0]
    out = np.empty((n, 3))
    for i in nb.prange(n):
        la, lo, h = geodetic(xyz[i, 0], xyz[i, 1], xyz[i, 2])
        out[i, 0] = la
        out[i, 1] = lo
        out[i, 2] = h
    return out


_geodetic_parallel, _geodetic_serial = _twins(_geodetic_impl)


def geodetic_many(xyz):
    """Vectorized :func:`geodetic`: (N, 3) ECEF -> (N, 3) lat (rad), lon (rad), height (m)."""
    return (_geodetic_parallel if xyz.shape[0] > 20000 else _geodetic_serial)(xyz)


def trajectory_tables(times, positions, velocities, order: int = 8):
    """The SPEC 2 interpolants as per-interval Taylor polynomials: the tuple
    ``(times, inv_dt, tmid, inv_h, base, coef)`` that the kernels take.

    For interval j, with u = (t - tmid[j]) * inv_h[j], position and velocity are
    ``base[j] + sum_k coef[j, k] u^k`` (columns 0-2 position, 3-5 velocity). The coefficients
    are the expanded Lagrange basis polynomials of the window's samples, taken relative to the
    window's middle sample (so that the expansion works on small numbers).
    """
    tt = np.ascontiguousarray(times, dtype=float)
    n = tt.size
    m = min(order, n)
    wstart = lagrange_windows(tt, order)
    y = np.concatenate([np.asarray(positions, float), np.asarray(velocities, float)], axis=1)
    tmid = 0.5 * (tt[:-1] + tt[1:])
    h = tt[1:] - tt[:-1]
    # window samples in the interval's normalised time u, relative to the middle sample
    idx = wstart[:, None] + np.arange(m)[None, :]
    u = (tt[idx] - tmid[:, None]) / h[:, None]                      # (n-1, m)
    base = y[wstart + m // 2]                                        # (n-1, 6)
    dy = y[idx] - base[:, None, :]                                   # (n-1, m, 6)
    # monomial coefficients of the interpolant: inverse Vandermonde applied to the samples
    vand = u[:, :, None] ** np.arange(m)[None, None, :]              # (n-1, m, m)
    coef = np.linalg.solve(vand, dy)                                 # (n-1, m, 6)
    dt = np.diff(tt)
    uniform = np.allclose(dt, dt[0], rtol=1e-9, atol=0.0)
    inv_dt = 1.0 / dt[0] if uniform else 0.0
    return (tt, inv_dt, np.ascontiguousarray(tmid), np.ascontiguousarray(1.0 / h),
            np.ascontiguousarray(base), np.ascontiguousarray(coef))


def lagrange_windows(times: np.ndarray, order: int = 8) -> np.ndarray:
    """First sample of the interpolation window of each interval (SPEC 2): for
    ``times[j] <= t < times[j+1]`` the samples ``j-3 .. j+4``, shifted inwards at the ends;
    fewer than ``order`` samples use all of them."""
    n = times.size
    m = min(order, n)
    j = np.arange(n - 1)
    return np.clip(j - (m - 1) // 2, 0, n - m).astype(np.int64)


@nb.njit(cache=True, parallel=True, nogil=True)
def trajectory_many(tr, times):
    """(N, 9) position, velocity, acceleration rows at ``times``."""
    n = times.size
    out = np.empty((n, 9))
    for i in nb.prange(n):
        r = trajectory_state(tr[0], tr[1], tr[2], tr[3], tr[4], tr[5], times[i])
        for q in range(9):
            out[i, q] = r[q]
    return out
