"""The TIFF file structure (TIFF 6.0 and BigTIFF), as far as Cloud Optimized GeoTIFF assembly
needs it: the image file directories (IFDs) of a file, each tag's raw value, and the
offsets and byte counts of its tiles; and the writing of IFDs at known offsets.

Only little-endian files are written; files written by GDAL (little-endian, classic or
BigTIFF) are read."""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

# field types: (struct code, size in bytes)
TYPES = {1: ("B", 1), 2: ("s", 1), 3: ("H", 2), 4: ("I", 4), 5: ("II", 8), 6: ("b", 1),
         7: ("B", 1), 8: ("h", 2), 9: ("i", 4), 10: ("ii", 8), 11: ("f", 4), 12: ("d", 8),
         16: ("Q", 8), 17: ("q", 8), 18: ("Q", 8)}
SHORT, LONG, ASCII, DOUBLE, LONG8 = 3, 4, 2, 12, 16

# tags
NEW_SUBFILE_TYPE = 254
IMAGE_WIDTH, IMAGE_LENGTH, BITS_PER_SAMPLE, COMPRESSION = 256, 257, 258, 259
PHOTOMETRIC, SAMPLES_PER_PIXEL, PLANAR_CONFIG = 262, 277, 284
PREDICTOR = 317
TILE_WIDTH, TILE_LENGTH, TILE_OFFSETS, TILE_BYTE_COUNTS = 322, 323, 324, 325
EXTRA_SAMPLES, SAMPLE_FORMAT = 338, 339


@dataclass
class Tag:
    """One IFD entry: its field type, value count and raw value bytes (little-endian)."""

    type: int
    count: int
    data: bytes

    def values(self):
        code, size = TYPES[self.type]
        if self.type == ASCII:
            return self.data.rstrip(b"\0").decode("latin-1")
        n = len(code) * self.count
        fmt = "<" + (code[0] * n if len(code) > 1 else code * self.count)
        return struct.unpack(fmt, self.data[:struct.calcsize(fmt)])


def read_ifds(path) -> list:
    """Every IFD of a little-endian TIFF or BigTIFF (a path, or a binary file object) as
    {tag: Tag}, in file order."""
    import contextlib
    with (open(path, "rb") if not hasattr(path, "read") else contextlib.nullcontext(path)) as f:
        head = f.read(16)
        if head[:2] != b"II":
            raise ValueError(f"{path}: not a little-endian TIFF")
        version = struct.unpack("<H", head[2:4])[0]
        big = version == 43
        if version not in (42, 43):
            raise ValueError(f"{path}: not a TIFF")
        offset = struct.unpack("<Q", head[8:16])[0] if big else struct.unpack("<I", head[4:8])[0]
        out = []
        while offset:
            f.seek(offset)
            n = struct.unpack("<Q" if big else "<H", f.read(8 if big else 2))[0]
            entry = 20 if big else 12
            raw = f.read(n * entry + (8 if big else 4))
            tags = {}
            for k in range(n):
                e = raw[k * entry:(k + 1) * entry]
                if big:
                    tag, typ, count = struct.unpack("<HHQ", e[:12])
                    inline, field = 8, e[12:20]
                else:
                    tag, typ, count = struct.unpack("<HHI", e[:8])
                    inline, field = 4, e[8:12]
                size = TYPES.get(typ, ("B", 1))[1] * count
                if size <= inline:
                    data = field[:size]
                else:
                    where = struct.unpack("<Q" if big else "<I", field)[0]
                    pos = f.tell()
                    f.seek(where)
                    data = f.read(size)
                    f.seek(pos)
                tags[tag] = Tag(typ, count, data)
            out.append(tags)
            offset = struct.unpack("<Q" if big else "<I", raw[n * entry:])[0]
        return out


def tile_index(ifd: dict):
    """(offsets, byte counts) of an IFD's tiles as int64 arrays (row-major tile order)."""
    return (np.asarray(ifd[TILE_OFFSETS].values(), np.int64),
            np.asarray(ifd[TILE_BYTE_COUNTS].values(), np.int64))


def encode_ifd(tags: dict, at: int, big: bool, next_ifd: int = 0) -> bytes:
    """The IFD ``tags`` ({tag: Tag}, written in tag order) placed at file offset ``at``, its
    out-of-line values right after it (each at an even offset), pointing to ``next_ifd``."""
    entry = 20 if big else 12
    inline = 8 if big else 4
    keys = sorted(tags)
    head = struct.pack("<Q" if big else "<H", len(keys))
    size = len(head) + len(keys) * entry + (8 if big else 4)
    extra = bytearray()
    entries = bytearray()
    for k in keys:
        t = tags[k]
        if big:
            e = struct.pack("<HHQ", k, t.type, t.count)
        else:
            e = struct.pack("<HHI", k, t.type, t.count)
        if len(t.data) <= inline:
            e += t.data.ljust(inline, b"\0")
        else:
            where = at + size + len(extra)
            e += struct.pack("<Q" if big else "<I", where)
            extra += t.data
            if len(extra) % 2:
                extra += b"\0"
        entries += e
    tail = struct.pack("<Q" if big else "<I", next_ifd)
    return head + bytes(entries) + tail + bytes(extra)


def ifd_size(tags: dict, big: bool) -> int:
    """The bytes :func:`encode_ifd` writes for ``tags``."""
    return len(encode_ifd(tags, 0, big))


def tag(type_: int, values) -> Tag:
    """A Tag of numeric ``values`` (a sequence) or an ASCII string."""
    if type_ == ASCII:
        data = values.encode("latin-1") + b"\0"
        return Tag(ASCII, len(data), data)
    code = TYPES[type_][0]
    vals = list(values)
    return Tag(type_, len(vals), struct.pack("<" + code * len(vals), *vals))
