"""One output tile, complete: geometry, resampling, radiometry, layers and the mosaic score
(:func:`render_tile`), computed from the tile alone."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geocode.grid import OutputGrid, Tile
from ..geocode.terrain import ellipsoid_incidence_cos
from ..geocode.tile import geocode_tile, geocode_tile_fast
from ..io.image import is_complex_dtype
from ..io.raster import Dem
from ..sensors import SensorModel
from .options import OrthoOptions
from .resample import BandLayout, remap_tile

#: radar pixels from the image border over which the mosaic score of a scene rises to full
EDGE_PX = 64.0


def mosaic_score(line, col, image, flat_sign: float, mask=None):
    """The mosaic rule's score of every pixel (see README, "The mosaic"): the number of radar
    samples per output pixel, |d(line, column) / d(row, col)|, the finest local ground
    resolution winning (Small 2012's local resolution weighting), scaled down linearly within
    :data:`EDGE_PX` radar pixels of the image border so seams stay off the image edges.
    Pixels where the map -> image mapping folds (its Jacobian has the opposite sign to that of
    flat ground: layover), or that the mask calls layover or shadow, get a negative score;
    NaN where there is no data."""
    from .. import ortho_kernels
    m = np.zeros((0, 0), np.float32) if mask is None else np.ascontiguousarray(mask, np.float32)
    return ortho_kernels.mosaic_score(np.ascontiguousarray(line, np.float64),
                                      np.ascontiguousarray(col, np.float64), image.lines,
                                      image.columns, float(flat_sign), EDGE_PX, m)


_LOOKS: dict = {}


def scene_looks(model: SensorModel, grid: OutputGrid, dem: Dem) -> tuple:
    """(rows, columns) of the multilook boxes of one scene on ``grid``: the source lines and
    columns one output pixel spans (along both map axes), medians over 17 x 17 points of the
    grid that the image covers, rounded down; once per scene and grid, so that every tile
    averages the same boxes (a factor of each tile's own medians changed between tiles of
    the same scene)."""
    from ..geocode.grid import project_grid_points
    key = (id(model), grid.width, grid.height, tuple(grid.transform)[:6])
    got = _LOOKS.get(key)
    if got is not None:
        return got[1]
    u = (np.arange(17) + 0.5) / 17
    rr, cc = np.meshgrid(u * grid.height - 0.5, u * grid.width - 0.5, indexing="ij")
    rr, cc = rr.ravel(), cc.ravel()
    # each point, the point one pixel east of it, and the point one pixel south
    p, _ = project_grid_points(model, grid, dem, np.concatenate([rr, rr, rr + 1]),
                               np.concatenate([cc, cc + 1, cc]))
    line, col = np.asarray(p.line).reshape(3, -1), np.asarray(p.column).reshape(3, -1)
    inside = (model.scene.image.contains(line[0], col[0], margin=0.0)
              & np.isfinite(line).all(0) & np.isfinite(col).all(0))
    out = (1, 1)
    if inside.any():
        span_r = np.median(np.abs(line[1] - line[0])[inside] + np.abs(line[2] - line[0])[inside])
        span_c = np.median(np.abs(col[1] - col[0])[inside] + np.abs(col[2] - col[0])[inside])
        out = (max(1, int(span_r)), max(1, int(span_c)))
    if len(_LOOKS) > 256:
        _LOOKS.clear()
    _LOOKS[key] = (model, out)           # the model kept: its id is not reused meanwhile
    return out


def area_ratio_on_tile(model, grid, tile, dem, line, col, geometry=None) -> np.ndarray:
    """A_gamma / A_beta (:func:`sargeo.radiometry.illuminated_ratio`) of the radar pixels the
    tile's pixels (image positions ``line``, ``col``) fall in, bilinear at every pixel (NaN
    where not imaged). ``geometry``: the tile's
    :class:`~sargeo.radiometry.AreaGeometry` if already computed with the tile's own."""
    import cv2

    from .. import ortho_kernels
    from ..radiometry.area import area_geometry, illuminated_ratio
    out = np.full(line.shape, np.nan)
    if not np.isfinite(line).any():
        return out
    if geometry is None:
        geometry = area_geometry(model, grid, tile, dem, inner=(line, col))
    win = geometry.window
    ratio = illuminated_ratio(model, grid, dem, geometry)
    mx, my = ortho_kernels.remap_maps(np.ascontiguousarray(line, np.float64),
                                      np.ascontiguousarray(col, np.float64), float(win[0]),
                                      float(win[2]), 1.0, 1.0)
    res = cv2.remap(ratio.astype(np.float32), mx, my, cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    return np.where(np.isfinite(line), res, np.nan)


@dataclass(frozen=True)
class TileResult:
    """One rendered output tile: ``data`` (bands, rows, cols) as the layout says, the mosaic
    ``score`` (rows, cols; None when not asked for) and the largest checked interpolation
    error (px)."""

    data: np.ndarray
    score: np.ndarray
    max_error_px: float
    footprint_pixels: int = 0


def render_tile(model: SensorModel, src, layout: BandLayout, dem: Dem, grid: OutputGrid,
                tile: Tile, options: OrthoOptions, flat_sign: float = 1.0,
                want_score: bool = True) -> TileResult:
    """Geometry, resampling and layers of one tile of ``grid``: everything an ortho tile
    holds, computed from the tile alone (so any tile can be computed anywhere, in any order,
    with the same result)."""
    err = 0.0
    mask = inc = geometry = None
    q = options.radiometry
    want_area = q == "gamma0-rtc" or "area" in options.layers
    if not options.exact and "incidence" not in options.layers and "mask" not in options.layers:
        if want_area:      # the tile geocoded with the margins its area needs
            from ..radiometry.area import area_geometry
            geometry = area_geometry(model, grid, tile, dem)
            (line, col), err = geometry.inner, geometry.error_px
        else:
            line, col, err = geocode_tile_fast(model, grid, tile, dem)
    elif "mask" in options.layers:
        line, col, (inc, mask) = geocode_tile(model, grid, tile, dem,
                                              want_incidence="incidence" in options.layers,
                                              want_mask=True)
    else:
        line, col, inc = geocode_tile(model, grid, tile, dem,
                                      want_incidence="incidence" in options.layers)
    bands = list(range(1, layout.image_bands + 1))
    cal = model.scene.calibration
    power = None
    if q != "dn":
        base = q if cal is not None and cal.defines(q) else "beta0"
        if cal is None or cal.kind == "constant":
            scale = np.full((1, 1), 1.0 if cal is None else cal.beta0_scale, np.float32)

            def power(r, c):
                return scale
        else:
            def power(r, c):
                return cal.factor(base, r, c)
    # complex DN asked for as an amplitude or in dB with --multilook: detected before the
    # looks are averaged (|DN|^2 averaged and resampled as power, incoherently; then its
    # square root, or its dB). Averaging I + jQ first and taking the magnitude after
    # averages the speckle's random phases away (a fifth of the amplitude). Without
    # --multilook I + jQ are interpolated and then detected: the band-limited complex signal
    # interpolates as it was sampled (a point target keeps its peak and position; its power,
    # of twice the bandwidth, would not)
    detect = (q == "dn" and options.multilook and (options.amplitude or options.db)
              and is_complex_dtype(src.dtypes[0]))
    if detect:
        unit = np.ones((1, 1), np.float32)

        def power(r, c):
            return unit
    noise = None
    if options.noise_removal:
        from ..radiometry import require_noise
        require_noise(model.scene)
        noise = cal.noise.power
    looks = scene_looks(model, grid, dem) if options.multilook else None
    img = remap_tile(src, bands, line, col, options.resampling, options.amplitude, looks,
                     power=power, noise=noise)
    if q in ("sigma0", "gamma0") and not (cal is not None and cal.defines(q)):
        cos_e = ellipsoid_incidence_cos(model, grid, tile, dem, line, col)
        sin_e = np.sqrt(np.clip(1.0 - cos_e ** 2, 0.0, 1.0))
        img = img * (sin_e if q == "sigma0" else sin_e / cos_e)[None]
    area = None
    if want_area:
        area = area_ratio_on_tile(model, grid, tile, dem, line, col, geometry)
        if q == "gamma0-rtc":
            with np.errstate(divide="ignore", invalid="ignore"):
                img = np.where(area[None] > 0, img / area[None], np.nan)
    if detect and not options.db:
        img = np.sqrt(np.maximum(img, 0.0))     # (negative power only with noise removal)
    if options.db:
        from ..radiometry import to_db
        img = to_db(img if q != "dn" or detect else np.abs(img) ** 2)
    img = img.astype(np.float32 if layout.dtype == "float32" else np.complex64, copy=False)
    extra = []
    if "lut" in options.layers:
        extra += [line.astype(np.float32), col.astype(np.float32)]
    if "incidence" in options.layers:
        extra.append(inc.astype(np.float32))
    if "mask" in options.layers:
        extra.append(mask.astype(np.float32))
    if "area" in options.layers:
        extra.append(area.astype(np.float32))
    data = np.concatenate([img, np.stack(extra)]) if extra else img
    score = None
    if want_score:
        score = mosaic_score(line, col, model.scene.image, flat_sign, mask)
        score[~np.isfinite(img[0].real)] = np.nan
    return TileResult(data.astype(layout.dtype, copy=False), score, err,
                      int(np.isfinite(line).sum()))
