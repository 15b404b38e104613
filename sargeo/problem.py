"""A block adjustment problem from what users have (scenes, ground points, image measurements,
control ids), and the report of its solution: the same problem and the same report from Python
as from ``sargeo adjust``."""

from __future__ import annotations

import logging
from typing import Sequence

import numpy as np

from .adjustment import AdjustmentOptions, AdjustmentResult, BlockProblem
from .errors import InputError
from .geodesy import enu_basis, geodetic, parse_crs, to_ecef

log = logging.getLogger(__name__)


def build_problem(scenes: Sequence, ground, measurements, control: Sequence[str] = (),
                  crs="EPSG:4979", gcp_sigma_m: float = 0.1, sigma_px: float = 0.5,
                  sources: tuple = ("points", "measurements", "control")) -> BlockProblem:
    """The :class:`sargeo.adjustment.BlockProblem` of ``scenes`` (Scene, unique ids), known
    ``ground`` points (:class:`sargeo.io.points_csv.GroundPoints` in ``crs``, with optional
    per-point sigmas), ``measurements`` (:class:`sargeo.io.points_csv.ImageMeasurements` with
    scene ids) and the ids of the points that are ``control``; ``gcp_sigma_m`` and
    ``sigma_px`` where the files give none. ``sources`` names the two files and the control
    list in errors."""
    pts_src, meas_src, ctrl_src = sources
    ids = [s.id for s in scenes]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise InputError("SCENES", "id", "unique scene ids", got=dup[0])
    scene_index = {s: k for k, s in enumerate(ids)}
    if any(s is None for s in measurements.scene_ids):
        raise InputError(meas_src, "(header)", "columns point_id,scene_id,line,column")
    unknown_scenes = sorted({s for s in measurements.scene_ids if s not in scene_index})
    if unknown_scenes:
        raise InputError(meas_src, "scene_id", "ids of the given scenes", got=unknown_scenes[0])
    known_index = {pid: k for k, pid in enumerate(ground.ids)}
    missing = [c for c in control if c not in known_index]
    if missing:
        raise InputError(ctrl_src, "id", f"ids of points in {pts_src}", got=missing[0])
    point_ids = list(ground.ids)
    index = dict(known_index)
    for pid in measurements.point_ids:
        if pid not in index:
            index[pid] = len(point_ids)
            point_ids.append(pid)
    n_p = len(point_ids)
    known_ecef = np.full((n_p, 3), np.nan)
    if ground.xyz.size:
        known_ecef[:len(ground.ids)] = to_ecef(ground.xyz[:, 0], ground.xyz[:, 1],
                                               ground.xyz[:, 2], parse_crs(crs))
    sig = np.full((n_p, 3), float(gcp_sigma_m))
    if ground.sigma_m is not None:
        s = ground.sigma_m
        sig[:len(ground.ids)] = np.where(np.isfinite(s), s, gcp_sigma_m)
    ctrl = np.zeros(n_p, dtype=bool)
    ctrl[[index[c] for c in control]] = True
    mp = np.array([index[p] for p in measurements.point_ids], dtype=int)
    ms = np.array([scene_index[s] for s in measurements.scene_ids], dtype=int)
    counts = np.bincount(mp, minlength=n_p)
    if len(control):
        named = list(dict.fromkeys(control))
        unmeasured = [c for c in named if counts[index[c]] == 0]
        if len(unmeasured) == len(named):
            raise InputError(ctrl_src, "id", f"control points measured in {meas_src}",
                             got=f"none of the {len(named)} is measured ({_ids(named)})")
        if unmeasured:
            log.warning("%d of %d control points have no measurement in %s and are left "
                        "out: %s", len(unmeasured), len(named), meas_src, _ids(unmeasured))
    once = ~ctrl & (counts == 1)
    if once.any():
        log.warning("%d points are measured in one scene only and cannot be intersected "
                    "(e.g. %s); left out", int(once.sum()), point_ids[int(np.argmax(once))])
    sigma = np.where(np.isfinite(measurements.sigma_px), measurements.sigma_px, sigma_px)
    return BlockProblem(tuple(scenes), tuple(point_ids), known_ecef, sig, ctrl, mp, ms,
                        measurements.line, measurements.column, sigma)


def _ids(ids, n: int = 8) -> str:
    return ", ".join(ids[:n]) + (f" and {len(ids) - n} more" if len(ids) > n else "")


def _enu_diff(a, b):
    g = geodetic(b)
    return np.einsum("nij,nj->ni", enu_basis(g[:, 0], g[:, 1]), a - b)


def _stats(d):
    if d.shape[0] == 0:
        return {"count": 0}
    plane = np.hypot(d[:, 0], d[:, 1])
    return {"count": int(d.shape[0]), "rms_plane_m": float(np.sqrt(np.mean(plane ** 2))),
            "rms_height_m": float(np.sqrt(np.mean(d[:, 2] ** 2))),
            "max_plane_m": float(plane.max()), "max_height_m": float(np.abs(d[:, 2]).max())}


def adjustment_report(problem: BlockProblem, result: AdjustmentResult,
                      opts: AdjustmentOptions) -> dict:
    """The report ``sargeo adjust --report`` writes: convergence, sigma0, the statistics,
    image residuals, control and check point differences (ENU, m), calibration, rejected
    measurements with their residuals."""
    p = problem
    act = ~result.rejected & result.used_points[p.meas_point] & np.isfinite(result.v_x)
    if result.outside is not None:
        act &= ~result.outside
    known = np.isfinite(p.known_ecef[:, 0])
    chk = known & ~p.control & result.used_points
    ctl = p.control & result.used_points
    rep = {"model": opts.model, "converged": bool(result.converged),
           "iterations": int(result.iterations), "sigma0": result.sigma0}
    if not result.converged:
        rep["reason"] = result.reason
    rep.update(result.statistics)
    rep["image_residuals"] = {"rms_line_px": float(np.sqrt(np.mean(result.v_x[act] ** 2))),
                              "rms_column_px": float(np.sqrt(np.mean(result.v_y[act] ** 2)))}
    rep["control"] = _stats(_enu_diff(result.points_ecef[ctl], p.known_ecef[ctl]))
    rep["check"] = _stats(_enu_diff(result.points_ecef[chk], p.known_ecef[chk]))
    rep["calibration"] = {k: {"dx0_px": c.dx0_px, "dy0_px": c.dy0_px, "sd_dx0_px": c.sd_dx0_px,
                              "sd_dy0_px": c.sd_dy0_px}
                          for k, c in result.orientation.calibration.items()}
    rep["rejected"] = [{"point_id": p.point_ids[p.meas_point[k]],
                        "scene_id": p.scenes[p.meas_scene[k]].id,
                        "line_px": float(result.v_x[k]), "column_px": float(result.v_y[k])}
                       for k in np.flatnonzero(result.rejected)]
    if result.outside is not None and result.outside.any():
        # measurements left out: outside their image or not finite
        rep["outside_image"] = [{"point_id": p.point_ids[p.meas_point[k]],
                                 "scene_id": p.scenes[p.meas_scene[k]].id,
                                 "line": float(p.meas_line[k]),
                                 "column": float(p.meas_column[k])}
                                for k in np.flatnonzero(result.outside)]
    rep["unused_points"] = int((~result.used_points).sum())
    return rep


def summary_table(rep: dict) -> str:
    """The report as the few lines ``sargeo adjust`` prints."""
    def f(d, k):
        v = d.get(k)
        return "-" if v is None else f"{v:.3f}"
    lines = [f"model {rep['model']}  converged {rep['converged']}  iterations {rep['iterations']}"
             f"  sigma0 {rep['sigma0']:.3f}  redundancy {rep['redundancy']}",
             f"image residuals rms: line {rep['image_residuals']['rms_line_px']:.3f} px, "
             f"column {rep['image_residuals']['rms_column_px']:.3f} px;  "
             f"rejected {len(rep['rejected'])}"
             + (f", outside the image {len(rep['outside_image'])}"
                if rep.get("outside_image") else ""),
             f"{'':10}{'count':>7}{'rms plane m':>13}{'rms height m':>14}{'max plane m':>13}"
             f"{'max height m':>14}"]
    for name in ("control", "check"):
        d = rep[name]
        lines.append(f"{name:10}{d['count']:>7}{f(d, 'rms_plane_m'):>13}{f(d, 'rms_height_m'):>14}"
                     f"{f(d, 'max_plane_m'):>13}{f(d, 'max_height_m'):>14}")
    if rep.get("model_error"):
        lines.append(rep["model_error"]["message"])
    for k, c in rep["calibration"].items():
        sdx = "-" if c["sd_dx0_px"] is None else f"{c['sd_dx0_px']:.3f}"
        sdy = "-" if c["sd_dy0_px"] is None else f"{c['sd_dy0_px']:.3f}"
        lines.append(f"calibration {k}: dx0 {c['dx0_px']:.3f} +- {sdx} px, "
                     f"dy0 {c['dy0_px']:.3f} +- {sdy} px")
    return "\n".join(lines)
