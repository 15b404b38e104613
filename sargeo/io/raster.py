"""GeoTIFF access through rasterio; the one place where GDAL's corner-based transforms meet
sargeo's pixel-centre convention (SPEC section 1)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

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
        lon, lat = _transformer(_crs_key(self.crs), _crs_key("EPSG:4326")
                                ).transform(x, y)
        return (float(np.min(lon)), float(np.min(lat)), float(np.max(lon)), float(np.max(lat)))

    def sample_geodetic(self, lon_deg, lat_deg) -> np.ndarray:
        """Bilinear ellipsoidal height at geodetic lon/lat (deg); NaN outside or on nodata."""
        lon = np.asarray(lon_deg, dtype=float)
        lat = np.asarray(lat_deg, dtype=float)
        x, y = _transformer(_crs_key("EPSG:4326"), _crs_key(self.crs)).transform(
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
        from .. import raster_kernels
        c = np.ascontiguousarray(np.asarray(c, dtype=float))
        r = np.ascontiguousarray(np.asarray(r, dtype=float))
        c, r = np.broadcast_arrays(c, r)
        h = raster_kernels.bilinear_sample(self.heights_m, np.ascontiguousarray(c),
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


@dataclass(frozen=True)
class DemSpec:
    """How to read a DEM, as a small value (for workers and for --resume): the files, the
    geoid grid file (None for ellipsoidal heights), the constant offset and the geodetic
    window."""

    paths: tuple
    geoid: Optional[str] = None
    geoid_offset_m: float = 0.0
    bounds: Optional[tuple] = None
    #: "auto": heights in the vertical datum the DEM's CRS declares (ellipsoidal without
    #: one); "ellipsoidal": as they are, whatever the CRS says (see :func:`read_dem`)
    vertical: str = "auto"

    def read(self) -> "Dem":
        return read_dem(self.paths, self.geoid_offset_m, self.geoid, self.bounds,
                        self.vertical)

    def identity(self) -> str:
        """Absolute paths, sizes and modification times of the files, and the settings."""
        import os
        from pathlib import Path
        parts = []
        for p in self.paths + ((self.geoid,) if self.geoid else ()):
            st = os.stat(p)
            parts.append(f"{Path(p).resolve()}|{st.st_size}|{st.st_mtime_ns}")
        return "|".join(parts) + f"|{self.geoid_offset_m}|{self.bounds}|{self.vertical}"

    def heights_tag(self) -> str:
        """What the heights are, for output tags."""
        declared = (dem_vertical(self.paths)[1] if self.geoid is None and
                    self.vertical == "auto" else None)
        text = ("ellipsoidal (WGS84)" if self.geoid is None else
                f"orthometric + geoid {self.geoid} = ellipsoidal (WGS84)")
        if declared is not None:
            text = f"declared by the DEM's CRS: {declared.describe()}"
        if self.geoid_offset_m:
            text = f"DEM + {self.geoid_offset_m} m geoid offset" + (
                "" if self.geoid is None else f" + geoid {self.geoid}") + ", ellipsoidal"
        return text


def dem_paths(dem) -> tuple:
    """The DEM argument as a tuple of file names (one file, a VRT, or several tiles)."""
    if isinstance(dem, (str, bytes)) or hasattr(dem, "__fspath__"):
        return (str(dem),)
    return tuple(str(p) for p in dem)


def dem_vertical(path):
    """What a DEM's files say about its heights: ``("declared", VerticalDatum)`` for a CRS
    with a vertical datum (EPSG:9707, UTM + EGM2008 height, ...; InputError for one that
    cannot be transformed), ``("ellipsoidal", None)`` for a geographic 3D CRS or a file
    tagged ``VERTICAL=ellipsoidal ...`` (sargeo's own DEMs), ``("undeclared", None)``
    for a 2D CRS (heights of unknown datum), ``("unreadable", None)`` for a file without a
    CRS or that cannot be opened (:func:`read_dem` says why)."""
    import warnings

    import rasterio
    from ..geoid import vertical_datum
    p = dem_paths(path)[0]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
            with rasterio.open(p) as ds:
                wkt = ds.crs.to_wkt() if ds.crs is not None else None
                tag = ds.tags().get("VERTICAL", "")
    except rasterio.errors.RasterioIOError:
        return "unreadable", None      # read_dem names the file and the problem
    if wkt is None:
        return "unreadable", None
    try:
        crs = pyproj.CRS.from_user_input(wkt)
    except pyproj.exceptions.CRSError:
        return "unreadable", None
    vd = vertical_datum(crs, p)
    if vd is not None:
        return "declared", vd
    if tag.lower().startswith("ellipsoidal") or (crs.is_geographic and
                                                 len(crs.axis_info) == 3):
        return "ellipsoidal", None
    return "undeclared", None


def read_dem(path, geoid_offset_m: float = 0.0, geoid=None, bounds=None,
             vertical: str = "auto") -> Dem:
    """Band 1 of a DEM (any raster GDAL reads and a CRS pyproj understands): one file, a VRT,
    or several files (tiles, mosaicked on the first file's grid).

    ``bounds`` (lon_min, lat_min, lon_max, lat_max) reads only the window that covers them;
    ``geoid`` (a grid file, see :func:`sargeo.geoid.resolve`) takes the heights as orthometric
    and makes them ellipsoidal per pixel; without it, a CRS that declares a vertical datum
    (EPSG:9707: EGM96 height) has its heights made ellipsoidal with that datum
    (:func:`sargeo.geoid.vertical_datum`) unless ``vertical="ellipsoidal"``;
    ``geoid_offset_m`` is added to every height."""
    import warnings

    import rasterio
    paths = dem_paths(path)
    if not paths:
        raise InputError("--dem", "value", "at least one DEM file")
    label = paths[0] if len(paths) == 1 else f"{paths[0]} (+{len(paths) - 1} more)"
    datasets = []
    try:
        for p in paths:
            try:
                with warnings.catch_warnings():     # _dem_crs names a missing CRS
                    warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
                    datasets.append(rasterio.open(p))
            except rasterio.errors.RasterioIOError as exc:
                raise InputError(p, "(file)", "a readable raster (GeoTIFF, VRT)",
                                 got=str(exc).split("\n")[0]) from None
            _refuse_non_dem(datasets[-1], p)
        crs = _dem_crs(datasets)
        from ..geoid import horizontal_part, vertical_datum
        declared = vertical_datum(crs, label) if vertical == "auto" and geoid is None else None
        crs = horizontal_part(crs)
        data, transform, nodata = _dem_window(datasets, crs, bounds, label)
    finally:
        for ds in datasets:
            ds.close()
    data = np.ascontiguousarray(data.astype(float))
    if nodata is not None:
        data[data == nodata] = np.nan
    data[~np.isfinite(data)] = np.nan
    if not np.isfinite(data).any():
        raise InputError(label, "band 1", "heights (every pixel is nodata"
                         + (" in the window the scenes need)" if bounds is not None else ")"),
                         got=f"nodata {nodata}")
    if geoid is not None:
        from ..geoid import undulation_on_raster
        n = undulation_on_raster(transform, crs, data.shape[0], data.shape[1], geoid)
        miss = int(np.sum(np.isfinite(data) & ~np.isfinite(n)))
        if miss:
            import logging
            logging.getLogger(__name__).warning(
                "%s: %d DEM pixels lie outside the geoid grid %s: nodata", label, miss, geoid)
        data = data + n
    elif declared is not None:
        from ..geoid import undulation_on_raster
        n = undulation_on_raster(transform, crs, data.shape[0], data.shape[1], declared)
        data = data * declared.unit_m + n
    return Dem(data, transform, crs, label, geoid_offset_m)


def _refuse_non_dem(ds, path):
    """InputError for a raster that is no DEM: a sargeo ortho or mosaic (its tags say so: a
    folder given as --dem that also held an ortho used its amplitudes as heights) or a
    complex image."""
    tags = ds.tags()
    if "SARGEO_SCENE" in tags or "SARGEO_SOURCES" in tags:
        what = (f"an ortho of scene {tags['SARGEO_SCENE']}" if "SARGEO_SCENE" in tags
                else "a sargeo mosaic")
        raise InputError(path, "SARGEO_SCENE tag", "a DEM (heights), not a sargeo output; "
                         "keep orthos out of a --dem folder", got=what)
    if str(ds.dtypes[0]).startswith("complex"):
        raise InputError(path, "band 1", "a DEM of real heights", got=ds.dtypes[0])
    if ds.count > 1:      # an image or an RGB rendering rather than a DEM: said, not refused
        import logging
        logging.getLogger(__name__).warning("%s has %d bands: band 1 is read as the heights",
                                            path, ds.count)


def _dem_crs(datasets) -> pyproj.CRS:
    crs = None
    for ds in datasets:
        if ds.crs is None:
            raise InputError(ds.name, "crs", "a georeferenced raster (no CRS found)")
        try:
            c = pyproj.CRS.from_user_input(ds.crs.to_wkt())
        except pyproj.exceptions.CRSError:
            raise InputError(ds.name, "crs", "a CRS pyproj understands",
                             got=str(ds.crs)) from None
        if crs is None:
            crs = c
        elif not c.equals(crs, ignore_axis_order=True):
            raise InputError(ds.name, "crs", f"the CRS of {datasets[0].name} (DEM tiles must "
                             "share one CRS)", got=c.name)
    return crs


def _dem_window(datasets, crs, bounds, label):
    """(heights, transform, nodata) of the DEM files over ``bounds`` (geodetic), or whole."""
    import rasterio.merge
    import rasterio.windows
    box = None
    if bounds is not None:
        from rasterio.warp import transform_bounds
        box = transform_bounds("EPSG:4326", crs.to_wkt(), *bounds, densify_pts=21)
    nodata = datasets[0].nodata
    if len(datasets) == 1:
        ds = datasets[0]
        if box is None:
            return ds.read(1), ds.transform, nodata
        w = rasterio.windows.from_bounds(*box, transform=ds.transform)
        c0 = int(np.floor(w.col_off)) - 2
        r0 = int(np.floor(w.row_off)) - 2
        c1 = int(np.ceil(w.col_off + w.width)) + 2
        r1 = int(np.ceil(w.row_off + w.height)) + 2
        c0, r0 = max(c0, 0), max(r0, 0)
        c1, r1 = min(c1, ds.width), min(r1, ds.height)
        if c1 <= c0 or r1 <= r0:
            return _outside(label, ds, bounds)
        w = rasterio.windows.Window(c0, r0, c1 - c0, r1 - r0)
        return ds.read(1, window=w), ds.window_transform(w), nodata
    res = datasets[0].res
    if box is not None:
        box = (box[0] - 2 * res[0], box[1] - 2 * res[1], box[2] + 2 * res[0], box[3] + 2 * res[1])
        lo = [max(box[0], min(d.bounds.left for d in datasets)),
              max(box[1], min(d.bounds.bottom for d in datasets))]
        hi = [min(box[2], max(d.bounds.right for d in datasets)),
              min(box[3], max(d.bounds.top for d in datasets))]
        if not (hi[0] > lo[0] and hi[1] > lo[1]):
            return _outside(label, datasets[0], bounds)
        # on the first file's pixel lattice, so that no pixel is resampled
        t = datasets[0].transform
        fl, ce = np.floor, np.ceil
        box = (t.c + fl((lo[0] - t.c) / res[0]) * res[0], t.f - ce((t.f - lo[1]) / res[1]) * res[1],
               t.c + ce((hi[0] - t.c) / res[0]) * res[0], t.f - fl((t.f - hi[1]) / res[1]) * res[1])
    fill = nodata if nodata is not None else np.nan
    data, transform = rasterio.merge.merge(datasets, bounds=box, res=res, nodata=fill,
                                           indexes=[1], dtype="float64")
    return data[0], transform, fill


def _outside(label, ds, bounds):
    raise InputError(label, "extent", "a DEM that covers the scenes (lon %.4f..%.4f, lat "
                     "%.4f..%.4f)" % (bounds[0], bounds[2], bounds[1], bounds[3]),
                     got="bounds %s in %s" % (tuple(round(v, 4) for v in ds.bounds),
                                              ds.crs.to_string() if ds.crs else "?"))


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
