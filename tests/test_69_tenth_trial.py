"""What the tenth new-user trial found: the --log-file kept no record of how a command
ended when it ended with an error or a Ctrl-C (stderr had the line, the log did not); and the
single scene's default tiles of 1024 px (block production keeps 512)."""

from __future__ import annotations

import numpy as np
import rasterio

from .conftest import ROOT, one_error, run_cli

S = ROOT / "sample_data" / "ortho"
ORTHO = ["ortho", S / "scene.json", "--dem", S / "dem.tif", "--orientation",
         S / "orientation.json"]


def test_the_log_file_records_an_error_and_an_interrupt(tmp_path, capsys, monkeypatch):
    log = tmp_path / "run.log"
    code, _, err = run_cli(capsys, *ORTHO, "--raster", tmp_path / "missing.tif",
                           "--out", tmp_path / "o.tif", "--log-file", log)
    line = one_error(code, err, "missing.tif")
    assert line.startswith("sargeo: error: ")
    text = log.read_text()
    assert line[len("sargeo: error: "):] in text and "(exit 2)" in text
    # a Ctrl-C in the middle of the work (here: raised by the tile computation)
    from sargeo.production import single

    def interrupt(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(single, "tile_values", interrupt)
    log2 = tmp_path / "run2.log"
    code, _, err = run_cli(capsys, *ORTHO, "--out", tmp_path / "o.tif", "--log-file", log2)
    assert code == 130 and err.strip().splitlines()[-1] == "sargeo: interrupted"
    assert err.count("interrupted") == 1               # once on stderr, as before
    assert "interrupted (exit 130)" in log2.read_text()
    assert not (tmp_path / "o.tif").exists()


def test_single_scene_tiles_default_to_1024_and_agree_with_512(tmp_path, capsys):
    """The default (1024 px tiles) and --tile-size 512 differ only by the interpolated
    geometry's own nodes: within its 0.01 px, so bilinear values within 0.01 px of the
    sample's steepest gradient; with --exact the same positions."""
    outs = {}
    for name, extra in (("d", []), ("t512", ["--tile-size", "512"]),
                        ("de", ["--exact"]), ("t512e", ["--exact", "--tile-size", "512"])):
        out = tmp_path / f"{name}.tif"
        code, _, err = run_cli(capsys, *ORTHO, "--out", out, "--layers", "lut", *extra)
        assert code == 0, err
        with rasterio.open(out) as ds:
            outs[name] = ds.read()
    d, t = outs["d"], outs["t512"]
    both = np.isfinite(d[0]) & np.isfinite(t[0])
    assert both.mean() > 0.95
    # lines and columns (bands 2, 3) within the interpolation's tolerance
    assert np.nanmax(np.abs(d[1:][:, both] - t[1:][:, both])) < 0.01
    grad = max(np.nanmax(np.abs(np.diff(d[0], axis=a))) for a in (0, 1))
    assert np.nanmax(np.abs(d[0][both] - t[0][both])) < 0.01 * 2 * grad
    # exact: the same lines and columns, and values within OpenCV's float32 rounding of the
    # positions in each tile's own source window (0.0122 DN at most on the sample)
    de, te = outs["de"], outs["t512e"]
    np.testing.assert_array_equal(de[1:], te[1:])
    assert np.array_equal(np.isfinite(de[0]), np.isfinite(te[0]))
    assert np.nanmax(np.abs(de[0] - te[0])) < 0.02


def test_the_dem_shares_the_grid_crs_by_equivalence_not_by_wkt(tmp_path):
    """The interpolated geometry takes the DEM's index from the grid's own coordinates when
    the two CRSs are the same one, however spelled (a DEM read back from its file carries
    GDAL's WKT, the grid pyproj's), and goes through lon/lat otherwise."""
    import pyproj
    from rasterio.transform import from_origin

    from sargeo.geodesy import same_crs as _same_crs
    from sargeo.io.raster import read_dem
    utm = pyproj.CRS.from_epsg(32649)
    path = tmp_path / "dem.tif"
    with rasterio.open(path, "w", driver="GTiff", width=4, height=4, count=1, dtype="float32",
                       crs=utm.to_wkt(), transform=from_origin(500000, 3800000, 10, 10)) as ds:
        ds.write(np.zeros((1, 4, 4), np.float32))
    dem = read_dem(path)
    assert dem.crs.to_wkt() != utm.to_wkt()           # not the same text
    assert _same_crs(utm, dem.crs)
    assert _same_crs(pyproj.CRS.from_proj4("+proj=utm +zone=49 +datum=WGS84"), utm)
    assert not _same_crs(pyproj.CRS.from_epsg(32650), dem.crs)
    assert not _same_crs(pyproj.CRS.from_epsg(4326), utm)


def test_a_scene_given_as_the_orientation_is_named_for_its_format(tmp_path, capsys):
    """(stop 29 left it alone: the line named the scene's first key, ``id``, as one an
    orientation does not allow)."""
    code, _, err = run_cli(capsys, "ortho", S / "scene.json", "--dem", S / "dem.tif",
                           "--orientation", S / "scene.json", "--out", tmp_path / "o.tif")
    line = one_error(code, err, "scene.json")
    assert "format: expected 'sargeo-orientation/1'" in line and "sargeo-scene/1" in line
    assert not (tmp_path / "o.tif").exists()


def test_an_ortho_over_a_dem_hole_says_the_dem_has_no_height(tmp_path, capsys):
    """(stop 29 left it alone: --bounds inside a hole of the DEM said 'the image does not
    cover the grid', which it does)."""
    with rasterio.open(S / "dem.tif") as ds:
        prof, h, b = ds.profile, ds.read(1), ds.bounds
    h[100:160, 100:160] = np.nan
    prof.update(nodata=np.nan)
    hole = tmp_path / "dem_hole.tif"
    with rasterio.open(hole, "w", **prof) as ds:
        ds.write(h[None])
    res = prof["transform"].a
    x0, x1 = b.left + res * 110, b.left + res * 150
    y0, y1 = b.top - res * 150, b.top - res * 110
    out = tmp_path / "o.tif"
    code, _, err = run_cli(capsys, "ortho", S / "scene.json", "--dem", hole, "--orientation",
                           S / "orientation.json", "--out", out, "--geoid", "none",
                           "--bounds", x0, y0, x1, y1)
    line = one_error(code, err, "no output pixel has data", want=1)
    assert "the DEM has no height on the grid" in line
    assert not out.exists()
