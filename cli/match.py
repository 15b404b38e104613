"""Tie-point measurement between overlapping scenes (ortho-projected patches, NCC).

  sargeo match SCENES... --dem DEM --out measurements.csv [--orientation O] [--spacing M]
               [--points known.csv [--crs C] [--reference-measurements M]] [--report R]
               [--plot PNG] [--model M] [--seed N]

SCENES are scene files (or folders of them) whose "raster" is the image. Candidate ground
points lie on a regular grid (--spacing metres) over the overlaps; with --points the known
points are candidates too (a point with a row in --reference-measurements keeps that
measurement and has it transferred to the other scenes). Scenes without an image, off the DEM
or overlapping no other scene are reported and left out; the rest of the block is matched.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from .common import (Progress, SCENE_FORMATS, add_crs_arg, add_dem_args, add_model_args,
                     check_block, check_orientation_names, finite_or_null, load_orientation,
                     load_scene, log, positive_float, scene_files, sigma)


def add_arguments(p):
    p.add_argument("scenes", nargs="+", metavar="SCENE",
                   help="scene metadata: " + SCENE_FORMATS + "; or a folder of them")
    add_dem_args(p, what="the scenes need")
    p.add_argument("--out", required=True, help="measurements CSV for sargeo adjust")
    p.add_argument("--spacing", type=positive_float, default=150.0,
                   help="candidate grid spacing on the ground (m, default 150; at least "
                        "what keeps the grid over the block to 1,000,000 nodes: the refusal "
                        "names it)")
    p.add_argument("--points", help="known points CSV (id,x,y,z...) to measure as well")
    p.add_argument("--reference-measurements",
                   help="measurements CSV: the first row of a known point is its reference "
                        "measurement, transferred to the other scenes; it keeps its own "
                        "sigma_px (empty where it has none)")
    p.add_argument("--template-m", type=positive_float, default=None,
                   help="fine template side on the ground (m, default 140)")
    p.add_argument("--pos-sigma-m", type=sigma(1e3, "m"), default=2.0,
                   help="POS position uncertainty per axis (m): sizes the search windows")
    p.add_argument("--range-sigma-m", type=sigma(1e3, "m"), default=3.0,
                   help="range delay uncertainty (m): sizes the search windows")
    p.add_argument("--seed", type=int, default=0, help="random seed of the RANSAC rejection")
    p.add_argument("--report", help="report JSON (overlaps, quality, rejected)")
    p.add_argument("--plot", help="PNG of the point distribution")
    add_crs_arg(p)
    add_model_args(p)


def _positive(name, v):
    from sargeo.errors import InputError
    if not (v > 0 and math.isfinite(v)):
        raise InputError(name, "value", "a positive number", got=v)


def _check_spacing(spacing, views, dem):
    """InputError, before any matching, for a --spacing whose candidate grid over the block
    would have more than :data:`sargeo.match.MAX_GRID_NODES` nodes (a MemoryError, or days
    of work, otherwise)."""
    from sargeo.errors import InputError
    from sargeo.match import MAX_GRID_NODES, grid_extent, grid_nodes
    w, h = grid_extent(views, dem)
    if spacing > max(w, h):
        # no node could fall in an overlap: it was answered "scenes that overlap on the DEM"
        raise InputError("--spacing", "value", f"a spacing below the block's extent "
                         f"({w / 1e3:.3g} x {h / 1e3:.3g} km)", got=spacing)
    if grid_nodes(views, dem, spacing) <= MAX_GRID_NODES:
        return
    least = max(math.sqrt(w * h / MAX_GRID_NODES), max(w, h) / MAX_GRID_NODES, 1e-6)
    while grid_nodes(views, dem, least) > MAX_GRID_NODES:
        least *= 1.01
    raise InputError("--spacing", "value", f"a spacing of at least {least:.3g} m for this "
                     f"block ({w / 1e3:.3g} x {h / 1e3:.3g} km: at most "
                     f"{MAX_GRID_NODES:,} candidate grid nodes)", got=spacing)


def _views(files, scenes, args, dem):
    """Scenes with a readable image and DEM cover, as matcher views; warnings for the rest."""
    from sargeo.errors import InputError
    from sargeo.geocode import footprint
    from sargeo.match import ImageSource, View
    from sargeo.sensors import make_model
    orientation = load_orientation(args.orientation)
    views, skipped = [], []
    for f, scene in zip(files, scenes):
        if scene.raster is None:
            skipped.append(f"{f}: no 'raster' (image) in the scene")
            continue
        raster = Path(scene.source).parent / scene.raster if scene.source else Path(scene.raster)
        from .common import raster_exists
        if not raster_exists(raster):
            skipped.append(f"{f}: image {raster} does not exist")
            continue
        try:
            img = ImageSource(raster)
        except InputError as exc:
            skipped.append(f"{f}: {exc}")
            continue
        if img.shape != (scene.image.lines, scene.image.columns):
            skipped.append(f"{raster}: {img.shape[0]} x {img.shape[1]} pixels, the scene says "
                           f"{scene.image.lines} x {scene.image.columns}")
            img.close()
            continue
        from .common import check_orientation_covers
        check_orientation_covers(orientation, [scene], args.orientation, args.allow_uncorrected)
        model = make_model(scene, args.model, orientation)
        lon, lat = footprint(model, None, samples=6)
        h = dem.sample_geodetic(lon, lat)
        if not np.isfinite(h).any():
            skipped.append(f"{f}: the DEM {dem.source} does not cover the scene's footprint")
            img.close()
            continue
        views.append(View(model, img, scene.id))
    return views, skipped


def _read_dem(args, scenes):
    """The DEM over the window of every scene's footprint (POS geometry, 0.01 deg margin)."""
    from sargeo.geocode import dem_window
    from sargeo.sensors import make_model

    from .common import dem_spec
    models = [make_model(sc, args.model) for sc in scenes]
    return dem_spec(args, dem_window(models, margin_deg=0.01)).read()


def run(args) -> int:
    from sargeo.errors import InputError
    from sargeo.io.points_csv import write_csv
    from sargeo.match import MatchOptions, match_scenes
    if args.reference_measurements and not args.points:
        raise InputError("--reference-measurements", "--points", "--points with it (the "
                         "reference measurements are of known points)")
    _positive("--spacing", args.spacing)
    for name in ("template_m", "pos_sigma_m", "range_sigma_m"):
        v = getattr(args, name)
        if v is not None:
            _positive("--" + name.replace("_", "-"), v)
    from .common import (check_distinct_paths, check_output_file, check_output_names,
                         input_paths, raster_inputs)
    files = scene_files(args.scenes)
    outputs = [("--" + f, getattr(args, f, None)) for f in ("out", "report", "plot")]
    check_distinct_paths(input_paths(args, files), outputs)
    check_output_names([(flag, path, kind) for (flag, path), kind in
                        zip(outputs, ("csv", "json", "png"))])
    for flag, path in outputs:
        if path:
            check_output_file(path, flag)
    if not files:
        raise InputError("SCENES", "(arguments)", "at least one scene file")
    scenes = [load_scene(f) for f in files]
    check_distinct_paths(input_paths(args, files) + raster_inputs(scenes), outputs)
    orientation = load_orientation(args.orientation, args)     # settles --model
    check_block(scenes, args.model)
    check_orientation_names(orientation, scenes, args.orientation)
    dem = _read_dem(args, scenes)
    views, skipped = _views(files, scenes, args, dem)
    for s in skipped:
        log.warning("not matched: %s", s)
    ids = [v.id for v in views]
    if len(set(ids)) != len(ids):
        raise InputError("SCENES", "id", "unique scene ids",
                         got=sorted({i for i in ids if ids.count(i) > 1})[0])
    if len(views) < 2:
        raise InputError("SCENES", "raster", "at least two scenes with images on the DEM",
                         got=len(views))
    _check_spacing(args.spacing, views, dem)
    kw = dict(spacing_m=args.spacing, pos_sigma_m=args.pos_sigma_m,
              range_sigma_m=args.range_sigma_m, seed=args.seed)
    if args.template_m is not None:
        kw["template_m"] = args.template_m
    o = MatchOptions(**kw)
    extra = _known(args, views, dem, o) if args.points else None
    bar = Progress("match", "pairs")
    t0 = time.perf_counter()
    try:
        res = match_scenes(views, dem, o, extra, progress=bar)
    finally:
        bar.close()
        for v in views:
            v.image.close()
    cand = res.candidates
    seen = cand.visible.sum(axis=0)
    for v, n in zip(views, seen):
        if n == 0:
            log.warning("scene %s overlaps no other scene (with room for a template): not "
                        "matched", v.id)
    if len(cand.ids) == 0:
        raise InputError("SCENES", "footprint", "scenes that overlap on the DEM (and a "
                         f"--spacing fine enough for nodes in their overlaps: {args.spacing:g}"
                         " m given)")
    seconds = time.perf_counter() - t0
    rows = [(cand.ids[p], ids[s], ln, co, sg) for p, s, ln, co, sg in
            zip(res.meas_point, res.meas_view, res.meas_line, res.meas_column, res.meas_sigma)]
    from .common import IMAGE_DECIMALS
    write_csv(args.out, ["point_id", "scene_id", "line", "column", "sigma_px"], rows,
              IMAGE_DECIMALS)
    summary = _summary(res, seconds, skipped)
    _print_summary(summary)
    if args.report:
        from sargeo.io.atomic import write_text
        write_text(args.report, json.dumps(finite_or_null(summary | {"attempts": _attempts(res)}),
                                           indent=1) + "\n")
    if args.plot:
        from sargeo.plots import match_plot
        match_plot(args.plot, [v.model.scene for v in views], res)
    if res.meas_point.size == 0:
        log.error("no tie point was accepted")
        return 1
    return 0


def _known(args, views, dem, o):
    from sargeo.errors import InputError
    from sargeo.geodesy import parse_crs, to_ecef
    from sargeo.io.points_csv import read_ground_points, read_measurements
    from sargeo.match import known_candidates
    pts = read_ground_points(args.points)
    ecef = to_ecef(pts.xyz[:, 0], pts.xyz[:, 1], pts.xyz[:, 2], parse_crs(args.crs))
    ref = {}
    if args.reference_measurements:
        m = read_measurements(args.reference_measurements)
        if any(s is None for s in m.scene_ids):
            raise InputError(args.reference_measurements, "(header)",
                             "columns point_id,scene_id,line,column")
        for pid, sid, ln, co, sg in zip(m.point_ids, m.scene_ids, m.line, m.column,
                                        m.sigma_px):
            ref.setdefault(pid, (sid, float(ln), float(co), float(sg)))
    return known_candidates(views, dem, pts.ids, ecef, o.reach_m, ref, o.min_incidence_deg)


def _summary(res, seconds, skipped):
    over = res.overlap_summary()
    st = {}
    for a in res.attempts:
        st[a["status"]] = st.get(a["status"], 0) + 1
    ties = [o["tie_points"] for o in over]
    n_pts = int(np.unique(res.meas_point).size)
    return {"scenes": list(res.view_ids), "not_matched": skipped,
            "candidates": len(res.candidates.ids), "points_measured": n_pts,
            "measurements": int(res.meas_point.size),
            "pair_attempts": len(res.attempts), "status": st,
            "overlaps": over,
            "tie_points_per_overlap": {"min": int(min(ties)) if ties else 0,
                                       "median": float(np.median(ties)) if ties else 0.0},
            "precision_px": res.pair_sigma,
            "seconds": seconds,
            "pairs_per_second": len(res.attempts) / seconds if seconds > 0 else None,
            "points_per_second": n_pts / seconds if seconds > 0 else None}


def _attempts(res):
    ids = res.candidates.ids
    return [{"point_id": ids[a["point"]], "reference": res.view_ids[a["ref"]],
             "scene_id": res.view_ids[a["view"]], "status": a["status"], "ncc": a["ncc"],
             "coarse_ncc": a["coarse_ncc"], "peak_ratio": a["peak_ratio"],
             "back_nodes": a["back_nodes"], "shift_en_m": a["shift_en_m"]}
            for a in res.attempts]


def _print_summary(s):
    print(f"{len(s['scenes'])} scenes, {s['candidates']} candidate points, "
          f"{s['points_measured']} points measured with {s['measurements']} measurements")
    st = ", ".join(f"{k} {v}" for k, v in sorted(s["status"].items()))
    print(f"pair measurements: {s['pair_attempts']} ({st})")
    t = s["tie_points_per_overlap"]
    print(f"{len(s['overlaps'])} overlaps, tie points per overlap: min {t['min']}, "
          f"median {t['median']:g}")
    sig = [v for v in s["precision_px"].values() if v is not None and math.isfinite(v)]
    if sig:
        print(f"estimated precision (robust sigma per coordinate): median {np.median(sig):.3f} "
              f"px, max {max(sig):.3f} px")
    if s["seconds"] > 0:
        print(f"{s['seconds']:.1f} s, {s['pairs_per_second']:.1f} pair measurements/s, "
              f"{s['points_per_second']:.1f} points/s")
