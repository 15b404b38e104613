"""The block mosaic: per output pixel the scene the mosaic rule prefers, feathered across the
seams, optionally radiometrically balanced; assembled tile by tile from the scene tile files.

The rule (README, "The mosaic"): among the scenes with data at a pixel, those whose mapping
does not fold there (no layover; no layover or shadow by the mask where it is computed) come
first; among them the highest score wins, the score being the number of radar samples per
output pixel (the finest local ground resolution: Small 2012, local resolution weighting),
lowered within 64 radar pixels of each image border. Seams are where the winner changes; a
seam is feathered over ``feather_px`` output pixels (linear weights across it, each side
``feather_px / 2``); away from seams, and wherever one scene alone has data, the mosaic pixel
is that scene's ortho pixel (times its gain with ``balance``).
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..geocode.grid import Tile
from ..ortho.tile import EDGE_PX  # noqa: F401 (EDGE_PX: the rule, documented here)


def _read_region(job, scene_index: int, r0: int, c0: int, rows: int, cols: int, bands):
    """Bands (1-based) of scene ``scene_index`` over block pixels [r0, r0+rows) x
    [c0, c0+cols), from its tiles (their raw values where they have them); NaN where it has
    none. A region inside one tile is one read."""
    from rasterio.windows import Window
    from ..io.cog import read_tile
    from ..io.cog_direct import raw_path
    w = job.windows[scene_index]
    dtype = np.complex64 if job_dtype(job, scene_index) == "complex64" else np.float32
    out = None
    for t in w.tiles:
        rr0, rr1 = max(r0, t.row0), min(r0 + rows, t.row0 + t.rows)
        cc0, cc1 = max(c0, t.col0), min(c0 + cols, t.col0 + t.cols)
        if rr1 <= rr0 or cc1 <= cc0:
            continue
        path = job.tile_path(scene_index, t)
        raw = raw_path(path)
        if raw.exists():
            a = np.load(raw, mmap_mode="r")
            b0 = bands[0] - 1
            sel = (slice(b0, b0 + len(bands)) if list(bands) == list(range(b0 + 1, b0 + 1 +
                                                                                 len(bands)))
                   else [b - 1 for b in bands])
            part = a[sel, rr0 - t.row0:rr1 - t.row0, cc0 - t.col0:cc1 - t.col0]
            if (rr0, rr1, cc0, cc1) == (r0, r0 + rows, c0, c0 + cols):
                return np.array(part, dtype=dtype)   # the region is this tile's
        else:
            win = Window(cc0 - t.col0, rr0 - t.row0, cc1 - cc0, rr1 - rr0)
            part = read_tile(path, bands, win)
        if out is None:
            out = np.full((len(bands), rows, cols), np.nan, dtype=dtype)
        out[:, rr0 - r0:rr1 - r0, cc0 - c0:cc1 - c0] = part
    if out is None:
        out = np.full((len(bands), rows, cols), np.nan, dtype=dtype)
    return out


_LAYOUTS: dict = {}


def job_layout(job, scene_index: int):
    key = (job.work_dir, scene_index, job.rasters[scene_index])
    if key not in _LAYOUTS:
        from .job import scene_layout
        _LAYOUTS[key] = scene_layout(job, scene_index)
    return _LAYOUTS[key]


def job_dtype(job, scene_index: int) -> str:
    return job_layout(job, scene_index).dtype


def scenes_at(job, tile: Tile, halo: int = 0):
    """Indices of the scenes with a tile file within ``halo`` pixels of ``tile``."""
    out = []
    r0, r1 = tile.row0 - halo, tile.row0 + tile.rows + halo
    c0, c1 = tile.col0 - halo, tile.col0 + tile.cols + halo
    for w in job.windows:
        if w.row0 >= r1 or w.row0 + w.rows <= r0 or w.col0 >= c1 or w.col0 + w.cols <= c0:
            continue
        if any(t.row0 < tile.row0 + tile.rows + halo and t.row0 + t.rows > tile.row0 - halo
               and t.col0 < tile.col0 + tile.cols + halo and t.col0 + t.cols > tile.col0 - halo
               for t in w.tiles):
            out.append(w.index)
    return out


def _gather(job, tile: Tile, halo: int):
    """(scene indices, values (n, bands, R, C), scores (n, R, C), region origin) over the
    tile grown by ``halo`` (clipped to the grid)."""
    g = job.grid
    r0, c0 = max(tile.row0 - halo, 0), max(tile.col0 - halo, 0)
    r1 = min(tile.row0 + tile.rows + halo, g.height)
    c1 = min(tile.col0 + tile.cols + halo, g.width)
    idx = scenes_at(job, tile, halo)
    vals, scores = [], []
    for s in idx:
        nb = job_layout(job, s).image_bands
        a = _read_region(job, s, r0, c0, r1 - r0, c1 - c0,
                         list(range(1, nb + 1)) + [job_layout(job, s).count + 1])
        vals.append(a[:nb])
        scores.append(a[nb].real.astype(np.float32))
    return idx, vals, scores, (r0, c0, r1, c1)


def winners(scores) -> np.ndarray:
    """Per pixel the position (in ``scores``) of the winning scene, -1 where none has data:
    the highest positive score; where no score is positive (layover everywhere), the
    largest magnitude."""
    s = np.stack(scores)
    has = np.isfinite(s)
    good = np.where(has & (s > 0), s, -np.inf)
    w = np.argmax(good, axis=0)
    none_good = ~np.isfinite(np.max(good, axis=0))
    if none_good.any():
        mag = np.where(has, np.abs(s), -np.inf)
        w = np.where(none_good, np.argmax(mag, axis=0), w)
    return np.where(has.any(axis=0), w, -1)


def _signed_distance(region: np.ndarray) -> np.ndarray:
    """Distance (px) of every pixel from the boundary of ``region``: positive inside, negative
    outside, +-0.5 next to the boundary."""
    import cv2
    inside = cv2.distanceTransform(region.astype(np.uint8), cv2.DIST_L2, 5)
    outside = cv2.distanceTransform((~region).astype(np.uint8), cv2.DIST_L2, 5)
    return np.where(region, inside - 0.5, 0.5 - outside)


def blend(vals, scores, feather_px: float):
    """Mosaic values (bands, R, C) and the winner positions (R, C) from the scenes' values and
    scores over one region."""
    win = winners(scores)
    n = len(vals)
    shape = win.shape
    nb = vals[0].shape[0] if n else 0
    out = np.full((nb,) + shape, np.nan, dtype=np.float32)
    if n == 0:
        return out, win
    if feather_px <= 0 or n == 1:
        for k in range(n):
            sel = win == k
            out[:, sel] = vals[k][:, sel]
        return out, win
    acc = np.zeros((nb,) + shape)
    wsum = np.zeros(shape)
    contributors = np.zeros(shape, np.int32)
    for k in range(n):
        valid = np.isfinite(scores[k]) & np.isfinite(vals[k][0])
        region = win == k
        if not region.any() and not valid.any():
            continue
        w = np.clip(0.5 + _signed_distance(region) / feather_px, 0.0, 1.0) * valid
        v = np.where(valid, vals[k], 0.0)
        acc += w * v
        wsum += w
        contributors += w > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        mixed = (acc / wsum).astype(np.float32)
    out = np.where(wsum > 0, mixed, np.nan).astype(np.float32)
    # one contributor: exactly its value (no rounding through the weights)
    single = contributors == 1
    for k in range(n):
        sel = single & (win == k)
        if sel.any():
            out[:, sel] = vals[k][:, sel]
    return out, win


def value_kind(job) -> str:
    """How pixel values relate to dB: 'db' (already dB), 'power' (calibrated power) or
    'amplitude' (digital numbers, taken as amplitudes)."""
    if job.options.db:
        return "db"
    return "power" if job.options.radiometry != "dn" else "amplitude"


def to_db_values(v, kind):
    with np.errstate(divide="ignore", invalid="ignore"):
        if kind == "db":
            return v
        a = np.abs(v).astype(np.float64)
        return np.where(a > 0, (20.0 if kind == "amplitude" else 10.0) * np.log10(a), np.nan)


def apply_gain(v, gain_db, kind):
    if gain_db == 0.0:
        return v
    if kind == "db":
        return v + gain_db
    return v * 10 ** (gain_db / (20.0 if kind == "amplitude" else 10.0))


def winner_path(job, row0: int):
    from pathlib import Path
    return Path(job.work_dir) / "winners" / f"r{row0:07d}.npy"


def winner_row(job, row0: int) -> dict:
    """The first pass of the mosaic: the winning scene (index into the job's scenes; -1 where
    none has data) of every pixel of one row of mosaic tiles, from the scores of the scenes
    with a tile there (one read each), written atomically as one file. The winner of a pixel
    depends on that pixel's scores alone, so a mosaic tile's seams near its border come from
    the winner rows around it (:func:`mosaic_tile`), not from every scene's neighbouring
    tiles."""
    from ..io.atomic import atomic_path
    from ..ortho_kernels import mosaic_winners
    t0 = time.perf_counter()
    g = job.grid
    ts = job.options.tile_size
    rows = min(ts, g.height - row0)
    win = np.full((rows, g.width), -1, np.int16 if len(job.windows) < 32767 else np.int32)
    for c0 in range(0, g.width, ts):
        tile = Tile(row0, c0, rows, min(ts, g.width - c0))
        idx = scenes_at(job, tile, 0)
        if not idx:
            continue
        scores = np.empty((len(idx), tile.rows, tile.cols), np.float32)
        for k, s in enumerate(idx):
            scores[k] = _read_region(job, s, tile.row0, tile.col0, tile.rows, tile.cols,
                                     [job_layout(job, s).count + 1])[0].real
        out = np.empty((tile.rows, tile.cols), np.int32)
        mosaic_winners(scores, np.asarray(idx, np.int32), out)   # winners(), compiled
        win[:, c0:c0 + tile.cols] = out
    path = winner_path(job, row0)
    with atomic_path(path, suffix=".npy", clean=False) as tmp:
        with open(tmp, "wb") as f:
            np.save(f, win)
    return dict(row0=row0, seconds=time.perf_counter() - t0)


def _winners_around(job, r0: int, c0: int, r1: int, c1: int) -> np.ndarray:
    """The winner map over block pixels [r0, r1) x [c0, c1) from the winner rows."""
    out = np.full((r1 - r0, c1 - c0), -1, np.int32)
    ts = job.options.tile_size
    for tr in range(r0 // ts * ts, r1, ts):
        a = np.load(winner_path(job, tr), mmap_mode="r")
        rr0, rr1 = max(r0, tr), min(r1, tr + a.shape[0])
        out[rr0 - r0:rr1 - r0] = a[rr0 - tr:rr1 - tr, c0:c1]
    return out


def mosaic_layout(job, want_source: bool):
    """The mosaic COG's direct layout (:func:`sargeo.production.job.direct_layout`) or None:
    band interleaved (each band's blocks compressed on their own: the image band of a tile
    that is one scene's tile is that tile's blocks, and a source band apart from the image
    compresses to almost nothing)."""
    from .job import direct_layout
    g = job.grid
    return direct_layout(g.width, g.height, job_layout(job, 0).image_bands + want_source,
                         "float32", job.options, interleave="band")


def _reusable(job, scene_index: int, lay) -> bool:
    """Whether the blocks of scene ``scene_index``'s tile files can stand for the mosaic's
    image band over the same tile: one band, compressed alike on the same block grid."""
    from .job import cog_layout
    s = cog_layout(job, scene_index, job_layout(job, scene_index))
    return (lay is not None and s is not None and s.bands == 1 and s.block == lay.block
            and s.compress == lay.compress)


def mosaic_tile(job, tile: Tile, feather_px: float, gains, want_source: bool, out_path):
    """Compute one mosaic tile (image bands, then ``source`` if asked) and write its tile file
    atomically: the seams around it from the winner rows of :func:`winner_row` (the tile
    grown by the feather's reach), then each scene that wins somewhere there read once (its
    own tile; the others have no weight in the tile). The same pixels as :func:`blend` over
    the grown region gives inside the tile. Where the tile is one scene's tile unchanged,
    the mosaic's image band takes that tile's compressed blocks."""
    t0 = time.perf_counter()
    g = job.grid
    halo = int(math.ceil(feather_px / 2)) + 1 if feather_px > 0 else 0
    r0, c0 = max(tile.row0 - halo, 0), max(tile.col0 - halo, 0)
    r1 = min(tile.row0 + tile.rows + halo, g.height)
    c1 = min(tile.col0 + tile.cols + halo, g.width)
    nb = job_layout(job, 0).image_bands
    kind = value_kind(job)
    win_all = _winners_around(job, r0, c0, r1, c1)
    ys = slice(tile.row0 - r0, tile.row0 - r0 + tile.rows)
    xs = slice(tile.col0 - c0, tile.col0 - c0 + tile.cols)
    win = win_all[ys, xs]
    # scenes with a tile here and a winning pixel in the grown region: a scene that wins
    # nowhere there has zero weight everywhere in the tile
    counts = np.bincount(win_all.ravel() + 1, minlength=len(job.windows) + 1)
    winning = set((np.flatnonzero(counts) - 1).tolist())    # -1: no scene
    idx = [s for s in scenes_at(job, tile, 0) if s in winning]
    direct = feather_px <= 0 or len(idx) <= 1
    vals, valid = [], []
    for s in idx:
        bands = list(range(1, nb + 1)) + ([] if direct else [job_layout(job, s).count + 1])
        a = _read_region(job, s, tile.row0, tile.col0, tile.rows, tile.cols, bands)
        v = a[:nb]
        if gains is not None:
            v = apply_gain(v, float(gains[s]), kind).astype(np.float32)
        vals.append(v)
        if not direct:
            valid.append(np.isfinite(a[nb].real) & np.isfinite(v[0]))
    out = np.full((nb, tile.rows, tile.cols), np.nan, np.float32)
    if direct:
        for s, v in zip(idx, vals):
            np.copyto(out, v, where=(win == s)[None])
    else:
        # blend()'s arithmetic (float32 weights, float64 sums), compiled; the distance
        # transforms only for scenes whose region has a border around the tile
        from ..ortho_kernels import FEATHER_DISTANCE, FEATHER_ONE, feather_tile
        n = len(idx)
        sd = np.zeros((n, tile.rows, tile.cols), np.float32)
        modes = np.empty(n, np.int64)
        for k, s in enumerate(idx):
            region = win_all == s
            if region.all():
                modes[k] = FEATHER_ONE
            else:
                modes[k] = FEATHER_DISTANCE
                sd[k] = _signed_distance(region)[ys, xs]
        pos = np.full(len(job.windows) + 1, -1, np.int64)
        pos[np.asarray(idx)] = np.arange(n)
        feather_tile(np.stack(vals), np.stack(valid), sd, modes,
                     np.ascontiguousarray(pos[win]), np.float32(feather_px), out)
    data = out
    if want_source:
        src = np.where(win >= 0, win, np.nan).astype(np.float32)
        data = np.concatenate([data, src[None]])
    data = np.ascontiguousarray(data, dtype=np.float32)
    lay = mosaic_layout(job, want_source)
    if lay is not None:
        from ..io.cog_direct import write_tile_blocks
        reuse = None
        if (nb == 1 and len(idx) == 1 and gains is None and _reusable(job, idx[0], lay)
                and np.array_equal(out.view(np.uint32), vals[0].view(np.uint32))):
            reuse = {0: job.tile_path(idx[0], tile)}   # bit for bit that tile's band
        write_tile_blocks(out_path, data, lay, reuse=reuse)
    else:
        from ..io.cog import write_tile
        write_tile(out_path, data)
    return dict(row0=tile.row0, col0=tile.col0, pixels=tile.rows * tile.cols,
                data_pixels=int(np.isfinite(data[0]).sum()), seconds=time.perf_counter() - t0)


def overlap_stats(job, tile: Tile, step: int = 2):
    """Sums for the gain adjustment over one tile: for every pair of scenes with data and no
    layover at the same pixels (every ``step``-th pixel), the count and the sum of their dB
    differences (dB of band 1: 20 log10 of digital numbers, taken as amplitudes; 10 log10 of
    calibrated power; dB values as they are)."""
    idx, vals, scores, _ = _gather(job, tile, 0)
    out = []
    db = []
    kind = value_kind(job)
    for v, s in zip(vals, scores):
        d = to_db_values(v[0][::step, ::step], kind)
        ok = np.isfinite(d) & np.isfinite(s[::step, ::step]) & (s[::step, ::step] > 0)
        db.append(np.where(ok, d, np.nan))
    for i in range(len(idx)):
        for j in range(i + 1, len(idx)):
            both = np.isfinite(db[i]) & np.isfinite(db[j])
            n = int(both.sum())
            if n:
                out.append((idx[i], idx[j], n, float((db[i][both] - db[j][both]).sum())))
    return out


def solve_gains(n_scenes: int, stats, min_pixels: int = 500) -> np.ndarray:
    """One gain per scene (dB) by least squares on the pairwise mean differences
    (g_i - g_j = -(mean dB_i - mean dB_j), weighted by the pixel count), the gains of each
    connected set of scenes summing to zero."""
    import scipy.sparse as sp
    import scipy.sparse.csgraph as csg
    pairs: dict = {}
    for i, j, n, s in stats:
        a = pairs.setdefault((i, j), [0, 0.0])
        a[0] += n
        a[1] += s
    pairs = {k: v for k, v in pairs.items() if v[0] >= min_pixels}
    gains = np.zeros(n_scenes)
    if not pairs:
        return gains
    ij = np.array(list(pairs.keys()))
    cnt = np.array([v[0] for v in pairs.values()], float)
    mean = np.array([v[1] for v in pairs.values()]) / cnt
    adj = sp.coo_matrix((np.ones(len(ij)), (ij[:, 0], ij[:, 1])), shape=(n_scenes,) * 2)
    ncomp, label = csg.connected_components(adj, directed=False)
    w = np.sqrt(cnt / cnt.max())
    rows = len(ij) + ncomp
    a = np.zeros((rows, n_scenes))
    b = np.zeros(rows)
    a[np.arange(len(ij)), ij[:, 0]] = w
    a[np.arange(len(ij)), ij[:, 1]] = -w
    b[:len(ij)] = -mean * w
    for c in range(ncomp):
        a[len(ij) + c, label == c] = 1.0
    gains = np.linalg.lstsq(a, b, rcond=None)[0]
    return gains
