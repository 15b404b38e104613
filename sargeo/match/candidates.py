"""Where to look: candidates on a grid over the overlaps, or at known points, kept where at least
two views see them with room for a template."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from ..errors import InputError
from ..geodesy import enu_basis, geodetic, geodetic_to_ecef
from ..io.raster import Dem
from .options import View

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class Candidates:
    """Ground points to measure: ids, ECEF (N, 3), the (N, S) visibility in the views (the
    whole search area inside the image and on the DEM), and optional fixed reference
    measurements (scene index, line, column; scene -1 where none) with their own sigma
    (px; NaN where the measurement gives none)."""

    ids: tuple
    ecef: np.ndarray
    visible: np.ndarray
    ref_scene: np.ndarray
    ref_line: np.ndarray
    ref_column: np.ndarray
    ref_sigma_px: Optional[np.ndarray] = None

    def sigmas(self) -> np.ndarray:
        """The reference measurements' own sigmas (NaN where none)."""
        return (np.full(len(self.ids), np.nan) if self.ref_sigma_px is None
                else np.asarray(self.ref_sigma_px, float))


def _en_offsets(ecef: np.ndarray, east, north) -> np.ndarray:
    """ECEF points displaced horizontally by (east, north) metres in their local frames."""
    g = geodetic(ecef)
    enu = enu_basis(g[:, 0], g[:, 1])
    return ecef + east * enu[:, 0] + north * enu[:, 1]


def visibility(views: Sequence[View], ecef: np.ndarray, reach_m: float,
               min_incidence_deg: float = 15.0) -> np.ndarray:
    """(N, S): point N lies in view S with a ground disc of ``reach_m`` around it, seen at an
    incidence of at least ``min_incidence_deg`` (near nadir the ground-range pixel grows
    without bound and a metre of DEM error moves the ground point by cot(incidence) metres:
    no place for tie points)."""
    out = np.ones((ecef.shape[0], len(views)), dtype=bool)
    probes = [(0.0, 0.0), (reach_m, 0.0), (-reach_m, 0.0), (0.0, reach_m), (0.0, -reach_m)]
    sin_min = math.sin(math.radians(min_incidence_deg))
    for s, v in enumerate(views):
        im = v.model.scene.image
        for de, dn in probes:
            pr = v.model.ground_to_image(_en_offsets(ecef, de, dn))
            out[:, s] &= pr.valid & im.contains(pr.line, pr.column, margin=4.0)
        idx = np.flatnonzero(out[:, s])
        if idx.size:
            out[idx, s] = _incidence(v, ecef[idx])[0] >= sin_min
    return out


#: the most nodes the candidate grid (at the spacing) may have over the block's extent: a
#: million candidates take hours to match, and the overlap grid at a third of the spacing
#: (:func:`sargeo.match.match_scenes`), nine times as many nodes, is projected into every
#: view (some 100 bytes a node and view)
MAX_GRID_NODES = 1_000_000


def _block_extent(views: Sequence[View], dem: Dem):
    """(UTM CRS, x, y): the views' footprints on the DEM in the UTM zone of the block."""
    from ..geocode import footprint
    from ..geodesy import transform_xy, utm_crs
    lons, lats = [], []
    for v in views:
        lo, la = footprint(v.model, dem, samples=12)
        lons.append(lo)
        lats.append(la)
    lon, lat = np.concatenate(lons), np.concatenate(lats)
    crs = utm_crs(float(np.mean(lon)), float(np.mean(lat)))
    x, y = transform_xy(lon, lat, "EPSG:4326", crs)
    return crs, x, y


def _axis(v: np.ndarray, spacing_m: float):
    """(first, last) node index of a grid axis of ``spacing_m`` over the values ``v``."""
    return math.floor(v.min() / spacing_m), math.ceil(v.max() / spacing_m)


def grid_extent(views: Sequence[View], dem: Dem):
    """(east, north) extent (m) of the block's footprints in the UTM zone of the block: what
    a candidate grid covers (:func:`grid_nodes`)."""
    _, x, y = _block_extent(views, dem)
    return float(np.ptp(x)), float(np.ptp(y))


def grid_nodes(views: Sequence[View], dem: Dem, spacing_m: float) -> int:
    """The number of nodes of :func:`grid_candidates` at ``spacing_m``, counted without
    building the grid (to refuse a spacing that would not fit in memory)."""
    _, x, y = _block_extent(views, dem)
    (x0, x1), (y0, y1) = _axis(x, spacing_m), _axis(y, spacing_m)
    return (x1 - x0 + 1) * (y1 - y0 + 1)


def grid_candidates(views: Sequence[View], dem: Dem, spacing_m: float, reach_m: float,
                    prefix: str = "M", min_incidence_deg: float = 15.0) -> Candidates:
    """A regular grid (``spacing_m``, in the UTM zone of the block) over the views' footprints,
    on the DEM, kept where at least two views see it. A grid of more than
    ten times :data:`MAX_GRID_NODES` nodes (that of the overlap grid, at a third of the
    spacing, included) is a ValueError: check the spacing with :func:`grid_nodes` first."""
    from ..geodesy import transform_xy
    crs, x, y = _block_extent(views, dem)
    (x0, x1), (y0, y1) = _axis(x, spacing_m), _axis(y, spacing_m)
    if (x1 - x0 + 1) * (y1 - y0 + 1) > 10 * MAX_GRID_NODES:
        raise ValueError(f"a grid of {spacing_m:g} m over the block has "
                         f"{(x1 - x0 + 1) * (y1 - y0 + 1):.3g} nodes, more than "
                         f"{10 * MAX_GRID_NODES:,}")
    xs = np.arange(x0, x1 + 1) * spacing_m
    ys = np.arange(y0, y1 + 1) * spacing_m
    gx, gy = [a.ravel() for a in np.meshgrid(xs, ys[::-1])]
    glon, glat = transform_xy(gx, gy, crs, "EPSG:4326")
    h = dem.sample_geodetic(glon, glat)
    ok = np.isfinite(h)
    ecef = geodetic_to_ecef(np.radians(glat[ok]), np.radians(glon[ok]), h[ok])
    vis = visibility(views, ecef, reach_m, min_incidence_deg)
    keep = vis.sum(axis=1) >= 2
    n = int(keep.sum())
    ids = tuple(f"{prefix}{k + 1:05d}" for k in range(n))
    none = np.full(n, -1)
    return Candidates(ids, ecef[keep], vis[keep], none, np.full(n, np.nan), np.full(n, np.nan))


def known_candidates(views: Sequence[View], dem: Dem, ids, ecef, reach_m: float,
                     ref=None, min_incidence_deg: float = 15.0) -> Candidates:
    """Known points (GCP or check points) as candidates. ``ref`` maps a point id to a measured
    (scene id, line, column[, sigma_px]): that measurement is kept, with its own sigma, and
    transferred to the other views (measurement support for control); without one the
    reference position is predicted."""
    ecef = np.asarray(ecef, float).reshape(-1, 3)
    n = len(ids)
    rs, rl, rc = np.full(n, -1), np.full(n, np.nan), np.full(n, np.nan)
    rsig = np.full(n, np.nan)
    index = {v.id: k for k, v in enumerate(views)}
    from ..projection import image_to_ground
    pts = ecef.copy()
    for k, pid in enumerate(ids):
        if ref and pid in ref and ref[pid][0] in index:
            s = index[ref[pid][0]]
            g = image_to_ground(views[s].model, [ref[pid][1]], [ref[pid][2]], dem=dem)
            if g.converged[0]:
                rs[k], rl[k], rc[k] = s, ref[pid][1], ref[pid][2]
                rsig[k] = ref[pid][3] if len(ref[pid]) > 3 else np.nan
                pts[k] = g.ecef[0]
    vis = visibility(views, pts, reach_m, min_incidence_deg)
    vis[np.arange(n), np.maximum(rs, 0)] |= rs >= 0
    return Candidates(tuple(ids), pts, vis, rs, rl, rc, rsig)


def merge_candidates(a: Candidates, b: Candidates) -> Candidates:
    """The candidates of ``a`` followed by those of ``b`` (ids must not clash)."""
    clash = set(a.ids) & set(b.ids)
    if clash:
        raise InputError("--points", "id", "ids other than the grid's", got=sorted(clash)[0])
    return Candidates(a.ids + b.ids, np.concatenate([a.ecef, b.ecef]),
                      np.concatenate([a.visible, b.visible]),
                      np.concatenate([a.ref_scene, b.ref_scene]),
                      np.concatenate([a.ref_line, b.ref_line]),
                      np.concatenate([a.ref_column, b.ref_column]),
                      np.concatenate([a.sigmas(), b.sigmas()]))


def _incidence(view: View, ecef: np.ndarray):
    """(sin of the incidence angle on the ellipsoid, range, azimuth time) at ``ecef``."""
    pr = view.model.ground_to_image(ecef)
    t, _, rng = view.model.image_times(pr.line, pr.column)
    s = view.model.state(t)[:, 0:3]
    g = geodetic(ecef)
    up = enu_basis(g[:, 0], g[:, 1])[:, 2]
    los = s - ecef
    cos_i = np.einsum("ij,ij->i", los, up) / np.linalg.norm(los, axis=1)
    return np.sqrt(np.clip(1 - cos_i ** 2, 1e-6, 1)), rng, t


def ground_pixel_m(view: View, ecef: np.ndarray) -> np.ndarray:
    """Ground-range pixel size (m) of ``view`` at ``ecef`` (range pixel over sin(incidence))."""
    sin_i, rng, t = _incidence(view, ecef)
    drange = np.abs(1.0 / view.model.scene.image.dcolumn_drange(rng, t))
    return drange / np.maximum(sin_i, 1e-3)
