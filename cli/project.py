"""Project points between ground and image.

  sargeo project SCENE --to image --points ground.csv [--crs C] [--model M]
                 [--orientation O] --out image.csv
  sargeo project SCENE --to ground --points image.csv (--height H | --dem DEM)
                 [--crs C] [--model M] [--orientation O] --out ground.csv

A point without a solution keeps its row with empty values; the command warns with a count.
"""

from __future__ import annotations

import numpy as np

from .common import (SCENE_FORMATS, add_crs_arg, add_dem_args, add_model_args, dem_spec,
                     load_orientation, load_scene, log, surface_height)


def add_arguments(p):
    p.add_argument("scene", metavar="SCENE",
                   help="scene metadata: " + SCENE_FORMATS)
    p.add_argument("--to", required=True, choices=["image", "ground"],
                   help="image: ground points (id,x,y,z in --crs) -> line, column, azimuth "
                        "time, slant range; ground: image points (id,line,column or the "
                        "measurements format) -> id,x,y,z on --height or --dem")
    p.add_argument("--points", required=True, help="input CSV")
    p.add_argument("--out", required=True, help="output CSV")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--height", type=surface_height,
                   help="--to ground: the ellipsoidal height (m, WGS84) of the points, -12000 "
                        "to 10000 (the Earth's surface); the output z is in the vertical "
                        "datum of --crs")
    add_dem_args(p, required=False, group=g, what="the image needs")
    add_crs_arg(p)
    add_model_args(p)


def run(args) -> int:
    from sargeo.errors import InputError
    from sargeo.geodesy import from_ecef, parse_crs, to_ecef
    from sargeo.io.points_csv import read_ground_points, read_measurements, write_csv
    from sargeo.sensors import STATUS_TEXT, make_model

    from .common import (IMAGE_DECIMALS, check_distinct_paths, check_orientation_covers,
                         check_output_file, check_output_names, coordinate_decimals,
                         input_paths, likely_cause)
    crs = parse_crs(args.crs)
    if args.to == "image":
        for flag, v in (("--height", args.height), ("--dem", args.dem),
                        ("--geoid", getattr(args, "geoid", None)),
                        ("--geoid-offset-m", args.geoid_offset_m or None)):
            if v is not None:
                raise InputError(flag, "--to image", "--to ground with it (ground points "
                                 "carry their own heights)")
    check_distinct_paths(input_paths(args, [args.scene]), [("--out", args.out)])
    check_output_names([("--out", args.out, "csv")])
    check_output_file(args.out)
    scene = load_scene(args.scene)
    orientation = load_orientation(args.orientation, args)
    check_orientation_covers(orientation, [scene], args.orientation, args.allow_uncorrected)
    model = make_model(scene, args.model, orientation)
    if args.to == "image":
        pts = read_ground_points(args.points)
        if crs.is_geographic:
            lat_bad = ~(np.abs(pts.xyz[:, 1]) <= 90.0)
            if lat_bad.any():     # named as such (it was only 'did not converge')
                log.warning("%d points have a latitude beyond +-90 deg (y is the latitude in "
                            "%s): %s", int(lat_bad.sum()), crs.name, _ids(pts.ids, lat_bad))
        ecef = to_ecef(pts.xyz[:, 0], pts.xyz[:, 1], pts.xyz[:, 2], crs)
        proj = model.ground_to_image(ecef)
        # the azimuth time and range the product's annotation gives the point (SPEC 9.7): of
        # its line and column, with a bistatic line shift undone and propagation effects added
        t_zd, _, r_line = model.image_times(proj.line, proj.column)
        t_axis = t_zd + scene.image.azimuth_shift_s
        r_axis = r_line + scene.image.range_delay_m
        for code in np.unique(proj.status[~proj.valid]):
            sel = proj.status == code
            log.warning("%d of %d points have no image position (their rows are empty): %s: "
                        "%s", np.sum(sel), len(pts.ids), STATUS_TEXT[int(code)],
                        _ids(pts.ids, sel))
        inside = proj.valid & scene.image.contains(proj.line, proj.column)
        if np.sum(proj.valid & ~inside):
            log.warning("%d points project outside the image extent: %s",
                        np.sum(proj.valid & ~inside), _ids(pts.ids, proj.valid & ~inside))
        if not proj.valid.any():       # nothing is written
            log.error("no point has an image position%s; %s not written",
                      likely_cause(pts.xyz, crs, model), args.out)
            return 1
        write_csv(args.out, ["id", "line", "column", "azimuth_time", "slant_range_m"],
                  list(zip(pts.ids, proj.line, proj.column, scene.utc(t_axis), r_axis)),
                  {**IMAGE_DECIMALS, "slant_range_m": 4})
        return 0
    if args.height is None and args.dem is None:
        raise InputError("--to ground", "--height/--dem", "one of --height H or --dem DEM")
    every = read_measurements(args.points)
    meas = every.for_scene(scene.id)
    if not meas.point_ids:
        raise InputError(args.points, "scene_id", f"rows of scene '{scene.id}'")
    if len(every.point_ids) > len(meas.point_ids):
        log.warning("%d rows of other scenes than %s skipped",
                    len(every.point_ids) - len(meas.point_ids), scene.id)
    outside = ~scene.image.contains(meas.line, meas.column)
    if outside.any():      # still solved (the model extends beyond the image), but said
        log.warning("%d of %d points lie outside the image extent (%d lines x %d columns): "
                    "%s", int(outside.sum()), len(meas.point_ids), scene.image.lines,
                    scene.image.columns, _ids(meas.point_ids, outside))
    dem = None
    if args.dem:
        from sargeo.geocode import dem_window
        dem = dem_spec(args, dem_window([model])).read()
    from sargeo.projection import image_to_ground
    sol = image_to_ground(model, meas.line, meas.column, height=args.height, dem=dem)
    x, y, z = from_ecef(sol.ecef, crs)
    if np.sum(~sol.converged):
        log.warning("%d of %d points have no ground solution (their rows are empty): %s",
                    np.sum(~sol.converged), len(meas.point_ids),
                    _ids(meas.point_ids, ~sol.converged))
    if not sol.converged.any():        # nothing is written
        log.error("no point has a ground solution: check that the lines and columns are of "
                  "scene %s and that %s; %s not written", scene.id, _reach(scene, args),
                  args.out)
        return 1
    write_csv(args.out, ["id", "x", "y", "z"],
              [(i, a, b, c) for i, a, b, c in zip(meas.point_ids, x, y, z)],
              coordinate_decimals(crs))
    return 0


def _reach(scene, args) -> str:
    """What the ranges must reach: the DEM, or --height below the sensor."""
    if args.dem:
        return "the DEM covers the image"
    from sargeo.geodesy import geodetic
    h = float(np.median(geodetic(np.asarray(scene.trajectory.positions_m, float))[:, 2]))
    return (f"the sensor (at about {h:,.0f} m) sees the ground at --height {args.height:g} m")


def _ids(ids, mask, n: int = 5) -> str:
    """The first ``n`` ids where ``mask``: "P01, P07 and 3 more"."""
    sel = [i for i, m in zip(ids, mask) if m]
    return ", ".join(sel[:n]) + (f" and {len(sel) - n} more" if len(sel) > n else "")
