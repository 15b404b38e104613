"""Compiled raster kernels (numba): bilinear sampling of DEMs and images, node-grid
interpolation of the ortho's geometry, and the layover/shadow ray march."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from . import _kernel_cache  # noqa: F401 - the kernel cache, before any kernel
from .kernels import _sized

def node_indices(n: int, step: int) -> np.ndarray:
    """Node indices every ``step`` of 0..n-1, the last one included (for
    :func:`bilinear_nodes`)."""
    return np.unique(np.concatenate([np.arange(0, n, step), [n - 1]])).astype(np.int64)


@nb.njit(cache=True, nogil=True)
def node_cells(node_c, cols):
    """For every pixel 0..cols-1: the node interval it falls in (index of its left node) and
    its fractional position in it (shared by the node interpolations)."""
    nc = node_c.size
    cj = np.empty(cols, dtype=np.int64)
    cw = np.empty(cols)
    j = 0
    for k in range(cols):
        while j < nc - 2 and node_c[j + 1] <= k:
            j += 1
        cj[k] = j
        cw[k] = (k - node_c[j]) / (node_c[j + 1] - node_c[j])
    return cj, cw


@_sized(lambda node_r, node_c, vals, rows, cols: rows * cols)
def bilinear_nodes(node_r, node_c, vals, rows, cols):
    """Bilinear interpolation of node values ``vals`` (L, nr, nc), given at integer pixel rows
    ``node_r`` and columns ``node_c`` (increasing), to every pixel of a rows x cols block."""
    nl, nr, nc = vals.shape
    out = np.empty((nl, rows, cols))
    cj, cw = node_cells(node_c, cols)
    for i in nb.prange(rows):
        q = 0
        while q < nr - 2 and node_r[q + 1] <= i:
            q += 1
        rw = (i - node_r[q]) / (node_r[q + 1] - node_r[q])
        for k in range(cols):
            j = cj[k]
            w = cw[k]
            for L in range(nl):
                a = vals[L, q, j] * (1.0 - w) + vals[L, q, j + 1] * w
                b = vals[L, q + 1, j] * (1.0 - w) + vals[L, q + 1, j + 1] * w
                out[L, i, k] = a * (1.0 - rw) + b * rw
    return out


@_sized(lambda node_r, node_c, vals, dem, offset, rows, cols: rows * cols)
def surface_points(node_r, node_c, vals, dem, offset, rows, cols):
    """ECEF (rows, cols, 3) of the DEM surface at every pixel of a rows x cols block:
    ``vals`` (8, nr, nc) holds at the nodes (as :func:`bilinear_nodes`) the ellipsoid point
    (3), its normal (3) and the DEM's pixel-centre (column, row) index; per pixel the
    bilinear of these, plus the DEM height (bilinear, plus ``offset``) along the normal."""
    nr = node_r.size
    out = np.empty((rows, cols, 3))
    cj, cw = node_cells(node_c, cols)
    for i in nb.prange(rows):
        q = 0
        while q < nr - 2 and node_r[q + 1] <= i:
            q += 1
        rw = (i - node_r[q]) / (node_r[q + 1] - node_r[q])
        v = np.empty(8)
        for k in range(cols):
            j = cj[k]
            w = cw[k]
            for L in range(8):
                a = vals[L, q, j] * (1.0 - w) + vals[L, q, j + 1] * w
                b = vals[L, q + 1, j] * (1.0 - w) + vals[L, q + 1, j + 1] * w
                v[L] = a * (1.0 - rw) + b * rw
            h = bilinear_at(dem, v[6], v[7]) + offset
            for L in range(3):
                out[i, k, L] = v[L] + h * v[3 + L]
    return out


@nb.njit(cache=True, nogil=True)
def bilinear_at(img, x, y):
    """Bilinear value of ``img`` at pixel-centre based (column x, row y); NaN outside the
    grid of pixel centres (the last row/column included)."""
    rows, cols = img.shape
    if not (x >= 0.0 and y >= 0.0 and x <= cols - 1 and y <= rows - 1):
        return math.nan
    j = min(int(x), cols - 2) if cols > 1 else 0
    k = min(int(y), rows - 2) if rows > 1 else 0
    fx = x - j
    fy = y - k
    j1 = min(j + 1, cols - 1)
    k1 = min(k + 1, rows - 1)
    return ((1 - fy) * ((1 - fx) * img[k, j] + fx * img[k, j1])
            + fy * ((1 - fx) * img[k1, j] + fx * img[k1, j1]))


@_sized(lambda img, c, r: c.size)
def bilinear_sample(img, c, r):
    """Bilinear samples of ``img`` at pixel-centre based (column, row) positions (any shape,
    flattened); NaN outside the grid of pixel centres (the last row/column included)."""
    rows, cols = img.shape
    cf = c.ravel()
    rf = r.ravel()
    out = np.empty(cf.size)
    for i in nb.prange(cf.size):
        out[i] = bilinear_at(img, cf[i], rf[i])
    return out.reshape(c.shape)


@nb.njit(cache=True, parallel=True, nogil=True)
def layover_shadow(dem, ox, oy, res, px, py, hp, s_enu, ux, uy, tan_el, hmax, step, reach):
    """Layover (1) / shadow (2) flags of ground points (map px, py, height hp) seen from the
    sensor at local ENU offset ``s_enu`` (n, 3), with the horizontal unit vector (ux, uy) toward
    the sensor and the elevation tangent of the line of sight. ``dem`` is a local north-up
    height grid (map origin ox, oy of its first pixel centre, spacing res). Flat-earth
    geometry within ``reach`` metres."""
    n = px.size
    rows, cols = dem.shape
    out = np.zeros(n, dtype=np.float32)
    for i in nb.prange(n):
        sx, sy, sz = s_enu[i, 0], s_enu[i, 1], s_enu[i, 2]
        rp = math.sqrt(sx * sx + sy * sy + sz * sz)
        shadow = False
        lay = False
        kmax = int(reach / step)
        for side in range(2):
            sgn = 1.0 if side == 0 else -1.0
            for k in range(1, kmax + 1):
                d = sgn * k * step
                qx = px[i] + d * ux[i]
                qy = py[i] + d * uy[i]
                c = (qx - ox) / res
                r = (oy - qy) / res
                if not (c >= 0 and r >= 0 and c <= cols - 1 and r <= rows - 1):
                    break
                j = min(int(c), cols - 2)
                q = min(int(r), rows - 2)
                fc = c - j
                fr = r - q
                hq = ((1 - fr) * ((1 - fc) * dem[q, j] + fc * dem[q, j + 1])
                      + fr * ((1 - fc) * dem[q + 1, j] + fc * dem[q + 1, j + 1]))
                if math.isnan(hq):
                    break
                dz = hq - hp[i]
                ex, ey = d * ux[i], d * uy[i]
                rq = math.sqrt((sx - ex) ** 2 + (sy - ey) ** 2 + (sz - dz) ** 2)
                if side == 0:
                    if dz > d * tan_el[i] + 1e-3:
                        shadow = True
                    if rq >= rp:
                        lay = True
                    if d * tan_el[i] > hmax - hp[i] and lay:
                        break
                    if d * tan_el[i] > hmax - hp[i] + 1.0:
                        break
                else:
                    if rq <= rp:
                        lay = True
                        break
        out[i] = (1.0 if lay else 0.0) + (2.0 if shadow else 0.0)
    return out
