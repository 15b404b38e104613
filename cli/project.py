"""Project points between ground and image.

  sargeo project SCENE --to image --points ground.csv [--crs C] [--model M]
                 [--orientation O] --out image.csv
  sargeo project SCENE --to ground --points image.csv (--height H | --dem DEM)
                 [--crs C] [--model M] [--orientation O] --out ground.csv

A point without a solution keeps its row with empty values; the command warns with a count.
"""

from __future__ import annotations

import numpy as np

from .common import (add_crs_arg, add_dem_args, add_model_args, dem_spec, finite_float,
                     load_orientation, load_scene, log)


def add_arguments(p):
    p.add_argument("scene", metavar="SCENE",
                   help="sargeo-scene/1 JSON, Sentinel-1 annotation, TerraSAR-X product XML, "
                   "a SICD (NITF or XML), an RCM product folder or product.xml, an ICEYE "
                   "product XML or SLC HDF5, or a Capella extended JSON or GeoTIFF")
    p.add_argument("--to", required=True, choices=["image", "ground"],
                   help="image: ground points (id,x,y,z in --crs) -> line, column, azimuth "
                        "time, slant range; ground: image points (id,line,column or the "
                        "measurements format) -> id,x,y,z on --height or --dem")
    p.add_argument("--points", required=True, help="input CSV")
    p.add_argument("--out", required=True, help="output CSV")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--height", type=finite_float,
                   help="--to ground: the ellipsoidal height (m, WGS84) of the points; the "
                        "output z is in the vertical datum of --crs")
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
    orientation = load_orientation(args.orientation)
    check_orientation_covers(orientation, [scene], args.orientation, args.allow_uncorrected)
    model = make_model(scene, args.model, orientation)
    if args.to == "image":
        pts = read_ground_points(args.points)
        ecef = to_ecef(pts.xyz[:, 0], pts.xyz[:, 1], pts.xyz[:, 2], crs)
        proj = model.ground_to_image(ecef)
        # the azimuth time and range the product's annotation gives the point (SPEC 9.7): of
        # its line and column, with a bistatic line shift undone and propagation effects added
        t_zd, _, r_line = model.image_times(proj.line, proj.column)
        t_axis = t_zd + scene.image.azimuth_shift_s
        r_axis = r_line + scene.image.range_delay_m
        write_csv(args.out, ["id", "line", "column", "azimuth_time", "slant_range_m"],
                  list(zip(pts.ids, proj.line, proj.column, scene.utc(t_axis), r_axis)),
                  {**IMAGE_DECIMALS, "slant_range_m": 4})
        for code in np.unique(proj.status[~proj.valid]):
            log.warning("%d of %d points have no image position: %s", np.sum(proj.status == code),
                        len(pts.ids), STATUS_TEXT[int(code)])
        inside = proj.valid & scene.image.contains(proj.line, proj.column)
        if np.sum(proj.valid & ~inside):
            log.warning("%d points project outside the image extent", np.sum(proj.valid & ~inside))
        if not proj.valid.any():
            log.error("no point has an image position%s", likely_cause(pts.xyz, crs, model))
            return 1
        return 0
    if args.height is None and args.dem is None:
        raise InputError("--to ground", "--height/--dem", "one of --height H or --dem DEM")
    meas = read_measurements(args.points).for_scene(scene.id)
    if not meas.point_ids:
        raise InputError(args.points, "scene_id", f"rows of scene '{scene.id}'")
    dem = None
    if args.dem:
        from sargeo.geocode import dem_window
        dem = dem_spec(args, dem_window([model])).read()
    from sargeo.projection import image_to_ground
    sol = image_to_ground(model, meas.line, meas.column, height=args.height, dem=dem)
    x, y, z = from_ecef(sol.ecef, crs)
    write_csv(args.out, ["id", "x", "y", "z"],
              [(i, a, b, c) for i, a, b, c in zip(meas.point_ids, x, y, z)],
              coordinate_decimals(crs))
    if np.sum(~sol.converged):
        log.warning("%d of %d points have no ground solution", np.sum(~sol.converged),
                    len(meas.point_ids))
    if not sol.converged.any():
        log.error("no point has a ground solution: are the lines and columns of this scene, "
                  "and does %s reach the ground?", "the DEM" if args.dem else "--height")
        return 1
    return 0
