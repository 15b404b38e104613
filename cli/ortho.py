"""Orthorectify SAR scenes onto a map grid against a DEM: one scene, or a whole block with a
mosaic.

  sargeo ortho SCENE --dem DEM --out ORTHO.tif [options]
  sargeo ortho SCENE... --dem DEM --orientation O --out-dir DIR [--mosaic MOSAIC.tif]
               [--workers N | --scheduler ADDRESS] [--resume] [--feather-px F] [--balance]
               [--layers source] [options]

SCENE is a sargeo-scene/1 JSON, a Sentinel-1 annotation XML, a TerraSAR-X product XML, a
SICD NITF, an RCM product folder, an ICEYE product XML or a Capella extended JSON, or a folder
of them (the products among its *.json and *.xml: other files, such as sargeo's
orientations and reports, are skipped); the image is the scene's "raster"
(for a SICD NITF the file itself) unless --raster.
DEM heights are in the vertical datum the DEM's CRS declares (EPSG:9707: EGM96, made
ellipsoidal with sargeo's EGM96 grid), else taken as ellipsoidal (WGS84) with a warning; give
--geoid egm96 (or a geoid grid file) for a DEM of orthometric heights such as SRTM or
Copernicus DEM without a vertical CRS, --geoid none for ellipsoidal ones. Every output is a Cloud Optimized
GeoTIFF: tiled, overviews inside, float32 (complex64 for SLC input unless --amplitude) with
NaN nodata outside the image footprint.

Several scenes share one grid (one CRS, one resolution, pixel edges aligned): DIR/<scene
id>.tif per scene, each on the window of whole tiles its footprint touches, and with --mosaic
one mosaic of the block (the rule: README, "The mosaic"). One task per (scene, output tile),
in this process (the default on 2 cores or for blocks under 100 M pixels), on a dask
LocalCluster of --workers processes, or on a running scheduler; --resume skips the tiles a
killed run finished.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .common import (Progress, SCENE_FORMATS, add_dem_args, add_model_args, check_distinct_paths,
                     check_free_space, check_orientation_covers, check_output_file,
                     check_writable_folder, dem_spec, finite_float, input_paths, load_orientation,
                     load_scene, log, non_negative_float, non_negative_int, outputs_committed,
                     plural, positive_float, scene_files, size_text)
from .common import _number


def _tile_side(text):
    """--tile-size: the range OrthoOptions takes, checked as argparse checks the other
    numbers (sargeo.ortho imported only when the flag is given: --help stays quick)."""
    from sargeo.ortho.options import TILE_RANGE
    lo, hi = TILE_RANGE
    return _number(int, lambda v: lo <= v <= hi, f"an integer from {lo} to {hi} pixels")(text)


def add_arguments(p):
    p.add_argument("scenes", metavar="SCENE", nargs="+",
                   help="scene metadata: " + SCENE_FORMATS + "; or a folder of them")
    add_dem_args(p, what="the scenes need")
    out = p.add_mutually_exclusive_group(required=True)
    out.add_argument("--out", help="output COG (one SCENE)")
    out.add_argument("--out-dir", metavar="DIR",
                     help="output folder: DIR/<scene id>.tif per scene (block production)")
    p.add_argument("--mosaic", metavar="MOSAIC.tif", help="with --out-dir: also the mosaic")
    p.add_argument("--raster", help="image to orthorectify (one SCENE; default: the scene's "
                   "raster)")
    p.add_argument("--resolution", default=None, metavar="R",
                   help="output pixel size: metres ('0.5' or '0.5m'), or degrees for a "
                        "geographic --crs ('2e-6deg'); metres are turned into degrees at the "
                        "footprint's latitude there (default: the coarsest image pixel)")
    p.add_argument("--crs", default="auto",
                   help="output CRS (EPSG code, WKT, PROJ string) or 'auto' (default: the UTM "
                        "zone of the footprint)")
    p.add_argument("--bounds", type=finite_float, nargs=4,
                   metavar=("XMIN", "YMIN", "XMAX", "YMAX"),
                   help="output extent, in the output CRS and its units (metres for UTM) "
                        "unless --bounds-crs; default: the footprint(s) on the DEM")
    p.add_argument("--bounds-crs", metavar="C", help="CRS of --bounds (e.g. EPSG:4326 for "
                   "lon/lat degrees); default the output CRS")
    p.add_argument("--resampling", default="bilinear",
                   choices=["nearest", "bilinear", "cubic", "lanczos"],
                   help="interpolation of the source pixels (default bilinear)")
    p.add_argument("--layers", default="",
                   help="extra bands, comma separated: lut (line, column), incidence (local "
                           "incidence, deg), mask (layover 1 / shadow 2), area (A_gamma / A_beta, "
                        "the terrain-flattening area ratio); source (mosaic: index of the scene "
                        "each pixel comes from)")
    p.add_argument("--amplitude", action="store_true", help="complex input -> amplitude")
    p.add_argument("--radiometry", default="dn",
                   choices=["dn", "beta0", "sigma0", "gamma0", "gamma0-rtc"],
                   help="pixel values: the input's digital numbers (default), calibrated "
                        "beta0/sigma0/gamma0 (power, on the ellipsoid as the product defines "
                        "them), or terrain-flattened gamma0 (README, 'Radiometry')")
    p.add_argument("--noise-removal", action="store_true",
                   help="with --radiometry: subtract the product's thermal noise "
                        "(Sentinel-1 noise annotation) from |DN|^2 before calibrating")
    p.add_argument("--db", action="store_true",
                   help="write 10 log10 of the power (after all averaging in linear power; "
                        "zero or negative power has no dB: NaN, nodata)")
    p.add_argument("--multilook", action="store_true",
                   help="average source pixels in boxes of about one output pixel first")
    p.add_argument("--tile-size", type=_tile_side, default=None,
                   help="output tile side in pixels: the unit of work and of memory per task "
                        "(default 1024 for one scene with --out, 512 with --out-dir, where "
                        "it is also the unit of the scenes' windows and tile files; "
                        "16-8192); with the interpolated geometry (no --exact) each tile has "
                        "its own nodes: positions differ by up to 0.01 px")
    p.add_argument("--compress", default="deflate", choices=["deflate", "zstd", "lzw", "none"],
                   help="COG compression, float predictor (default deflate; zstd writes "
                        "faster but needs GDAL >= 2.3 to read)")
    p.add_argument("--exact", action="store_true",
                   help="solve the geometry at every pixel (default: exact on a coarse grid at "
                        "three heights, interpolated, checked per tile to 0.01 px)")
    p.add_argument("--max-pixels", type=positive_float, default=4e9,
                   help="refuse an output grid of more pixels than this (default 4e9)")
    p.add_argument("--quicklook", help="also write a PNG quick look (alpha 0 on nodata)")
    blk = p.add_argument_group("block production (--out-dir)")
    blk.add_argument("--workers", type=non_negative_int, default=None,
                     help="dask LocalCluster worker processes; 0 runs every task in this "
                          "process (the compiled kernels use every core). Default: this "
                          "process, unless the machine has more than 2 cores and the block "
                          "more than 100 M pixels (then one worker per core)")
    blk.add_argument("--scheduler", metavar="ADDRESS",
                     help="a running dask scheduler (tcp://host:8786) whose workers see the "
                          "same paths")
    blk.add_argument("--resume", action="store_true",
                     help="keep the tiles that a previous, interrupted run of the same job "
                          "finished (DIR/.sargeo/manifest.json)")
    blk.add_argument("--keep-tiles", action="store_true",
                     help="keep DIR/.sargeo/tiles after success")
    blk.add_argument("--feather-px", type=non_negative_float, default=None,
                     help="mosaic seams are blended over this many output pixels (default 8; "
                          "0: none)")
    blk.add_argument("--balance", action="store_true",
                     help="mosaic: one gain per scene from the overlaps (least squares in dB)")
    add_model_args(p)


#: block-production flags that mean nothing for one --out, with their "not given" values
_BLOCK_ONLY = (("--workers", "workers", None), ("--scheduler", "scheduler", None),
               ("--resume", "resume", False), ("--keep-tiles", "keep_tiles", False),
               ("--balance", "balance", False), ("--feather-px", "feather_px", None))


def _refuse_options_that_do_not_apply(args):
    """InputError for a flag the chosen outputs would ignore, and for output names whose
    extension says another format than the one written."""
    from sargeo.errors import InputError
    if args.out is not None:
        for flag, name, unset in _BLOCK_ONLY:
            if getattr(args, name) != unset:
                raise InputError(flag, "output", "--out-dir DIR (block production) with it; "
                                 "one --out is orthorectified in this process")
    elif args.quicklook is not None and args.mosaic is None:
        raise InputError("--quicklook", "output", "--out ORTHO.tif or --mosaic MOSAIC.tif with "
                         "it (the quick look is of the single ortho or of the mosaic)")
    from .common import check_output_folder_name, check_output_names
    check_output_names([("--out", args.out, "tif"), ("--mosaic", args.mosaic, "tif"),
                        ("--quicklook", args.quicklook, "png")])
    if args.out_dir is not None:
        check_output_folder_name(args.out_dir, "--out-dir")


def _check_map_crs(text):
    """InputError for an output CRS that is no map grid (geocentric, vertical only)."""
    from sargeo.errors import InputError
    from sargeo.geodesy import parse_crs
    crs = parse_crs(text, "--crs")
    if crs.is_geocentric or not (crs.is_projected or crs.is_geographic):
        raise InputError("--crs", "value", "a map CRS for the output grid: projected (UTM "
                         "...) or geographic (lon/lat)",
                         got=f"{text} ({'geocentric' if crs.is_geocentric else crs.type_name})")


def parse_resolution(text):
    """(value, unit) of a --resolution text: unit 'm' (also with no suffix) or 'deg'."""
    from sargeo.errors import InputError
    t = str(text).strip().lower()
    unit = "m"
    for suffix, u in (("deg", "deg"), ("m", "m")):
        if t.endswith(suffix):
            t, unit = t[:-len(suffix)].strip(), u
            break
    try:
        v = float(t)
    except ValueError:
        v = float("nan")
    if not (math.isfinite(v) and v > 0):
        raise InputError("--resolution", "value", "a positive size in metres ('0.5', '0.5m') "
                         "or degrees ('2e-6deg')", got=text)
    return v, unit


def resolve_resolution(text, default_m, crs, lat_deg):
    """The resolution in the units of ``crs``."""
    from sargeo.errors import InputError
    value, unit = (default_m, "m") if text is None else parse_resolution(text)
    if crs.is_geographic:
        if unit == "deg":
            return value
        import pyproj
        # metres along the meridian at the footprint's latitude
        _, lat2, _ = pyproj.Geod(ellps="WGS84").fwd(0.0, lat_deg, 0.0, value)
        deg = abs(lat2 - lat_deg)
        log.info("resolution %.4g m = %.4g deg at latitude %.2f", value, deg, lat_deg)
        return deg
    if unit == "deg":
        raise InputError("--resolution", "unit", f"metres for the projected CRS {crs.name}",
                         got=text)
    return value


def run(args) -> int:
    from sargeo.errors import InputError
    paths = scene_files(args.scenes)
    if not paths:
        raise InputError(" ".join(args.scenes), "SCENE", "scene files (or folders of them)")
    if args.out is not None and len(paths) > 1:
        raise InputError("--out", "scenes", "one SCENE (use --out-dir for several)",
                         got=f"{len(paths)} scenes")
    if args.raster is not None and len(paths) > 1:
        raise InputError("--raster", "scenes", "one SCENE (the scenes' own rasters otherwise)")
    if args.mosaic is not None and args.out_dir is None:
        raise InputError("--mosaic", "output", "--out-dir DIR with it")
    # an output that would destroy an input, or another output, is named first
    check_distinct_paths(input_paths(args, paths), _outputs(args))
    _refuse_options_that_do_not_apply(args)
    if args.feather_px is None:
        args.feather_px = 8.0
    if args.workers and args.scheduler:
        raise InputError("--scheduler", "--workers", "one of --workers and --scheduler")
    if args.workers and args.workers > 2 * _cores():
        raise InputError("--workers", "value", f"at most {2 * _cores()} on this machine of "
                         f"{_cores()} cores (more local worker processes only compete for "
                         "them; --scheduler uses a cluster)", got=args.workers)
    if args.crs != "auto":
        _check_map_crs(args.crs)
    layers = [s.strip() for s in args.layers.split(",") if s.strip()]
    mosaic_layers = [s for s in layers if s == "source"]
    layers = tuple(s for s in layers if s != "source")
    from sargeo.ortho import OrthoOptions
    from sargeo.ortho.options import BLOCK_TILE, SINGLE_TILE
    if args.tile_size is None:
        args.tile_size = SINGLE_TILE if args.out is not None else BLOCK_TILE
    # validated now (tile size, layers, choices): before any work
    options = OrthoOptions(args.resampling, layers, args.amplitude, args.multilook, args.exact,
                           args.tile_size, args.compress, args.radiometry, args.db,
                           args.noise_removal)
    if mosaic_layers and args.mosaic is None:
        raise InputError("--layers", "source", "--mosaic (source is a mosaic layer)")
    # outputs first: fail before any work
    if args.out is not None:
        check_output_file(args.out)
    else:
        check_writable_folder(args.out_dir, "--out-dir")
        if args.mosaic:
            check_output_file(args.mosaic, "--mosaic")
    if args.quicklook:
        check_output_file(args.quicklook, "--quicklook")
    remote = None
    if args.scheduler:
        # an unreachable scheduler fails now, not after the planning
        from sargeo.production import DaskExecutor
        remote = DaskExecutor(scheduler=args.scheduler)
    try:
        return _run(args, paths, options, mosaic_layers, remote)
    finally:
        if remote is not None:
            remote.close()


def _run(args, paths, options, mosaic_layers, remote) -> int:
    from sargeo.errors import InputError
    scenes = [load_scene(p) for p in paths]
    ids = [s.id for s in scenes]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise InputError(", ".join(dup), "id", "unique scene ids in a block")
    rasters = [_raster_of(sc, p, args.raster) for sc, p in zip(scenes, paths)]
    # the images, and the per-scene outputs, are known now: still before any work
    check_distinct_paths(input_paths(args, paths) + [(f"image of {p}", r) for p, r in
                                                     zip(paths, rasters)],
                         _outputs(args, scenes))
    orientation = load_orientation(args.orientation, args)
    check_orientation_covers(orientation, scenes, args.orientation, args.allow_uncorrected)
    from sargeo.sensors import make_model
    models = [make_model(sc, args.model, orientation) for sc in scenes]
    from sargeo.geocode import dem_coverage, dem_window
    spec = dem_spec(args, dem_window(models))
    args.dem_spec = spec
    dem = spec.read()
    for m, p in zip(models, paths):
        cov = dem_coverage(m, dem)
        if cov.fraction == 0 and not np.isfinite(cov.footprint).all():
            # no image pixel reaches the ground the DEM describes (no footprint to name)
            raise InputError(dem.source, "heights", f"heights that the rays of {p} reach "
                             "(are they above the sensor, or in another unit or datum?)")
        if cov.fraction == 0:
            raise InputError(dem.source, "extent", f"a DEM that covers the footprint of {p} "
                             f"(lon {cov.footprint[0]:.4f}..{cov.footprint[2]:.4f}, lat "
                             f"{cov.footprint[1]:.4f}..{cov.footprint[3]:.4f})",
                             got=f"lon {cov.dem[0]:.4f}..{cov.dem[2]:.4f}, lat "
                                 f"{cov.dem[1]:.4f}..{cov.dem[3]:.4f}")
        if cov.fraction < 0.999:
            log.warning("%s: the DEM covers %.1f %% of the image; the rest is nodata",
                        m.scene.id, 100 * cov.fraction)
    if args.radiometry != "dn":
        for m in models:
            if (m.scene.sicd is not None and args.radiometry == "gamma0-rtc"
                    and m.scene.sicd.image_plane != "SLANT"):
                raise InputError(m.scene.source, "Grid.ImagePlane", "SLANT for --radiometry "
                                 "gamma0-rtc (its pixels' slant-plane area A_beta)",
                                 got=m.scene.sicd.image_plane or "none")
        if args.noise_removal:         # before any work (the tiles check it too)
            from sargeo.radiometry import require_noise
            for m in models:
                require_noise(m.scene)
        for m in models:
            if m.scene.calibration is None:
                log.warning("%s has no calibration: %s computed from |DN|^2 as beta0 "
                            "(uncalibrated)", m.scene.id, args.radiometry)
    grid = _grid(args, models, dem)
    npx = grid.width * grid.height
    log.info("output grid %d x %d at %.4g %s in %s", grid.width, grid.height, grid.resolution,
             "deg" if grid.crs.is_geographic else "m", grid.crs.name)
    if npx > args.max_pixels:
        raise InputError("--resolution", "output size",
                         f"at most --max-pixels {args.max_pixels:.3g} pixels",
                         got=f"{grid.width} x {grid.height} = {npx:.3g} pixels "
                             f"({_float32_size(npx, len(scenes))})")
    # the inputs are all good now: say which geometry each scene gets
    _log_orientations(scenes, orientation, args.orientation)
    tags = _tags(args, models)
    tags["SARGEO_RADIOMETRY"] = _radiometry_tag(args, models)
    if args.out is not None:
        return _single(args, models[0], rasters[0], dem, grid, options, tags)
    return _block(args, models, rasters, dem, grid, options, mosaic_layers, tags, remote)


def _outputs(args, scenes=()):
    """(what, path) of every file the command writes (the per-scene orthos once the scenes
    are read)."""
    outs = [("--out", args.out)]
    if args.out_dir is not None:
        from sargeo.production.block import _safe_id
        outs += [(f"--out-dir (the ortho of {sc.id})", Path(args.out_dir) /
                  f"{_safe_id(sc.id)}.tif") for sc in scenes]
    return outs + [("--mosaic", args.mosaic), ("--quicklook", args.quicklook)]


def orientation_of(scene, orientation, source) -> str:
    """What geometry ``scene`` gets: its group's Eq. 16 correction and its sensor's
    calibration from ``source``, the calibration alone, or the POS (product) geometry."""
    if orientation is None:
        return "the product's own (POS) geometry: no --orientation, no correction or " \
               "sensor calibration"
    g = orientation.group_of(scene.id)
    cal = orientation.calibration.get(scene.sensor)
    what = ([f"group {_group_name(orientation, g)}'s correction"] if g is not None else []) + (
        [f"the calibration of {scene.sensor}"] if cal is not None else [])
    if not what:
        return f"the product's own (POS) geometry: {source} has nothing for it"
    return " and ".join(what) + f" from {source}"


def _group_name(orientation, group):
    return next((k for k, v in orientation.groups.items() if v is group), "?")


def _log_orientations(scenes, orientation, source):
    """Which orientation every scene gets: a line per scene, or for a block of more than 5
    scenes a line per kind (corrected, calibration only, POS geometry) naming a few."""
    if len(scenes) <= 5:
        for sc in scenes:
            log.info("%s: %s", sc.id, orientation_of(sc, orientation, source))
        return
    kinds = {}
    for sc in scenes:
        if orientation is not None and orientation.group_of(sc.id) is not None:
            k = f"corrected by their group in {source}"
        elif orientation is not None and sc.sensor in orientation.calibration:
            k = f"their sensor's calibration from {source} only"
        else:
            k = "the product's own (POS) geometry" + ("" if orientation is not None else
                                                      " (no --orientation)")
        kinds.setdefault(k, []).append(sc.id)
    for k, ids in kinds.items():
        shown = ", ".join(ids[:3]) + (f" and {len(ids) - 3} more" if len(ids) > 3 else "")
        log.info("%d of %d scenes (%s): %s", len(ids), len(scenes), shown, k)


def _float32_size(npx, scenes):
    size = size_text(npx * 4) + " of float32"
    return size if scenes == 1 else size + " per band and scene"


def _raster_of(scene, path, override):
    from sargeo.errors import InputError
    raster = override
    if raster is None:
        if scene.raster is None:
            raise InputError(path, "raster", "a raster in the scene, or --raster IMG")
        raster = str(Path(scene.source).parent / scene.raster) if scene.source else scene.raster
    from .common import raster_exists
    if not raster_exists(raster):
        raise InputError(raster, "(file)", f"an existing image file (the raster of {path})")
    return raster


def _grid(args, models, dem):
    """The output grid: --crs, --resolution (in the CRS's units), --bounds (in --bounds-crs)
    or the footprints; InputError saying what is wrong with bounds that miss the scenes."""
    from sargeo.errors import InputError
    from sargeo.geodesy import parse_crs, transform_xy
    from sargeo.geocode import footprint
    from sargeo.production.plan import block_crs, block_grid
    crs = block_crs(models, dem, args.crs)
    feet = [footprint(m, dem) for m in models]
    lon = np.concatenate([f[0] for f in feet])
    lat = np.concatenate([f[1] for f in feet])
    default_m = max(max(m.scene.image.azimuth_pixel_m,
                        m.scene.image.ground_pixel_m or m.scene.image.range_pixel_m)
                    for m in models)
    res = resolve_resolution(args.resolution, default_m, crs, float(np.mean(lat)))
    bounds = None
    fx, fy = transform_xy(lon, lat, "EPSG:4326", crs)
    if args.bounds:
        b = args.bounds
        if not (b[2] > b[0] and b[3] > b[1]):
            raise InputError("--bounds", "value", "XMIN < XMAX and YMIN < YMAX", got=args.bounds)
        bcrs = parse_crs(args.bounds_crs, "--bounds-crs") if args.bounds_crs else crs
        if bcrs.is_geographic:
            _check_lon_lat_order(b, bcrs, lon, lat)
        if args.bounds_crs:
            xs, ys = transform_xy([b[0], b[2], b[0], b[2]], [b[1], b[1], b[3], b[3]], bcrs, crs)
            b = (xs.min(), ys.min(), xs.max(), ys.max())
            if not np.all(np.isfinite(b)):
                raise InputError("--bounds", "value", f"a box that {crs.name} can hold",
                                 got=args.bounds)
        foot = (fx.min(), fy.min(), fx.max(), fy.max())
        overlaps = b[0] < foot[2] and b[2] > foot[0] and b[1] < foot[3] and b[3] > foot[1]
        if not overlaps:
            if (not crs.is_geographic and not args.bounds_crs
                    and all(abs(v) <= 180 for v in b[::2]) and all(abs(v) <= 90 for v in b[1::2])):
                raise InputError("--bounds", "CRS", f"coordinates of the output CRS {crs.name} "
                                 "(metres); these look like longitude/latitude: add "
                                 "--bounds-crs EPSG:4326", got=args.bounds)
            d = 6 if crs.is_geographic else 1
            raise InputError("--bounds", "extent", f"a box that overlaps the footprint "
                             f"({foot[0]:.{d}f} {foot[1]:.{d}f} {foot[2]:.{d}f} "
                             f"{foot[3]:.{d}f} in {crs.name})",
                             got=tuple(round(float(v), 6) for v in b))
        bounds = b
    box = bounds if bounds is not None else (fx.min(), fy.min(), fx.max(), fy.max())
    # (less the rounding of the bounds' difference: bounds exactly two pixels wide pass)
    if min(box[2] - box[0], box[3] - box[1]) < 2 * res * (1 - 1e-9):
        unit = "deg" if crs.is_geographic else "m"
        raise InputError("--resolution", "value", "pixels that fit at least twice across the "
                         f"output extent ({box[2] - box[0]:.6g} x {box[3] - box[1]:.6g} "
                         f"{unit})", got=f"{res:.6g} {unit}")
    return block_grid(models, dem, res, crs, bounds)


def _check_lon_lat_order(b, bcrs, lon, lat):
    """InputError for geographic bounds given as latitude, longitude (a box with a
    'latitude' beyond 90 degrees, or that misses the footprint which its swap would hit)."""
    from sargeo.errors import InputError
    fl = (float(lon.min()), float(lat.min()), float(lon.max()), float(lat.max()))

    def hits(x0, y0, x1, y1):
        return x0 < fl[2] and x1 > fl[0] and y0 < fl[3] and y1 > fl[1]
    if (abs(b[1]) > 90 or abs(b[3]) > 90 or not hits(*b)) and hits(b[1], b[0], b[3], b[2]):
        raise InputError("--bounds", "order", f"longitude, latitude in {bcrs.name}: XMIN YMIN "
                         "XMAX YMAX = lon_min lat_min lon_max lat_max (these look like "
                         f"lat/lon: the footprint is lon {fl[0]:.6f}..{fl[2]:.6f}, lat "
                         f"{fl[1]:.6f}..{fl[3]:.6f})", got=tuple(b))


def _tags(args, models):
    import sargeo
    from sargeo.io.raster import file_identity
    return {"SARGEO_VERSION": sargeo.__version__, "SARGEO_MODEL": args.model,
            "SARGEO_ORIENTATION": (str(Path(args.orientation).resolve()) if args.orientation
                                   else "none (POS)"),
            "SARGEO_DEM": "; ".join(file_identity(p) for p in args.dem_spec.paths),
            "SARGEO_HEIGHTS": args.dem_spec.heights_tag(),
            "SARGEO_RESAMPLING": args.resampling}


def _radiometry_tag(args, models) -> str:
    """What the pixel values are, for the output tags."""
    from sargeo.calibration import S1_VECTORS
    q = args.radiometry
    if q == "dn":
        return ("digital numbers of the input" + (", dB of |DN|^2" if args.db else "")
                + " (no radiometric calibration applied)")
    cals = {_calibration_kind(m.scene) for m in models}
    how = {"vectors": f"Sentinel-1 calibration vectors ({S1_VECTORS.get(q, 'betaNought')}: "
                      "|DN|^2 / A^2, A bilinear in line and pixel)",
           "constant": "the scene's beta0_scale x |DN|^2",
           "polynomials": "SICD Radiometric scale-factor polynomials x |pixel|^2",
           "none": "|DN|^2 taken as beta0 (the product carries no calibration)",
           "nisar": "NISAR RSLC: |DN|^2 is beta0, times the product's calibrationInformation/"
                    "geometry/beta0 LUT where it has one (bilinear in zero-Doppler time and "
                    "slant range)" + ("" if q == "beta0" else "; sigma0, gamma0 from beta0 "
                                      "and the ellipsoid incidence")}
    text = {"beta0": "beta0", "sigma0": "sigma0 on the ellipsoid",
            "gamma0": "gamma0 on the ellipsoid",
            "gamma0-rtc": "terrain-flattened gamma0 (beta0 A_beta / A_gamma, Small 2011)"}[q]
    noise = ("; thermal noise subtracted (Sentinel-1 noise annotation: range x azimuth "
             "noise vectors, |DN|^2 - N before calibration)" if args.noise_removal else "")
    return (f"{text}, power{', dB' if args.db else ''}; from "
            + "; ".join(how[c] for c in sorted(cals)) + noise)


def _calibration_kind(scene) -> str:
    cal = scene.calibration
    if cal is None:
        return "none"
    return "nisar" if "NISAR RSLC" in (cal.source or "") else cal.kind


def _single(args, model, raster, dem, grid, options, tags) -> int:
    from sargeo.io.cog import estimated_bytes
    from sargeo.production import single_scene_ortho
    out = Path(args.out)
    check_free_space(out.parent if str(out.parent) else Path("."),
                     2 * estimated_bytes(grid.width, grid.height, 1 + len(options.layers) * 2,
                                         "float32"), args.out)
    bar = Progress("ortho", "tiles")
    # every option, radiometry included, as the block production gets them
    summary = single_scene_ortho(model, raster, dem, grid, args.out, options,
                                 dict(tags, SARGEO_SCENE=model.scene.id), bar)
    bar.close()
    outputs_committed()        # (a quicklook, a second's work, is then made in any case)
    if summary.data_pixels == 0:
        Path(args.out).unlink(missing_ok=True)       # an all-nodata ortho is no result
        log.error("no output pixel has data (%s): nothing written",
                  _why_no_data(model, grid, dem, summary))
        return 1
    log.info("%d data pixels of %d written to %s", summary.data_pixels,
             grid.width * grid.height, args.out)
    if args.quicklook:
        quicklook(args.out, args.quicklook)
    return 0


def _why_no_data(model, grid, dem, summary) -> str:
    """Why an ortho has no data pixel: the image's pixels are nodata where it covers the
    grid, the DEM has no height where the image covers the grid, or the image does not
    cover the grid (:func:`sargeo.geocode.grid.coverage`)."""
    if summary.footprint_pixels > 0:
        return "the image's pixels are nodata wherever it covers the grid"
    from sargeo.geocode.grid import coverage
    inside, dem_covered = coverage(model, grid, dem)
    if inside > 0 and dem_covered == 0:
        return "the DEM has no height on the grid where the image covers it"
    return "the image does not cover the part of the grid that the DEM covers"


def _block(args, models, rasters, dem, grid, options, mosaic_layers, tags, remote) -> int:
    from sargeo.io.cog import estimated_bytes
    from sargeo.production import DemSource, make_executor, plan_block, produce_block
    out_dir = Path(args.out_dir)
    work = out_dir / ".sargeo"
    job = plan_block(models, rasters, dem, DemSource(args.dem_spec), grid, options, work,
                     mosaic=bool(args.mosaic))
    scene_px = sum(w.rows * w.cols for w in job.windows)
    nbands = 2 + len(options.layers) * 2
    need = 2 * estimated_bytes(scene_px, 1, nbands, "float32")
    if args.mosaic:
        need += 2 * estimated_bytes(grid.width, grid.height, 2, "float32")
    check_free_space(out_dir, need, str(out_dir))
    log.info("%s, %d tiles of %d x %d px (%.1f M pixels of scene windows)",
             plural(len(models), "scene"), len(job.tasks()), options.tile_size,
             options.tile_size, scene_px / 1e6)
    bar = Progress("ortho", "tiles")
    t_rate = {}

    def progress(p):
        rate = p.pixels / p.seconds if p.seconds > 0 else 0.0
        t_rate["last"] = rate
        bar(p.done, p.total, f" ({p.stage}), {_rate(rate)}" if p.stage == "tiles"
            else f" ({p.stage})")

    workers = args.workers
    if workers is None and remote is None:
        workers, why = default_workers(scene_px, _cores())
        log.info("%s (%s); --workers N sets it", "tasks in this process" if not workers else
                 f"a LocalCluster of {workers} workers", why)
    ex = remote or make_executor(workers)
    with ex:
        if hasattr(ex, "client"):
            log.info("dask: %d workers at %s", ex.workers, ex.client.scheduler.address)
        res = produce_block(job, out_dir, ex, args.mosaic, args.feather_px, args.balance,
                            mosaic_layers,
                            scene_tags=lambda k: dict(tags, SARGEO_SCENE=models[k].scene.id),
                            mosaic_tags=dict(tags, SARGEO_SCENE="mosaic"),
                            resume=args.resume, keep_tiles=args.keep_tiles, progress=progress)
    bar.close()
    outputs_committed()        # (a quicklook, a second's work, is then made in any case)
    log.info("%d tiles computed (%d kept from an earlier run), %d data pixels; %s in %s%s; "
             "%.1f s", res.tiles_computed, res.tiles_skipped, res.data_pixels,
             plural(len(res.scene_paths), "scene ortho"), out_dir,
             f", mosaic {res.mosaic_path}" if res.mosaic_path else "",
             res.seconds.get("total", 0.0))
    log.info("stage seconds: %s", ", ".join(f"{k} {v:.1f}" for k, v in res.seconds.items()))
    if args.quicklook and res.mosaic_path:
        quicklook(res.mosaic_path, args.quicklook)
    return 0


#: scene-window pixels below which a LocalCluster costs more than it gains: its start
#: (several seconds of CPU on 2 loaded cores) against tiles at about 9 M pixels/s
CLUSTER_MIN_PIXELS = 100e6


def default_workers(scene_px: float, cores: int):
    """(workers, why) when --workers is not given: this process (0), whose compiled kernels
    already use every core, unless the machine has more than 2 cores and the block more
    than :data:`CLUSTER_MIN_PIXELS` pixels of scene windows (then one worker per core). On
    the README's pair block on 2 cores the LocalCluster took 8-16 s against 5-10 s in one
    process; on the 99-scene block (1.4 G pixels) 3.8 % longer."""
    if cores <= 2:
        return 0, f"{cores} cores: the compiled kernels use them all in one process"
    if scene_px < CLUSTER_MIN_PIXELS:
        return 0, f"{scene_px / 1e6:.1f} M pixels: a cluster's start would cost more"
    return cores, f"{scene_px / 1e6:.0f} M pixels on {cores} cores"


def _rate(px_per_s: float) -> str:
    """A pixel rate with the unit that shows its digits (never '0.0 M px/s')."""
    if px_per_s >= 1e6:
        return f"{px_per_s / 1e6:.1f} M px/s"
    if px_per_s >= 1e3:
        return f"{px_per_s / 1e3:.1f} k px/s"
    return f"{px_per_s:.0f} px/s"


def _cores():
    import os
    return os.cpu_count() or 1


def quicklook(tif, png, size=1024):
    """An 8-bit grey PNG of band 1 in dB (2-98 % stretch) with alpha 0 on nodata: of the
    amplitude of complex pixels, of the values themselves when they are dB already."""
    import cv2
    import rasterio
    from sargeo.io.atomic import atomic_path
    with rasterio.open(tif) as ds:
        f = max(1, int(np.ceil(max(ds.width, ds.height) / size)))
        a = ds.read(1, out_shape=(max(1, ds.height // f), max(1, ds.width // f)))
        in_db = ", dB" in ds.tags().get("SARGEO_RADIOMETRY", "")
    if in_db:
        a = a.astype(float)
        ok = np.isfinite(a)
    else:
        a = np.abs(a).astype(float)        # the amplitude of complex pixels
        ok = np.isfinite(a) & (a > 0)
    grey = np.zeros(a.shape, np.uint8)
    if ok.any():
        db = a[ok] if in_db else 10 * np.log10(a[ok])
        lo, hi = np.percentile(db, [2, 98])
        grey[ok] = np.clip((db - lo) / max(hi - lo, 1e-6) * 254 + 1, 1, 255).astype(np.uint8)
    alpha = np.where(ok, 255, 0).astype(np.uint8)
    with atomic_path(png, suffix=".png") as tmp:
        cv2.imwrite(str(tmp), np.dstack([grey, grey, grey, alpha]))
