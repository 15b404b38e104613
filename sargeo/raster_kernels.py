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


@nb.njit(cache=True, nogil=True, inline="always")
def node_row(node_r, i):
    """The node interval pixel row i falls in (index of its upper node) and its fractional
    position in it (the row counterpart of :func:`node_cells`)."""
    q = 0
    while q < node_r.size - 2 and node_r[q + 1] <= i:
        q += 1
    return q, (i - node_r[q]) / (node_r[q + 1] - node_r[q])


@nb.njit(cache=True, nogil=True, inline="always")
def node_values(vals, q, rw, j, w, v):
    """``v[L]``: the bilinear of the node values ``vals[L]`` (L, nr, nc) in the node cell
    (q, j) at fractions (rw, w), for every L < v.size."""
    for L in range(v.size):
        a = vals[L, q, j] * (1.0 - w) + vals[L, q, j + 1] * w
        b = vals[L, q + 1, j] * (1.0 - w) + vals[L, q + 1, j + 1] * w
        v[L] = a * (1.0 - rw) + b * rw


@_sized(lambda node_r, node_c, vals, rows, cols: rows * cols)
def bilinear_nodes(node_r, node_c, vals, rows, cols):
    """Bilinear interpolation of node values ``vals`` (L, nr, nc), given at integer pixel rows
    ``node_r`` and columns ``node_c`` (increasing), to every pixel of a rows x cols block."""
    nl = vals.shape[0]
    out = np.empty((nl, rows, cols))
    cj, cw = node_cells(node_c, cols)
    for i in nb.prange(rows):
        q, rw = node_row(node_r, i)
        v = np.empty(nl)
        for k in range(cols):
            node_values(vals, q, rw, cj[k], cw[k], v)
            for L in range(nl):
                out[L, i, k] = v[L]
    return out


@_sized(lambda node_r, node_c, vals, dem, offset, out: out.shape[0] * out.shape[1])
def surface_points(node_r, node_c, vals, dem, offset, out):
    """ECEF ``out`` (rows, cols, 3) of the DEM surface at every pixel of a rows x cols block:
    ``vals`` (8, nr, nc) holds at the nodes (as :func:`bilinear_nodes`) the ellipsoid point
    (3), its normal (3) and the DEM's pixel-centre (column, row) index; per pixel the
    bilinear of these, plus the DEM height (bilinear, plus ``offset``) along the normal."""
    rows, cols = out.shape[0], out.shape[1]
    cj, cw = node_cells(node_c, cols)
    for i in nb.prange(rows):
        q, rw = node_row(node_r, i)
        v = np.empty(8)
        for k in range(cols):
            node_values(vals, q, rw, cj[k], cw[k], v)
            h = bilinear_at(dem, v[6], v[7]) + offset
            for L in range(3):
                out[i, k, L] = v[L] + h * v[3 + L]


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


@nb.njit(cache=True, nogil=True, error_model="numpy")
def cell_spans(q, hn, clo, chi, S, offset):
    """Per cell of a grid for :func:`sargeo.radiometry._dem_reach`: (a min, a max, rho min,
    rho max, output row, output column of its centre), NaN for a cell without heights. ``q``
    (10, NR + 1, NC + 1) holds at the corner nodes of blocks a0, na, w0 (3), wn (3), row,
    column, a block's heights between ``clo`` and ``chi`` (NR, NC); with S > 1 each block
    (a DEM pixel) is cut in S x S cells whose heights lie between the bilinear heights at
    their corners (``hn`` (1, NR + 1, NC + 1) the node heights). a = a0 + h na,
    rho = |w0 + h wn| at a corner, everything else bilinear between the block's nodes."""
    NR, NC = clo.shape
    # the values at every cell corner, bilinear within the blocks
    sub = np.empty((NR * S + 1, NC * S + 1, 10))
    hs = np.empty((NR * S + 1, NC * S + 1))
    v = np.empty(10)
    v1 = np.empty(1)
    for ri in range(NR * S + 1):
        i = min(ri // S, NR - 1)
        y = (ri - i * S) / S
        for rj in range(NC * S + 1):
            j = min(rj // S, NC - 1)
            x = (rj - j * S) / S
            node_values(q, i, y, j, x, v)
            sub[ri, rj, :] = v
            if S > 1:
                node_values(hn, i, y, j, x, v1)
                hs[ri, rj] = v1[0]
    out = np.full((NR * NC * S * S, 6), np.nan)
    n = 0
    for ri in range(NR * S):
        for rj in range(NC * S):
            if S > 1:
                lo = min(hs[ri, rj], hs[ri, rj + 1], hs[ri + 1, rj], hs[ri + 1, rj + 1])
                hi = max(hs[ri, rj], hs[ri, rj + 1], hs[ri + 1, rj], hs[ri + 1, rj + 1])
            else:
                lo = clo[ri, rj]
                hi = chi[ri, rj]
            if not (lo == lo and hi == hi):
                n += 1
                continue
            lo += offset
            hi += offset
            amin = rmin = np.inf
            amax = rmax = -np.inf
            gr = gc = 0.0
            for (ci, cj) in ((ri, rj), (ri, rj + 1), (ri + 1, rj), (ri + 1, rj + 1)):
                gr += 0.25 * sub[ci, cj, 8]
                gc += 0.25 * sub[ci, cj, 9]
                for hh in (lo, hi):
                    a = sub[ci, cj, 0] + hh * sub[ci, cj, 1]
                    rx = sub[ci, cj, 2] + hh * sub[ci, cj, 5]
                    ry = sub[ci, cj, 3] + hh * sub[ci, cj, 6]
                    rz = sub[ci, cj, 4] + hh * sub[ci, cj, 7]
                    rr = math.sqrt(rx * rx + ry * ry + rz * rz)
                    amin = min(amin, a)
                    amax = max(amax, a)
                    rmin = min(rmin, rr)
                    rmax = max(rmax, rr)
            out[n, 0] = amin
            out[n, 1] = amax
            out[n, 2] = rmin
            out[n, 3] = rmax
            out[n, 4] = gr
            out[n, 5] = gc
            n += 1
    return out


@nb.njit(cache=True, nogil=True, error_model="numpy")
def reaching_margins(spans, row0, col0, row1, col1, half_px, pad, width):
    """(top, bottom, left, right) output pixels beyond the tile rows row0..row1, columns
    col0..col1 (inclusive, pixel-centre based) of the cells (:func:`cell_spans`) outside it
    that can reach it: whose rho span, widened by ``pad``, meets that of the tile's own
    cells (centre within ``half_px`` of the tile) in a bin of a (bins ``width`` wide) their
    a span, widened by ``pad``, covers."""
    n = spans.shape[0]
    own = np.zeros(n, np.bool_)
    amin = np.inf
    amax = -np.inf
    for k in range(n):
        gr, gc = spans[k, 4], spans[k, 5]
        if spans[k, 0] == spans[k, 0] and (row0 - half_px <= gr <= row1 + half_px
                                            and col0 - half_px <= gc <= col1 + half_px):
            own[k] = True
            amin = min(amin, spans[k, 0])
            amax = max(amax, spans[k, 1])
    out = np.zeros(4)
    if amax < amin:
        return out
    base = amin - 2.0 * pad
    nbin = int((amax - amin + 4.0 * pad) / width) + 2
    blo = np.full(nbin, np.inf)
    bhi = np.full(nbin, -np.inf)
    for k in range(n):
        if own[k]:
            k0 = max(int((spans[k, 0] - pad - base) / width), 0)
            k1 = min(int((spans[k, 1] + pad - base) / width), nbin - 1)
            for b in range(k0, k1 + 1):
                blo[b] = min(blo[b], spans[k, 2])
                bhi[b] = max(bhi[b], spans[k, 3])
    for k in range(n):
        if own[k] or not spans[k, 0] == spans[k, 0]:
            continue
        k0 = int((spans[k, 0] - pad - base) / width)
        k1 = int((spans[k, 1] + pad - base) / width)
        if k1 < 0 or k0 >= nbin:
            continue
        hit = False
        for b in range(max(k0, 0), min(k1, nbin - 1) + 1):
            if spans[k, 3] >= blo[b] - pad and spans[k, 2] <= bhi[b] + pad:
                hit = True
                break
        if hit:
            gr, gc = spans[k, 4], spans[k, 5]
            out[0] = max(out[0], row0 - (gr - half_px))
            out[1] = max(out[1], gr + half_px - row1)
            out[2] = max(out[2], col0 - (gc - half_px))
            out[3] = max(out[3], gc + half_px - col1)
    for k in range(4):
        out[k] = math.ceil(out[k])
    return out


# --- overviews (sargeo.io.cog_direct): one level from the next larger one, as GDAL's COG
# driver computes it: averages weighted by the overlap of each source pixel with the
# destination pixel's footprint (whole 2 x 2 blocks when the size halves exactly), nodata
# (NaN) left out; nearest picks source pixel int(i * ratio + 0.5)

OVR_MEAN, OVR_DB, OVR_NEAREST = 0, 1, 2


def overview_axis(src: int, dst: int):
    """For every destination index of an axis of ``src`` pixels reduced to ``dst``: the first
    source index, the weights (dst, 3) of the source pixels from it (overlap lengths of
    the pixel footprints; at most 3 pixels while the ratio is below 3) and the nearest
    source index."""
    r = src / dst
    lo = np.floor(np.arange(dst) * r).astype(np.int64)
    w = np.zeros((dst, 3))
    for k in range(3):
        x = lo + k
        a = np.maximum(np.arange(dst) * r, x)
        b = np.minimum((np.arange(dst) + 1) * r, x + 1)
        w[:, k] = np.where(x < src, np.maximum(b - a, 0.0), 0.0)
    near = np.minimum((np.arange(dst) * r + 0.5).astype(np.int64), src - 1)
    return lo, w, near


@nb.njit(cache=True, nogil=True)
def overview_rows(src, src_row0, ylo, wy, ynear, xlo, wx, xnear, kinds, j0, out):
    """Destination rows j0 .. j0 + out.shape[1] - 1 (bands, rows, dst width) of one overview
    level from the source rows ``src`` (bands, n, src width; its first row is source row
    ``src_row0``) that their footprints need; ``kinds`` per band: OVR_MEAN (mean of the
    values), OVR_DB (dB values averaged as linear power) or OVR_NEAREST."""
    nb_, rows, dw = out.shape
    sw = src.shape[2]
    # the three source columns of each destination pixel, inside the row (a column past
    # the edge has weight 0 and is not counted)
    xi = np.empty((dw, 3), np.int64)
    for i in range(dw):
        for k in range(3):
            xi[i, k] = min(xlo[i] + k, sw - 1)
    for b in range(nb_):
        kind = kinds[b]
        for jj in range(rows):
            j = j0 + jj
            o = out[b, jj]
            if kind == OVR_NEAREST:
                r = src[b, ynear[j] - src_row0]
                for i in range(dw):
                    o[i] = r[xnear[i]]
            elif kind == OVR_MEAN:
                # the sums of the OVR_DB loop below in the same order, a zero weight or a NaN
                # adding exactly 0 (no branches in the loop over the pixels: 1.7x faster)
                y0 = ylo[j] - src_row0
                n_y = 3
                while n_y > 0 and wy[j, n_y - 1] == 0.0:
                    n_y -= 1
                for i in range(dw):
                    tot = 0.0
                    wt = 0.0
                    for ky in range(n_y):
                        w1 = wy[j, ky]
                        r = src[b, y0 + ky]
                        for kx in range(3):
                            w = w1 * wx[i, kx]
                            v = np.float64(r[xi[i, kx]])
                            ok = (v == v) & (w != 0.0)
                            tot += w * v if ok else 0.0
                            wt += w if ok else 0.0
                    o[i] = tot / wt if wt > 0.0 else math.nan
            else:
                for i in range(dw):
                    tot = 0.0
                    wt = 0.0
                    for ky in range(3):
                        w1 = wy[j, ky]
                        if w1 == 0.0:
                            continue
                        y = ylo[j] + ky - src_row0
                        for kx in range(3):
                            w2 = wx[i, kx]
                            if w2 == 0.0:
                                continue
                            v = src[b, y, xlo[i] + kx]
                            if v == v:
                                v = 10.0 ** (v / 10.0)
                                w = w1 * w2
                                tot += w * v
                                wt += w
                    o[i] = 10.0 * math.log10(tot / wt) if wt > 0.0 else math.nan


@nb.njit(cache=True, nogil=True)
def overview_rows_2x2(src, src_row0, kinds, j0, out):
    """:func:`overview_rows` where both axes halve exactly (every destination pixel the 2 x 2
    block at (2j, 2i)): the same sums in the same order, without the weights."""
    nb_, rows, dw = out.shape
    for b in range(nb_):
        kind = kinds[b]
        for jj in range(rows):
            y = 2 * (j0 + jj) - src_row0
            for i in range(dw):
                x = 2 * i
                if kind == OVR_NEAREST:
                    out[b, jj, i] = src[b, y, x]
                    continue
                tot = 0.0
                n = 0
                for dy in range(2):
                    for dx in range(2):
                        v = src[b, y + dy, x + dx]
                        if v == v:
                            if kind == OVR_DB:
                                v = 10.0 ** (v / 10.0)
                            tot += v
                            n += 1
                if n > 0:
                    m = tot / n
                    out[b, jj, i] = 10.0 * math.log10(m) if kind == OVR_DB else m
                else:
                    out[b, jj, i] = math.nan


@nb.njit(cache=True, nogil=True)
def float_predictor(words, spp, out):
    """The TIFF floating-point predictor (predictor 3, TIFF Technical Note 3) of a block:
    ``words`` (rows, samples per row) the float32 values' bits as uint32; per row, ``out``
    (rows, 4 x samples, uint8) gets the four byte planes, most significant first, each byte
    then less the byte ``spp`` (samples per pixel) before it in the row (modulo 256)."""
    rows, wc = words.shape
    n = 4 * wc
    planes = np.empty(n, np.uint8)
    for r in range(rows):
        w = words[r]
        for j in range(wc):
            v = w[j]
            planes[j] = np.uint8(v >> np.uint32(24))
            planes[wc + j] = np.uint8(v >> np.uint32(16))
            planes[2 * wc + j] = np.uint8(v >> np.uint32(8))
            planes[3 * wc + j] = np.uint8(v)
        o = out[r]
        for i in range(spp):
            o[i] = planes[i]
        # the difference from a copy, forwards on slices: vectorised (4x the in-place loop)
        cur, prev, dst = planes[spp:], planes[:n - spp], o[spp:]
        for i in range(n - spp):
            dst[i] = np.uint8(cur[i] - prev[i])
