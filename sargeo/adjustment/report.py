"""What an adjustment reports: residuals at the solution, the adjusted orientation with its
standard deviations, weak points, and the messages of a failed model evaluation."""

from __future__ import annotations

import logging
import math

import numpy as np

from ..geodesy import enu_basis, geodetic
from ..orientation import Calibration, GroupCorrection, Orientation
from . import kernels as adjustment_kernels
from .problem import BlockProblem, _Layout, lay_scene_ids

log = logging.getLogger(__name__)


def _model_error_message(found, sigma0: float, self_calibration: bool) -> str:
    parts = [f"{f['component']} {f['median_px']:+.2f} px (median of {f['control_rays']} "
             f"control rays of {f['sensor']} looking {f['look']})" for f in found]
    hint = ("check the control coordinates (datum, geoid) and the scenes' timing and range "
            "annotations" if self_calibration else "try --self-calibration")
    return (f"sigma0 {sigma0:.2f}: the residuals at control points share a systematic offset, "
            f"{'; '.join(parts)}: the model misses a systematic error, and these rays were "
            f"not rejected for it; {hint}")


def _residuals_at(solver, x, ks, xyz):
    """Residuals (v_x, v_y) and point partials of measurements ``ks`` at points ``xyz``."""
    p = solver.p
    vx = np.empty(ks.size)
    vy = np.empty(ks.size)
    jp = np.empty((ks.size, 2, 3))
    scenes = p.meas_scene[ks]
    for s in np.unique(scenes):
        sel = np.flatnonzero(scenes == s)
        r = solver.model(x, s).residuals(xyz[sel], p.meas_line[ks[sel]], p.meas_column[ks[sel]],
                                         partials="point")
        vx[sel], vy[sel], jp[sel] = r.v_x, r.v_y, r.d_point
    return vx, vy, jp


def _one_line(p: BlockProblem, used, rays=None) -> np.ndarray:
    """Points (not control) whose rays (those of the mask ``rays``, all when None) all come
    from one line of flight (one strip): their range circles share an axis, so the height is
    undetermined."""
    line_of = {}
    line_idx = np.array([line_of.setdefault(s.strip or s.id, len(line_of)) for s in p.scenes])
    keep = np.arange(p.meas_point.size) if rays is None else np.flatnonzero(rays)
    lines = line_idx[p.meas_scene[keep]]
    n_p = len(p.point_ids)
    order = np.argsort(p.meas_point[keep], kind="stable")
    mp, ln = p.meas_point[keep][order], lines[order]
    first_of = np.full(n_p, -1)
    starts = np.flatnonzero(np.r_[True, mp[1:] != mp[:-1]])
    first_of[mp[starts]] = ln[starts]
    differs = np.zeros(n_p, dtype=bool)
    np.logical_or.at(differs, mp, ln != first_of[mp])
    return used & ~differs & ~p.control


def _weak_points(solver, x, pts, active, used, limit=1e-8):
    p = solver.p
    _, _, _, jp, _ = solver.linearise(x, pts, active, np.ones(active.size), "point")
    a = np.flatnonzero(active)
    j = jp[a] / p.meas_sigma[a, None, None]
    v, _ = adjustment_kernels.point_normals(np.ascontiguousarray(j), np.zeros((0, 2)),
                                 np.ascontiguousarray(p.meas_point[a]), len(pts))
    if solver.ctrl_idx.size:
        v[solver.ctrl_idx] += solver.wg
    vu = v[used]
    # a point whose partials are not finite (its rays miss the model's domain) is weak:
    # eigvalsh of a NaN matrix fails ("Eigenvalues did not converge")
    bad = ~np.isfinite(vu).all(axis=(1, 2))
    vu[bad] = 0.0
    ev = np.linalg.eigvalsh(vu)
    weak = np.zeros(len(pts), dtype=bool)
    weak[np.flatnonzero(used)] = bad | (ev[:, 0] <= limit * np.maximum(ev[:, 2], 1e-300))
    return weak


def _enu_sd(cov, pts, used, sigma0):
    """East/north/up standard deviations of points from their ECEF cofactor matrices."""
    g = geodetic(np.where(used[:, None], pts, [[6378137.0, 0, 0]]))
    r = enu_basis(g[:, 0], g[:, 1])
    cenu = np.einsum("nai,nij,nbj->nab", r, cov, r)
    sd = sigma0 * np.sqrt(np.clip(np.einsum("nii->ni", cenu), 0, None))
    sd[~used] = np.nan
    return sd


def _orientation(lay: _Layout, x, sd, opts, sigma0) -> Orientation:
    groups = {}
    for gi, name in enumerate(lay.group_names):
        v = x[gi * lay.nc:(gi + 1) * lay.nc]
        s = sd[gi * lay.nc:(gi + 1) * lay.nc]
        att = lay.kind.attitude_params
        sdd = {"a_m": [s[0], s[1]], "b_m": [s[2], s[3]], "c_m": [s[4], s[5]]}
        if att:
            sdd.update(f_deg=[math.degrees(s[6]), math.degrees(s[7])],
                       g_deg=[math.degrees(s[8]), math.degrees(s[9])])
        else:
            sdd.update(v_mps=[s[6], s[7], s[8]])
        groups[name] = GroupCorrection(
            scenes=tuple(lay_scene_ids(lay, gi)), t_ref_s=float(lay.t_ref[gi]),
            a_m=(v[0], v[1]), b_m=(v[2], v[3]), c_m=(v[4], v[5]),
            f_rad=(v[6], v[7]) if att else (0.0, 0.0), g_rad=(v[8], v[9]) if att else (0.0, 0.0),
            v_mps=None if att else (v[6], v[7], v[8]),
            sd={k: [float(t) if np.isfinite(t) else None for t in vals]
                for k, vals in sdd.items()})
    cal = {}
    if lay.self_cal:
        for ci, name in enumerate(lay.sensors):
            c = lay.n_orient + 2 * ci
            fin = np.isfinite(sd[c])
            cal[name] = Calibration(float(x[c]), float(x[c + 1]),
                                    float(sd[c]) if fin else None,
                                    float(sd[c + 1]) if fin else None)
    return Orientation(opts.model, groups, cal, {"sigma0": sigma0})
