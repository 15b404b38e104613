"""Block adjustment with POS data, sparse GCPs and self-calibration (paper Eq. 16-18).

  sargeo adjust SCENES... --measurements M --points P [--crs C]
                [--control IDS | --control-file F] [--self-calibration]
                [--group-by scene|strip] [--pos-sigma-m S] [--pos-drift-sigma-mps S]
                [--att-sigma-deg S] [--att-drift-sigma-degps S] [--cal-sigma-px S]
                [--sigma-px S] [--model rcd|rd] --out ORIENTATION --report REPORT
                --points-out ADJUSTED [--plot PNG]

SCENES are scene files (or folders of them). Points of --points named by --control are ground
control; the other known points that are measured become check points. Exit 0 when the
adjustment converged, 1 when it did not (the report says why), 2 on bad input.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .common import (add_crs_arg, add_prior_args, finite_or_null, load_scene, log, positive_float,
                     priors_from,
                     scene_files)


def add_arguments(p):
    p.add_argument("scenes", nargs="+", metavar="SCENE", help="scene files or folders")
    p.add_argument("--measurements", required=True)
    p.add_argument("--points", required=True, help="known points CSV (id,x,y,z[,sx,sy,sz])")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--control", default="", help="comma-separated GCP ids")
    g.add_argument("--control-file", help="file of GCP ids (JSON list or one per line)")
    p.add_argument("--self-calibration", action="store_true", help="estimate dx0, dy0 per sensor")
    p.add_argument("--group-by", choices=["scene", "strip"], default="scene")
    p.add_argument("--model", choices=["rcd", "rd"], default="rcd")
    p.add_argument("--gcp-sigma-m", type=positive_float, default=0.1,
                   help="GCP sigma where the points file gives none (m)")
    p.add_argument("--no-robust", action="store_true", help="no reweighting or rejection")
    p.add_argument("--out", required=True, help="orientation JSON")
    p.add_argument("--report", required=True, help="report JSON")
    p.add_argument("--points-out", required=True, help="adjusted points CSV")
    p.add_argument("--plot", help="residual plot of the block (PNG)")
    add_crs_arg(p)
    add_prior_args(p)


def _control_ids(args):
    from sargeo.errors import InputError
    if args.control_file:
        try:
            text = Path(args.control_file).read_text()
        except OSError as exc:
            raise InputError(args.control_file, "(file)", "a readable file",
                             got=exc.strerror) from None
        try:
            ids = json.loads(text)
            if not isinstance(ids, list):
                raise ValueError
            return [str(i) for i in ids]
        except ValueError:
            return [t for t in text.replace(",", " ").split() if t]
    return [t.strip() for t in args.control.split(",") if t.strip()]


def run(args) -> int:
    from sargeo.adjustment import AdjustmentOptions, BlockProblem, adjust
    from sargeo.errors import InputError
    from sargeo.geodesy import parse_crs, to_ecef
    from sargeo.io.points_csv import read_ground_points, read_measurements

    from .common import check_output_file
    crs = parse_crs(args.crs)
    for flag in ("out", "report", "points_out", "plot"):
        if getattr(args, flag, None):
            check_output_file(getattr(args, flag), "--" + flag.replace("_", "-"))
    files = scene_files(args.scenes)
    if not files:
        raise InputError("SCENES", "(arguments)", "at least one scene file")
    scenes = [load_scene(f) for f in files]
    ids = [s.id for s in scenes]
    dup = {i for i in ids if ids.count(i) > 1}
    if dup:
        raise InputError("SCENES", "id", "unique scene ids", got=sorted(dup)[0])
    scene_index = {s: k for k, s in enumerate(ids)}
    known = read_ground_points(args.points)
    meas = read_measurements(args.measurements)
    if any(s is None for s in meas.scene_ids):
        raise InputError(args.measurements, "(header)", "columns point_id,scene_id,line,column")
    unknown_scenes = sorted({s for s in meas.scene_ids if s not in scene_index})
    if unknown_scenes:
        raise InputError(args.measurements, "scene_id",
                         "ids of the given scenes", got=unknown_scenes[0])
    control = _control_ids(args)
    known_index = {pid: k for k, pid in enumerate(known.ids)}
    missing = [c for c in control if c not in known_index]
    if missing:
        raise InputError("--control", "id", f"ids of points in {args.points}", got=missing[0])

    point_ids = list(known.ids)
    index = dict(known_index)
    for pid in meas.point_ids:
        if pid not in index:
            index[pid] = len(point_ids)
            point_ids.append(pid)
    n_p = len(point_ids)
    known_ecef = np.full((n_p, 3), np.nan)
    if known.xyz.size:
        known_ecef[:len(known.ids)] = to_ecef(known.xyz[:, 0], known.xyz[:, 1], known.xyz[:, 2],
                                              crs)
    sig = np.full((n_p, 3), args.gcp_sigma_m)
    if known.sigma_m is not None:
        s = known.sigma_m
        sig[:len(known.ids)] = np.where(np.isfinite(s), s, args.gcp_sigma_m)
    ctrl = np.zeros(n_p, dtype=bool)
    ctrl[[index[c] for c in control]] = True
    mp = np.array([index[p] for p in meas.point_ids], dtype=int)
    ms = np.array([scene_index[s] for s in meas.scene_ids], dtype=int)
    counts = np.bincount(mp, minlength=n_p)
    once = ~ctrl & (counts == 1)
    if once.any():
        log.warning("%d points are measured in one scene only and cannot be intersected "
                    "(e.g. %s); left out", int(once.sum()), point_ids[int(np.argmax(once))])
    sigma = np.where(np.isfinite(meas.sigma_px), meas.sigma_px, args.sigma_px)
    problem = BlockProblem(tuple(scenes), tuple(point_ids), known_ecef, sig, ctrl, mp, ms,
                           meas.line, meas.column, sigma)
    opts = AdjustmentOptions(model=args.model, self_calibration=args.self_calibration,
                             group_by=args.group_by, priors=priors_from(args),
                             robust=not args.no_robust)

    def progress(it, cost, phase):
        log.info("iteration %2d  %-28s weighted sum of squares %.6g", it, phase, cost)
    result = adjust(problem, opts, progress)
    from sargeo.adjustment import CONVERGED
    if result.converged:
        log.info("converged after %d iterations: %s", result.iterations, CONVERGED)
    report = build_report(problem, result, opts)
    _write_outputs(args, problem, result, report, crs)
    print(summary_table(report))
    if not result.converged:
        log.warning("the adjustment did not converge: %s", result.reason)
        return 1
    return 0


def _enu_diff(a, b):
    from sargeo.geodesy import enu_basis, geodetic
    g = geodetic(b)
    r = enu_basis(g[:, 0], g[:, 1])
    return np.einsum("nij,nj->ni", r, a - b)


def _stats(d):
    if d.shape[0] == 0:
        return {"count": 0}
    plane = np.hypot(d[:, 0], d[:, 1])
    return {"count": int(d.shape[0]), "rms_plane_m": float(np.sqrt(np.mean(plane ** 2))),
            "rms_height_m": float(np.sqrt(np.mean(d[:, 2] ** 2))),
            "max_plane_m": float(plane.max()), "max_height_m": float(np.abs(d[:, 2]).max())}


def build_report(problem, result, opts) -> dict:
    p = problem
    act = ~result.rejected & result.used_points[p.meas_point] & np.isfinite(result.v_x)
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
    rep["unused_points"] = int((~result.used_points).sum())
    return rep


def summary_table(rep) -> str:
    def f(d, k):
        v = d.get(k)
        return "-" if v is None else f"{v:.3f}"
    lines = [f"model {rep['model']}  converged {rep['converged']}  iterations {rep['iterations']}"
             f"  sigma0 {rep['sigma0']:.3f}  redundancy {rep['redundancy']}",
             f"image residuals rms: line {rep['image_residuals']['rms_line_px']:.3f} px, "
             f"column {rep['image_residuals']['rms_column_px']:.3f} px;  "
             f"rejected {len(rep['rejected'])}",
             f"{'':10}{'count':>7}{'rms plane m':>13}{'rms height m':>14}{'max plane m':>13}"
             f"{'max height m':>14}"]
    for name in ("control", "check"):
        d = rep[name]
        lines.append(f"{name:10}{d['count']:>7}{f(d, 'rms_plane_m'):>13}{f(d, 'rms_height_m'):>14}"
                     f"{f(d, 'max_plane_m'):>13}{f(d, 'max_height_m'):>14}")
    for k, c in rep["calibration"].items():
        sdx = "-" if c["sd_dx0_px"] is None else f"{c['sd_dx0_px']:.3f}"
        sdy = "-" if c["sd_dy0_px"] is None else f"{c['sd_dy0_px']:.3f}"
        lines.append(f"calibration {k}: dx0 {c['dx0_px']:.3f} +- {sdx} px, "
                     f"dy0 {c['dy0_px']:.3f} +- {sdy} px")
    return "\n".join(lines)


def _write_outputs(args, problem, result, report, crs):
    from sargeo.geodesy import from_ecef
    from sargeo.io.atomic import write_text
    from sargeo.io.orientation_json import write_orientation
    from sargeo.io.points_csv import write_csv
    write_orientation(args.out, result.orientation)
    write_text(args.report, json.dumps(finite_or_null(report), indent=1) + "\n")
    x, y, z = from_ecef(result.points_ecef, crs)
    sd = result.point_sd_enu if result.point_sd_enu is not None else np.full((len(x), 3), np.nan)
    from .common import coordinate_decimals
    write_csv(args.points_out, ["id", "x", "y", "z", "sx", "sy", "sz"],
              [(i, a, b, c, *s) for i, a, b, c, s in zip(problem.point_ids, x, y, z, sd)],
              coordinate_decimals(crs))
    if args.plot:
        from sargeo.plots import residual_plot
        residual_plot(args.plot, problem, result)
