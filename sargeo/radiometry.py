"""Radiometry: calibrated backscatter (beta0, sigma0, gamma0) from a product's calibration, and
the illuminated area for radiometric terrain correction (terrain-flattened gamma0).

Conventions (README, "Radiometry"):

* beta0 is radar brightness: power per unit area in the slant plane, ``|DN|^2 / A_beta^2``
  (Sentinel-1 calibration vectors) or ``K |DN|^2`` (a scene's ``beta0_scale`` K);
* sigma0 and gamma0 "on the ellipsoid" are what the product defines: Sentinel-1's own
  sigmaNought and gamma vectors; otherwise beta0 sin(theta_e) and beta0 tan(theta_e), theta_e
  the incidence angle on the ellipsoid (between the look vector and the ellipsoid normal);
* gamma0-rtc is terrain-flattened gamma0 (Small 2011): beta0 A_beta / A_gamma, where A_gamma
  is the area of the DEM's facets that a radar pixel sees, each projected on the plane
  perpendicular to the look direction and summed in radar geometry (layover adds up, facets
  facing away from the radar add nothing), and A_beta the pixel's area in the slant plane
  (azimuth spacing x slant-range spacing). On flat ground A_beta / A_gamma = tan(theta).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .errors import InputError

QUANTITIES = ("dn", "beta0", "sigma0", "gamma0", "gamma0-rtc")
#: Sentinel-1 calibration vector names of each quantity
S1_VECTORS = {"beta0": "betaNought", "sigma0": "sigmaNought", "gamma0": "gamma", "dn": "dn"}


@dataclass(frozen=True, eq=False)
class Calibration:
    """A product's calibration. ``kind`` 'vectors' (Sentinel-1: ``lines`` (nv,), ``pixels``
    (nv, np) and ``vectors`` {quantity: (nv, np)} of A, the value being |DN|^2 / A^2) or
    'constant' (beta0 = ``beta0_scale`` |DN|^2). ``source`` names the file."""

    kind: str
    lines: Optional[np.ndarray] = None
    pixels: Optional[np.ndarray] = None
    vectors: Optional[dict] = None
    beta0_scale: float = 1.0
    source: str = ""
    #: 'polynomials' (SICD ``Radiometric``): {quantity: 2-D coefficients in (xrow, ycol)}, the
    #: value being poly(xrow, ycol) |pixel|^2, and ``to_xy(rows, cols)`` giving the image
    #: coordinates (m) of file pixels
    polynomials: Optional[dict] = None
    to_xy: Optional[object] = None

    def __post_init__(self):
        if self.kind not in ("vectors", "constant", "polynomials"):
            raise InputError(self.source or "calibration", "kind",
                             "'vectors', 'constant' or 'polynomials'", got=self.kind)
        if self.kind == "constant" and not (np.isfinite(self.beta0_scale)
                                            and self.beta0_scale > 0):
            raise InputError(self.source or "scene", "radiometry.beta0_scale",
                             "a positive number", got=self.beta0_scale)

    def defines(self, quantity: str) -> bool:
        """True when the product itself defines ``quantity`` (no incidence angle needed)."""
        if self.kind == "vectors":
            return quantity in self.vectors
        if self.kind == "polynomials":
            return quantity in self.polynomials
        return quantity == "beta0"

    def factor(self, quantity: str, rows, cols) -> np.ndarray:
        """(len(rows), len(cols)) factor F with quantity = F |DN|^2 at image pixels
        (rows, cols) (pixel-centre based; fractional for decimated windows)."""
        rows = np.asarray(rows, float)
        cols = np.asarray(cols, float)
        if self.kind == "constant":
            return np.full((rows.size, cols.size), self.beta0_scale)
        if self.kind == "polynomials":
            xr, yc = self.to_xy(rows, cols)
            return np.polynomial.polynomial.polygrid2d(xr, yc, self.polynomials[quantity])
        a = vector_lut(self.lines, self.pixels, self.vectors[quantity], rows, cols)
        return 1.0 / (a * a)


def vector_lut(lines, pixels, values, rows, cols) -> np.ndarray:
    """Bilinear interpolation of calibration vectors (ESA's definition): each vector linearly
    along its pixels, then linearly between the two vectors around each row; held constant
    beyond the first and last vector and node."""
    per_vector = np.stack([np.interp(cols, p, v) for p, v in zip(pixels, values)])
    k = np.clip(np.searchsorted(lines, rows, side="right") - 1, 0, len(lines) - 2)
    l0, l1 = lines[k], lines[k + 1]
    w = np.clip((rows - l0) / (l1 - l0), 0.0, 1.0)[:, None]
    return per_vector[k] * (1.0 - w) + per_vector[k + 1] * w


def to_db(power):
    """10 log10 of a power quantity (NaN where not positive)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(power > 0, 10.0 * np.log10(power), np.nan).astype(np.float32)


# ---------------------------------------------------------------------------------------------
# illuminated area in radar geometry (compiled)

import math  # noqa: E402

import numba as nb  # noqa: E402

from . import _kernel_cache  # noqa: E402,F401 - the kernel cache, before any kernel


@nb.njit(cache=True, nogil=True)
def _clip(xs, ys, n, edge, value, keep_below, ox, oy):
    """Sutherland-Hodgman: the polygon (xs, ys)[:n] cut by the line x = value (edge 0) or
    y = value (edge 1), keeping the side below (keep_below) or above; into (ox, oy)."""
    m = 0
    for i in range(n):
        j = (i + 1) % n
        ai = xs[i] if edge == 0 else ys[i]
        aj = xs[j] if edge == 0 else ys[j]
        in_i = ai <= value if keep_below else ai >= value
        in_j = aj <= value if keep_below else aj >= value
        if in_i:
            ox[m] = xs[i]
            oy[m] = ys[i]
            m += 1
        if in_i != in_j:
            f = (value - ai) / (aj - ai)
            ox[m] = xs[i] + f * (xs[j] - xs[i])
            oy[m] = ys[i] + f * (ys[j] - ys[i])
            m += 1
    return m


@nb.njit(cache=True, nogil=True)
def _polygon_area(xs, ys, n):
    s = 0.0
    for q in range(n):
        p = (q + 1) % n
        s += xs[q] * ys[p] - xs[p] * ys[q]
    return abs(0.5 * s)


@nb.njit(cache=True, nogil=True)
def _splat_triangle(l, c, weight, r0, c0, out, xa, ya, xb, yb, xs, ys):
    """Add ``weight`` to the radar pixels of ``out`` (first row r0, first column c0) in
    proportion to the area of the triangle (l, c) (line, column of its corners, pixel-centre
    based: pixel k spans [k - 0.5, k + 0.5)) that falls in each. The triangle is cut into
    its part in each row of pixels, and that part into its pixels (exact polygon clipping);
    ``xa`` .. ``ys`` are work buffers of at least 16 values."""
    rows, cols = out.shape
    area = 0.5 * abs((l[1] - l[0]) * (c[2] - c[0]) - (l[2] - l[0]) * (c[1] - c[0]))
    lmin = min(l[0], l[1], l[2])
    lmax = max(l[0], l[1], l[2])
    cmin = min(c[0], c[1], c[2])
    cmax = max(c[0], c[1], c[2])
    i0 = int(math.floor(lmin + 0.5))
    i1 = int(math.floor(lmax + 0.5))
    k0 = int(math.floor(cmin + 0.5))
    k1 = int(math.floor(cmax + 0.5))
    if i0 == i1 and k0 == k1 or area < 1e-12:
        # inside one pixel (or degenerate: a fold line): all of it there
        i = int(math.floor((l[0] + l[1] + l[2]) / 3 + 0.5)) - r0
        k = int(math.floor((c[0] + c[1] + c[2]) / 3 + 0.5)) - c0
        if 0 <= i < rows and 0 <= k < cols:
            out[i, k] += weight
        return
    for i in range(i0, i1 + 1):
        ii = i - r0
        if ii < 0 or ii >= rows:
            continue
        for q in range(3):
            xa[q] = c[q]
            ya[q] = l[q]
        n = 3
        if i0 != i1:       # the part of the triangle in this row of pixels
            n = _clip(xa, ya, n, 1, i - 0.5, False, xb, yb)
            n = _clip(xb, yb, n, 1, i + 0.5, True, xs, ys)
        else:
            for q in range(3):
                xs[q] = xa[q]
                ys[q] = ya[q]
        if n < 3:
            continue
        xmin = xs[0]
        xmax = xs[0]
        for q in range(1, n):
            xmin = min(xmin, xs[q])
            xmax = max(xmax, xs[q])
        ka = max(int(math.floor(xmin + 0.5)), k0)
        kb = min(int(math.floor(xmax + 0.5)), k1)
        if ka == kb:       # the row's part lies in one pixel
            kk = ka - c0
            if 0 <= kk < cols:
                out[ii, kk] += weight * _polygon_area(xs, ys, n) / area
            continue
        for k in range(ka, kb + 1):
            kk = k - c0
            if kk < 0 or kk >= cols:
                continue
            m = _clip(xs, ys, n, 0, k - 0.5, False, xb, yb)
            m = _clip(xb, yb, m, 0, k + 0.5, True, xa, ya)
            if m < 3:
                continue
            out[ii, kk] += weight * _polygon_area(xa, ya, m) / area


@nb.njit(cache=True, nogil=True, parallel=True)
def accumulate_area(line, col, ecef, sensor, up, r0, c0, out, threads):
    """:func:`accumulate_rows` over bands of rows on ``threads`` threads, each band into its
    own copy of ``out`` (facets of different bands may share radar pixels), summed at the end.
    (``threads`` comes from the caller: numba cannot cache a function that asks for it.)"""
    R = line.shape[0]
    nchunk = min(threads, max(1, (R - 1) // 16))
    parts = np.zeros((nchunk,) + out.shape)
    for k in nb.prange(nchunk):
        a = (R - 1) * k // nchunk
        b = (R - 1) * (k + 1) // nchunk
        accumulate_rows(line, col, ecef, sensor, up, r0, c0, parts[k], a, b)
    for k in range(nchunk):
        out += parts[k]


@nb.njit(cache=True, nogil=True)
def accumulate_rows(line, col, ecef, sensor, up, r0, c0, out, row_a, row_b):
    """Illuminated area (m^2) of the facets of a grid of ground points, projected on the plane
    perpendicular to the look direction, added into radar pixels ``out`` (first row r0,
    first column c0). ``line``/``col`` (R, C) are the points' image positions (NaN: not
    imaged), ``ecef`` (R, C, 3) the points, ``sensor`` (R, C, 3) the sensor position when each
    is imaged, ``up`` (3,) a vector on the side facets face. Every cell of four neighbouring
    points (cell rows ``row_a`` to ``row_b`` - 1) is two triangles; a triangle facing away
    from the sensor adds nothing."""
    R, C = line.shape
    ll = np.empty(3)
    cc = np.empty(3)
    work = np.empty((6, 16))
    tri = ((0, 0, 0, 1, 1, 1), (0, 0, 1, 1, 1, 0))
    for i in range(row_a, row_b):
        for j in range(C - 1):
            for t in range(2):
                a = tri[t]
                ia, ja, ib, jb, ic, jc = i + a[0], j + a[1], i + a[2], j + a[3], i + a[4], j + a[5]
                ll[0] = line[ia, ja]
                ll[1] = line[ib, jb]
                ll[2] = line[ic, jc]
                if not (ll[0] == ll[0] and ll[1] == ll[1] and ll[2] == ll[2]):
                    continue
                cc[0] = col[ia, ja]
                cc[1] = col[ib, jb]
                cc[2] = col[ic, jc]
                # area vector of the facet, turned to the side of ``up``
                ux = ecef[ib, jb, 0] - ecef[ia, ja, 0]
                uy = ecef[ib, jb, 1] - ecef[ia, ja, 1]
                uz = ecef[ib, jb, 2] - ecef[ia, ja, 2]
                vx = ecef[ic, jc, 0] - ecef[ia, ja, 0]
                vy = ecef[ic, jc, 1] - ecef[ia, ja, 1]
                vz = ecef[ic, jc, 2] - ecef[ia, ja, 2]
                nx = 0.5 * (uy * vz - uz * vy)
                ny = 0.5 * (uz * vx - ux * vz)
                nz = 0.5 * (ux * vy - uy * vx)
                if nx * up[0] + ny * up[1] + nz * up[2] < 0:
                    nx, ny, nz = -nx, -ny, -nz
                # look direction from the facet's centre to the sensor
                lx = ly = lz = 0.0
                for (pi, pj) in ((ia, ja), (ib, jb), (ic, jc)):
                    lx += sensor[pi, pj, 0] - ecef[pi, pj, 0]
                    ly += sensor[pi, pj, 1] - ecef[pi, pj, 1]
                    lz += sensor[pi, pj, 2] - ecef[pi, pj, 2]
                norm = math.sqrt(lx * lx + ly * ly + lz * lz)
                proj = (nx * lx + ny * ly + nz * lz) / norm
                if proj <= 0.0:
                    continue
                _splat_triangle(ll, cc, proj, r0, c0, out, work[0], work[1], work[2],
                                work[3], work[4], work[5])


# ---------------------------------------------------------------------------------------------
# per tile

def beta_area(model, rows, cols) -> np.ndarray:
    """A_beta of radar pixels (rows, cols) (m^2): azimuth pixel spacing x slant-range extent
    of the pixel (the range pixel for slant-range products, dR/dcolumn for ground range)."""
    im = model.scene.image
    rows = np.asarray(rows, float)
    cols = np.asarray(cols, float)
    t = np.repeat(im.line_to_time(rows)[:, None], cols.size, axis=1)
    c = np.repeat(cols[None, :], rows.size, axis=0)
    r = im.column_to_range(c, t)
    dr = 1.0 / np.abs(im.dcolumn_drange(r, t))
    return im.azimuth_pixel_m * dr


def sensor_at(model, t) -> np.ndarray:
    """Sensor positions (..., 3) at times ``t`` (NaN stays NaN), from the trajectory sampled on
    65 times over the span of ``t`` and interpolated linearly (a straight stretch of orbit or
    flight within a tile: errors of micrometres)."""
    t = np.asarray(t, float)
    ok = np.isfinite(t)
    out = np.full(t.shape + (3,), np.nan)
    if not ok.any():
        return out
    lo, hi = float(t[ok].min()), float(t[ok].max())
    ts = np.linspace(lo, hi if hi > lo else lo + 1e-6, 65)
    st = model.state(ts)[:, 0:3]
    for k in range(3):
        out[..., k] = np.interp(t, ts, st[:, k])
    out[~ok] = np.nan
    return out


def illuminated_ratio(model, grid, tile, dem, window, margins):
    """A_gamma / A_beta of the radar pixels ``window`` = (r0, r1, c0, c1): the area of every
    DEM facet of the output grid within ``margins`` (top, bottom, left, right pixels) around
    ``tile`` that the radar sees, projected on the plane perpendicular to the look direction,
    summed per radar pixel (:func:`accumulate_area`), over the pixel's slant-plane area."""
    from .ortho import Tile, geocode_tile_fast, ground_points
    top, bottom, left, right = margins
    ext = Tile(tile.row0 - top, tile.col0 - left, tile.rows + top + bottom,
               tile.cols + left + right)
    line, col, _ = geocode_tile_fast(model, grid, ext, dem)
    ecef, up, _ = ground_points(grid, ext, dem)
    t, _, _ = model.image_times(line, col)
    sensor = sensor_at(model, t)
    r0, r1, c0, c1 = window
    acc = np.zeros((r1 - r0, c1 - c0))
    accumulate_area(np.ascontiguousarray(line), np.ascontiguousarray(col),
                    np.ascontiguousarray(ecef), np.ascontiguousarray(sensor), up, r0, c0, acc,
                    nb.get_num_threads())
    return acc / beta_area(model, np.arange(r0, r1), np.arange(c0, c1))


def layover_margins_px(model, dem, grid, tile):
    """(top, bottom, left, right) output pixels around a tile whose facets can lay over into
    its radar pixels. A facet shares its range with a point ``d = dh cot(theta)`` farther or
    nearer in ground range (dh their height difference), in its azimuth: the relief of the
    DEM under and around the tile times the cotangent of the smallest incidence at the
    tile's corners, on both sides along the ground-range direction; 2 pixels across it."""
    from .geodesy import enu_basis, geodetic, geodetic_to_ecef, transform_xy
    from .io.raster import pixel_centres
    r = np.array([tile.row0, tile.row0, tile.row0 + tile.rows, tile.row0 + tile.rows], float)
    c = np.array([tile.col0, tile.col0 + tile.cols, tile.col0, tile.col0 + tile.cols], float)
    x, y = pixel_centres(grid.transform, r, c)
    lon, lat = transform_xy(x, y, grid.crs, "EPSG:4326")
    dx, dy = transform_xy(lon, lat, "EPSG:4326", dem.crs)
    dc, dr = dem.index_of(dx, dy)
    rows, cols = dem.heights_m.shape
    pad = 500.0 / abs(dem.transform.a)
    a0 = int(np.clip(np.floor(dr.min() - pad), 0, rows - 1))
    a1 = int(np.clip(np.ceil(dr.max() + pad) + 1, 1, rows))
    b0 = int(np.clip(np.floor(dc.min() - pad), 0, cols - 1))
    b1 = int(np.clip(np.ceil(dc.max() + pad) + 1, 1, cols))
    win = dem.heights_m[a0:a1, b0:b1]
    if not np.isfinite(win).any():
        return 2, 2, 2, 2
    hmin, hmax = float(np.nanmin(win)), float(np.nanmax(win))
    p = geodetic_to_ecef(np.radians(lat), np.radians(lon), np.full(4, 0.5 * (hmin + hmax)))
    t = model.azimuth_time(p)[0]
    ok = np.isfinite(t)
    if not ok.any():
        return 2, 2, 2, 2
    s = model.state(t[ok])[:, 0:3]
    g = geodetic(p[ok])
    enu = np.einsum("nij,nj->ni", enu_basis(g[:, 0], g[:, 1]), s - p[ok])
    horiz = np.hypot(enu[:, 0], enu[:, 1])
    cot = float(np.max(horiz / np.maximum(enu[:, 2], 1e-3)))
    far = -np.mean(enu[:, 0:2] / horiz[:, None], axis=0)        # away from the sensor
    res_m = grid.resolution * (111e3 if grid.crs.is_geographic else 1.0)
    reach = int(min(512, math.ceil((hmax - hmin) * min(cot, 10.0) / res_m) + 2))
    across = reach if abs(far[0]) > 0.05 else 2          # east-west component
    along = reach if abs(far[1]) > 0.05 else 2           # north-south component
    return along, along, across, across
