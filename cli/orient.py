"""Single-image orientation (paper Table 1): the residuals v_x, v_y (px) of each GCP under
each model, and with --resect the least-squares estimation of the scene's Eq. 16 corrections
(and, with --self-calibration, dx0/dy0) from its GCPs.

  sargeo orient SCENE --points ground.csv --measurements image.csv
                [--models leberl,rd,rcp,rcd] [--resect [--model rcd] [--self-calibration]
                --orientation-out O.json] --json OUT

Exit 0 when done, 1 when the resection did not converge (the report is written and says
so; the orientation is not, since other commands would apply it), 2 on bad input.
"""

from __future__ import annotations

import json
import math

import numpy as np

from .common import (SCENE_FORMATS, add_crs_arg, add_prior_args, check_block, load_scene, log,
                     priors_from, product_priors)


def add_arguments(p):
    p.add_argument("scene", metavar="SCENE",
                   help="scene metadata: " + SCENE_FORMATS)
    p.add_argument("--points", required=True, help="ground points CSV (id,x,y,z)")
    p.add_argument("--measurements", required=True,
                   help="image measurements CSV (point_id,scene_id,line,column or id,line,column)")
    p.add_argument("--models", default="leberl,rd,rcp,rcd",
                   help="comma-separated models to report (default leberl,rd,rcp,rcd)")
    p.add_argument("--json", required=True, help="report JSON")
    p.add_argument("--resect", action="store_true", help="estimate the Eq. 16 corrections")
    p.add_argument("--model", default="rcd", choices=["rd", "leberl", "rcd", "rcp"],
                   help="model of the resection (default rcd)")
    p.add_argument("--self-calibration", action="store_true", help="estimate dx0, dy0 too")
    p.add_argument("--orientation-out", help="write the resection as sargeo-orientation/1")
    add_crs_arg(p)
    add_prior_args(p)


def run(args) -> int:
    from sargeo.errors import InputError
    from sargeo.geodesy import parse_crs, to_ecef
    from sargeo.io.atomic import write_text
    from sargeo.io.points_csv import read_ground_points, read_measurements
    from sargeo.resection import point_residuals, resect
    from sargeo.sensors import MODELS, corrected_model

    if not args.resect:
        for flag, v in (("--orientation-out", args.orientation_out),
                        ("--self-calibration", args.self_calibration or None)):
            if v is not None:
                raise InputError(flag, "--resect", "--resect with it (it applies to the "
                                 "resection)")
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    for m in models:
        if m not in MODELS:
            raise InputError("--models", "model", "ids among " + ", ".join(MODELS), got=m)
    from .common import (check_distinct_paths, check_output_file, check_output_names,
                         input_paths)
    crs = parse_crs(args.crs)
    check_distinct_paths(input_paths(args, [args.scene]),
                         [("--json", args.json), ("--orientation-out", args.orientation_out)])
    check_output_names([("--json", args.json, "json"),
                        ("--orientation-out", args.orientation_out, "json")])
    check_output_file(args.json, "--json")
    if args.orientation_out:
        check_output_file(args.orientation_out, "--orientation-out")
    scene = load_scene(args.scene)
    if args.resect:
        check_block([scene], args.model)
    pts = read_ground_points(args.points)
    meas = read_measurements(args.measurements).for_scene(scene.id)
    index = {pid: k for k, pid in enumerate(pts.ids)}
    keep = [k for k, pid in enumerate(meas.point_ids) if pid in index]
    missing = len(meas.point_ids) - len(keep)
    if missing:
        log.warning("%d measurements name points not in %s; skipped", missing, args.points)
    if not keep:
        raise InputError(args.measurements, "point_id",
                         f"measurements of scene '{scene.id}' naming points of {args.points}")
    ids = [meas.point_ids[k] for k in keep]
    unmeasured = sorted(set(pts.ids) - set(ids))
    if unmeasured:
        log.info("%d points of %s have no measurement in scene %s and are not used: %s%s",
                 len(unmeasured), args.points, scene.id, ", ".join(unmeasured[:10]),
                 " ..." if len(unmeasured) > 10 else "")
    xyz = pts.xyz[[index[i] for i in ids]]
    ecef = to_ecef(xyz[:, 0], xyz[:, 1], xyz[:, 2], crs)
    line, column = meas.line[keep], meas.column[keep]
    # points that no model can place (swapped lon/lat, another CRS) give NaN residuals:
    # say so and exit 1, as `sargeo project` does
    from .common import likely_cause
    pos = corrected_model(scene, "rd")
    seen = pos.ground_to_image(ecef).valid
    if not seen.any():
        log.error("no point has an image position%s", likely_cause(xyz, crs, pos))
        return 1
    if not seen.all():
        # left out of the residuals' RMS and of the resection: one bad point does not spoil
        # the batch (its v_y was infinite, the RMS NaN)
        bad = [i for i, s in zip(ids, seen) if not s]
        log.warning("%d of %d points have no image position and are left out: %s%s",
                    len(bad), len(seen), ", ".join(bad[:10]), " ..." if len(bad) > 10 else "")
        ids = [i for i, s in zip(ids, seen) if s]
        ecef, line, column = ecef[seen], line[seen], column[seen]
        keep = [k for k, s in zip(keep, seen) if s]
    report = {"scene": scene.id, "models": {}}
    for m in models:
        if m == "rcp" and scene.attitude is None:
            log.warning("scene %s has no POS attitude: model rcp skipped", scene.id)
            continue
        report["models"][m] = point_residuals(corrected_model(scene, m), ids, ecef, line,
                                              column).to_dict()
    if args.resect:
        sig = np.where(np.isfinite(meas.sigma_px[keep]), meas.sigma_px[keep], args.sigma_px)
        priors = priors_from(args, [scene]).merged()
        sp = product_priors(args, [scene], args.model)
        res = resect(scene, args.model, ids, ecef, line, column, sig, priors,
                     args.self_calibration, scene_prior=sp[0] if sp else None)
        if not res:
            log.warning("resection did not converge in %d iterations", res.iterations)
        report["resection"] = _resection_dict(args.model, res)
        from .common import priors_and_sources, priors_dict
        report["resection"]["priors"] = priors_dict(priors, priors_and_sources(args,
                                                                              [scene])[1])
        if sp:
            # the product's own accuracy weights the resection
            report["resection"]["priors"]["scene"] = sp[0].to_dict()
        if args.orientation_out and res:
            from sargeo.io.orientation_json import write_orientation
            write_orientation(args.orientation_out, _as_orientation(scene, args.model, res))
        elif args.orientation_out:     # an orientation that other commands would apply
            log.warning("%s not written: the resection did not converge",
                        args.orientation_out)
    write_text(args.json, json.dumps(report, indent=1) + "\n")
    for m, r in report["models"].items():
        log.info("%-7s rms v_x %10.3f px   rms v_y %10.3f px", m, r["rms_x"] or float("nan"),
                 r["rms_y"] or float("nan"))
    if args.resect:
        r = report["resection"]
        def num(v):
            return float("nan") if v is None else v
        log.info("resection (%s): rms v_x %.3f -> %.3f px, v_y %.3f -> %.3f px, sigma0 %.3f",
                 args.model, *map(num, (r["before"]["rms_x"], r["after"]["rms_x"],
                                        r["before"]["rms_y"], r["after"]["rms_y"],
                                        r["sigma0"])))
        log.info("resection: %d image observations, %d unknowns (%.1f determined by the "
                 "GCPs, the rest by the POS priors)%s", r["observations"]["image"],
                 r["unknowns"], r["unknowns_determined_by_gcps"],
                 f"; fixed by the priors: {', '.join(r['fixed_by_priors'])}"
                 if r["fixed_by_priors"] else "")
        if not res:
            return 1       # as adjust: written, and said in the exit code
    return 0


def _coeffs(res):
    out = {}
    for name, v, s, d in zip(res.names, _values(res), res.sd, res.data_share):
        scale = math.degrees(1.0) if name[0] in "fg" else 1.0
        out[name] = {"value": v * scale, "sd": float(s) * scale, "data_share": float(d)}
    return out


def _values(res):
    c = res.correction
    table = {"a0": c.a[0], "a1": c.a[1], "b0": c.b[0], "b1": c.b[1], "c0": c.c[0], "c1": c.c[1],
             "f0": c.f[0], "f1": c.f[1], "g0": c.g[0], "g1": c.g[1], "vE": c.v_mps[0],
             "vN": c.v_mps[1], "vU": c.v_mps[2], "dx0": c.dx0_px, "dy0": c.dy0_px}
    return [float(table[n]) for n in res.names]


def _resection_dict(model, res):
    return {"model": model, "converged": res.converged, "iterations": res.iterations,
            "sigma0": res.sigma0,
            "observations": {"image": res.image_observations, "prior": res.unknowns},
            "unknowns": res.unknowns, "redundancy": res.redundancy,
            "redundancy_without_priors": res.redundancy_without_priors,
            "unknowns_determined_by_gcps": float(np.sum(res.data_share)),
            "fixed_by_priors": list(res.prior_fixed),
            "coefficients": _coeffs(res),
            "units": "a,b,c: m and m/s; f,g: deg and deg/s; v: m/s; dx0,dy0: px",
            "before": res.before.to_dict(), "after": res.after.to_dict()}


def _as_orientation(scene, model, res):
    from sargeo.orientation import Calibration, GroupCorrection, Orientation
    c = res.correction
    sd = dict(zip(res.names, res.sd))
    grp = GroupCorrection(scenes=(scene.id,), t_ref_s=c.t_ref_s, a_m=c.a, b_m=c.b, c_m=c.c,
                          f_rad=c.f, g_rad=c.g,
                          v_mps=None if model in ("rcd", "rcp") else c.v_mps,
                          sd={k: [float(sd.get(k + "0", 0.0)), float(sd.get(k + "1", 0.0))]
                              for k in ("a", "b", "c")})
    cal = {}
    if "dx0" in sd:
        cal[scene.sensor] = Calibration(c.dx0_px, c.dy0_px, float(sd["dx0"]), float(sd["dy0"]))
    return Orientation(model, {scene.id: grp}, cal, {"sigma0": res.sigma0})
