"""Compiled per-pixel loops of the ortho (numba): the interpolated geometry of a tile in one
pass, and the mosaic score. Each replaces a chain of whole-array numpy operations (one
temporary array per step) by one loop over the tile's pixels.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from . import _kernel_cache  # noqa: F401 - the kernel cache, before any kernel

from .kernels import _sized
from .raster_kernels import bilinear_at, node_cells, node_row


@_sized(lambda node_r, node_c, nodes, *a: a[-2] * a[-1])
def interpolated_lut(node_r, node_c, nodes, dem, geoid_offset_m, h0, h1, h2, lines, columns,
                     rows, cols):
    """(line, column) of every pixel of a rows x cols tile, NaN outside the image or without
    a DEM height. ``nodes`` (8, nr, nc) holds at the node pixels (rows ``node_r``, columns
    ``node_c``): the DEM's pixel-centre (column, row) index, then line and column at the
    heights h0, h1, h2 (3 + 3 layers). Per pixel: bilinear in the nodes, the DEM height
    bilinear at the interpolated DEM index (as :func:`sargeo.raster_kernels.bilinear_sample`), and
    the quadratic in height through the three levels."""
    out_l = np.empty((rows, cols))
    out_c = np.empty((rows, cols))
    cj, cw = node_cells(node_c, cols)
    ncn = nodes.shape[2]
    # the pixels of each node interval j: [start[j], start[j + 1])
    start = np.full(ncn, cols, np.int64)
    for k in range(cols - 1, -1, -1):
        start[cj[k]] = k
    for j in range(ncn - 2, -1, -1):
        start[j] = min(start[j], start[j + 1])
    i0 = 1.0 / ((h0 - h1) * (h0 - h2))
    i1 = 1.0 / ((h1 - h0) * (h1 - h2))
    i2 = 1.0 / ((h2 - h0) * (h2 - h1))
    for i in nb.prange(rows):
        q, rw = node_row(node_r, i)
        # the 8 node layers interpolated to this row once; per pixel only along the row,
        # interval by interval (its two nodes' values held while its pixels are computed)
        rv = np.empty((8, ncn))
        for L in range(8):
            for j in range(ncn):
                rv[L, j] = nodes[L, q, j] * (1.0 - rw) + nodes[L, q + 1, j] * rw
        hh = np.empty(cols)
        ol = out_l[i]
        oc = out_c[i]
        for j in range(ncn - 1):
            x0, x1, y0, y1 = rv[0, j], rv[0, j + 1], rv[1, j], rv[1, j + 1]
            for k in range(start[j], start[j + 1]):
                w = cw[k]
                u = 1.0 - w
                hh[k] = bilinear_at(dem, x0 * u + x1 * w, y0 * u + y1 * w)
            la, lb, ma, mb, na, nb_ = rv[2, j], rv[2, j + 1], rv[3, j], rv[3, j + 1], rv[4, j], \
                rv[4, j + 1]
            ca, cb, da, db, ea, eb = rv[5, j], rv[5, j + 1], rv[6, j], rv[6, j + 1], rv[7, j], \
                rv[7, j + 1]
            for k in range(start[j], start[j + 1]):
                w = cw[k]
                u = 1.0 - w
                # no DEM height: NaN, which the inside test below turns into NaN outputs
                h = hh[k] + geoid_offset_m
                a = h - h0
                b = h - h1
                c = h - h2
                w0 = b * c * i0
                w1 = a * c * i1
                w2 = a * b * i2
                ln = w0 * (la * u + lb * w) + w1 * (ma * u + mb * w) + w2 * (na * u + nb_ * w)
                cl = w0 * (ca * u + cb * w) + w1 * (da * u + db * w) + w2 * (ea * u + eb * w)
                inside = ln >= -0.5 and ln <= lines - 0.5 and cl >= -0.5 and cl <= columns - 0.5
                ol[k] = ln if inside else math.nan
                oc[k] = cl if inside else math.nan
    return out_l, out_c


@nb.njit(cache=True, nogil=True)
def _score_row(line, col, row, lines, columns, flat_sign, edge_px, mask, use_mask, out):
    rows, cols = line.shape
    i = np.int64(row)   # prange's index may be unsigned: i - 1 would turn float
    for k in range(cols):
        ln = line[i, k]
        if not ln == ln:
            out[i, k] = math.nan
            continue
        c = col[i, k]
        i0 = i - 1 if i > 0 and line[i - 1, k] == line[i - 1, k] else i
        i1 = i + 1 if i < rows - 1 and line[i + 1, k] == line[i + 1, k] else i
        k0 = k - 1 if k > 0 and line[i, k - 1] == line[i, k - 1] else k
        k1 = k + 1 if k < cols - 1 and line[i, k + 1] == line[i, k + 1] else k
        if i1 == i0 or k1 == k0:
            out[i, k] = 1e-9
            continue
        dl_dr = (line[i1, k] - line[i0, k]) / (i1 - i0)
        dc_dr = (col[i1, k] - col[i0, k]) / (i1 - i0)
        dl_dc = (line[i, k1] - line[i, k0]) / (k1 - k0)
        dc_dc = (col[i, k1] - col[i, k0]) / (k1 - k0)
        det = (dl_dr * dc_dc - dl_dc * dc_dr) * flat_sign
        edge = min(ln + 0.5, lines - 0.5 - ln, c + 0.5, columns - 0.5 - c)
        ramp = min(max(edge / edge_px, 1.0 / edge_px), 1.0)
        s = abs(det) * ramp + 1e-9
        if det < 0 or (use_mask and mask[i, k] > 0):
            s = -s
        out[i, k] = s


@_sized(lambda line, *a: line.size)
def mosaic_score(line, col, lines, columns, flat_sign, edge_px, mask):
    """The mosaic score of every pixel (:func:`sargeo.ortho.mosaic_score`): |det| of the
    map -> image Jacobian by central differences (one-sided at the tile border and next to
    nodata), times the border ramp; negative where the Jacobian's sign is not that of flat
    ground or ``mask`` (same shape, or 0 x 0 for none) is non-zero; NaN without data."""
    rows = line.shape[0]
    out = np.empty(line.shape, dtype=np.float32)
    use_mask = mask.shape[0] == rows
    for i in nb.prange(rows):
        _score_row(line, col, i, lines, columns, flat_sign, edge_px, mask, use_mask, out)
    return out


@nb.njit(cache=True, nogil=True)
def finite_bounds(line, col):
    """(min line, max line, min column, max column) over the finite entries (NaN if none)."""
    lmin = cmin = math.inf
    lmax = cmax = -math.inf
    fl = line.ravel()
    fc = col.ravel()
    for i in range(fl.size):
        a = fl[i]
        if a == a:
            b = fc[i]
            lmin = min(lmin, a)
            lmax = max(lmax, a)
            cmin = min(cmin, b)
            cmax = max(cmax, b)
    if lmin == math.inf:
        return math.nan, math.nan, math.nan, math.nan
    return lmin, lmax, cmin, cmax


#: entries per block of :func:`finite_counts`
FINITE_BLOCK = 1024


@nb.njit(cache=True, nogil=True)
def finite_counts(a):
    """The number of finite entries of ``a`` (1-D) before each block of
    :data:`FINITE_BLOCK` entries, and in all (the last entry): for :func:`finite_indices`."""
    nblk = (a.size + FINITE_BLOCK - 1) // FINITE_BLOCK
    out = np.zeros(nblk + 1, np.int64)
    for b in range(nblk):
        n = 0
        for i in range(b * FINITE_BLOCK, min((b + 1) * FINITE_BLOCK, a.size)):
            v = a[i]
            n += 1 if v - v == 0.0 else 0
        out[b + 1] = out[b] + n
    return out


@nb.njit(cache=True, nogil=True)
def finite_indices(a, counts, ranks):
    """The indices into ``a`` (1-D) of its finite entries of the given ranks (0: the first
    finite entry; ranks below the count of finite entries, in any order, repeats allowed):
    what ``np.flatnonzero(np.isfinite(a))[ranks]`` gives, from ``counts``
    (:func:`finite_counts` of ``a``) and a scan of one block per rank."""
    out = np.empty(ranks.size, np.int64)
    for m in range(ranks.size):
        r = ranks[m]
        b = np.searchsorted(counts, r, side="right") - 1
        n = counts[b]
        for i in range(b * FINITE_BLOCK, min((b + 1) * FINITE_BLOCK, a.size)):
            v = a[i]
            if v - v == 0.0:
                if n == r:
                    out[m] = i
                    break
                n += 1
    return out


@_sized(lambda line, *a: line.size)
def remap_maps(line, col, r0, c0, sr, sc):
    """cv2.remap's (map_x, map_y), float32, of pixel-centre (line, column) in a source window
    starting at (r0, c0) and decimated by (sr, sc); -1 where line is NaN."""
    rows, cols = line.shape
    mx = np.empty((rows, cols), dtype=np.float32)
    my = np.empty((rows, cols), dtype=np.float32)
    for i in nb.prange(rows):
        for k in range(cols):
            a = line[i, k]
            if a == a:
                my[i, k] = (a - r0 + 0.5) / sr - 0.5
                mx[i, k] = (col[i, k] - c0 + 0.5) / sc - 0.5
            else:
                my[i, k] = -1.0
                mx[i, k] = -1.0
    return mx, my


@_sized(lambda line, *a: line.size)
def remap_maps_fixed(line, col, r0, c0, sr, sc):
    """The positions of :func:`remap_maps` as cv2.remap's fixed-point maps (CV_16SC2 whole
    pixels, CV_16UC1 the 1/32-pixel step of each axis), rounded from float64: what OpenCV
    makes of float maps for lanczos, without their float32 rounding, which differs with
    the window's start (and with it, now and then, the step: lanczos values then differed
    by a few percent between tilings). Bilinear and cubic take float maps as they are."""
    rows, cols = line.shape
    whole = np.empty((rows, cols, 2), dtype=np.int16)
    step = np.empty((rows, cols), dtype=np.uint16)
    for i in nb.prange(rows):
        for k in range(cols):
            a = line[i, k]
            fy = -32
            fx = -32
            if a == a:
                fy = int(math.floor(((a - r0 + 0.5) / sr - 0.5) * 32.0 + 0.5))
                fx = int(math.floor(((col[i, k] - c0 + 0.5) / sc - 0.5) * 32.0 + 0.5))
            whole[i, k, 0] = fx >> 5
            whole[i, k, 1] = fy >> 5
            step[i, k] = (fy & 31) * 32 + (fx & 31)
    return whole, step


# --- the mosaic's per-pixel rule (sargeo.production.mosaic), the arithmetic of its array
# form: winners() and the feathering of blend()

@nb.njit(cache=True, nogil=True)
def mosaic_winners(scores, idx, out):
    """Per pixel the scene index ``idx[k]`` of the winning score ``scores[k]`` (k, R, C): the
    highest positive score (the first on a tie); where none is positive, the largest
    magnitude; -1 where no score is finite."""
    n, rows, cols = scores.shape
    for r in range(rows):
        for c in range(cols):
            best, kb = -np.inf, -1
            mag, km = -np.inf, -1
            for k in range(n):
                s = scores[k, r, c]
                if not math.isfinite(s):
                    continue
                if s > 0 and s > best:
                    best, kb = s, k
                if abs(s) > mag:
                    mag, km = abs(s), k
            out[r, c] = idx[kb] if kb >= 0 else (idx[km] if km >= 0 else -1)


#: how a scene's feather weight comes (feather_tile): zero, one, or from its signed distance
FEATHER_ZERO, FEATHER_ONE, FEATHER_DISTANCE = 0, 1, 2


@nb.njit(cache=True, nogil=True)
def feather_tile(vals, ok, sd, modes, winner, feather, out):
    """A feathered mosaic tile, as blend() computes it: per scene k (in order) the weight
    w = clip(0.5 + sd[k] / feather, 0, 1) (float32; 0 or 1 throughout when ``modes[k]`` says
    so) where ``ok[k]``, the values ``vals[k]`` (bands, R, C) summed with it in float64 and
    divided by the summed weights (then float32; NaN without weight); where one scene alone
    has a positive weight, exactly the value of the pixel's ``winner`` (position in
    ``vals``)."""
    n, nb_, rows, cols = vals.shape
    half = np.float32(0.5)
    zero = np.float32(0.0)
    one = np.float32(1.0)
    acc = np.empty(nb_)
    for r in range(rows):
        for c in range(cols):
            acc[:] = 0.0
            wsum = 0.0
            contributors = 0
            for k in range(n):
                if not ok[k, r, c]:
                    continue
                if modes[k] == FEATHER_DISTANCE:
                    w = half + sd[k, r, c] / feather
                    w = min(max(w, zero), one)
                elif modes[k] == FEATHER_ONE:
                    w = one
                else:
                    w = zero
                if w > 0:
                    contributors += 1
                wsum += w
                for b in range(nb_):
                    acc[b] += w * vals[k, b, r, c]
            wk = winner[r, c]
            for b in range(nb_):
                if contributors == 1:
                    out[b, r, c] = vals[wk, b, r, c] if wk >= 0 else np.nan
                elif wsum > 0:
                    out[b, r, c] = np.float32(acc[b] / wsum)
                else:
                    out[b, r, c] = np.nan
