"""Block adjustment with POS data, sparse GCPs and self-calibration (paper Eq. 16-18).

  sargeo adjust SCENES... --measurements M --points P [--crs C]
                [--control IDS | --control-file F] [--self-calibration]
                [--group-by scene|strip] [--pos-sigma-m S] [--pos-drift-sigma-mps S]
                [--att-sigma-deg S] [--att-drift-sigma-degps S] [--cal-sigma-px S]
                [--sigma-px S] [--model rcd|rd] --out ORIENTATION --report REPORT
                --points-out ADJUSTED [--plot PNG]

SCENES are scene files (or folders of them). Points of --points named by --control are ground
control; the other known points that are measured become check points. Exit 0 when the
adjustment converged, 1 when it did not (the report says why) or broke down numerically (no
outputs then), 2 on bad input.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .common import (SCENE_FORMATS, add_crs_arg, add_prior_args, check_block, finite_or_null,
                     load_scene, log, priors_from, product_priors, scene_files, sigma)


def add_arguments(p):
    p.add_argument("scenes", nargs="+", metavar="SCENE",
                   help="scene metadata: " + SCENE_FORMATS + "; or a folder of them")
    p.add_argument("--measurements", required=True,
                   help="image measurements CSV (point_id,scene_id,line,column), from "
                        "sargeo match or measured by hand")
    p.add_argument("--points", required=True, help="known points CSV (id,x,y,z[,sx,sy,sz])")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--control", default="", help="comma-separated GCP ids")
    g.add_argument("--control-file", help="file of GCP ids (JSON list or one per line)")
    p.add_argument("--self-calibration", action="store_true", help="estimate dx0, dy0 per sensor")
    p.add_argument("--group-by", choices=["scene", "strip"], default="scene")
    p.add_argument("--model", choices=["rcd", "rd"], default="rcd")
    p.add_argument("--gcp-sigma-m", type=sigma(1e4, "m"), default=0.1,
                   help="GCP sigma where the points file gives none (m; at most 10000)")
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
    from sargeo.adjustment import AdjustmentOptions, adjust
    from sargeo.errors import InputError
    from sargeo.geodesy import parse_crs
    from sargeo.io.points_csv import read_ground_points, read_measurements
    from sargeo.problem import adjustment_report, build_problem, summary_table

    from .common import (check_distinct_paths, check_output_file, check_output_names,
                         input_paths)
    crs = parse_crs(args.crs)
    files = scene_files(args.scenes)
    outputs = [("--" + f.replace("_", "-"), getattr(args, f, None))
               for f in ("out", "report", "points_out", "plot")]
    check_distinct_paths(input_paths(args, files), outputs)
    check_output_names([(flag, path, kind) for (flag, path), kind in
                        zip(outputs, ("json", "json", "csv", "png"))])
    for flag, path in outputs:
        if path:
            check_output_file(path, flag)
    if not files:
        raise InputError("SCENES", "(arguments)", "at least one scene file")
    scenes = [load_scene(f) for f in files]
    check_block(scenes, args.model)
    known = read_ground_points(args.points)
    meas = read_measurements(args.measurements)
    control = _control_ids(args)
    problem = build_problem(scenes, known, meas, control, crs, args.gcp_sigma_m, args.sigma_px,
                            sources=(args.points, args.measurements,
                                     args.control_file or "--control"))
    from .common import priors_and_sources, priors_dict
    priors = priors_from(args, scenes)
    opts = AdjustmentOptions(model=args.model, self_calibration=args.self_calibration,
                             group_by=args.group_by, priors=priors,
                             robust=not args.no_robust,
                             scene_priors=product_priors(args, scenes, args.model))

    def progress(it, cost, phase):
        log.info("iteration %2d  %-28s weighted sum of squares %.6g", it, phase, cost)
    from sargeo.errors import NumericalError
    try:
        result = adjust(problem, opts, progress)
    except NumericalError as exc:
        # a failed solution, as one that does not converge (exit 1); there is none to write
        log.error("%s", exc)
        return 1
    from sargeo.adjustment import CONVERGED
    if result.converged:
        log.info("converged after %d iterations: %s", result.iterations, CONVERGED)
    report = adjustment_report(problem, result, opts)
    report["priors"] = priors_dict(priors, priors_and_sources(args, scenes)[1])
    report["priors"]["measurement_sigma_px"] = float(args.sigma_px)
    report["priors"]["gcp_sigma_m"] = float(args.gcp_sigma_m)
    if opts.scene_priors is not None:
        # the products' own accuracy weights each scene (the block-wide fields above are
        # what the flags would give a scene that states none)
        report["priors"]["scenes"] = {sc.id: pr.to_dict()
                                      for sc, pr in zip(scenes, opts.scene_priors)}
    _write_outputs(args, problem, result, report, crs)
    print(summary_table(report))
    s0 = report.get("sigma0")
    if result.converged and s0 is not None and s0 > 3.0 and not report.get("model_error"):
        # a converged solution whose residuals are far beyond the measurements' sigmas: a
        # gross error the plain least squares spread over the block, or sigmas too small
        log.warning("sigma0 %.3g: the residuals are about %.0f times the measurements' "
                    "sigmas (gross errors, or --sigma-px too small)%s", s0, s0,
                    "; the default robust estimation screens and rejects gross errors"
                    if args.no_robust else "")
    if not result.converged:
        log.warning("the adjustment did not converge: %s", result.reason)
        return 1
    return 0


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
