"""Output map grids and their tiles: a scene's footprint on the DEM, the DEM window scenes can
image, UTM grids snapped to the resolution, and how much of a grid a scene covers."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterator, Optional

import numpy as np
import pyproj

from ..errors import InputError
from ..geodesy import from_ecef, geodetic_to_ecef, transform_xy, utm_crs
from ..io.raster import Dem, pixel_centres
from ..projection import image_to_ground
from ..sensors import SensorModel


@dataclass(frozen=True)
class OutputGrid:
    """A north-up map grid: ``crs``, corner-based affine ``transform``, ``width``/``height``."""

    crs: pyproj.CRS
    transform: object
    width: int
    height: int

    @property
    def resolution(self) -> float:
        return float(self.transform.a)

    def tiles(self, size: int = 512) -> Iterator["Tile"]:
        for r0 in range(0, self.height, size):
            for c0 in range(0, self.width, size):
                yield Tile(r0, c0, min(size, self.height - r0), min(size, self.width - c0))


@dataclass(frozen=True)
class Tile:
    """A block of output pixels: first row/column and its size; computable on its own."""

    row0: int
    col0: int
    rows: int
    cols: int


def footprint(model: SensorModel, dem: Optional[Dem], samples: int = 40):
    """Geodetic (lon, lat) of the image border on the DEM (or at 0 m without one)."""
    im = model.scene.image
    t = np.linspace(0, 1, samples)
    lines = np.concatenate([t * (im.lines - 1), np.full(samples, im.lines - 1.0),
                            (1 - t) * (im.lines - 1), np.zeros(samples)])
    cols = np.concatenate([np.zeros(samples), t * (im.columns - 1),
                           np.full(samples, im.columns - 1.0), (1 - t) * (im.columns - 1)])
    g = None
    if dem is not None:
        g = image_to_ground(model, lines, cols, dem=dem)
    mean_h = float(np.nanmean(dem.heights_m)) if dem is not None else 0.0
    flat = image_to_ground(model, lines, cols, height=mean_h)
    ecef = flat.ecef if g is None else np.where(g.converged[:, None], g.ecef, flat.ecef)
    ok = np.isfinite(ecef[:, 0])
    lon, lat, _ = from_ecef(ecef[ok])
    return lon, lat


def dem_window(models, low_m: float = -500.0, high_m: float = 9000.0,
               margin_deg: float = 0.005, samples: int = 24) -> tuple:
    """Geodetic (lon_min, lat_min, lon_max, lat_max) of the ground the scenes can image between
    ``low_m`` and ``high_m`` ellipsoidal height (the top kept below the sensor): the window of a
    DEM that an ortho, a match or a projection of these scenes reads."""
    lons, lats = [], []
    for m in models:
        im = m.scene.image
        t = np.linspace(0, 1, samples)
        lines = np.concatenate([t * (im.lines - 1), np.full(samples, im.lines - 1.0),
                                (1 - t) * (im.lines - 1), np.zeros(samples), [0.5 * im.lines]])
        cols = np.concatenate([np.zeros(samples), t * (im.columns - 1),
                               np.full(samples, im.columns - 1.0), (1 - t) * (im.columns - 1),
                               [0.5 * im.columns]])
        _, _, h_sensor = from_ecef(m.scene.trajectory.positions_m)
        top = min(high_m, 0.8 * float(np.min(h_sensor)))
        for h in (low_m, 0.0, top):
            g = image_to_ground(m, lines, cols, height=h)
            if g.converged.any():
                lon, lat, _ = from_ecef(g.ecef[g.converged])
                lons.append(lon)
                lats.append(lat)
    if not lons:
        raise InputError(", ".join(m.scene.id for m in models), "footprint",
                         "image corners that reach the ground")
    lon = np.concatenate(lons)
    lat = np.concatenate(lats)
    return (float(lon.min()) - margin_deg, float(lat.min()) - margin_deg,
            float(lon.max()) + margin_deg, float(lat.max()) + margin_deg)


def snap_grid(crs, resolution: float, bounds) -> OutputGrid:
    """A north-up grid in ``crs`` whose pixel edges lie on multiples of ``resolution`` and
    which covers ``bounds`` (xmin, ymin, xmax, ymax). Bounds already on the lattice (within
    1e-9 pixel) are kept as they are, so a grid's own bounds give that grid back."""
    from rasterio.transform import from_origin
    if not (isinstance(resolution, (int, float)) and math.isfinite(resolution)
            and resolution > 0):
        raise InputError("--resolution", "value", "a positive number of metres", got=resolution)
    xmin, ymin, xmax, ymax = (float(v) for v in bounds)
    if not all(math.isfinite(v) for v in (xmin, ymin, xmax, ymax)):
        raise InputError("--bounds", "value", "finite numbers", got=bounds)
    if not (xmax > xmin and ymax > ymin):
        raise InputError("--bounds", "value", "xmin < xmax and ymin < ymax", got=bounds)
    eps = 1e-9
    x0 = math.floor(xmin / resolution + eps) * resolution
    y1 = math.ceil(ymax / resolution - eps) * resolution
    width = max(1, int(math.ceil((xmax - x0) / resolution - eps)))
    height = max(1, int(math.ceil((y1 - ymin) / resolution - eps)))
    return OutputGrid(crs, from_origin(x0, y1, resolution, resolution), width, height)


def output_grid(model: SensorModel, dem: Optional[Dem], resolution: float, crs="auto",
                bounds=None) -> OutputGrid:
    """The output grid: ``crs`` ('auto' = UTM zone of the footprint), pixel edges on multiples
    of ``resolution``, ``bounds`` (xmin, ymin, xmax, ymax in the output CRS) or the footprint."""
    if not (isinstance(resolution, (int, float)) and math.isfinite(resolution)
            and resolution > 0):
        raise InputError("--resolution", "value", "a positive number of metres", got=resolution)
    lon, lat = footprint(model, dem)
    if lon.size == 0:
        raise InputError(model.scene.source or model.scene.id, "image",
                         "an image whose border reaches the ground")
    if isinstance(crs, str) and crs == "auto":
        out_crs = utm_crs(float(np.mean(lon)), float(np.mean(lat)))
    else:
        from ..geodesy import parse_crs
        out_crs = crs if isinstance(crs, pyproj.CRS) else parse_crs(crs)
    if bounds is None:
        x, y = transform_xy(lon, lat, "EPSG:4326", out_crs)
        bounds = (x.min(), y.min(), x.max(), y.max())
    return snap_grid(out_crs, resolution, bounds)


@dataclass(frozen=True)
class DemCoverage:
    """How much of an image reaches the DEM: ``fraction`` of a 33 x 33 grid of image pixels,
    and the (lon_min, lat_min, lon_max, lat_max) of the DEM and, when nothing reaches it, of
    the footprint (NaN otherwise)."""

    fraction: float
    footprint: tuple
    dem: tuple


def dem_coverage(model: SensorModel, dem: Dem, samples: int = 33) -> DemCoverage:
    im = model.scene.image
    ll, cc = np.meshgrid(np.linspace(0, im.lines - 1, samples),
                         np.linspace(0, im.columns - 1, samples), indexing="ij")
    g = image_to_ground(model, ll.ravel(), cc.ravel(), dem=dem)
    fraction = float(np.mean(g.converged))
    foot = (math.nan,) * 4
    if fraction == 0:   # the extents are for the message that nothing can be made
        lon, lat = footprint(model, dem)
        if lon.size:
            foot = (float(lon.min()), float(lat.min()), float(lon.max()), float(lat.max()))
    return DemCoverage(fraction, foot, dem.bounds_geodetic())


def project_grid_points(model: SensorModel, grid: OutputGrid, dem: Dem, rows, cols):
    """(image projection, DEM heights) of the centres of grid pixels (rows, cols) on the
    DEM; heights outside the DEM (NaN in the second) are taken as its mean."""
    x, y = pixel_centres(grid.transform, rows, cols)
    lon, lat = transform_xy(x, y, grid.crs, "EPSG:4326")
    h = dem.sample_geodetic(lon, lat)
    fill = np.where(np.isfinite(h), h, np.nanmean(dem.heights_m))
    return model.ground_to_image(geodetic_to_ecef(np.radians(lat), np.radians(lon), fill)), h


def coverage(model: SensorModel, grid: OutputGrid, dem: Dem, samples: int = 64):
    """(fraction of the grid inside the image footprint, fraction of that covered by the DEM),
    from a coarse sample of the grid (heights outside the DEM taken as its mean)."""
    rows = np.linspace(0, grid.height - 1, min(samples, grid.height))
    cols = np.linspace(0, grid.width - 1, min(samples, grid.width))
    rr, cc = np.meshgrid(np.round(rows), np.round(cols), indexing="ij")
    proj, h = project_grid_points(model, grid, dem, rr.ravel(), cc.ravel())
    im = model.scene.image
    inside = proj.valid & im.contains(proj.line, proj.column)
    frac = float(inside.mean())
    dem_cov = float(np.isfinite(h)[inside].mean()) if inside.any() else 0.0
    return frac, dem_cov


def ground_points(grid: OutputGrid, tile: Tile, dem: Dem, step: int = 16, normals=True,
                  out=None):
    """ECEF (rows, cols, 3) of the DEM surface under every pixel centre of ``tile``, the mean
    ellipsoid normal (3,) and the ellipsoid normals (rows, cols, 3; None unless
    ``normals``): the ellipsoid point and normal bilinear from nodes every ``step`` pixels
    (exact at the nodes, micrometres between them), plus the DEM height along the normal
    (P = P0 + h n for geodetic coordinates). Without normals the points go into ``out``
    (rows, cols, 3) if given."""
    from .. import raster_kernels
    rows, cols = tile.rows, tile.cols
    if min(rows, cols) < 2:
        step = 1
    nr, nc = raster_kernels.node_indices(rows, step), raster_kernels.node_indices(cols, step)
    rr, cc = np.meshgrid(tile.row0 + nr, tile.col0 + nc, indexing="ij")
    x, y = pixel_centres(grid.transform, rr.ravel(), cc.ravel())
    lon, lat = transform_xy(x, y, grid.crs, "EPSG:4326")
    la, lo = np.radians(lat), np.radians(lon)
    p0 = geodetic_to_ecef(la, lo, np.zeros_like(la))
    n = np.stack([np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)], -1)
    dx, dy = transform_xy(lon, lat, "EPSG:4326", dem.crs)
    dcol, drow = dem.index_of(dx, dy)
    vals = np.concatenate([p0.T, n.T, dcol[None], drow[None]]).reshape(8, nr.size, nc.size)
    if nr.size < 2 or nc.size < 2:
        h = dem.sample_index(vals[6], vals[7])
        ecef = np.moveaxis(vals[0:3] + h[None] * vals[3:6], 0, -1)
        return ecef, n.mean(0), np.moveaxis(vals[3:6], 0, -1) if normals else None
    if not normals:
        out = np.empty((rows, cols, 3)) if out is None else out
        raster_kernels.surface_points(nr, nc, vals, dem.heights_m, float(dem.geoid_offset_m),
                                      out)
        return out, n.mean(0), None
    out = raster_kernels.bilinear_nodes(nr, nc, vals, rows, cols)
    h = dem.sample_index(out[6], out[7])
    ecef = np.moveaxis(out[0:3] + h[None] * out[3:6], 0, -1)
    return ecef, n.mean(0), np.moveaxis(out[3:6], 0, -1)
