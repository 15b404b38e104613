"""Orthorectify a SAR image onto a map grid against a DEM.

  sargeo ortho SCENE --dem DEM --out ORTHO.tif [--raster IMG] [--orientation O]
               [--model M] [--resolution M] [--crs C|auto] [--bounds XMIN YMIN XMAX YMAX]
               [--resampling nearest|bilinear|cubic|lanczos] [--layers lut,incidence,mask]
               [--amplitude] [--multilook] [--exact] [--geoid-offset-m H] [--quicklook PNG]

DEM heights are taken as ellipsoidal (WGS84); give --geoid-offset-m (the geoid undulation)
for a DEM of orthometric heights. Output: tiled, deflate-compressed GeoTIFF with overviews,
float32 (complex64 for SLC input unless --amplitude), NaN nodata outside the image footprint.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .common import Progress, add_model_args, load_orientation, load_scene, log


def add_arguments(p):
    p.add_argument("scene", metavar="SCENE")
    p.add_argument("--dem", required=True, help="DEM GeoTIFF (any CRS)")
    p.add_argument("--out", required=True, help="output GeoTIFF")
    p.add_argument("--raster", help="image to orthorectify (default: the scene's raster)")
    p.add_argument("--resolution", type=float, default=None,
                   help="output pixel size in metres (default: the coarser image pixel)")
    p.add_argument("--crs", default="auto", help="output CRS or 'auto' (UTM zone)")
    p.add_argument("--bounds", type=float, nargs=4, metavar=("XMIN", "YMIN", "XMAX", "YMAX"))
    p.add_argument("--resampling", default="bilinear",
                   choices=["nearest", "bilinear", "cubic", "lanczos"])
    p.add_argument("--layers", default="",
                   help="extra bands: lut (line, column), incidence, mask (layover/shadow)")
    p.add_argument("--amplitude", action="store_true", help="complex input -> amplitude")
    p.add_argument("--multilook", action="store_true",
                   help="average source pixels in boxes of about one output pixel first")
    p.add_argument("--geoid-offset-m", type=float, default=0.0,
                   help="added to DEM heights to make them ellipsoidal")
    p.add_argument("--tile-size", type=int, default=512)
    p.add_argument("--compress", default="deflate", choices=["deflate", "zstd", "lzw", "none"],
                   help="GeoTIFF compression (zstd writes 3x faster; needs a GDAL-based reader)")
    p.add_argument("--exact", action="store_true",
                   help="solve the geometry at every pixel (default: exact on a coarse grid at "
                        "three heights, interpolated, checked per tile to 0.01 px)")
    p.add_argument("--quicklook", help="also write a PNG quick look")
    add_model_args(p)


def run(args) -> int:
    import sargeo
    from sargeo.errors import InputError
    from sargeo.io.raster import read_dem
    from sargeo.models import make_model
    from sargeo.ortho import coverage, orthorectify, output_grid

    scene = load_scene(args.scene)
    raster = args.raster
    if raster is None:
        if scene.raster is None:
            raise InputError(args.scene, "raster", "a raster in the scene, or --raster IMG")
        raster = str(Path(scene.source).parent / scene.raster) if scene.source else scene.raster
    if not Path(raster).exists():
        raise InputError(raster, "(file)", "an existing image file")
    dem = read_dem(args.dem, geoid_offset_m=args.geoid_offset_m)
    orientation = load_orientation(args.orientation)
    model = make_model(scene, args.model, orientation)
    res = args.resolution or max(scene.image.azimuth_pixel_m,
                                 scene.image.ground_pixel_m or scene.image.range_pixel_m)
    grid = output_grid(model, dem, res, args.crs, tuple(args.bounds) if args.bounds else None)
    frac, dem_cov = coverage(model, grid, dem)
    if frac == 0:
        raise InputError(args.dem, "coverage", "a grid that overlaps the image footprint")
    if dem_cov < 0.999:
        log.warning("the DEM covers %.1f %% of the image footprint; the rest is nodata",
                    100 * dem_cov)
    layers = [s.strip() for s in args.layers.split(",") if s.strip()]
    tags = {"SARGEO_VERSION": sargeo.__version__, "SARGEO_SCENE": scene.id,
            "SARGEO_MODEL": args.model, "SARGEO_ORIENTATION": args.orientation or "none (POS)",
            "SARGEO_DEM": str(args.dem),
            "SARGEO_HEIGHTS": ("ellipsoidal (WGS84)" if args.geoid_offset_m == 0 else
                               f"DEM + {args.geoid_offset_m} m geoid offset, ellipsoidal"),
            "SARGEO_RESAMPLING": args.resampling}
    log.info("output grid %d x %d at %.3g m in %s", grid.width, grid.height, grid.resolution,
             grid.crs.name)
    bar = Progress("ortho", "tiles")
    summary = orthorectify(model, raster, dem, grid, args.out, args.resampling, layers,
                           args.amplitude, args.tile_size, tags, multilook=args.multilook,
                           exact=args.exact, compress=args.compress, progress=bar)
    bar.close()
    log.info("%d data pixels of %d written to %s", summary.data_pixels, grid.width * grid.height,
             args.out)
    if args.quicklook:
        quicklook(args.out, args.quicklook)
    return 0


def quicklook(tif, png, size=1024):
    import cv2
    import rasterio
    from sargeo.io.atomic import atomic_path
    with rasterio.open(tif) as ds:
        f = max(1, int(np.ceil(max(ds.width, ds.height) / size)))
        a = ds.read(1, out_shape=(max(1, ds.height // f), max(1, ds.width // f))).astype(float)
    a = np.abs(a)
    ok = np.isfinite(a) & (a > 0)
    out = np.zeros(a.shape, np.uint8)
    if ok.any():
        db = 10 * np.log10(a[ok])
        lo, hi = np.percentile(db, [2, 98])
        out[ok] = np.clip((db - lo) / max(hi - lo, 1e-6) * 254 + 1, 1, 255).astype(np.uint8)
    with atomic_path(png, suffix=".png") as tmp:
        cv2.imwrite(str(tmp), out)
