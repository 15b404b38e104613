"""What the ninth new-user trial found (besides the tile-size dependence that
test_50_ortho's ``tile_size`` test covers): a raster that breaks while its pixels are read
was an internal error (exit 1); ``--amplitude`` that the output ignores was accepted."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest
import rasterio

from .conftest import ROOT, one_error, run_cli

S = ROOT / "sample_data" / "ortho"
ORTHO = ["ortho", S / "scene.json", "--dem", S / "dem.tif", "--orientation",
         S / "orientation.json"]


def test_a_raster_cut_short_is_exit_2_naming_it(tmp_path, capsys):
    """A tiled, compressed copy of the sample image cut in half: its header is whole, so it
    opens, and the tiles past the cut fail only when they are read."""
    with rasterio.open(S / "image.tif") as ds:
        profile, pixels = ds.profile, ds.read()
    profile.update(tiled=True, blockxsize=256, blockysize=256, compress="deflate")
    whole = tmp_path / "whole.tif"
    with rasterio.open(whole, "w", **profile) as ds:
        ds.write(pixels)
    cut = tmp_path / "cut.tif"
    shutil.copy(whole, cut)
    os.truncate(cut, whole.stat().st_size // 2)
    out = tmp_path / "o.tif"
    code, _, err = run_cli(capsys, *ORTHO, "--raster", cut, "--out", out)
    line = one_error(code, err, str(cut))
    assert "pixels of rows" in line and "truncated or damaged" in line
    # GDAL's own reason, not rasterio's "See previous exception for details"
    assert "See previous exception" not in line and "got ''" not in line
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == [
        "cut.tif", "whole.tif"]
    # the whole copy is fine
    code, _, err = run_cli(capsys, *ORTHO, "--raster", whole, "--out", out)
    assert code == 0, err


@pytest.mark.parametrize("extra, names", [
    (["--amplitude", "--db"], "with --db"),
    (["--amplitude", "--radiometry", "beta0"], "with --radiometry"),
    (["--amplitude"], "a complex (SLC) image"),        # the sample image is uint8
])
def test_amplitude_the_output_would_ignore_is_exit_2(tmp_path, capsys, extra, names):
    out = tmp_path / "o.tif"
    code, _, err = run_cli(capsys, *ORTHO, *extra, "--out", out)
    line = one_error(code, err, "--amplitude")
    assert names in line
    assert not out.exists()


def test_amplitude_of_complex_input_is_still_taken(tmp_path, capsys):
    """The sample image as a complex one (its DN times a random phase): --amplitude
    gives the DN back, within float rounding of the interpolation."""
    with rasterio.open(S / "image.tif") as ds:
        profile, dn = ds.profile, ds.read().astype(np.float32)
    phase = np.random.default_rng(3).uniform(0, 2 * np.pi, dn.shape)
    profile = {k: v for k, v in profile.items() if k not in ("photometric", "jpeg_quality")}
    profile.update(dtype="complex64", compress="deflate")
    slc = tmp_path / "slc.tif"
    with rasterio.open(slc, "w", **profile) as ds:
        ds.write((dn * np.exp(1j * phase)).astype(np.complex64))
    out = tmp_path / "a.tif"
    code, _, err = run_cli(capsys, *ORTHO, "--raster", slc, "--amplitude", "--resampling",
                           "nearest", "--out", out)
    assert code == 0, err
    with rasterio.open(out) as ds:
        a = ds.read(1)
        assert ds.dtypes[0] == "float32"
    ok = np.isfinite(a)
    assert ok.sum() > 1e6
    # nearest: every output pixel is |DN| of one source pixel
    assert np.isin(np.round(a[ok]), np.unique(dn)).all()


def test_a_dem_above_the_sensor_is_named_for_its_heights(tmp_path, capsys):
    """The sample DEM raised by 20 km (the sensor flies at about 3 km): no ray reaches it,
    so there is no footprint to compare extents with (the message gave 'lon nan..nan')."""
    with rasterio.open(S / "dem.tif") as ds:
        profile, h = ds.profile, ds.read()
    high = tmp_path / "high.tif"
    with rasterio.open(high, "w", **profile) as ds:
        ds.write(h + 20000.0)
    code, _, err = run_cli(capsys, "ortho", S / "scene.json", "--dem", high, "--orientation",
                           S / "orientation.json", "--out", tmp_path / "o.tif")
    line = one_error(code, err, f"{high}: heights")
    assert "nan" not in line.lower()


def test_multilooked_sample_does_not_depend_on_the_tile_size(tmp_path, capsys):
    """The sample at 1.5 m multilooked (boxes of about 4 x 6 source pixels): the box size is
    the scene's, not each tile's own estimate (tiles of 128 px chose other boxes than the
    one 512 px tile: up to 47 DN apart, a second trial found)."""
    out = {}
    for size in (512, 128, 96):
        path = tmp_path / f"m{size}.tif"
        code, _, err = run_cli(capsys, *ORTHO, "--exact", "--multilook", "--resolution",
                               "1.5", "--tile-size", size, "--out", path)
        assert code == 0, err
        with rasterio.open(path) as ds:
            out[size] = ds.read(1)
    ok = np.isfinite(out[512])
    assert ok.sum() > 50000
    for size in (128, 96):
        np.testing.assert_array_equal(np.isfinite(out[size]), ok)
        assert np.abs(out[size][ok] - out[512][ok]).max() < 0.05, size
