"""Cloud Optimized GeoTIFFs written in their final layout from tiles computed elsewhere, with no
second pass over the full resolution.

Whoever computes a tile (a worker) writes it twice: its blocks compressed exactly as they go
into the COG (a small TIFF of whole COG blocks that sargeo writes, :func:`write_tile_blocks`)
and its raw values (``.npy``, which the overviews and the mosaic read). Assembling the COG
(:func:`assemble`) then computes the overview levels from the raw tiles, strip by strip as
GDAL's COG driver does (level k from level k - 1, sizes halved and rounded down, averages
weighted by the overlap of the pixel footprints, nodata left out; nearest for layer bands; dB
bands averaged as linear power), compresses them (:func:`encode_blocks`: deflate by sargeo
itself, the other codecs by GDAL), and
writes GDAL's COG layout: the ghost header (``LAYOUT=IFDS_BEFORE_DATA``, block leaders and
trailers), every IFD first (full resolution, then the overviews), then the blocks of the
smallest overview ... the largest, then the full-resolution blocks, copied byte for byte from
the tile files. The georeferencing and metadata tags are GDAL's own, taken from a one-pixel
GeoTIFF that GDAL writes with the same CRS, transform, tags and band descriptions.

Full-resolution pixels are the tiles' values bit for bit (lossless codecs); overviews equal
GDAL's to float rounding. Valid under ``rio cogeo validate``.
"""

from __future__ import annotations

import functools
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from . import tiff
from .atomic import atomic_path
from .cog import COMPRESS, block_size

#: GTiff creation options of the blocks per --compress choice (those of sargeo.io.cog.COMPRESS)
GTIFF_COMPRESS = {"deflate": {"compress": "deflate", "zlevel": 1},
                  "zstd": {"compress": "zstd", "zstd_level": 1},
                  "lzw": {"compress": "lzw"},
                  "none": {}}

#: GDAL's metadata (its tags() as XML)
GDAL_METADATA_TAG = 42112
#: tags of the full-resolution IFD that come from GDAL's one-pixel template
GEO_TAGS = (33550, 33922, 34264, 34735, 34736, 34737, 42112)
NODATA_TAG = 42113
#: tags of the tile files' IFD that describe the block encoding (the same in every level)
CODING_TAGS = (tiff.BITS_PER_SAMPLE, tiff.COMPRESSION, tiff.PHOTOMETRIC,
               tiff.SAMPLES_PER_PIXEL, tiff.PLANAR_CONFIG, tiff.PREDICTOR, tiff.EXTRA_SAMPLES,
               tiff.SAMPLE_FORMAT)

#: compressed blocks of :meth:`CogBuilder.add` held in memory up to this many bytes, the rest
#: spilled to a file in the work folder (memory stays bounded; most outputs need no spill)
MEMORY_BLOCKS = 512 << 20

#: files from this size on are BigTIFF
BIGTIFF_FROM = 2 ** 32 - 1024

GHOST = ("LAYOUT=IFDS_BEFORE_DATA\nBLOCK_ORDER=ROW_MAJOR\nBLOCK_LEADER=SIZE_AS_UINT4\n"
         "BLOCK_TRAILER=LAST_4_BYTES_REPEATED\nKNOWN_INCOMPATIBLE_EDITION=NO\n ")


@dataclass(frozen=True)
class CogLayout:
    """The block structure of one COG: full-resolution size, bands, block size, compression,
    interleave ('pixel': one block holds every band; 'band': one block per band, the blocks
    of each level band after band), and the overview level sizes (GDAL's OVERVIEWS=AUTO:
    halved, rounded down, until the level fits one block)."""

    width: int
    height: int
    bands: int
    compress: str
    block: int
    interleave: str = "pixel"

    @property
    def planes(self) -> int:
        """Blocks per block position: the bands with 'band' interleave, else 1."""
        return self.bands if self.interleave == "band" else 1

    @property
    def levels(self) -> list:
        """(width, height) of every overview level, largest first."""
        out = []
        w, h = self.width, self.height
        k = 1
        while max(w, h) > self.block:
            w, h = max(self.width >> k, 1), max(self.height >> k, 1)
            out.append((w, h))
            k += 1
        return out

    def blocks(self, w: int, h: int):
        return -(-w // self.block), -(-h // self.block)

    def profile(self, width: int, height: int, count: Optional[int] = None) -> dict:
        """rasterio profile of a GTiff whose blocks are this COG's blocks."""
        p = dict(driver="GTiff", width=width, height=height, count=count or self.bands,
                 dtype="float32", tiled=True, blockxsize=self.block, blockysize=self.block,
                 interleave=self.interleave if (count or self.bands) > 1 else "pixel",
                 **GTIFF_COMPRESS[self.compress])
        if self.compress != "none":
            p["predictor"] = 3
        return p


def layout_for(width: int, height: int, bands: int, compress: str,
               interleave: str = "pixel") -> CogLayout:
    if compress not in COMPRESS:
        from ..errors import InputError
        raise InputError("--compress", "value", "one of " + ", ".join(COMPRESS), got=compress)
    return CogLayout(int(width), int(height), int(bands), compress, block_size(width, height),
                     interleave if bands > 1 else "pixel")


def raw_path(block_path) -> Path:
    """The raw (``.npy``) twin of a tile's block file."""
    p = Path(block_path)
    return p.with_suffix(".npy")


def ref_path(block_path) -> Path:
    """The plane references of a tile that takes some of its blocks from other tile files
    (:func:`write_tile_blocks` with ``reuse``)."""
    return Path(block_path).with_suffix(".ref.json")


def tile_done(block_path) -> bool:
    """Whether a tile written by :func:`write_tile_blocks` is complete."""
    p = Path(block_path)
    return (p.is_file() and p.stat().st_size > 0) or ref_path(p).is_file()


def write_tile_blocks(path, data: np.ndarray, layout: CogLayout, raw: Optional[np.ndarray] = None,
                      tags: Optional[dict] = None, reuse: Optional[dict] = None):
    """Write one tile: ``raw`` (default ``data``; float32 (bands, rows, cols)) as the
    ``.npy`` twin, then ``data`` (the COG's bands) as whole COG blocks (padded with NaN),
    compressed with the layout's options, with ``tags``; both atomically, the block file
    last (a tile whose block file exists is complete).

    ``reuse`` {plane: block file}: plane ``plane``'s blocks (a band of a 'band' layout, or
    the one plane of a one-band layout) are those of the one-plane tile file given, whose
    values are this tile's values of that plane bit for bit, compressed with the same
    options on the same block grid (the caller's guarantee); they are not compressed again.
    The other planes go to a block file of their own and a reference file (:func:`ref_path`,
    written last) lists where each plane's blocks are."""
    data = np.asarray(data, dtype=np.float32)
    raw = data if raw is None else np.asarray(raw, dtype=np.float32)
    # the raw twin needs no atomic rename: it is complete before the block file exists
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(raw_path(path), "wb") as f:
        np.save(f, np.ascontiguousarray(raw))
    if reuse:
        import json
        rest = [q for q in range(layout.planes) if q not in reuse]
        own = Path(path).with_suffix(".planes.tif")
        if rest:
            sub = layout if len(rest) == layout.planes else CogLayout(
                layout.width, layout.height, len(rest), layout.compress, layout.block,
                layout.interleave)
            per = data.shape[0] // layout.planes
            write_tile_blocks(own, np.concatenate([data[q * per:(q + 1) * per] for q in rest]),
                              sub, raw=data[:0], tags=tags)
            raw_path(own).unlink()
        planes = [[str(reuse[q]), 0] if q in reuse else [str(own), rest.index(q)]
                  for q in range(layout.planes)]
        with atomic_path(ref_path(path), suffix=".json", clean=False) as tmp:
            tmp.write_text(json.dumps({"planes": planes}))
        return
    # the blocks as the COG holds them (padded with NaN to whole blocks), in a TIFF that
    # sargeo writes around them
    b = layout.block
    pr, pc = -(-data.shape[1] // b) * b, -(-data.shape[2] // b) * b
    with atomic_path(path, suffix=".tif", clean=False) as tmp:
        _write_block_tiff(tmp, encode_blocks(data, layout), coding_tags(layout, data.shape[0]),
                          pc, pr, b, tags)


def coding_tags(layout: CogLayout, bands: Optional[int] = None) -> dict:
    """GDAL's block-encoding tags (:data:`CODING_TAGS`) of the layout's blocks (of ``bands``
    bands, default the layout's)."""
    return _coding_tags(bands or layout.bands, layout.interleave, layout.compress,
                        layout.block)


@functools.lru_cache(maxsize=32)
def _coding_tags(bands: int, interleave: str, compress: str, block: int) -> dict:
    """:func:`coding_tags`, from one block that GDAL writes in memory."""
    import io

    from rasterio.io import MemoryFile
    lay = CogLayout(block, block, bands, compress, block, interleave)
    with MemoryFile() as mf:
        with mf.open(transform=_placeholder(), **lay.profile(block, block, bands)) as ds:
            ds.write(np.zeros((bands, block, block), np.float32))
        buf = mf.read()
    ifd = tiff.read_ifds(io.BytesIO(buf))[0]
    return {k: v for k, v in ifd.items() if k in CODING_TAGS}


def _write_block_tiff(path, blocks, coding: dict, width: int, height: int, block: int,
                      tags: Optional[dict]):
    """A tiled TIFF (classic, little-endian) of compressed ``blocks`` (in the order of
    :func:`encode_blocks`) with the encoding tags ``coding``, and ``tags`` as GDAL's
    metadata (GDAL_METADATA, read back by rasterio's ``tags()``)."""
    from xml.sax.saxutils import escape, quoteattr
    ifd = dict(coding)
    dim = tiff.SHORT if max(width, height) < 65536 else tiff.LONG
    ifd[tiff.IMAGE_WIDTH] = tiff.tag(dim, [width])
    ifd[tiff.IMAGE_LENGTH] = tiff.tag(dim, [height])
    ifd[tiff.TILE_WIDTH] = tiff.tag(tiff.SHORT, [block])
    ifd[tiff.TILE_LENGTH] = tiff.tag(tiff.SHORT, [block])
    ifd[tiff.TILE_BYTE_COUNTS] = tiff.tag(tiff.LONG, [len(k) for k in blocks])
    ifd[tiff.TILE_OFFSETS] = tiff.tag(tiff.LONG, [0] * len(blocks))
    if tags:
        # as GDAL writes it: each value XML-escaped, then escaped again by the serialiser;
        # UTF-8
        items = "".join(f"  <Item name={quoteattr(str(k))}>{escape(escape(str(v)))}</Item>\n"
                        for k, v in tags.items())
        xml = f"<GDALMetadata>\n{items}</GDALMetadata>\n".encode("utf-8") + b"\0"
        ifd[GDAL_METADATA_TAG] = tiff.Tag(tiff.ASCII, len(xml), xml)
    at = 8 + tiff.ifd_size(ifd, False)
    at += at % 2
    offsets = []
    for k in blocks:
        offsets.append(at)
        at += len(k)
    ifd[tiff.TILE_OFFSETS] = tiff.tag(tiff.LONG, offsets)
    head = b"II" + struct.pack("<HI", 42, 8) + tiff.encode_ifd(ifd, 8, False)
    with open(path, "wb") as f:
        f.write(head + b"\0" * (offsets[0] - len(head) if offsets else 0))
        for k in blocks:
            f.write(k)


def read_raw(path, bands=None) -> np.ndarray:
    """A tile's raw values (bands, rows, cols) from its block file's ``.npy`` twin (``bands``:
    0-based indices, default all)."""
    a = np.load(raw_path(path), mmap_mode="r")
    return np.array(a if bands is None else a[list(bands)])


class _Pyramid:
    """The overview levels of an image fed as strips of whole rows, top to bottom; each level
    compresses its rows in whole block rows (:func:`encode_blocks`) into one spill file."""

    def __init__(self, layout: CogLayout, kinds, folder: Path):
        from .. import raster_kernels as rk
        self.kinds = np.asarray(kinds, np.int64)
        self.levels = []
        self.layout = layout
        # every level's blocks, compressed as they are complete, in one spill file
        self.spill_path = Path(folder) / "levels.bin"
        self.spill = open(self.spill_path, "wb")
        src_w, src_h = layout.width, layout.height
        for k, (w, h) in enumerate(layout.levels, start=1):
            y = rk.overview_axis(src_h, h)
            # the source rows each destination row needs (weights and nearest pick)
            need = np.maximum(y[0] + np.count_nonzero(y[1], axis=1), y[2] + 1)
            self.levels.append(dict(
                w=w, h=h, src_h=src_h, blocks=[[] for _ in range(layout.planes)],
                x=rk.overview_axis(src_w, w), y=y, need=np.maximum.accumulate(need),
                halves=(src_w == 2 * w and src_h == 2 * h),
                buf=None, buf_row0=0, fed=0, next_row=0, out=[], out_row0=0))
            src_w, src_h = w, h
        self.block = layout.block

    def kept(self) -> np.ndarray:
        """The full-resolution rows kept for the rows still to come (bands, k, width): what
        the next strip may begin with (``feed(..., head=k)``) instead of being joined to."""
        L = self.levels[0]
        if L["buf"] is None:
            return np.zeros((len(self.kinds), 0, self.layout.width), np.float32)
        return L["buf"]

    def feed(self, strip: np.ndarray, last: bool = False, level: int = 0, head: int = 0):
        """Source rows ``strip`` (bands, n, width) of level ``level`` (0: full resolution),
        following the rows fed before; its first ``head`` rows are the rows :meth:`kept`
        (level 0)."""
        if level >= len(self.levels):
            return
        from .. import raster_kernels as rk
        L = self.levels[level]
        if head:
            L["buf"] = strip              # buf_row0 stays: the strip begins with the kept rows
        elif L["buf"] is None or L["buf"].shape[1] == 0:
            L["buf"] = strip
            L["buf_row0"] = L["fed"]
        else:
            L["buf"] = np.concatenate([L["buf"], strip], axis=1)
        L["fed"] += strip.shape[1] - head
        have = L["buf_row0"] + L["buf"].shape[1]
        ylo, wy, ynear = L["y"]
        j0 = L["next_row"]
        if last and have == L["src_h"]:
            j1 = L["h"]
        else:
            j1 = max(j0, int(np.searchsorted(L["need"], have, side="right")))
        if j1 > j0:
            out = np.empty((strip.shape[0], j1 - j0, L["w"]), np.float32)
            if L["halves"]:
                rk.overview_rows_2x2(L["buf"], L["buf_row0"], self.kinds, j0, out)
            else:
                rk.overview_rows(L["buf"], L["buf_row0"], ylo, wy, ynear, L["x"][0], L["x"][1],
                                 L["x"][2], self.kinds, j0, out)
            L["next_row"] = j1
            self._emit(level, out, last and j1 == L["h"])
            self.feed(out, last and j1 == L["h"], level + 1)
        # keep the source rows that rows still to come may need
        if L["next_row"] < L["h"]:
            keep = min(int(ylo[L["next_row"]]), int(ynear[L["next_row"]]))
            drop = keep - L["buf_row0"]
            if drop > 0:
                L["buf"] = L["buf"][:, drop:]
                L["buf_row0"] = keep
        else:
            L["buf"] = L["buf"][:, :0]

    def _emit(self, level: int, rows: np.ndarray, last: bool):
        """Collect a level's rows; compress them in whole block rows."""
        L = self.levels[level]
        L["out"].append(rows)
        n = sum(r.shape[1] for r in L["out"])
        if n >= self.block or (last and n):
            a = np.concatenate(L["out"], axis=1) if len(L["out"]) > 1 else L["out"][0]
            k = n if last else (n // self.block) * self.block
            blocks = encode_blocks(a[:, :k], self.layout)
            per = len(blocks) // self.layout.planes
            for q in range(self.layout.planes):
                for blk in blocks[q * per:(q + 1) * per]:
                    L["blocks"][q].append((self.spill.tell(), len(blk)))
                    self.spill.write(blk)
            L["out_row0"] += k
            L["out"] = [a[:, k:]] if k < n else []

    def close(self):
        """(spill file, block offsets, block byte counts) of every level, its blocks in the
        order of its IFD (plane after plane, each row-major)."""
        out = []
        for k, L in enumerate(self.levels):
            if L["out"]:
                rest = np.concatenate(L["out"], axis=1)
                L["out"] = []
                self._emit(k, rest, True)
            refs = [r for plane in L["blocks"] for r in plane]
            out.append((str(self.spill_path), np.array([r[0] for r in refs], np.int64),
                        np.array([r[1] for r in refs], np.int64)))
        self.spill.close()
        return out


def _template_tags(folder: Path, crs_wkt, transform, tags, descriptions, bands) -> dict:
    """GDAL's georeferencing, metadata and nodata tags for an output (from a one-pixel GeoTIFF
    written with the same CRS, transform, tags and band descriptions)."""
    import rasterio
    path = folder / "template.tif"
    with rasterio.open(path, "w", driver="GTiff", width=1, height=1, count=bands,
                       dtype="float32", crs=crs_wkt, transform=transform, nodata=np.nan) as ds:
        if tags:
            ds.update_tags(**{str(k): str(v) for k, v in tags.items()})
        for i, d in enumerate(descriptions, start=1):
            ds.set_band_description(i, d)
    ifd = tiff.read_ifds(path)[0]
    path.unlink()
    return {k: v for k, v in ifd.items() if k in GEO_TAGS or k == NODATA_TAG}


def _blocks_of(path) -> tuple:
    """(IFD, offsets, byte counts) of a GTiff of blocks."""
    ifd = tiff.read_ifds(path)[0]
    off, cnt = tiff.tile_index(ifd)
    return ifd, off, cnt


def tile_blocks(path) -> list:
    """(file, offset, byte count) of every block of a tile written by
    :func:`write_tile_blocks`, plane after plane, each plane's blocks row-major."""
    rp = ref_path(path)
    if not rp.is_file():
        _, off, cnt = _blocks_of(path)
        return [(str(path), int(o), int(c)) for o, c in zip(off, cnt)]
    import json
    out, files = [], {}
    for f, q in json.loads(rp.read_text())["planes"]:
        if f not in files:
            ifd, off, cnt = _blocks_of(f)
            n = int(ifd[tiff.PLANAR_CONFIG].values()[0]) if tiff.PLANAR_CONFIG in ifd else 1
            planes = int(ifd[tiff.SAMPLES_PER_PIXEL].values()[0]) if n == 2 else 1
            files[f] = (off.reshape(planes, -1), cnt.reshape(planes, -1))
        off, cnt = files[f]
        out += [(f, int(o), int(c)) for o, c in zip(off[q], cnt[q])]
    return out


class CogBuilder:
    """A COG built from its tiles in row-major order (tile rows top to bottom), each given
    once: as a tile file (:func:`write_tile_blocks`: its blocks are copied, its raw values
    read for the overviews) or as values in memory (compressed here, by GDAL, in a
    background thread while the caller computes the next tile). Each finished row of tiles
    goes into the overviews; :meth:`finish` writes the file. Pixels no tile covers are NaN.
    ``kinds`` per band: raster_kernels.OVR_MEAN, OVR_DB or OVR_NEAREST."""

    def __init__(self, layout: CogLayout, kinds, folder):
        self.layout = layout
        self.folder = Path(folder)
        self.pyr = _Pyramid(layout, kinds, self.folder) if layout.levels else None
        nbx, nby = layout.blocks(layout.width, layout.height)
        # per plane (:attr:`CogLayout.planes`), the source of every full-resolution block
        self.src = [[[None] * nbx for _ in range(nby)] for _ in range(layout.planes)]
        self.fed = 0                  # rows given to the overviews
        self.strip = None             # the current row of tiles: (row0, values, kept rows,
        #                               the column ranges the tiles gave)
        self.spill = None
        self.pool = None
        self.pending = []
        self.in_memory = 0            # bytes of compressed blocks held in memory
        self._strips = [None, None]   # the two strip buffers (:meth:`_strip_buffer`)
        self._turn = 0

    # -- tiles
    def add_file(self, path, r0: int, c0: int, rows: int, cols: int):
        """A tile written by :func:`write_tile_blocks`."""
        self._place(r0, c0, cols, tile_blocks(path))
        if self.pyr is not None:
            a = np.load(raw_path(path), mmap_mode="r")
            self._values(r0, c0, rows, a[:self.layout.bands, :rows, :cols])

    def add(self, data: np.ndarray, r0: int, c0: int):
        """A tile's values (bands, rows, cols), float32."""
        from concurrent.futures import ThreadPoolExecutor
        data = np.ascontiguousarray(data, dtype=np.float32)
        if self.pool is None:
            import threading

            from ..kernels import core_threads
            # the encoders run without the GIL: one per core keeps every core busy while
            # the caller computes the next tiles (deflate costs about as much as the tile)
            self.workers = core_threads()
            # the spill first: a pool without it would make close() fail on it and hide why
            self.spill = open(self.folder / "blocks.bin", "wb")
            self.lock = threading.Lock()
            self.pool = ThreadPoolExecutor(self.workers)
        while len(self.pending) >= 2 * self.workers:
            self.pending.pop(0).result()
        self.pending.append(self.pool.submit(self._encode, data, r0, c0))
        if self.pyr is not None:
            self._values(r0, c0, data.shape[1], data)

    def _encode(self, data, r0, c0):
        blocks = encode_blocks(data, self.layout)
        refs = []
        with self.lock:
            for blk in blocks:
                if self.in_memory + len(blk) <= MEMORY_BLOCKS:
                    self.in_memory += len(blk)
                    refs.append(blk)       # kept: written once, into the COG
                else:
                    refs.append((str(self.folder / "blocks.bin"), self.spill.tell(),
                                 len(blk)))
                    self.spill.write(blk)
            self._place(r0, c0, data.shape[2], refs)

    def _place(self, r0, c0, cols, refs):
        b = self.layout.block
        nby, nbx = len(self.src[0]), len(self.src[0][0])
        tbx = -(-cols // b)
        per = len(refs) // self.layout.planes
        for k, ref in enumerate(refs):
            q, k = divmod(k, per)
            by, bx = r0 // b + k // tbx, c0 // b + k % tbx
            if by < nby and bx < nbx:
                self.src[q][by][bx] = ref

    # -- overviews
    def _values(self, r0, c0, rows, values):
        if self.strip is not None and self.strip[0] != r0:
            self._flush_strip()
        if self.strip is None:
            self._feed_nan_until(r0)
            # the strip begins with the rows the overviews keep (no copy of it to join them)
            kept = self.pyr.kept()
            k = kept.shape[1]
            a = self._strip_buffer((self.layout.bands, k + rows, self.layout.width))
            a[:, :k] = kept
            self.strip = (r0, a, k, [])
        _, a, k, covered = self.strip
        a[:, k:, c0:c0 + values.shape[2]] = values
        covered.append((c0, c0 + values.shape[2]))

    def _strip_buffer(self, shape) -> np.ndarray:
        """An array of ``shape`` for the next strip: two buffers in turn (the rows kept from
        the last strip, a view of one, are copied into the other; nothing else keeps either),
        so that the strips of a large output do not each fault in fresh memory."""
        n = int(np.prod(shape))
        self._turn = 1 - self._turn
        if self._strips[self._turn] is None or self._strips[self._turn].size < n:
            self._strips[self._turn] = np.empty(n, np.float32)
        return self._strips[self._turn][:n].reshape(shape)

    def _flush_strip(self):
        r0, a, k, covered = self.strip
        self.strip = None
        # NaN where no tile of the row gave values (only there: most rows are covered whole)
        at = 0
        for c0, c1 in sorted(covered) + [(self.layout.width, self.layout.width)]:
            if c0 > at:
                a[:, k:, at:c0] = np.nan
            at = max(at, c1)
        self.fed = r0 + a.shape[1] - k
        self.pyr.feed(a, last=self.fed == self.layout.height, head=k)

    def _feed_nan_until(self, row):
        """NaN rows for the overviews up to ``row`` (rows no tile covers), in blocks."""
        b = self.layout.block
        while self.fed < row:
            n = min(b, row - self.fed)
            self.fed += n
            self.pyr.feed(np.full((self.layout.bands, n, self.layout.width), np.nan,
                                  np.float32), last=self.fed == self.layout.height)

    # -- the file
    def close(self):
        """Stop the encoders (the tiles not yet encoded are dropped) and close the block
        spill; idempotent (what :meth:`finish` does first, and what a failed run needs)."""
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.spill.close()
            self.pool = None

    def finish(self, out_path, crs_wkt: str, transform, descriptions, tags=None):
        """Write the COG ``out_path`` (atomically)."""
        for f in self.pending:
            f.result()
        self.pending = []
        self.close()
        levels = []
        if self.pyr is not None:
            if self.strip is not None:
                self._flush_strip()
            self._feed_nan_until(self.layout.height)
            levels = self.pyr.close()
        lay = self.layout
        geo = _template_tags(self.folder, crs_wkt, transform, tags, descriptions, lay.bands)
        # a block of nodata, for the blocks no tile covers
        nan_block = encode_blocks(np.full((lay.bands, lay.block, lay.block), np.nan,
                                          np.float32), lay)[0]
        _write(Path(out_path), lay, geo, coding_tags(lay), self.src, nan_block, levels)


def _placeholder():
    """The transform of the in-memory GTiffs whose blocks are kept (any will do but the
    identity, which rasterio warns about)."""
    from rasterio.transform import Affine
    return Affine(1.0, 0.0, 1.0, 0.0, -1.0, 1.0)


def encode_blocks(data: np.ndarray, layout: CogLayout) -> list:
    """The compressed COG blocks (bytes; plane after plane, each row-major) of a tile's
    values (bands, rows, cols) on the layout's block grid (padded with NaN): deflate by
    :func:`_deflate_blocks`, the other codecs by GDAL in memory."""
    import io

    from rasterio.io import MemoryFile
    b = layout.block
    rows, cols = data.shape[1], data.shape[2]
    pr, pc = -(-rows // b) * b, -(-cols // b) * b
    if (pr, pc) != (rows, cols):
        pad = np.full((data.shape[0], pr, pc), np.nan, np.float32)
        pad[:, :rows, :cols] = data
        data = pad
    if layout.compress == "deflate":
        return _deflate_blocks(data, layout)
    # a placeholder transform (only the blocks are kept) instead of catch_warnings, which
    # swaps the process's warning filters and is not safe in the encoder threads
    with MemoryFile() as mf:
        with mf.open(transform=_placeholder(), **layout.profile(pc, pr, data.shape[0])) as ds:
            ds.write(data)
        buf = mf.read()
    off, cnt = tiff.tile_index(tiff.read_ifds(io.BytesIO(buf))[0])
    return [buf[int(o):int(o) + int(c)] for o, c in zip(off, cnt)]


def _deflate_blocks(data: np.ndarray, layout: CogLayout) -> list:
    """:func:`encode_blocks` for deflate, without GDAL: the TIFF floating-point predictor
    (predictor 3, TIFF Technical Note 3: each row's bytes as byte planes, most significant
    first, then differenced along the row at the stride of the samples per pixel), then a
    zlib stream (TIFF compression 8) from ISA-L at level 1, about four times faster than
    libdeflate's fastest level in GDAL with the same ratio. ``data`` (bands, rows, cols)
    is whole blocks."""
    from isal import isal_zlib

    from .. import raster_kernels as rk
    b = layout.block
    planes = layout.planes
    spp = data.shape[0] // planes             # samples per pixel in each block
    buf = np.empty((b, 4 * b * spp), np.uint8)
    out = []
    for q in range(planes):
        # (rows, cols, samples): samples of a pixel side by side, as PlanarConfig 1 stores
        pix = np.moveaxis(data[q * spp:(q + 1) * spp], 0, -1).astype("<f4", copy=False)
        for r0 in range(0, data.shape[1], b):
            for c0 in range(0, data.shape[2], b):
                blk = np.ascontiguousarray(pix[r0:r0 + b, c0:c0 + b]).reshape(b, b * spp)
                rk.float_predictor(blk.view(np.uint32), spp, buf)
                out.append(isal_zlib.compress(buf, 1))
    return out


def assemble(out_path, layout: CogLayout, tiles, crs_wkt: str, transform, descriptions,
             kinds, tags: Optional[dict] = None, work_dir=None):
    """Write the COG ``out_path`` (atomically) from tile files ``tiles``: (block file, row0,
    col0, rows, cols) in output pixels, on the layout's block grid (row0, col0 multiples of
    the block, rows and cols too except at the right and bottom edges); pixels no tile
    covers are NaN. ``kinds`` as :class:`CogBuilder`."""
    import tempfile
    out_path = Path(out_path)
    folder = Path(work_dir) if work_dir is not None else out_path.parent
    folder.mkdir(parents=True, exist_ok=True)
    from .atomic import temp_prefix
    # named as this process's temporary for the output: a killed run's is removed by the
    # next run's atomic write of the same output
    with tempfile.TemporaryDirectory(prefix=temp_prefix(out_path.name), dir=folder) as tmpd:
        cb = CogBuilder(layout, kinds, tmpd)
        for t in sorted(tiles, key=lambda t: (t[1], t[2])):
            cb.add_file(*t)
        cb.finish(out_path, crs_wkt, transform, descriptions, tags)


def _write(out_path, layout: CogLayout, geo: dict, coding: dict, src, nan_block: bytes,
           levels):
    """The COG file: header, ghost header, IFDs, then the blocks (smallest overview first,
    full resolution last), each with its size before it and its last 4 bytes after it."""
    src = [row for plane in src for row in plane]       # plane after plane, row-major
    sizes0 = [[_ref_size(s, nan_block) for s in row] for row in src]
    level_sizes = [cnt for _, _, cnt in levels]
    data_bytes = sum(sum(r) for r in sizes0) + sum(int(c.sum()) for c in level_sizes)
    n_blocks = sum(len(r) for r in sizes0) + sum(c.size for c in level_sizes)
    for big in (False, True):
        ifds = _ifds(layout, geo, coding, big)
        head = (16 if big else 8)
        ghost = f"GDAL_STRUCTURAL_METADATA_SIZE={len(GHOST):06d} bytes\n" + GHOST
        first = head + len(ghost)
        first += first % 2
        ifd_bytes = sum(tiff.ifd_size(t, big) for t in ifds)
        total = first + ifd_bytes + data_bytes + 8 * n_blocks
        if big or total < BIGTIFF_FROM:
            break
    # offsets of the data: levels from the smallest, then full resolution, row-major
    pos = first + ifd_bytes
    offsets = [None] * (len(levels) + 1)
    for lv in range(len(levels), 0, -1):
        cnt = level_sizes[lv - 1]
        o = np.empty(cnt.size, np.int64)
        for k in range(cnt.size):
            o[k] = pos + 4
            pos += 8 + int(cnt[k])
        offsets[lv] = o
    flat0 = [s for row in sizes0 for s in row]
    o = np.empty(len(flat0), np.int64)
    for k, s in enumerate(flat0):
        o[k] = pos + 4
        pos += 8 + s
    offsets[0] = o
    counts = [np.asarray(flat0, np.int64)] + level_sizes
    typ = tiff.LONG8 if big else tiff.LONG
    at = first
    blobs = []
    for k, t in enumerate(ifds):
        t = dict(t)
        t[tiff.TILE_OFFSETS] = tiff.tag(typ, offsets[k].tolist())
        t[tiff.TILE_BYTE_COUNTS] = tiff.tag(typ, counts[k].tolist())
        nxt = at + tiff.ifd_size(t, big) if k + 1 < len(ifds) else 0
        blob = tiff.encode_ifd(t, at, big, nxt)
        blobs.append(blob)
        at += len(blob)
    assert at == first + ifd_bytes
    with atomic_path(out_path, suffix=".tif") as tmp:
        with open(tmp, "wb", buffering=1 << 22) as f:
            if big:
                f.write(b"II" + struct.pack("<HHHQ", 43, 8, 0, first))
            else:
                f.write(b"II" + struct.pack("<HI", 42, first))
            f.write(ghost.encode("ascii"))
            f.write(b"\0" * (first - head - len(ghost)))
            for blob in blobs:
                f.write(blob)

            f.flush()
            out = _BlockCopier(f.fileno())
            for lv in range(len(levels), 0, -1):
                path, offs, cnts = levels[lv - 1]
                for off, cnt in zip(offs, cnts):
                    out.copy(path, int(off), int(cnt))
            try:
                for row in src:
                    for s in row:
                        out.block(s, nan_block)
            finally:
                out.close()
            assert os.lseek(f.fileno(), 0, os.SEEK_CUR) == pos


def _ref_size(ref, nan_block: bytes) -> int:
    """The byte count of a full-resolution block given by its reference in
    :attr:`CogBuilder.src`: None (no tile: the nodata block), the compressed bytes (held in
    memory) or (file, offset, byte count)."""
    return len(nan_block) if ref is None else len(ref) if isinstance(ref, bytes) else ref[2]


class _BlockCopier:
    """Blocks appended to the open file descriptor ``fd``, each with GDAL's block leader (its
    size, 4 bytes) and trailer (its last 4 bytes again); the blocks of other files are
    copied by the kernel (``os.copy_file_range``, where there is one), not through Python."""

    def __init__(self, fd: int):
        self.fd = fd
        self.handles = {}
        self.kernel_copy = hasattr(os, "copy_file_range")

    def block(self, ref, nan_block: bytes):
        """A full-resolution block by its reference (:func:`_ref_size`)."""
        if ref is None or isinstance(ref, bytes):
            self.put(nan_block if ref is None else ref)
        else:
            self.copy(*ref)

    def put(self, data: bytes):
        _write_all(self.fd, struct.pack("<I", len(data)), data, data[-4:])

    def copy(self, path, offset: int, count: int):
        src = self.handles.get(path)
        if src is None:
            if len(self.handles) > 64:
                self.close()
            src = self.handles[path] = os.open(path, os.O_RDONLY)
        if not self.kernel_copy:
            self.put(os.pread(src, count, offset))
            return
        _write_all(self.fd, struct.pack("<I", count))
        done = 0
        while done < count:
            try:
                n = os.copy_file_range(src, self.fd, count - done, offset + done)
            except OSError:               # a file system without it: through Python
                n = 0
            if n <= 0:
                _write_all(self.fd, os.pread(src, count - done, offset + done))
                break
            done += n
        _write_all(self.fd, os.pread(src, 4, offset + count - 4))

    def close(self):
        for h in self.handles.values():
            os.close(h)
        self.handles.clear()


def _write_all(fd: int, *parts: bytes):
    """``parts`` written to ``fd`` one after the other, whole (gathered by one system call
    where there is ``os.writev``: a block is not copied to put its leader before it)."""
    views = [memoryview(b) for b in parts if len(b)]
    gather = hasattr(os, "writev")
    while views:
        n = os.writev(fd, views) if gather else os.write(fd, views[0])
        while views and n >= len(views[0]):
            n -= len(views[0])
            views.pop(0)
        if n:
            views[0] = views[0][n:]


def _ifds(layout: CogLayout, geo: dict, coding: dict, big: bool) -> list:
    """The IFDs (without tile offsets and byte counts) of the full resolution and the
    overviews."""
    typ = tiff.LONG8 if big else tiff.LONG
    out = []
    for k, (w, h) in enumerate([(layout.width, layout.height)] + layout.levels):
        t = dict(coding)
        dim = tiff.SHORT if max(w, h) < 65536 else tiff.LONG
        t[tiff.IMAGE_WIDTH] = tiff.tag(dim, [w])
        t[tiff.IMAGE_LENGTH] = tiff.tag(dim, [h])
        t[tiff.TILE_WIDTH] = tiff.tag(tiff.SHORT, [layout.block])
        t[tiff.TILE_LENGTH] = tiff.tag(tiff.SHORT, [layout.block])
        n = np.prod(layout.blocks(w, h)) * layout.planes
        t[tiff.TILE_OFFSETS] = tiff.tag(typ, [0] * int(n))
        t[tiff.TILE_BYTE_COUNTS] = tiff.tag(typ, [0] * int(n))
        if k == 0:
            t.update({g: v for g, v in geo.items() if g != NODATA_TAG})
        else:
            t[tiff.NEW_SUBFILE_TYPE] = tiff.tag(tiff.LONG, [1])
        if NODATA_TAG in geo:
            t[NODATA_TAG] = geo[NODATA_TAG]
        out.append(t)
    return out
