"""Cloud Optimized GeoTIFF output: tiles written as small GeoTIFFs, stitched by a VRT, copied
by GDAL's COG driver (tiled, overviews inside, header first, ghost area with the layout
flags), atomically.

The COG driver only creates a file by copying a whole source dataset, so a large output is
assembled from tile files through a VRT that references them: no mosaic in memory, and the
same bytes whichever process wrote which tile.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from ..errors import InputError
from .atomic import atomic_path

#: COG creation options per --compress choice; the float predictor shrinks float32 data
COMPRESS = {"deflate": {"COMPRESS": "DEFLATE", "LEVEL": "1"},
            "zstd": {"COMPRESS": "ZSTD", "LEVEL": "1"},
            "lzw": {"COMPRESS": "LZW"},
            "none": {"COMPRESS": "NONE"}}
GDAL_TYPES = {"float32": "Float32", "complex64": "CFloat32"}


def write_tile(path, data: np.ndarray, tags=None) -> None:
    """Write one (bands, rows, cols) tile as an uncompressed, ungeoreferenced GeoTIFF,
    atomically (a tile file that exists is complete), with ``tags``."""
    import warnings
    import rasterio
    profile = dict(driver="GTiff", width=data.shape[2], height=data.shape[1],
                   count=data.shape[0], dtype=data.dtype.name, interleave="band")
    with atomic_path(path, suffix=".tif", clean=False) as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
        with rasterio.open(tmp, "w", **profile) as ds:
            ds.write(data)
            if tags:
                ds.update_tags(**tags)


def tile_tags(path) -> dict:
    """The tags of a tile file."""
    import warnings
    import rasterio
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
        with rasterio.open(path) as ds:
            return ds.tags()


def read_tile(path, bands=None, window=None) -> np.ndarray:
    import warnings
    import rasterio
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
        with rasterio.open(path) as ds:
            return ds.read(bands, window=window)


def vrt_xml(width: int, height: int, crs_wkt: str, transform, dtype: str, descriptions,
            tiles, tags=None, bands=None) -> str:
    """A VRT of ``width`` x ``height`` pixels whose bands come from tile files: ``tiles`` is a
    list of (path, row0, col0, rows, cols); ``bands`` the 1-based tile bands to take
    (default all of ``descriptions``). Pixels no tile covers are nodata (NaN)."""
    t = transform
    bands = bands or list(range(1, len(descriptions) + 1))
    out = [f'<VRTDataset rasterXSize="{width}" rasterYSize="{height}">',
           f"<SRS>{escape(crs_wkt)}</SRS>",
           f"<GeoTransform>{t.c!r}, {t.a!r}, {t.b!r}, {t.f!r}, {t.d!r}, {t.e!r}</GeoTransform>"]
    if tags:
        out.append("<Metadata>")
        out += [f'<MDI key="{escape(str(k))}">{escape(str(v))}</MDI>' for k, v in tags.items()]
        out.append("</Metadata>")
    gtype = GDAL_TYPES[dtype]
    for i, (b, d) in enumerate(zip(bands, descriptions), start=1):
        out.append(f'<VRTRasterBand dataType="{gtype}" band="{i}">')
        out.append(f"<Description>{escape(d)}</Description>")
        # NaN nodata for complex bands too, as the README promises
        out.append("<NoDataValue>nan</NoDataValue>")
        for path, r0, c0, rows, cols in tiles:
            out.append(f'<SimpleSource><SourceFilename relativeToVRT="0">'
                       f'{escape(str(Path(path).resolve()))}</SourceFilename>'
                       f"<SourceBand>{b}</SourceBand>"
                       f'<SrcRect xOff="0" yOff="0" xSize="{cols}" ySize="{rows}"/>'
                       f'<DstRect xOff="{c0}" yOff="{r0}" xSize="{cols}" ySize="{rows}"/>'
                       "</SimpleSource>")
        out.append("</VRTRasterBand>")
    out.append("</VRTDataset>")
    return "\n".join(out)


def cog_options(dtype: str, compress: str, width: int, height: int,
                threads: str = "ALL_CPUS") -> dict:
    if compress not in COMPRESS:
        raise InputError("--compress", "value", "one of " + ", ".join(COMPRESS), got=compress)
    opts = dict(COMPRESS[compress])
    if compress != "none" and dtype == "float32":
        opts["PREDICTOR"] = "FLOATING_POINT"
    # overviews halve until the image fits one block (GDAL's AUTO)
    opts.update(BLOCKSIZE=str(block_size(width, height)), OVERVIEWS="AUTO",
                OVERVIEW_RESAMPLING="AVERAGE",
                NUM_THREADS=threads, BIGTIFF="IF_SAFER")
    return opts


def block_size(width: int, height: int) -> int:
    """512, or 256 (else 128) where a level of the image (full resolution or an overview)
    would be exactly one block wide and taller than 512: such a level is tiled, but ``rio
    cogeo validate`` mistakes a block as wide as the image for strips."""
    for b in (512, 256, 128):
        w, h, ok = width, height, True
        while True:
            if w == b and h > 512:
                ok = False
                break
            if max(w, h) <= b:
                break
            w, h = -(-w // 2), -(-h // 2)
        if ok:
            return b
    return 512


def copy_to_cog(source, out_path, dtype: str, compress: str = "deflate",
                threads: str = "ALL_CPUS") -> None:
    """Copy the dataset ``source`` (a VRT or any GDAL dataset path) to ``out_path`` as a COG,
    atomically."""
    import rasterio
    from rasterio.shutil import copy as rio_copy
    with rasterio.open(source) as ds:
        opts = cog_options(dtype, compress, ds.width, ds.height, threads)
    with atomic_path(out_path, suffix=".tif") as tmp, rasterio.Env(GDAL_CACHEMAX=256):
        rio_copy(str(source), str(tmp), driver="COG", **opts)


def write_cog_from_tiles(out_path, width, height, crs_wkt, transform, dtype, descriptions,
                         tiles, compress="deflate", tags=None, bands=None,
                         threads="ALL_CPUS") -> None:
    """Assemble tile files into one COG at ``out_path`` (through a VRT beside it, removed
    afterwards)."""
    out_path = Path(out_path)
    xml = vrt_xml(width, height, crs_wkt, transform, dtype, descriptions, tiles, tags, bands)
    vrt = out_path.parent / f".{out_path.name}.{os.getpid()}.vrt"
    vrt.parent.mkdir(parents=True, exist_ok=True)
    vrt.write_text(xml)
    try:
        copy_to_cog(vrt, out_path, dtype, compress, threads)
    finally:
        vrt.unlink(missing_ok=True)


def estimated_bytes(width: int, height: int, bands: int, dtype: str) -> int:
    """Upper size of an uncompressed output (with a third more for overviews)."""
    per = 8 if dtype == "complex64" else 4
    return int(math.ceil(width * height * bands * per * 4 / 3))
