"""Robust estimation: leave-one-out residuals, rejection of measurements by their normalized
residual and re-admission, and the patterns of systematic residuals."""

from __future__ import annotations

import logging
import math

import numpy as np

from . import kernels as adjustment_kernels
from .priors import _ground_weight
from .problem import PHASES
from .report import _residuals_at

log = logging.getLogger(__name__)


def _ray_names(p, rays, n: int = 8) -> str:
    """'point in scene (line, column)' for the first ``n`` rays, and how many more."""
    names = [f"{p.point_ids[p.meas_point[k]]} in {p.scenes[p.meas_scene[k]].id} "
             f"(line {p.meas_line[k]:.1f}, column {p.meas_column[k]:.1f})" for k in rays[:n]]
    more = len(rays) - n
    return ", ".join(names) + (f" and {more} more" if more > 0 else "")


def _leave_one_out(solver, x, pts, active, flagged, norm, iterations=5):
    """For each flagged point, the active ray whose removal minimises the weighted residual sum
    of the remaining rays, with the point intersected again from them (orientation fixed).
    Points with two rays (no control) cannot tell: their larger normalized residual goes."""
    p = solver.p
    ks = np.flatnonzero(active & np.isin(p.meas_point, flagged))
    members: dict = {}
    for k in ks:
        members.setdefault(int(p.meas_point[k]), []).append(int(k))
    vp_point, vp_out, m_vp, m_k = [], [], [], []
    worst = []
    for pi, ms in members.items():
        if len(ms) < 3 and not p.control[pi]:
            worst.append(ms[int(np.argmax(norm[ms]))])
            continue
        for out in ms:
            v = len(vp_point)
            vp_point.append(pi)
            vp_out.append(out)
            for k in ms:
                if k != out:
                    m_vp.append(v)
                    m_k.append(k)
    if not vp_point:
        return np.array(worst, dtype=int)
    vp_point = np.array(vp_point, dtype=int)
    vp_out = np.array(vp_out, dtype=int)
    m_vp = np.array(m_vp, dtype=int)
    m_k = np.array(m_k, dtype=int)
    xyz = pts[vp_point].copy()
    ctrl = np.flatnonzero(p.control[vp_point])
    wg = (_ground_weight(p.known_ecef[vp_point[ctrl]], p.known_sigma_enu[vp_point[ctrl]])
          if ctrl.size else None)
    w = 1.0 / p.meas_sigma[m_k]
    for it in range(iterations + 1):
        vx, vy, jp = _residuals_at(solver, x, m_k, xyz[m_vp])
        r = np.stack([vx, vy], 1) * w[:, None]
        if it == iterations:
            break
        j = jp * w[:, None, None]
        v, g = adjustment_kernels.point_normals(np.ascontiguousarray(j),
                                                np.ascontiguousarray(r), m_vp, len(vp_point))
        if ctrl.size:
            v[ctrl] += wg
            g[ctrl] += np.einsum("nij,nj->ni", wg, xyz[ctrl] - p.known_ecef[vp_point[ctrl]])
        ok = np.linalg.det(v) > 0
        xyz[ok] -= np.linalg.solve(v[ok], g[ok][..., None])[..., 0]
    cost = np.bincount(m_vp, weights=np.sum(r ** 2, axis=1), minlength=len(vp_point))
    for pi in np.unique(vp_point):
        sel = np.flatnonzero(vp_point == pi)
        worst.append(int(vp_out[sel[np.argmin(cost[sel])]]))
    return np.array(worst, dtype=int)


#: a ray is a gross error before the adjustment when its residual at the POS geometry, net of
#: its scene's median (the POS's common offset), exceeds ``GROSS_SIGMAS`` robust sigmas of all
#: rays, ``GROSS_MIN_SIGMAS`` of its own a-priori sigmas and ``GROSS_PRIOR`` times what the POS
#: prior lets the ray move. The floor leaves what is not gross to the rejection rounds: at
#: known points the rays show an unmodelled systematic error (a 9.2 px range delay without
#: self-calibration, 17 px there) that is no blunder
GROSS_SIGMAS = 20.0
GROSS_MIN_SIGMAS = 100.0
GROSS_PRIOR = 3.0


def _gross_rays(solver, x, pts, active):
    """Rays that no orientation the POS prior allows can explain, from the residuals at the
    initial (POS) geometry: ``(mask, excess)``, ``excess`` each ray's residual over its limit
    (> 1: gross; the limits: :data:`GROSS_SIGMAS`). Per scene the median residual goes first
    (the POS error moves a scene's rays alike); the scale is the block's robust sigma (1.4826
    MAD, at least 1) of what is left; the prior's reach is the ray's 1-sigma image motion under the unknowns' prior
    sigmas, each taken alone (an overestimate, so that only gross errors pass). Least-squares
    iterations started with such a ray are dragged by it before any rejection can act."""
    p, lay = solver.p, solver.lay
    m = p.meas_point.size
    vx, vy, jo, _, cols = solver.linearise(x, pts, active, np.ones(m), True)
    v = np.stack([vx, vy], 1)
    a = active & np.isfinite(v).all(1)
    excess = np.zeros(m)
    if a.sum() < 10:
        return np.zeros(m, dtype=bool), excess
    off = np.zeros((m, 2))
    for s in np.unique(p.meas_scene[a]):
        sel = a & (p.meas_scene == s)
        off[sel] = np.median(v[sel], axis=0)
    d = np.abs(v - off)
    scale = max(1.4826 * float(np.median((d / p.meas_sigma[:, None])[a])), 1.0)
    sd = lay.prior_sd[cols] if cols.size else np.zeros((m, 0))
    reach = np.sqrt(np.sum((jo * sd[:, None, :]) ** 2, axis=2))
    limit = np.maximum(max(GROSS_SIGMAS * scale, GROSS_MIN_SIGMAS) * p.meas_sigma[:, None],
                       GROSS_PRIOR * reach)
    with np.errstate(invalid="ignore", divide="ignore"):
        excess[a] = np.max(d[a] / limit[a], axis=1)
    excess[~np.isfinite(excess)] = 0.0
    return a & (excess > 1.0), excess


class _RobustRounds:
    """The robust stages of an adjustment run (mixed into :class:`sargeo.adjustment.run._Run`):
    the robust sigma0, systematic-error patterns, rejection rounds by normalized residual and
    the re-admission of measurements that fit again."""

    # -- robust rounds --------------------------------------------------------------------------
    def prescreen(self, pts, intersect, rounds: int = 3):
        """Gross errors before the iterations (:func:`_gross_rays` at the POS geometry): per
        point with such a ray, the ray whose removal leaves the others most consistent
        (:func:`_leave_one_out`) is rejected and the point intersected again, until none is
        left. Returns the points."""
        p = self.p
        x0 = np.zeros(self.lay.n)
        found = []
        for _ in range(rounds):
            gross, excess = _gross_rays(self.solver, x0, pts, self.active)
            if not gross.any():
                break
            worst = _leave_one_out(self.solver, x0, pts, self.active,
                                   np.unique(p.meas_point[gross]), excess)
            if worst.size == 0:
                break
            self.rejected[worst] = True
            self.active[worst] = False
            self._update_used(self.used.copy())
            found.extend(int(k) for k in worst)
            pts = intersect(self.active)
        if found:
            log.warning("%d measurements are gross errors against the POS geometry (beyond "
                        "%g robust sigmas, %g a-priori sigmas and %g times what the POS prior "
                        "explains) and are rejected before the adjustment: %s", len(found),
                        GROSS_SIGMAS, GROSS_MIN_SIGMAS, GROSS_PRIOR, _ray_names(p, found))
        return pts

    def _robust_sigma0(self) -> float:
        """Robust sigma0 of the active residuals, floored at half the a-priori sigma: with
        little redundancy (two-ray points) residuals are small and a bare MAD would reject
        good rays."""
        p, active = self.p, self.active
        vx, vy = self.state["lin"][0], self.state["lin"][1]
        comp = np.concatenate([vx[active], vy[active]]) / np.tile(p.meas_sigma[active], 2)
        return max(1.4826 * np.median(np.abs(comp)), 0.5)

    def _update_used(self, base):
        p = self.p
        cnt = np.bincount(p.meas_point[self.active], minlength=len(p.point_ids))
        self.used[:] = base & ((cnt >= 2) | (p.control & (cnt >= 1)))
        self.active &= self.used[p.meas_point]

    def systematic(self) -> list:
        """The systematic-pattern test, run on the least-squares residuals before any
        rejection: per sensor and image component, the residuals at control points. A model
        that misses a systematic error (an unmodelled range delay, a timing offset) lets the
        free tie points absorb it, and it surfaces at the control points, which cannot move,
        as residuals of one sign and similar size. Blunders are rare and of random sign, so
        the median of the control rays stays near 0 with them. A pattern is reported where
        at least 4 control rays have a median beyond 4 of its standard errors
        (1.2533 sigma / sqrt(n)) and 0.5 sigma, with 75 % of the rays of its sign."""
        p = self.p
        vx, vy = self.state["lin"][0], self.state["lin"][1]
        ctrl = self.active & p.control[p.meas_point]
        found = []
        for name, look, rows in self._pattern_groups(ctrl):
            if rows.size < 4:
                continue
            for comp, v in (("line", vx), ("column", vy)):
                u = v[rows] / p.meas_sigma[rows]
                med = float(np.median(u))
                se = 1.2533 / math.sqrt(rows.size)
                same = float(np.mean(np.sign(u) == np.sign(med)))
                if abs(med) > max(4 * se, 0.5) and same >= 0.75:
                    found.append({"sensor": name, "look": look, "component": comp,
                                  "control_rays": int(rows.size),
                                  "median_px": float(np.median(v[rows])),
                                  "median_sigma": med, "same_sign": same})
        return found

    def _pattern_groups(self, mask):
        """(sensor, look direction name, rows of ``mask``) per sensor and look direction: a
        wrong model errs alike for rays of one sensor looking one way."""
        p, lay = self.p, self.lay
        sensor = lay.scene_cal[p.meas_scene]
        look = self.solver.look_class[p.meas_scene]
        for si, name in enumerate(lay.sensors):
            for cls, label in ((True, "as the first scene"), (False, "opposite")):
                yield name, label, np.flatnonzero(mask & (sensor == si) & (look == cls))

    def _pattern(self, found):
        """(n_meas, 2) the systematic part of each control ray's residual (px), 0 elsewhere,
        and (n_meas, 2) the spread of the control rays about it (in sigmas, robust: 1.4826
        MAD; 0 elsewhere): a wrong model strains the control unevenly across the block, so
        a control ray is a blunder only when it stands out of that spread."""
        p = self.p
        off = np.zeros((p.meas_point.size, 2))
        spread = np.zeros((p.meas_point.size, 2))
        ctrl = p.control[p.meas_point]
        vs = (self.state["lin"][0], self.state["lin"][1])
        groups = {(name, look): rows for name, look, rows in self._pattern_groups(ctrl)}
        for f in found:
            rows = groups[f["sensor"], f["look"]]
            c = 0 if f["component"] == "line" else 1
            u = (vs[c][rows] - f["median_px"]) / p.meas_sigma[rows]
            off[rows, c] = f["median_px"]
            spread[rows, c] = 1.4826 * np.median(np.abs(u))
            f["spread_sigma"] = float(spread[rows[0], c])
        return off, spread

    def _last_cross_rays(self) -> np.ndarray:
        """Mask of active rays that are the last ray of their look direction at a point that
        has rays from the opposite direction: removing one takes the point's intersection
        from two directions down to one."""
        p = self.p
        look = self.solver.look_class[p.meas_scene]
        a = self.active
        n = len(p.point_ids)
        same = np.bincount(p.meas_point[a & look], minlength=n)
        opposite = np.bincount(p.meas_point[a & ~look], minlength=n)
        mine = np.where(look, same[p.meas_point], opposite[p.meas_point])
        other = np.where(look, opposite[p.meas_point], same[p.meas_point])
        return a & (mine == 1) & (other >= 1)

    def reject(self, converged: bool) -> bool:
        """Rejection rounds: one ray per point whose normalized residual exceeds the
        threshold, chosen by leave-one-out, until none does (at most 20 rounds). Control
        rays are tested net of the systematic pattern (:meth:`systematic`): residuals of a
        wrong model are not blunders. A point's last ray from one look direction goes only
        if its residual passes twice the threshold: it alone gives the point its second
        direction, so only a gross error justifies losing it."""
        p, opts = self.p, self.opts
        rounds = 0
        found = self.systematic() if converged else []
        self.model_error = found
        pattern, spread = self._pattern(found)
        while converged and rounds < 20:
            vx, vy = self.state["lin"][0], self.state["lin"][1]
            s0r = self._robust_sigma0()
            scale = np.maximum(spread, s0r) * p.meas_sigma[:, None]
            norm = np.maximum(np.abs(vx - pattern[:, 0]) / scale[:, 0],
                              np.abs(vy - pattern[:, 1]) / scale[:, 1])
            limit = np.where(self._last_cross_rays(), 2 * opts.reject_threshold,
                             opts.reject_threshold)
            bad = np.flatnonzero(self.active & (norm > limit))
            if bad.size == 0:
                break
            rounds += 1
            # one ray per flagged point goes: the one whose removal leaves the other rays most
            # consistent (a blunder pulls the point, so the worst residual can sit on a good
            # ray)
            worst = _leave_one_out(self.solver, self.state["x"], self.state["pts"],
                                   self.active, np.unique(p.meas_point[bad]), norm)
            worst = worst[norm[worst] > limit[worst]]
            if worst.size == 0:
                break
            self.rejected[worst] = True
            self.active[worst] = False
            self._update_used(self.used.copy())
            self.state["phase"] = f"{PHASES['rejection']} {rounds} ({worst.size} rays out)"
            converged = self.gauss_newton(huber=False)
        return converged

    def readmit(self, converged: bool) -> bool:
        """Re-admission: a good ray of a point with a blunder can look worst while the
        blunder still pulls the point; once the solution is clean it fits again and comes
        back."""
        p, opts = self.p, self.opts
        n_meas = p.meas_point.size
        for _ in range(3):
            if not (converged and self.rejected.any()):
                break
            cand = np.flatnonzero(self.rejected & self.used0[p.meas_point])
            cand = cand[np.isfinite(self.state["pts"][p.meas_point[cand], 0])]
            if cand.size == 0:
                break
            probe = np.zeros(n_meas, dtype=bool)
            probe[cand] = True
            lin_r = self.solver.linearise(self.state["x"], self.state["pts"], probe,
                                          np.ones(n_meas), False)
            s0r = self._robust_sigma0()
            norm = (np.maximum(np.abs(lin_r[0][cand]), np.abs(lin_r[1][cand]))
                    / p.meas_sigma[cand])
            back = cand[norm <= opts.reject_threshold * s0r]
            if back.size == 0:
                break
            self.rejected[back] = False
            self.active[back] = True
            self._update_used(self.used0)
            self.state["phase"] = f"{PHASES['readmission']} ({back.size} rays back)"
            converged = self.gauss_newton(huber=False)
        return converged
