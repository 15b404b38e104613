"""COGs written in their final layout (sargeo.io.cog_direct) against GDAL's COG driver copying
the same tiles (the way sargeo wrote them before): the same full-resolution pixels bit for
bit, the same tags, overviews within float32 rounding of GDAL's (bit for bit where every
level halves exactly), nearest-neighbour layers as GDAL's NEAREST, dB bands averaged as
linear power; valid under rio-cogeo; BigTIFF when large."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import rasterio
from rasterio.shutil import copy as rio_copy
from rasterio.transform import from_origin

from sargeo import raster_kernels as rk
from sargeo.io import cog, cog_direct, tiff

CRS = "EPSG:32649"
TRANSFORM = from_origin(686384.0, 3811510.0, 0.5, 0.5)
#: float32 rounding of a value (2 ulp): the largest difference allowed between two ways of
#: averaging the same pixels
ROUNDING = 2.4e-7


def _image(height, width, seed=0):
    rng = np.random.default_rng(seed)
    a = np.empty((2, height, width), np.float32)
    a[0] = rng.gamma(1, 1, (height, width))          # speckled power
    a[0, 100:180, 50:300] = np.nan                   # a hole
    a[0][rng.random((height, width)) < 0.05] = np.nan
    a[1] = np.floor(rng.random((height, width)) * 4)  # a class layer
    a[1][np.isnan(a[0])] = np.nan
    return a


def _tiles(tmp, a, layout, size, skip=lambda r, c: False):
    tiles = []
    for r0 in range(0, a.shape[1], size):
        for c0 in range(0, a.shape[2], size):
            if skip(r0 // size, c0 // size):
                continue
            block = a[:, r0:r0 + size, c0:c0 + size]
            p = tmp / f"t_{r0}_{c0}.tif"
            cog_direct.write_tile_blocks(p, block, layout)
            tiles.append((p, r0, c0, block.shape[1], block.shape[2]))
    return tiles


def _gdal_cog(tmp, name, a, resampling, tags=None, descriptions=None):
    """GDAL's COG driver on the whole image (what sargeo's VRT copy produced)."""
    src = tmp / f"{name}.src.tif"
    with rasterio.open(src, "w", driver="GTiff", width=a.shape[2], height=a.shape[1],
                       count=a.shape[0], dtype="float32", crs=CRS, transform=TRANSFORM,
                       nodata=np.nan) as ds:
        ds.write(a)
        if tags:
            ds.update_tags(**tags)
        for i, d in enumerate(descriptions or [], start=1):
            ds.set_band_description(i, d)
    out = tmp / f"{name}.tif"
    opts = cog.cog_options("float32", "deflate", a.shape[2], a.shape[1])
    opts["OVERVIEW_RESAMPLING"] = resampling
    rio_copy(str(src), str(out), driver="COG", **opts)
    return out


def _levels(path):
    with rasterio.open(path) as ds:
        n = len(ds.overviews(1))
    out = []
    for k in range(n):
        with rasterio.open(path, overview_level=k) as ds:
            out.append(ds.read())
    return out


@pytest.mark.parametrize("height, width, size, exact", [
    (1100, 1029, 512, False),     # odd width: GDAL's footprint-weighted averages
    (1537, 2001, 512, False),     # odd both ways, three levels
    (2048, 1536, 1024, True),     # tiles of 2 x 2 blocks; every level halves exactly
    (600, 3000, 512, False),      # one block tall
    (1500, 512, 512, False),      # a level one block wide: 128 px blocks keep it valid
])
def test_direct_cog_is_gdals_cog_of_the_same_tiles(tmp_path, height, width, size, exact):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = _image(height, width)
        layout = cog_direct.layout_for(width, height, 2, "deflate")
        missing = (lambda r, c: (r + c) % 3 == 2)
        tiles = _tiles(tmp_path, a, layout, size, missing)
        full = np.full_like(a, np.nan)
        for _, r0, c0, rows, cols in tiles:
            full[:, r0:r0 + rows, c0:c0 + cols] = a[:, r0:r0 + rows, c0:c0 + cols]
        tags = {"SARGEO_SCENE": "S-1", "NOTE": "two words & <xml>"}
        desc = ["beta0", "class"]
        out = tmp_path / "direct.tif"
        cog_direct.assemble(out, layout, tiles, CRS, TRANSFORM, desc,
                            [rk.OVR_MEAN, rk.OVR_NEAREST], tags)
        avg = _gdal_cog(tmp_path, "avg", full, "AVERAGE", tags, desc)
        near = _gdal_cog(tmp_path, "near", full, "NEAREST")
        from rio_cogeo.cogeo import cog_validate
        assert cog_validate(str(out), quiet=True)[0]
        with rasterio.open(out) as n, rasterio.open(avg) as o:
            assert n.profile == o.profile or all(str(n.profile[k]) == str(o.profile[k])
                                                 for k in o.profile)
            assert n.tags() == o.tags() and n.descriptions == o.descriptions
            assert n.tags(ns="IMAGE_STRUCTURE") == o.tags(ns="IMAGE_STRUCTURE")
            assert n.overviews(1) == o.overviews(1) and n.overviews(1)
            np.testing.assert_array_equal(n.read(), full)     # NaN where NaN
        mine, gdal_avg, gdal_near = _levels(out), _levels(avg), _levels(near)
        for lv, (m, g, gn) in enumerate(zip(mine, gdal_avg, gdal_near)):
            assert m.shape == g.shape
            np.testing.assert_array_equal(np.isnan(m[0]), np.isnan(g[0]))
            f = np.isfinite(g[0])
            rel = np.abs(m[0][f].astype(float) - g[0][f]) / g[0][f]
            assert rel.max() <= (0.0 if exact else ROUNDING), (lv, rel.max())
            np.testing.assert_array_equal(m[1], gn[1])        # the layer: nearest


def test_db_bands_average_linear_power(tmp_path):
    """An overview of dB values is the dB of the average linear power (GDAL's AVERAGE of the
    power image, in dB), to 1e-5 dB."""
    a = _image(1100, 1029)[:1]
    db = (10 * np.log10(a)).astype(np.float32)
    layout = cog_direct.layout_for(1029, 1100, 1, "zstd")
    tiles = _tiles(tmp_path, db, layout, 512)
    out = tmp_path / "db.tif"
    cog_direct.assemble(out, layout, tiles, CRS, TRANSFORM, ["beta0 (dB)"], [rk.OVR_DB])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        power = _gdal_cog(tmp_path, "power", a, "AVERAGE")
    for m, g in zip(_levels(out), _levels(power)):
        want = 10 * np.log10(g[0].astype(float))
        f = np.isfinite(want)
        np.testing.assert_array_equal(np.isnan(m[0]), ~f)
        assert np.abs(m[0][f] - want[f]).max() < 1e-5


def test_a_large_cog_is_bigtiff(tmp_path, monkeypatch):
    """Above 4 GB the file is a BigTIFF (forced here): the same pixels, still a valid COG."""
    a = _image(1100, 1029)
    layout = cog_direct.layout_for(1029, 1100, 2, "deflate")
    tiles = _tiles(tmp_path, a, layout, 512)
    small, big = tmp_path / "small.tif", tmp_path / "big.tif"
    kinds = [rk.OVR_MEAN, rk.OVR_NEAREST]
    cog_direct.assemble(small, layout, tiles, CRS, TRANSFORM, ["a", "b"], kinds)
    monkeypatch.setattr(cog_direct, "BIGTIFF_FROM", 0)
    cog_direct.assemble(big, layout, tiles, CRS, TRANSFORM, ["a", "b"], kinds)
    assert small.read_bytes()[2:4] == b"\x2a\x00" and big.read_bytes()[2:4] == b"\x2b\x00"
    from rio_cogeo.cogeo import cog_validate
    assert cog_validate(str(big), quiet=True)[0]
    for x, y in zip([a] + _levels(small), [rasterio.open(big).read()] + _levels(big)):
        np.testing.assert_array_equal(x, y)
    assert len(tiff.read_ifds(big)) == len(layout.levels) + 1


def _gdal_blocks(data, layout):
    """The blocks GDAL itself writes for ``data`` with the layout's options (the reference
    for sargeo's own deflate encoder)."""
    import io
    from rasterio.io import MemoryFile
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with MemoryFile() as mf:
            with mf.open(**layout.profile(data.shape[2], data.shape[1], data.shape[0])) as ds:
                ds.write(data)
            buf = mf.read()
    off, cnt = tiff.tile_index(tiff.read_ifds(io.BytesIO(buf))[0])
    return [buf[int(o):int(o) + int(c)] for o, c in zip(off, cnt)]


@pytest.mark.parametrize("bands, interleave", [(1, "pixel"), (3, "pixel"), (3, "band")])
def test_own_deflate_blocks_hold_gdals_predicted_bytes(bands, interleave):
    import zlib
    layout = cog_direct.layout_for(1500, 1100, bands, "deflate", interleave)
    b = layout.block
    rng = np.random.default_rng(4)
    data = rng.gamma(1, 1, (bands, 2 * b, 3 * b)).astype(np.float32)
    data[:, :7, :] = np.nan
    data[-1] = np.floor(data[-1] * 3)                 # a layer of few values
    mine = cog_direct.encode_blocks(data, layout)
    ref = _gdal_blocks(data, layout)
    assert len(mine) == len(ref) == 6 * layout.planes
    for m, r in zip(mine, ref):
        assert zlib.decompress(m) == zlib.decompress(r)   # same predictor bytes, block order


def _structure(path):
    """Each IFD's tags but the block offsets and byte counts, and every block's bytes
    uncompressed, in file order."""
    import zlib
    out = []
    with open(path, "rb") as f:
        for ifd in tiff.read_ifds(path):
            off, cnt = tiff.tile_index(ifd)
            blocks = []
            for o, c in zip(off, cnt):
                f.seek(int(o))
                blocks.append(zlib.decompress(f.read(int(c))))
            tags = {k: v.values() for k, v in ifd.items()
                    if k not in (tiff.TILE_OFFSETS, tiff.TILE_BYTE_COUNTS)}
            out.append((tags, blocks, np.argsort(off).tolist()))
    return out


@pytest.mark.parametrize("interleave, budget", [("pixel", None), ("band", None),
                                                ("pixel", 0), ("band", 3_000_000)])
def test_cog_built_from_tiles_in_memory_equals_the_one_from_tile_files(tmp_path, monkeypatch,
                                                                       interleave, budget):
    """The same file, whether the full-resolution blocks compressed in the encoder threads
    are held in memory (budget None), all spilled to the work folder (0) or some of
    each."""
    if budget is not None:
        monkeypatch.setattr(cog_direct, "MEMORY_BLOCKS", budget)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = _image(1537, 2001)
        layout = cog_direct.layout_for(2001, 1537, 2, "deflate", interleave)
        size = 512
        tiles = _tiles(tmp_path, a, layout, size)
        kinds = [rk.OVR_MEAN, rk.OVR_NEAREST]
        files = tmp_path / "files.tif"
        cog_direct.assemble(files, layout, tiles, CRS, TRANSFORM, ["a", "b"], kinds)
        work = tmp_path / "work"
        work.mkdir()
        cb = cog_direct.CogBuilder(layout, kinds, work)
        for r0 in range(0, 1537, size):
            for c0 in range(0, 2001, size):
                cb.add(a[:, r0:r0 + size, c0:c0 + size], r0, c0)
        memory = tmp_path / "memory.tif"
        cb.finish(memory, CRS, TRANSFORM, ["a", "b"])
        from rio_cogeo.cogeo import cog_validate
        assert cog_validate(str(memory), quiet=True)[0]
        with rasterio.open(memory) as m:
            np.testing.assert_array_equal(m.read(), a)
        for lm, lf in zip(_levels(memory), _levels(files)):
            np.testing.assert_array_equal(lm, lf)
        # the same file but for the compressed bytes (ISA-L's deflate of the same block is
        # not always the same bytes) and so the offsets
        assert _structure(memory) == _structure(files)
        assert ((work / "blocks.bin").stat().st_size > 0) == (budget is not None)


@pytest.mark.parametrize("bands, interleave", [(1, "pixel"), (2, "pixel"), (2, "band")])
def test_tile_files_of_sargeos_own_deflate_read_back_in_gdal(tmp_path, bands, interleave):
    """The block production's tile files, written by sargeo (its deflate blocks in a TIFF
    of its own), as GDAL reads them: the values bit for bit, NaN padding to whole blocks,
    and the tags as rasterio's tags() gives them, XML-special and non-ASCII characters
    included."""
    from sargeo.io.cog import tile_tags
    layout = cog_direct.layout_for(3000, 2000, bands, "deflate", interleave)
    a = _image(700, 900)[:bands]
    tags = {"SARGEO_DATA_PIXELS": 123, "NOTE": "a<b> & \"c\" ü€", "K&<>": "v"}
    p = tmp_path / "tile.tif"
    cog_direct.write_tile_blocks(p, a, layout, tags=tags)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with rasterio.open(p) as ds:
            got = ds.read()
            assert ds.profile["compress"] == "deflate"
    np.testing.assert_array_equal(got[:, :700, :900], a)
    assert np.isnan(got[:, 700:]).all() and np.isnan(got[:, :, 900:]).all()
    assert tile_tags(p) == {k: str(v) for k, v in tags.items()}
    assert len(cog_direct.tile_blocks(p)) == 4 * layout.planes
