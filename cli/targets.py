"""Point-target (corner reflector) analysis: every reflector inside the image is predicted
with the scene's model (and --orientation), found as the peak of the image around the
prediction (band-limited interpolation of a chip, --upsample times), and its impulse response
measured.

  sargeo targets SCENE --points REFLECTORS.csv --out TARGETS.csv [--orientation O]
                 [--model M] [--upsample 32] [--chip 64|LxC] [--search-px 16] [--crs C]
                 [--raster IMG] [--plate-motion] [--measurements-out M.csv]
                 [--points-out P.csv] [--sigma-floor-px S] [--plot P.png]

REFLECTORS.csv is sargeo's points CSV (id,x,y,z in --crs), a UAVSAR corner-reflector CSV or a
NISAR one (several surveys per ID: the latest not after the acquisition; validity 0
skipped). Complex images are analysed in |z|^2, detected ones in the square of their
amplitude. A reflector outside the image, or too near its border for a chip, keeps its row
with empty values (and a status); the command warns with a count. When no reflector is
measured nothing is written (exit 1), and when none falls inside the image the error names
the likely cause (swapped longitude/latitude, another CRS). --measurements-out writes
the measured peaks as image measurements and --points-out the reflectors' coordinates as
ground points, so that `sargeo orient` and `sargeo adjust` take them as control.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .common import (SCENE_FORMATS, add_crs_arg, add_model_args, check_distinct_paths,
                     check_orientation_covers, check_output_file, check_output_names, input_paths,
                     load_orientation, load_scene, log, non_negative_float, positive_int, sigma)

COLUMNS = ["id", "line", "column", "line_predicted", "column_predicted", "d_line", "d_column",
           "azimuth_error_m", "range_error_m", "irw_azimuth_m", "irw_range_m",
           "pslr_azimuth_db", "pslr_range_db", "islr_azimuth_db", "islr_range_db", "islr_db",
           "peak_db", "irw_azimuth_px", "irw_range_px", "scr_db", "sigma_px", "status"]
DECIMALS = {"line": 6, "column": 6, "line_predicted": 6, "column_predicted": 6, "d_line": 6,
            "d_column": 6, "azimuth_error_m": 4, "range_error_m": 4, "irw_azimuth_m": 4,
            "irw_range_m": 4, "pslr_azimuth_db": 3, "pslr_range_db": 3, "islr_azimuth_db": 3,
            "islr_range_db": 3, "islr_db": 3, "peak_db": 3, "irw_azimuth_px": 4,
            "irw_range_px": 4, "scr_db": 2, "sigma_px": 4}


def add_arguments(p):
    p.add_argument("scene", metavar="SCENE",
                   help="scene metadata: " + SCENE_FORMATS)
    p.add_argument("--points", required=True, metavar="REFLECTORS.csv",
                   help="reflectors: sargeo points CSV (id,x,y,z), UAVSAR or NISAR corner "
                        "reflector CSV")
    p.add_argument("--out", required=True, metavar="TARGETS.csv", help="output CSV")
    p.add_argument("--raster", help="the image (default: the scene's raster)")
    p.add_argument("--upsample", type=positive_int, default=32,
                   help="interpolation factor of the peak search and the cuts (default 32)")
    p.add_argument("--chip", type=chip_size, default=(64, 64), metavar="N|LxC",
                   help="chip size in pixels around the prediction: N x N, or L lines x C "
                        "columns (default 64; 8 to 1024, and at most the image's size)")
    p.add_argument("--search-px", type=non_negative_float, default=None,
                   help="search the peak within this many pixels of the prediction "
                        "(default: a quarter of the chip's size in each direction)")
    p.add_argument("--plate-motion", action="store_true",
                   help="move NISAR-CSV reflectors by their velocity from the survey date to "
                        "the acquisition (ISCE3 does not)")
    p.add_argument("--measurements-out", metavar="M.csv",
                   help="the measured peaks as image measurements "
                        "(point_id,scene_id,line,column,sigma_px)")
    p.add_argument("--points-out", metavar="P.csv",
                   help="the reflectors used, as ground points (id,x,y,z in --crs)")
    p.add_argument("--sigma-floor-px", type=sigma(10.0, "px", zero=True), default=0.01,
                   help="added in quadrature to the clutter-limited precision of each peak "
                        "in --measurements-out (default 0.01 px; at most 10)")
    p.add_argument("--plot", metavar="P.png",
                   help="PNG of every measured reflector: its chip and its two cuts")
    add_crs_arg(p)
    add_model_args(p)


#: chip sides (pixels): the band-limited interpolant of a chip costs its pixel count per
#: sample, --upsample squared samples per pixel of the search
CHIP_PX = (8, 1024)


def chip_size(text):
    """An argparse type: 'N' or 'LxC' pixels, each from 8 to 1024."""
    import argparse
    parts = text.lower().split("x")
    try:
        vals = [int(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) == 1:
        vals = vals * 2
    if len(vals) != 2 or min(vals) < CHIP_PX[0] or max(vals) > CHIP_PX[1]:
        raise argparse.ArgumentTypeError(f"expected N or LxC pixels, each from {CHIP_PX[0]} "
                                         f"to {CHIP_PX[1]}, got {text!r}")
    return tuple(vals)


def _raster(scene, path, override):
    from sargeo.errors import InputError
    raster = override
    if raster is None:
        if scene.raster is None:
            raise InputError(path, "raster", "a raster in the scene, or --raster IMG")
        raster = str(Path(scene.source).parent / scene.raster) if scene.source else scene.raster
    if not Path(raster).is_file():
        raise InputError(raster, "(file)", f"an existing image file (the raster of {path})")
    return raster


def acquisition_time(scene) -> np.datetime64:
    """The UTC time of the scene's middle line."""
    mid = 0.5 * (scene.image.first_line_time_s + scene.image.last_line_time_s)
    return np.datetime64(scene.utc([mid])[0].rstrip("Z"), "ns")


def run(args) -> int:
    from sargeo.errors import InputError
    from sargeo.geodesy import parse_crs
    from sargeo.io.reflectors import read_reflectors
    from sargeo.sensors import make_model

    crs = parse_crs(args.crs)
    if not 2 <= args.upsample <= 256:
        raise InputError("--upsample", "value", "an integer from 2 to 256", got=args.upsample)
    outputs = [("--" + flag.replace("_", "-"), getattr(args, flag))
               for flag in ("out", "measurements_out", "points_out", "plot")]
    check_output_names([(what, path, "png" if what == "--plot" else "csv")
                        for what, path in outputs])
    for what, path in outputs:
        if path:
            check_output_file(path, what)
    check_distinct_paths(input_paths(args, [args.scene]), outputs)
    listed = read_reflectors(args.points, crs)
    if listed.layout != "points" and not crs.equals("EPSG:4979"):
        # the corner-reflector layouts state WGS84 longitude, latitude and ellipsoidal height
        raise InputError("--crs", "value", f"no --crs with a {listed.layout.upper()} corner "
                         "reflector CSV (its coordinates are WGS84 longitude, latitude and "
                         "ellipsoidal height; --crs applies to sargeo points CSVs)",
                         got=args.crs)
    scene = load_scene(args.scene)
    im = scene.image
    if args.chip[0] > im.lines or args.chip[1] > im.columns:
        raise InputError("--chip", "value", f"a chip inside the image of {args.scene} "
                         f"({im.lines} lines x {im.columns} columns)",
                         got=f"{args.chip[0]}x{args.chip[1]}")
    if args.search_px is not None and args.search_px > min(args.chip) / 2:
        # beyond half the chip the search reaches its edge: a peak there is the chip's, not
        # the reflector's
        raise InputError("--search-px", "value", f"at most half the chip ({min(args.chip) / 2:g}"
                         f" px of --chip {args.chip[0]}x{args.chip[1]})", got=args.search_px)
    orientation = load_orientation(args.orientation, args)
    check_orientation_covers(orientation, [scene], args.orientation, args.allow_uncorrected)
    model = make_model(scene, args.model, orientation)
    raster = _raster(scene, args.scene, args.raster)
    check_distinct_paths([("the image of SCENE", raster)], outputs)
    acq = acquisition_time(scene)
    refl = listed.at(acq)
    if len(refl) == 0:
        log.error("no reflector of %s is valid at the acquisition (%s)", args.points,
                  np.datetime_as_string(acq, "s"))
        return 1
    ecef = refl.moved_to(acq) if args.plate_motion else refl.ecef()
    if args.plate_motion:
        shift = np.linalg.norm(ecef - refl.ecef(), axis=1)
        log.info("plate motion moves the reflectors by up to %.4f m", float(shift.max()))
    res = measure(model, raster, refl.ids, ecef, chip=args.chip, factor=args.upsample,
                  search_px=args.search_px, sigma_floor_px=args.sigma_floor_px)
    code = _report(args, res, ecef, model)
    if code == 0:                  # a run that measured nothing writes nothing
        _write(args, scene, refl, ecef, res, crs)
    return code


def measure(model, raster, ids, ecef, chip=64, factor: int = 32, search_px=None,
            sigma_floor_px: float = 0.01) -> dict:
    """Predict, cut out, analyse: the columns of :data:`COLUMNS` (arrays), plus the
    impulse responses (``"responses"``: id -> :class:`sargeo.targets.ImpulseResponse`
    with the chip's origin ``"origins"``). ``chip``: N or (lines, columns). Needs no CLI
    state (the benchmark calls it)."""
    from threadpoolctl import threadpool_limits

    from sargeo import targets
    from sargeo.io.image import is_complex_dtype, open_source
    from sargeo.projection import image_to_ground

    scene = model.scene
    im = scene.image
    n = len(ids)
    proj = model.ground_to_image(ecef)
    out = {c: np.full(n, np.nan) for c in COLUMNS if c not in ("id", "status")}
    out["id"] = list(ids)
    status = np.array(["ok"] * n, dtype=object)
    out["line_predicted"] = np.where(proj.valid, proj.line, np.nan)
    out["column_predicted"] = np.where(proj.valid, proj.column, np.nan)
    inside = proj.valid & im.contains(proj.line, proj.column)
    status[~inside] = "outside the image"
    nl, nc = (chip, chip) if np.isscalar(chip) else (int(chip[0]), int(chip[1]))
    r0 = np.where(inside, np.round(np.nan_to_num(proj.line)).astype(int) - nl // 2, -1)
    c0 = np.where(inside, np.round(np.nan_to_num(proj.column)).astype(int) - nc // 2, -1)
    fits = inside & (r0 >= 0) & (c0 >= 0) & (r0 + nl <= im.lines) & (c0 + nc <= im.columns)
    status[inside & ~fits] = "too near the border for a chip"
    search = (nl / 4.0, nc / 4.0) if search_px is None else (float(search_px),) * 2
    responses, origins = {}, {}
    if fits.any():
        from rasterio.windows import Window
        with open_source(raster, scene) as src, threadpool_limits(limits=1, user_api="blas"):
            cplx = is_complex_dtype(src.dtypes[0])
            for k in np.flatnonzero(fits):
                a = src.read(1, window=Window(int(c0[k]), int(r0[k]), nc, nl))
                a = np.asarray(a)
                a = a.astype(np.complex64 if cplx else np.float64, copy=False)
                near = (proj.line[k] - r0[k], proj.column[k] - c0[k])
                try:
                    ir = targets.analyze(a, factor, near=near, search_px=search)
                except ValueError as exc:
                    status[k] = f"no peak ({exc})"
                    continue
                responses[ids[k]] = ir
                origins[ids[k]] = (int(r0[k]), int(c0[k]))
                out["line"][k] = r0[k] + ir.line
                out["column"][k] = c0[k] + ir.column
                out["irw_azimuth_px"][k] = ir.azimuth.irw_px
                out["irw_range_px"][k] = ir.range.irw_px
                out["pslr_azimuth_db"][k] = ir.azimuth.pslr_db
                out["pslr_range_db"][k] = ir.range.pslr_db
                out["islr_azimuth_db"][k] = ir.azimuth.islr_db
                out["islr_range_db"][k] = ir.range.islr_db
                out["islr_db"][k] = ir.islr_db
                out["peak_db"][k] = ir.peak_db
                out["scr_db"][k] = 10 * np.log10(ir.scr) if ir.scr > 0 else np.nan
                s_az = targets.location_sigma_px(ir.azimuth.irw_px, ir.scr)
                s_rg = targets.location_sigma_px(ir.range.irw_px, ir.scr)
                out["sigma_px"][k] = float(np.hypot(np.nanmax([s_az, s_rg, 0.0]),
                                                    sigma_floor_px))
    ok = np.isfinite(out["line"])
    out["d_line"] = out["line"] - out["line_predicted"]
    out["d_column"] = out["column"] - out["column_predicted"]
    if ok.any():
        # metres per line along the track (on the ground, at the reflector's height) and
        # slant range of the measured and the predicted columns
        from sargeo.geodesy import geodetic
        h = geodetic(ecef[ok])[:, 2]
        lm, cm = out["line"][ok], out["column"][ok]
        g0 = image_to_ground(model, lm - 0.5, cm, height=h).ecef
        g1 = image_to_ground(model, lm + 0.5, cm, height=h).ecef
        m_line = np.linalg.norm(g1 - g0, axis=1)
        _, _, r_meas = model.image_times(lm, cm)
        _, _, r_pred = model.image_times(out["line_predicted"][ok], out["column_predicted"][ok])
        _, _, ra = model.image_times(lm, cm - 0.5)
        _, _, rb = model.image_times(lm, cm + 0.5)
        m_col = np.abs(rb - ra)
        out["azimuth_error_m"][ok] = out["d_line"][ok] * m_line
        out["range_error_m"][ok] = r_meas - r_pred
        out["irw_azimuth_m"][ok] = out["irw_azimuth_px"][ok] * m_line
        out["irw_range_m"][ok] = out["irw_range_px"][ok] * m_col
    out["status"] = list(status)
    out["responses"] = responses
    out["origins"] = origins
    return out


def _write(args, scene, refl, ecef, res, crs):
    from sargeo.geodesy import from_ecef
    from sargeo.io.points_csv import write_csv

    from .common import coordinate_decimals
    n = len(res["id"])
    rows = [[res[c][k] for c in COLUMNS] for k in range(n)]
    write_csv(args.out, COLUMNS, rows, DECIMALS)
    ok = np.isfinite(res["line"])
    if args.measurements_out:
        write_csv(args.measurements_out, ["point_id", "scene_id", "line", "column", "sigma_px"],
                  [(res["id"][k], scene.id, res["line"][k], res["column"][k],
                    res["sigma_px"][k]) for k in np.flatnonzero(ok)],
                  {"line": 6, "column": 6, "sigma_px": 4})
    if args.points_out:
        x, y, z = from_ecef(ecef, crs)
        write_csv(args.points_out, ["id", "x", "y", "z"],
                  [(i, a, b, c) for i, a, b, c in zip(refl.ids, x, y, z)],
                  coordinate_decimals(crs))
    if args.plot:
        from sargeo.targets.plot import targets_plot
        targets_plot(args.plot, res, scene.id)


def _report(args, res, ecef, model) -> int:
    status = np.array(res["status"], dtype=object)
    n = len(status)
    ok = status == "ok"
    for s in sorted(set(status[~ok])):
        log.warning("%d of %d reflectors not measured: %s", int(np.sum(status == s)), n, s)
    if (status == "outside the image").all():
        from sargeo.geodesy import from_ecef, parse_crs

        from .common import likely_cause
        geographic = parse_crs("EPSG:4979")
        lonlat = np.stack(from_ecef(ecef, geographic), axis=1)
        log.error("no reflector of %s falls inside the image of the scene%s; %s not written",
                  args.points, likely_cause(lonlat, geographic, model) or " (check --crs)",
                  args.out)
        return 1
    if not ok.any():
        log.error("no reflector was measured: are the reflectors far enough inside the "
                  "image for a --chip of %dx%d, and is there a peak in their chips? %s not "
                  "written", args.chip[0], args.chip[1], args.out)
        return 1
    da, dr = res["azimuth_error_m"][ok], res["range_error_m"][ok]
    log.info("%d reflectors measured: azimuth error mean %+.4f m (rms %.4f), range error "
             "mean %+.4f m (rms %.4f); d_line %+.4f, d_column %+.4f px (mean)", int(ok.sum()),
             float(np.mean(da)), float(np.sqrt(np.mean(da ** 2))), float(np.mean(dr)),
             float(np.sqrt(np.mean(dr ** 2))), float(np.mean(res["d_line"][ok])),
             float(np.mean(res["d_column"][ok])))
    return 0
