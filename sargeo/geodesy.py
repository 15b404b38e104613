"""Datum and frame helpers: CRS <-> ECEF through pyproj, WGS84 geodetic coordinates, ENU bases.

Object space is ECEF WGS84 (EPSG:4978, metres); geodetic input/output defaults to EPSG:4979
(longitude, latitude in degrees, ellipsoidal height in metres), SPEC section 1.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pyproj

from . import kernels
from .errors import InputError

ECEF = "EPSG:4978"
GEODETIC = "EPSG:4979"


def parse_crs(text, source: str = "--crs") -> pyproj.CRS:
    """A :class:`pyproj.CRS` from user text; InputError naming ``source`` if pyproj rejects it."""
    try:
        return pyproj.CRS.from_user_input(text)
    except pyproj.exceptions.CRSError:
        raise InputError(source, "crs", "a CRS that pyproj understands (e.g. EPSG:4979)",
                         got=str(text)) from None


@lru_cache(maxsize=64)
def _transformer(src: str, dst: str) -> pyproj.Transformer:
    return pyproj.Transformer.from_crs(pyproj.CRS.from_user_input(src),
                                       pyproj.CRS.from_user_input(dst), always_xy=True)


def _crs_key(crs) -> str:
    if not isinstance(crs, pyproj.CRS):
        return _text_key(str(crs))
    hit = _WKT.get(id(crs))
    if hit is None or hit[0] is not crs:
        if len(_WKT) > 256:
            _WKT.clear()
        hit = _WKT[id(crs)] = (crs, crs.to_wkt())      # the CRS kept: its id stays its own
    return hit[1]


_WKT: dict = {}


def same_crs(a, b) -> bool:
    """Whether two CRSs are the same (PROJ's equivalence, axis order aside: sargeo's
    coordinates are always x/east first), however spelled: a DEM read from its file carries
    GDAL's WKT, a grid's CRS pyproj's."""
    return a is b or _same_crs(_crs_key(a), _crs_key(b))


@lru_cache(maxsize=64)
def _same_crs(a: str, b: str) -> bool:
    return pyproj.CRS.from_user_input(a).equals(pyproj.CRS.from_user_input(b),
                                                ignore_axis_order=True)


@lru_cache(maxsize=64)
def _text_key(text: str) -> str:
    return parse_crs(text).to_wkt()


@lru_cache(maxsize=64)
def _vertical(key: str, source: str):
    """(vertical datum, horizontal CRS key) of a CRS with orthometric heights, else None."""
    from .geoid import horizontal_part, vertical_datum
    crs = pyproj.CRS.from_wkt(key)
    vd = vertical_datum(crs, source)
    if vd is None:
        return None
    return vd, horizontal_part(crs).to_wkt()


def to_ecef(x, y, z, crs=GEODETIC, source: str = "--crs") -> np.ndarray:
    """(N, 3) ECEF metres of points given in ``crs`` (x, y, z as that CRS orders them with
    ``always_xy``: longitude/easting first). A 2D CRS needs z as ellipsoidal height; the
    heights of a CRS with a vertical datum (EPSG:4326+5773, EPSG:9707) are made ellipsoidal
    with that datum's geoid (:func:`sargeo.geoid.vertical_datum`; InputError naming
    ``source`` for one that cannot be transformed)."""
    crs = parse_crs(crs) if not isinstance(crs, pyproj.CRS) else crs
    x, y, z = (np.asarray(v, dtype=float) for v in (x, y, z))
    vert = _vertical(_crs_key(crs), source) if crs.is_compound or crs.is_vertical else None
    if vert is not None:
        vd, horizontal = vert
        lon, lat = _transformer(horizontal, _crs_key(parse_crs("EPSG:4326"))).transform(x, y)
        h = vd.to_ellipsoidal(lon, lat, z)
        X, Y, Z = _transformer(_crs_key(parse_crs(GEODETIC)), _crs_key(parse_crs(ECEF))
                               ).transform(lon, lat, h)
        return np.stack([X, Y, Z], axis=-1)
    if len(crs.axis_info) < 3 and not crs.is_compound:
        # a 2D CRS: reach geodetic lon/lat first, then take z as ellipsoidal height
        lon, lat = _transformer(_crs_key(crs), _crs_key(parse_crs("EPSG:4326"))).transform(x, y)
        x, y = lon, lat
        crs = parse_crs(GEODETIC)
    X, Y, Z = _transformer(_crs_key(crs), _crs_key(parse_crs(ECEF))).transform(x, y, z)
    return np.stack([X, Y, Z], axis=-1)


def from_ecef(xyz, crs=GEODETIC, source: str = "--crs"):
    """Coordinates (x, y, z) in ``crs`` of (N, 3) ECEF points; z is ellipsoidal height for a 2D
    CRS, and a height in the vertical datum of a CRS that has one (see :func:`to_ecef`)."""
    crs = parse_crs(crs) if not isinstance(crs, pyproj.CRS) else crs
    xyz = np.asarray(xyz, dtype=float)
    vert = _vertical(_crs_key(crs), source) if crs.is_compound or crs.is_vertical else None
    if vert is not None:
        vd, horizontal = vert
        lon, lat, h = _transformer(_crs_key(parse_crs(ECEF)), _crs_key(parse_crs(GEODETIC))
                                   ).transform(xyz[..., 0], xyz[..., 1], xyz[..., 2])
        z = vd.from_ellipsoidal(lon, lat, h)
        x, y = _transformer(_crs_key(parse_crs("EPSG:4326")), horizontal).transform(lon, lat)
        return np.asarray(x), np.asarray(y), np.asarray(z)
    if len(crs.axis_info) < 3 and not crs.is_compound:
        lon, lat, h = _transformer(_crs_key(parse_crs(ECEF)), _crs_key(parse_crs(GEODETIC))
                                   ).transform(xyz[..., 0], xyz[..., 1], xyz[..., 2])
        x, y = _transformer(_crs_key(parse_crs("EPSG:4326")), _crs_key(crs)).transform(lon, lat)
        return np.asarray(x), np.asarray(y), np.asarray(h)
    x, y, z = _transformer(_crs_key(parse_crs(ECEF)), _crs_key(crs)).transform(
        xyz[..., 0], xyz[..., 1], xyz[..., 2])
    return np.asarray(x), np.asarray(y), np.asarray(z)


def geodetic(xyz) -> np.ndarray:
    """(N, 3) WGS84 latitude (rad), longitude (rad), ellipsoidal height (m) of ECEF points; the
    compiled kernel that the sensor models use for the ellipsoid normal."""
    xyz = np.ascontiguousarray(np.atleast_2d(np.asarray(xyz, dtype=float)))
    return kernels.geodetic_many(xyz)


def geodetic_to_ecef(lat_rad, lon_rad, h_m) -> np.ndarray:
    """(N, 3) ECEF of WGS84 geodetic coordinates (closed form)."""
    a, e2 = kernels.WGS84_A, kernels.WGS84_E2
    sl, cl = np.sin(lat_rad), np.cos(lat_rad)
    n = a / np.sqrt(1.0 - e2 * sl * sl)
    return np.stack([(n + h_m) * cl * np.cos(lon_rad), (n + h_m) * cl * np.sin(lon_rad),
                     (n * (1.0 - e2) + h_m) * sl], axis=-1)


def enu_basis(lat_rad, lon_rad) -> np.ndarray:
    """(..., 3, 3) rows east, north, up (ECEF unit vectors) at geodetic lat/lon."""
    sl, cl = np.sin(lat_rad), np.cos(lat_rad)
    so, co = np.sin(lon_rad), np.cos(lon_rad)
    e = np.stack([-so, co, np.zeros_like(so)], axis=-1)
    n = np.stack([-sl * co, -sl * so, cl], axis=-1)
    u = np.stack([cl * co, cl * so, sl], axis=-1)
    return np.stack([e, n, u], axis=-2)


def utm_crs(lon_deg: float, lat_deg: float) -> pyproj.CRS:
    """The WGS84 UTM zone CRS of a geodetic position."""
    zone = int((lon_deg + 180.0) // 6.0) % 60 + 1
    return pyproj.CRS.from_epsg((32600 if lat_deg >= 0 else 32700) + zone)


def transform_xy(x, y, src, dst):
    """2D coordinate transformation between CRSs (always x/east/longitude first)."""
    xx, yy = _transformer(_crs_key(src), _crs_key(dst)).transform(np.asarray(x, float),
                                                                  np.asarray(y, float))
    return np.asarray(xx), np.asarray(yy)


def ellipsoid_up(lat, lon):
    """(..., 3) unit ellipsoid normals (geodetic up) at geodetic latitudes and longitudes
    (radians)."""
    return np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=-1)
