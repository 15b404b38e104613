"""Backward geocoding of one tile of an output grid: every pixel centre, map -> lon/lat -> DEM
height -> ECEF -> (line, column) by the model's ground -> image, exactly or interpolated from
an exact solution on a node grid at three height levels (README, "Geometry")."""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from ..geodesy import geodetic_to_ecef, same_crs, transform_xy
from ..io.raster import Dem, pixel_centres
from ..sensors import SensorModel
from .grid import OutputGrid, Tile
from .terrain import _local_incidence, layover_shadow_mask


def geocode_tile(model: SensorModel, grid: OutputGrid, tile: Tile, dem: Dem,
                 want_incidence: bool = False, want_mask: bool = False):
    """(line, column) of every pixel centre of ``tile`` (NaN where not imaged), and the local
    incidence angle (deg) if asked."""
    rows, cols = np.meshgrid(tile.row0 + np.arange(tile.rows), tile.col0 + np.arange(tile.cols),
                             indexing="ij")
    x, y = pixel_centres(grid.transform, rows, cols)
    lon, lat = transform_xy(x.ravel(), y.ravel(), grid.crs, "EPSG:4326")
    h = dem.sample_geodetic(lon, lat)
    ecef = geodetic_to_ecef(np.radians(lat), np.radians(lon), h)
    proj = model.ground_to_image(np.nan_to_num(ecef, nan=0.0))
    im = model.scene.image
    inside = proj.valid & np.isfinite(h) & im.contains(proj.line, proj.column)
    line = np.where(inside, proj.line, np.nan).reshape(tile.rows, tile.cols)
    col = np.where(inside, proj.column, np.nan).reshape(tile.rows, tile.cols)
    inc = None
    if want_incidence:
        inc = _local_incidence(model, grid, x, y, h.reshape(x.shape), ecef, proj.time_s,
                               inside).reshape(tile.rows, tile.cols)
    if want_mask:
        mask = layover_shadow_mask(model, grid, x, y, h, ecef, proj.time_s, inside,
                                   dem).reshape(tile.rows, tile.cols)
        return line, col, (inc, mask)
    return line, col, inc


def node_step(model: SensorModel, grid: OutputGrid, dem: Optional[Dem] = None,
              tolerance_px: float = 0.003) -> int:
    """Output pixels between geometry nodes, from the geometry: bilinear interpolation of the
    slant range across a cell of side d errs by about d^2 H^2 / (8 R^3) (H the sensor's
    height above the ground, R the slant range), so nodes are at most
    sqrt(8 R^3 tol dr / H^2) apart for an error of ``tolerance_px`` range pixels dr (8 m for
    airborne X-band at 3 km, 0.25 m pixels; 240 m for Sentinel-1 IW), between 2 and 32
    pixels."""
    im = model.scene.image
    h = float(np.nanmean(dem.heights_m)) if dem is not None else 0.0
    t = 0.5 * (im.first_line_time_s + im.last_line_time_s)
    s = model.state(np.array([t]))[0, 0:3]
    from ..geodesy import geodetic
    height = max(float(geodetic(s[None])[0, 2]) - h, 1.0)
    r = float(im.column_to_range(np.array([im.columns / 2.0]), np.array([t]))[0])
    dr = im.range_pixel_m if im.ground_range is None else 0.5 * im.ground_pixel_m
    d = math.sqrt(8.0 * r ** 3 * tolerance_px * dr) / height
    res_m = grid.resolution * (111e3 if grid.crs.is_geographic else 1.0)
    return int(np.clip(math.floor(d / res_m), 2, 32))


def geocode_tile_fast(model: SensorModel, grid: OutputGrid, tile: Tile, dem: Dem,
                      step: int = None, tolerance_px: float = 0.01, checks: int = 64,
                      rng=None):
    """(line, column, max checked error in px) of every pixel of ``tile``, from the exact
    solution on a coarse node grid (every ``step`` pixels, by default :func:`node_step`) at
    three height levels, bilinear in
    the map and quadratic in height. The interpolation is checked against the exact solution
    at ``checks`` random pixels (and the tile's corners); above ``tolerance_px`` the tile is
    computed exactly (:func:`geocode_tile`) and the returned error is 0. A check that fails
    by a finite error (the node step was chosen for the scene's mid range: the near range
    of a wide scene bends more) is first tried again, up to twice, with the node spacing
    the error calls for (it falls with the square of the spacing: the spacing that brings
    the checked error to 80 % of the tolerance, at least one pixel less, at most half for
    an error beyond 3 times the tolerance), before the exact solution, which costs about 30
    interpolated tiles."""
    if step is None:
        step = node_step(model, grid)    # height above the ellipsoid: conservative
    rng = rng or np.random.default_rng(abs(tile.row0 * 7919 + tile.col0))
    for _ in range(3):
        if min(tile.rows, tile.cols) < 2 * step:
            break
        line, col, err = _interpolated(model, grid, tile, dem, step, checks, rng)
        if err <= tolerance_px:
            return line, col, err
        if not math.isfinite(err) or step <= 2:
            break
        scale = math.sqrt(0.8 * tolerance_px / err)
        step = max(2, min(step - 1, int(step * (scale if err <= 3 * tolerance_px else 0.5))))
    line, col, _ = geocode_tile(model, grid, tile, dem)
    return line, col, 0.0


def _interpolated(model: SensorModel, grid: OutputGrid, tile: Tile, dem: Dem, step: int,
                  checks: int, rng):
    """(line, column, max checked error in px; inf where the check disagrees on what is
    imaged, 0 for a tile off the DEM) of ``tile`` interpolated from nodes ``step`` apart."""
    from .. import raster_kernels
    nr, nc = raster_kernels.node_indices(tile.rows, step), raster_kernels.node_indices(tile.cols, step)
    rr, cc = np.meshgrid(tile.row0 + nr, tile.col0 + nc, indexing="ij")
    x, y = pixel_centres(grid.transform, rr.ravel(), cc.ravel())
    lon, lat = transform_xy(x, y, grid.crs, "EPSG:4326")
    # the DEM's own map coordinates: the grid's where the two share a CRS (the usual case:
    # the DEM reprojected to the output's), otherwise through lon/lat
    same = same_crs(grid.crs, dem.crs)
    dcol, drow = dem.index_of(*((x, y) if same else
                                transform_xy(lon, lat, "EPSG:4326", dem.crs)))
    from .. import ortho_kernels
    dc2 = np.stack([dcol, drow]).reshape(2, nr.size, nc.size)
    # heights within the tile lie between the extremes of the DEM pixels around it (bilinear
    # interpolation does not overshoot)
    finite = np.isfinite(dc2[0]) & np.isfinite(dc2[1])
    if not finite.any():
        nan = np.full((tile.rows, tile.cols), np.nan)
        return nan, nan.copy(), 0.0
    drows, dcols = dem.heights_m.shape
    c_lo = int(np.clip(np.floor(dc2[0][finite].min()) - 1, 0, dcols - 1))
    c_hi = int(np.clip(np.ceil(dc2[0][finite].max()) + 2, 1, dcols))
    r_lo = int(np.clip(np.floor(dc2[1][finite].min()) - 1, 0, drows - 1))
    r_hi = int(np.clip(np.ceil(dc2[1][finite].max()) + 2, 1, drows))
    window = dem.heights_m[r_lo:r_hi, c_lo:c_hi]
    if window.size == 0 or not np.isfinite(window).any():
        nan = np.full((tile.rows, tile.cols), np.nan)
        return nan, nan.copy(), 0.0
    hmin = float(np.nanmin(window)) + dem.geoid_offset_m
    hmax = float(np.nanmax(window)) + dem.geoid_offset_m
    levels = np.array([hmin - 1.0, 0.5 * (hmin + hmax), hmax + 1.0])
    la, lo = np.radians(lat), np.radians(lon)
    im = model.scene.image
    # products whose image coordinates switch between pieces (GRD conversion records, TOPS
    # bursts) interpolate azimuth time and slant range, smooth across the switches, and
    # convert every pixel with its own piece
    piecewise = im.ground_range is not None or im.bursts is not None
    nodes = np.empty((8, nr.size, nc.size))
    nodes[0:2] = dc2
    # the three levels in one call (the points are solved one by one: the same solutions)
    p = model.ground_to_image(geodetic_to_ecef(np.tile(la, 3), np.tile(lo, 3),
                                               np.repeat(levels, la.size)))
    a, b = (p.time_s, p.range_m) if piecewise else (p.line, p.column)
    nodes[2:5] = np.where(p.valid, a, np.nan).reshape(3, nr.size, nc.size)
    nodes[5:8] = np.where(p.valid, b, np.nan).reshape(3, nr.size, nc.size)
    # the kernel's inside test applies to lines and columns, not to times and ranges
    lim_l, lim_c = (1e300, 1e300) if piecewise else (im.lines, im.columns)
    line, col = ortho_kernels.interpolated_lut(nr, nc, nodes, dem.heights_m,
                                               float(dem.geoid_offset_m), *map(float, levels),
                                               lim_l, lim_c, tile.rows, tile.cols)
    if piecewise:
        line, col, _ = model.image_coordinates(line, col)
        inside = im.contains(line, col)
        line = np.where(inside, line, np.nan)
        col = np.where(inside, col, np.nan)
    # check against the exact solution
    # random pixels inside the image (as rng.choice among the finite ones draws them)
    flat = line.ravel()
    counts = ortho_kernels.finite_counts(flat)
    n_in = int(counts[-1])
    pick = (ortho_kernels.finite_indices(flat, counts, rng.integers(0, n_in, checks)) if n_in
            else rng.integers(0, line.size, checks))
    pr = np.concatenate([[0, 0, tile.rows - 1, tile.rows - 1], pick // tile.cols])
    pc = np.concatenate([[0, tile.cols - 1, 0, tile.cols - 1], pick % tile.cols])
    xs, ys = pixel_centres(grid.transform, tile.row0 + pr, tile.col0 + pc)
    lon_s, lat_s = transform_xy(xs, ys, grid.crs, "EPSG:4326")
    h_s = dem.sample(xs, ys) if same else dem.sample_geodetic(lon_s, lat_s)
    ex = model.ground_to_image(geodetic_to_ecef(np.radians(lat_s), np.radians(lon_s),
                                                np.nan_to_num(h_s)))
    ex_in = ex.valid & np.isfinite(h_s) & im.contains(ex.line, ex.column)
    got = np.isfinite(line[pr, pc])
    both = ex_in & got
    err = 0.0
    if both.any():
        err = float(max(np.abs(line[pr, pc][both] - ex.line[both]).max(),
                        np.abs(col[pr, pc][both] - ex.column[both]).max()))
    # where only one of the two calls a pixel inside, the exact position must be at the
    # image border (the interpolated one then differs from it by no more than the tolerance)
    one = ex_in != got
    if one.any():
        el, ec = ex.line[one], ex.column[one]
        edge = ((np.abs(el + 0.5) < 0.05) | (np.abs(el - im.lines + 0.5) < 0.05)
                | (np.abs(ec + 0.5) < 0.05) | (np.abs(ec - im.columns + 0.5) < 0.05))
        if not np.all(edge & ex.valid[one]):
            err = np.inf
    return line, col, err


