"""Geoid undulations: orthometric DEM heights -> ellipsoidal heights, through PROJ.

``h = H + N``: the ellipsoidal height h is the orthometric height H plus the geoid undulation N,
interpolated bilinearly from a geoid grid by PROJ's ``vgridshift`` (any grid PROJ reads: GTX,
PROJ's GeoTIFF grids such as ``us_nga_egm96_15.tif`` or an EGM2008 grid). ``egm96`` is PROJ's
own EGM96 grid when PROJ has it, else the copy inside sargeo (``sargeo/data``, see its README).
"""

from __future__ import annotations

import functools
import logging
import os
from pathlib import Path

import numpy as np

from .errors import InputError

log = logging.getLogger(__name__)

#: the names PROJ's data and older installations give NGA's EGM96 15' grid
EGM96_NAMES = ("us_nga_egm96_15.tif", "egm96_15.gtx")
BUNDLED_EGM96 = Path(__file__).resolve().parent / "data" / "egm96_15.tif"


def _proj_dirs() -> list:
    dirs = []
    try:
        import pyproj.datadir
        dirs += pyproj.datadir.get_data_dir().split(os.pathsep)
        dirs.append(pyproj.datadir.get_user_data_dir())
    except Exception:    # noqa: BLE001 - a PROJ without a data directory has no grid
        pass
    for var in ("PROJ_DATA", "PROJ_LIB"):
        dirs += [d for d in os.environ.get(var, "").split(os.pathsep) if d]
    dirs.append("/usr/share/proj")
    return dirs


def resolve(geoid: str, source: str = "--geoid") -> str:
    """The grid file of ``geoid``: ``egm96`` (PROJ's grid when present, else sargeo's copy)
    or the path of a geoid grid file PROJ can read."""
    if str(geoid).lower() == "egm96":
        for d in _proj_dirs():
            for name in EGM96_NAMES:
                p = Path(d) / name
                if p.is_file():
                    return str(p)
        return str(BUNDLED_EGM96)
    p = Path(geoid)
    if not p.is_file():
        raise InputError(source, "value", "egm96 or an existing geoid grid file (GTX or "
                         "GeoTIFF, as PROJ reads them)", got=geoid)
    _transformer(str(p.resolve()), source)     # refuse an unreadable grid now
    return str(p.resolve())


@functools.lru_cache(maxsize=8)
def _transformer(grid: str, source: str = "--geoid"):
    import pyproj
    pipeline = ("+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
                f"+step +proj=vgridshift +grids={grid} +multiplier=1 "
                "+step +proj=unitconvert +xy_in=rad +xy_out=deg")
    try:
        t = pyproj.Transformer.from_pipeline(pipeline)
        t.transform(0.0, 0.0, 0.0, errcheck=False)
    except pyproj.exceptions.ProjError as exc:
        raise InputError(grid if source == "--geoid" else source, "(file)",
                         "a geoid grid PROJ can read (GTX or PROJ GeoTIFF grid)",
                         got=str(exc).split("\n")[0]) from None
    return t


def undulation(lon_deg, lat_deg, grid: str) -> np.ndarray:
    """Geoid undulation N (m) at geodetic longitudes and latitudes (deg); NaN outside the
    grid."""
    lon = np.asarray(lon_deg, dtype=float)
    lat = np.asarray(lat_deg, dtype=float)
    z = np.zeros(np.broadcast(lon, lat).shape)
    lon, lat = np.broadcast_arrays(lon, lat)
    _, _, n = _transformer(grid).transform(lon.ravel(), lat.ravel(), z.ravel(), errcheck=False)
    n = np.asarray(n, dtype=float).reshape(z.shape)
    n[~np.isfinite(n) | (np.abs(n) > 1e3)] = np.nan
    return n


def undulation_on_raster(transform, crs, rows: int, cols: int, grid: str,
                         max_points: int = 1_000_000) -> np.ndarray:
    """N (m) at every pixel centre of a raster (rasterio ``transform`` in ``crs``). Large
    rasters are sampled on a sub-grid of at most ``max_points`` nodes (spacing far below the
    geoid grid's) and interpolated bilinearly between them."""
    from scipy.interpolate import RectBivariateSpline

    from .geodesy import transform_xy
    step = max(1, int(np.ceil(np.sqrt(rows * cols / max_points))))
    r = np.unique(np.r_[np.arange(0, rows, step), rows - 1])
    c = np.unique(np.r_[np.arange(0, cols, step), cols - 1])
    cc, rr = np.meshgrid(c + 0.5, r + 0.5)
    x = transform.a * cc + transform.b * rr + transform.c
    y = transform.d * cc + transform.e * rr + transform.f
    lon, lat = transform_xy(x.ravel(), y.ravel(), crs, "EPSG:4326")
    n = undulation(lon, lat, grid).reshape(rr.shape)
    if step == 1:
        return n
    if not np.isfinite(n).all():       # keep NaN where the geoid grid ends
        n = np.where(np.isfinite(n), n, np.nan)
    nodes = RectBivariateSpline(r, c, np.nan_to_num(n), kx=1, ky=1)
    out = nodes(np.arange(rows), np.arange(cols))
    if not np.isfinite(n).all():
        miss = RectBivariateSpline(r, c, (~np.isfinite(n)).astype(float), kx=1, ky=1)
        out[miss(np.arange(rows), np.arange(cols)) > 0] = np.nan
    return out
