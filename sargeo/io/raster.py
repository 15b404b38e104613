"""GeoTIFF access through rasterio; the one place where GDAL's corner-based transforms meet
sargeo's pixel-centre convention (SPEC section 1)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyproj

from ..errors import InputError
from ..geodesy import _transformer, _crs_key


@dataclass(frozen=True, eq=False)
class Dem:
    """A DEM in memory: ``heights_m`` (rows, cols) with NaN for nodata, the rasterio affine
    ``transform`` (corner based, as GDAL) and its ``crs``. Heights are ellipsoidal plus
    ``geoid_offset_m`` (0 for an ellipsoidal DEM)."""

    heights_m: np.ndarray
    transform: object
    crs: pyproj.CRS
    source: str = "dem"
    geoid_offset_m: float = 0.0

    def bounds_geodetic(self):
        """(lon_min, lat_min, lon_max, lat_max) of the DEM's outer pixel edges."""
        rows, cols = self.heights_m.shape
        t = self.transform
        xs = np.array([0, cols, 0, cols], float)
        ys = np.array([0, 0, rows, rows], float)
        x = t.a * xs + t.b * ys + t.c
        y = t.d * xs + t.e * ys + t.f
        lon, lat = _transformer(_crs_key(self.crs), _crs_key(pyproj.CRS.from_epsg(4326))
                                ).transform(x, y)
        return (float(np.min(lon)), float(np.min(lat)), float(np.max(lon)), float(np.max(lat)))

    def sample_geodetic(self, lon_deg, lat_deg) -> np.ndarray:
        """Bilinear ellipsoidal height at geodetic lon/lat (deg); NaN outside or on nodata."""
        lon = np.asarray(lon_deg, dtype=float)
        lat = np.asarray(lat_deg, dtype=float)
        x, y = _transformer(_crs_key(pyproj.CRS.from_epsg(4326)), _crs_key(self.crs)).transform(
            lon, lat)
        return self.sample(np.asarray(x), np.asarray(y))

    def index_of(self, x, y):
        """Pixel-centre based (column, row) indices of map coordinates of the DEM's CRS."""
        inv = ~self.transform
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        col = inv.a * x + inv.b * y + inv.c
        row = inv.d * x + inv.e * y + inv.f
        # corner-based (col, row) -> pixel-centre based indices
        return col - 0.5, row - 0.5

    def sample(self, x, y) -> np.ndarray:
        """Bilinear height at map coordinates of the DEM's CRS."""
        c, r = self.index_of(x, y)
        return self.sample_index(c, r)

    def sample_index(self, c, r) -> np.ndarray:
        """Bilinear height at pixel-centre based (column, row) indices; NaN outside."""
        from .. import kernels
        c = np.ascontiguousarray(np.asarray(c, dtype=float))
        r = np.ascontiguousarray(np.asarray(r, dtype=float))
        c, r = np.broadcast_arrays(c, r)
        h = kernels.bilinear_sample(self.heights_m, np.ascontiguousarray(c),
                                    np.ascontiguousarray(r))
        return h + self.geoid_offset_m


def file_identity(path) -> str:
    """What identifies a file in output tags: its absolute path, size and SHA-256."""
    import hashlib
    from pathlib import Path
    p = Path(path).resolve()
    h = hashlib.sha256()
    with open(p, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return f"{p} ({p.stat().st_size} bytes, sha256 {h.hexdigest()})"


def pixel_centres(transform, rows, cols):
    """Map coordinates of the centres of pixels (rows, cols) of a corner-based affine
    ``transform`` (GDAL convention): the one place where corner meets centre."""
    r = np.asarray(rows, dtype=float) + 0.5
    c = np.asarray(cols, dtype=float) + 0.5
    t = transform
    return t.a * c + t.b * r + t.c, t.d * c + t.e * r + t.f


def read_dem(path, geoid_offset_m: float = 0.0) -> Dem:
    """Read band 1 of a GeoTIFF DEM (any CRS rasterio and pyproj understand)."""
    import rasterio
    try:
        with rasterio.open(path) as ds:
            if ds.crs is None:
                raise InputError(path, "crs", "a georeferenced raster (no CRS found)")
            data = np.ascontiguousarray(ds.read(1).astype(float))
            if ds.nodata is not None:
                data[data == ds.nodata] = np.nan
            data[~np.isfinite(data)] = np.nan
            if not np.isfinite(data).any():
                raise InputError(path, "band 1", "heights (every pixel is nodata)",
                                 got=f"nodata {ds.nodata}")
            try:
                crs = pyproj.CRS.from_user_input(ds.crs.to_wkt())
            except pyproj.exceptions.CRSError:
                raise InputError(path, "crs", "a CRS pyproj understands",
                                 got=str(ds.crs)) from None
            return Dem(data, ds.transform, crs, str(path), geoid_offset_m)
    except rasterio.errors.RasterioIOError as exc:
        raise InputError(path, "(file)", "a readable GeoTIFF", got=str(exc).split("\n")[0]) from None


def write_geotiff(path, data, transform, crs, nodata=None, tags=None,
                  descriptions=None, compress="deflate") -> None:
    """Write (bands, rows, cols) or (rows, cols) atomically as a tiled GeoTIFF."""
    import rasterio
    from .atomic import atomic_path
    arr = np.asarray(data)
    if arr.ndim == 2:
        arr = arr[None]
    profile = dict(driver="GTiff", width=arr.shape[2], height=arr.shape[1], count=arr.shape[0],
                   dtype=arr.dtype, nodata=nodata, tiled=True,
                   blockxsize=256, blockysize=256, compress=compress)
    if crs is not None:  # radar-geometry images have no map georeferencing
        profile.update(crs=crs, transform=transform)
    if arr.shape[1] < 256 or arr.shape[2] < 256:
        profile.update(tiled=False)
        profile.pop("blockxsize")
        profile.pop("blockysize")
    import warnings
    with atomic_path(path, suffix=".tif") as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
        with rasterio.open(tmp, "w", **profile) as ds:
            ds.write(arr)
            if tags:
                ds.update_tags(**tags)
            for i, d in enumerate(descriptions or [], start=1):
                ds.set_band_description(i, d)
