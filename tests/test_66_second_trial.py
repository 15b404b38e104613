"""Layer 6c: a second new user's trial (issue 20). Outputs never overwrite inputs, declared
vertical datums are honoured, products users bring are recognised, and whatever goes wrong
ends in one line."""

import json
from pathlib import Path
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
import rasterio


from .conftest import FIXTURES, ROOT, SHARED_FIXTURES, one_error, run_cli as run

SAMPLE = ROOT / "sample_data"
S = SAMPLE / "ortho"
ORTHO = ["ortho", S / "scene.json", "--dem", S / "dem.tif", "--orientation",
         S / "orientation.json"]


def _digest(path):
    import hashlib
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


# 1. an output that is an input (or another output) is refused before any work
@pytest.fixture
def sample(tmp_path):
    """Copies of the sample files (so that a failing test cannot destroy the originals)."""
    d = tmp_path / "in"
    shutil.copytree(SAMPLE, d, ignore=shutil.ignore_patterns("*.py"))
    return d


def _clashes(d, o):
    """(argv, the flag the error names, the input that must survive) for every command."""
    sc, gcps, meas = d / "scene.json", d / "gcps.csv", d / "measurements.csv"
    od = d / "ortho"
    ortho = ["ortho", od / "scene.json", "--dem", od / "dem.tif", "--orientation",
             od / "orientation.json", "--resolution", "4"]
    adjust = ["adjust", sc, "--measurements", meas, "--points", gcps, "--control", "P01,P02"]
    return [
        (["project", sc, "--to", "image", "--points", gcps, "--out", gcps], "--out", gcps),
        (["project", sc, "--to", "ground", "--points", meas, "--height", "300", "--out",
          meas], "--out", meas),
        ([*ortho, "--out", od / "dem.tif"], "--out", od / "dem.tif"),
        ([*ortho, "--out", od / "image.tif"], "--out", od / "image.tif"),
        ([*ortho, "--out", o / "x.tif", "--quicklook", o / "x.tif"], "--quicklook", None),
        ([*ortho, "--out", od / "orientation.json"], "--out", od / "orientation.json"),
        ([*ortho, "--out-dir", o / "blk", "--mosaic", o / "blk" / "S-01.tif"], "--mosaic",
         None),
        ([*adjust, "--out", o / "o.json", "--report", o / "o.json", "--points-out",
          o / "p.csv"], "--report", None),
        ([*adjust, "--out", o / "o.json", "--report", o / "r.json", "--points-out", gcps],
         "--points-out", gcps),
        (["orient", sc, "--points", gcps, "--measurements", meas, "--json", meas], "--json",
         meas),
        (["orient", sc, "--points", gcps, "--measurements", meas, "--json", o / "r.json",
          "--resect", "--orientation-out", o / "r.json"], "--orientation-out", None),
        (["match", od / "scene.json", sc, "--dem", od / "dem.tif", "--points", gcps, "--out",
          gcps], "--out", gcps),
        (["project", sc, "--to", "image", "--points", gcps, "--out", o / "i.csv",
          "--log-file", gcps], "--log-file", gcps),
    ]


def test_an_output_that_is_an_input_or_another_output_is_refused(sample, tmp_path, capsys):
    o = tmp_path / "out"
    o.mkdir()
    before = {p: _digest(p) for p in sample.rglob("*") if p.is_file()}
    for argv, flag, victim in _clashes(sample, o):
        code, _, err = run(capsys, *argv)
        line = one_error(code, err, flag)
        assert "other than" in line, line
        if victim is not None:
            assert _digest(victim) == before[victim], argv
    assert {p: _digest(p) for p in sample.rglob("*") if p.is_file()} == before
    assert not [p for p in o.rglob("*")], "nothing written"


def test_an_output_that_reaches_an_input_through_a_symlink_or_hard_link(sample, tmp_path,
                                                                          capsys):
    gcps = sample / "gcps.csv"
    keep = _digest(gcps)
    link = tmp_path / "link.csv"
    link.symlink_to(gcps)
    folder = tmp_path / "folder"
    folder.symlink_to(sample)
    hard = tmp_path / "hard.csv"
    os.link(gcps, hard)
    for out in (link, folder / "gcps.csv", hard):
        code, _, err = run(capsys, "project", sample / "scene.json", "--to", "image",
                           "--points", gcps, "--out", out)
        one_error(code, err, "--points")
    assert _digest(gcps) == keep


# 2. declared vertical datums: orthometric heights are never taken as ellipsoidal
def _egm96(lon, lat):
    """N (m) of EGM96 from the grid sargeo ships (checked against NGA's values and PROJ's own
    transformation in test_24)."""
    from sargeo import geoid
    return geoid.undulation(lon, lat, str(geoid.BUNDLED_EGM96))


def _points_in(path, crs_heights):
    """The sample GCPs with their heights replaced by ``crs_heights(lon, lat, h)``."""
    rows = (SAMPLE / "gcps.csv").read_text().splitlines()
    out = [rows[0]]
    for r in rows[1:]:
        f = r.split(",")
        lon, lat, h = float(f[1]), float(f[2]), float(f[3])
        out.append(",".join([f[0], f[1], f[2], repr(float(crs_heights(lon, lat, h)))]
                            + f[4:]))
    path.write_text("\n".join(out) + "\n")
    return path


def _read_csv(path):
    import csv
    with open(path) as fh:
        return list(csv.DictReader(fh))


@pytest.mark.parametrize("crs", ["EPSG:4326+5773", "EPSG:9707", "EPSG:32649+5773"])
def test_points_with_egm96_heights_project_as_their_ellipsoidal_heights(tmp_path, capsys,
                                                                         crs):
    from sargeo.geodesy import transform_xy
    ell = tmp_path / "ell.csv"
    code, _, err = run(capsys, "project", SAMPLE / "scene.json", "--to", "image", "--points",
                       SAMPLE / "gcps.csv", "--out", ell)
    assert code == 0, err
    src = _points_in(tmp_path / "egm96.csv", lambda lon, lat, h: h - _egm96(lon, lat))
    if crs.startswith("EPSG:32649"):
        rows = src.read_text().splitlines()
        out = [rows[0]]
        for r in rows[1:]:
            f = r.split(",")
            x, y = transform_xy([float(f[1])], [float(f[2])], "EPSG:4326", "EPSG:32649")
            out.append(",".join([f[0], repr(float(x[0])), repr(float(y[0]))] + f[3:]))
        src.write_text("\n".join(out) + "\n")
    got = tmp_path / "got.csv"
    code, _, err = run(capsys, "project", SAMPLE / "scene.json", "--to", "image", "--points",
                       src, "--crs", crs, "--out", got)
    assert code == 0, err
    a, b = _read_csv(ell), _read_csv(got)
    d = max(max(abs(float(p["line"]) - float(q["line"])),
                abs(float(p["column"]) - float(q["column"]))) for p, q in zip(a, b))
    assert d < 1e-4, f"{d} px from the ellipsoidal heights' pixels"


def test_ground_points_are_written_in_the_vertical_datum_of_crs(tmp_path, capsys):
    out = tmp_path / "g.csv"
    code, _, err = run(capsys, "project", SAMPLE / "scene.json", "--to", "ground", "--points",
                       SAMPLE / "measurements.csv", "--height", "330", "--crs", "EPSG:9707",
                       "--out", out)
    assert code == 0, err
    rows = _read_csv(out)
    lon = np.array([float(r["x"]) for r in rows])
    lat = np.array([float(r["y"]) for r in rows])
    z = np.array([float(r["z"]) for r in rows])
    n = _egm96(lon, lat)
    assert np.abs(n).min() > 10         # the sample is where EGM96 is -20 m
    assert np.max(np.abs(z - (330.0 - n))) < 1e-3


def _no_egm2008_grid():
    import warnings

    from pyproj.transformer import TransformerGroup
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        g = TransformerGroup("EPSG:4326+3855", "EPSG:4979")
    return all("ballpark" in t.description.lower() for t in g.transformers)


@pytest.mark.skipif(not _no_egm2008_grid(), reason="PROJ has an EGM2008 grid here")
def test_a_vertical_datum_without_its_grid_is_refused(tmp_path, capsys):
    code, _, err = run(capsys, "project", SAMPLE / "scene.json", "--to", "image", "--points",
                       SAMPLE / "gcps.csv", "--crs", "EPSG:4326+3855", "--out",
                       tmp_path / "o.csv")
    line = one_error(code, err, "EGM2008 height")
    assert "us_nga_egm08_25.tif" in line
    assert not (tmp_path / "o.csv").exists()


def test_a_vertical_datum_uses_the_grid_proj_has(tmp_path):
    """With an EGM2008 grid in PROJ's data path (here EGM96's values under EGM2008's file
    name, so that the answer is known), EPSG:4326+3855 uses it: the pixels are those of the
    same heights in EPSG:4326+5773."""
    from sargeo import geoid
    d = tmp_path / "proj"
    d.mkdir()
    shutil.copy(geoid.BUNDLED_EGM96, d / "us_nga_egm08_25.tif")
    src = _points_in(tmp_path / "p.csv", lambda lon, lat, h: h - _egm96(lon, lat))
    script = ("import sys, pyproj; pyproj.datadir.append_data_dir(sys.argv[1]); "
              "from sargeo_cli.main import main; sys.exit(main(sys.argv[2:]))")
    outs = {}
    for crs in ("EPSG:4326+3855", "EPSG:4326+5773"):
        outs[crs] = tmp_path / f"{crs[-4:]}.csv"
        r = subprocess.run([sys.executable, "-c", script, str(d), "project",
                            str(SAMPLE / "scene.json"), "--to", "image", "--points", str(src),
                            "--crs", crs, "--out", str(outs[crs])], capture_output=True,
                           text=True)
        assert r.returncode == 0, r.stderr
    a, b = (_read_csv(p) for p in outs.values())
    assert max(abs(float(p["line"]) - float(q["line"])) for p, q in zip(a, b)) < 1e-4


def _sample_dem_as(path, crs, heights=lambda lon, lat, h: h, tags=None):
    """The sample DEM (ellipsoidal) rewritten with ``heights`` and the CRS ``crs``."""
    from sargeo.geodesy import transform_xy
    from sargeo.io.raster import pixel_centres
    with rasterio.open(S / "dem.tif") as ds:
        h = ds.read(1).astype(float)
        prof = ds.profile
    rr, cc = np.meshgrid(np.arange(h.shape[0]), np.arange(h.shape[1]), indexing="ij")
    x, y = pixel_centres(prof["transform"], rr, cc)
    lon, lat = transform_xy(x.ravel(), y.ravel(), "EPSG:32649", "EPSG:4326")
    prof.update(dtype="float64", crs=rasterio.crs.CRS.from_user_input(crs))
    with rasterio.open(path, "w", **prof) as ds:
        ds.write(heights(lon, lat, h.ravel()).reshape(h.shape)[None])
        if tags:
            ds.update_tags(**tags)
    return path


def test_a_dem_whose_crs_declares_egm96_heights_is_converted(tmp_path, capsys):
    """UTM + EGM96 height (the sample DEM's heights minus N) gives the ortho of the
    ellipsoidal DEM without --geoid (0.01 px), and the output says what it did."""
    dem = _sample_dem_as(tmp_path / "dem_egm96.tif", "EPSG:32649+5773",
                         lambda lon, lat, h: h - _egm96(lon, lat))
    luts = {}
    for label, d in (("ell", S / "dem.tif"), ("egm", dem)):
        out = tmp_path / f"{label}.tif"
        code, _, err = run(capsys, "ortho", S / "scene.json", "--dem", d, "--orientation",
                           S / "orientation.json", "--out", out, "--resolution", "4",
                           "--layers", "lut")
        assert code == 0, err
        with rasterio.open(out) as ds:
            luts[label] = ds.read()[1:3]
            tags = ds.tags()
    assert "EGM96" in tags["SARGEO_HEIGHTS"]
    ok = np.isfinite(luts["ell"]) & np.isfinite(luts["egm"])
    assert ok.mean() > 0.3
    assert np.abs(luts["ell"] - luts["egm"])[ok].max() <= 0.01


@pytest.mark.skipif(not _no_egm2008_grid(), reason="PROJ has an EGM2008 grid here")
def test_a_dem_in_a_vertical_datum_sargeo_cannot_transform_is_refused(tmp_path, capsys):
    dem = _sample_dem_as(tmp_path / "e08.tif", "EPSG:32649+3855")
    code, _, err = run(capsys, "ortho", S / "scene.json", "--dem", dem, "--orientation",
                       S / "orientation.json", "--out", tmp_path / "x.tif")
    one_error(code, err, "EGM2008 height")
    assert not (tmp_path / "x.tif").exists()


def test_a_dem_of_undeclared_heights_is_warned_about(tmp_path, capsys):
    bare = _sample_dem_as(tmp_path / "bare.tif", "EPSG:32649")      # no VERTICAL tag
    warned = []
    for dem, extra in ((bare, []), (bare, ["--geoid", "none"]), (S / "dem.tif", [])):
        code, _, err = run(capsys, "ortho", S / "scene.json", "--dem", dem, "--orientation",
                           S / "orientation.json", "--out", tmp_path / "o.tif",
                           "--resolution", "8", *extra)
        assert code == 0, err
        warned.append("no vertical CRS" in err)
    assert warned == [True, False, False]


# 11. library warnings do not break the one-line contract
def _cli(*argv, **kw):
    return subprocess.run([sys.executable, "-m", "sargeo_cli.main", *map(str, argv)],
                          capture_output=True, text=True, **kw)


def test_a_dem_without_georeferencing_is_one_line(tmp_path):
    bare = tmp_path / "bare.tif"
    with rasterio.open(S / "dem.tif") as ds:
        h = ds.read(1)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with rasterio.open(bare, "w", driver="GTiff", width=h.shape[1], height=h.shape[0],
                           count=1, dtype=h.dtype) as ds:
            ds.write(h[None])
    r = _cli(*ORTHO[:2], "--dem", bare, "--orientation", S / "orientation.json", "--out",
             tmp_path / "o.tif")
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.strip().splitlines() if not ln.startswith("sargeo: info:")]
    assert len(lines) == 1 and "bare.tif: crs" in lines[0], r.stderr


# 3. the quick look of a complex ortho is its amplitude
def _monotonic(grey, value):
    """Whether the PNG's grey levels rise with ``value`` (by at most one level of rounding
    the other way, where values differ in float32 rounding only)."""
    order = np.argsort(value, kind="stable")
    return bool(np.all(np.diff(grey[order].astype(int)) >= -1))


def test_the_quicklook_of_complex_pixels_is_their_amplitude(tmp_path):
    import cv2
    from rasterio.transform import from_origin
    from sargeo_cli.ortho import quicklook
    rng = np.random.default_rng(4)
    amp = np.tile(np.geomspace(1.0, 1000.0, 64), (32, 1))
    z = (amp * np.exp(1j * rng.uniform(-np.pi, np.pi, amp.shape))).astype(np.complex64)
    z[:4, :4] = np.nan
    tif = tmp_path / "c.tif"
    with rasterio.open(tif, "w", driver="GTiff", width=64, height=32, count=1,
                       dtype="complex64", crs="EPSG:32649",
                       transform=from_origin(0, 0, 1, 1)) as ds:
        ds.write(z[None])
    quicklook(tif, tmp_path / "c.png")
    q = cv2.imread(str(tmp_path / "c.png"), cv2.IMREAD_UNCHANGED)
    ok = q[..., 3] == 255
    assert not ok[:4, :4].any() and ok.sum() == z.size - 16
    assert _monotonic(q[..., 0][ok], amp[ok])


def test_the_quicklook_of_a_complex_sicd_ortho(tmp_path, capsys):
    import cv2
    from rasterio.transform import from_origin
    from sargeo.geodesy import from_ecef
    from sargeo.io import sicd
    from sargeo.sensors import sicd as sicd_projection
    f = SHARED_FIXTURES / "sicd" / "sicd_50x50.nitf"
    if not f.exists():
        pytest.skip("no SICD fixture")
    g = sicd.read_sicd(f)
    lon, lat, _ = from_ecef(sicd_projection.image_to_ground(g, [25.0], [25.0], 50.0))
    dem = tmp_path / "flat.tif"
    with rasterio.open(dem, "w", driver="GTiff", width=140, height=140, count=1,
                       dtype="float32", crs="EPSG:4979",
                       transform=from_origin(lon[0] - 0.035, lat[0] + 0.035, 0.0005,
                                             0.0005)) as ds:
        ds.write(np.full((1, 140, 140), 50.0, np.float32))
    out, png = tmp_path / "o.tif", tmp_path / "o.png"
    code, _, err = run(capsys, "ortho", f, "--dem", dem, "--out", out, "--resolution", "2",
                       "--quicklook", png)
    assert code == 0, err
    with rasterio.open(out) as ds:
        z = ds.read(1)
        assert np.iscomplexobj(z)
    q = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    assert q.shape[:2] == z.shape
    ok = q[..., 3] == 255
    assert ok.sum() > 1000
    assert _monotonic(q[..., 0][ok], np.abs(z[ok]))


# 4. a reference measurement keeps its own sigma through the matcher
def test_a_reference_measurement_keeps_its_own_sigma():
    """Known points of the rendered pair with reference measurements in scene 0, given at
    0.5 px (and one without a sigma): the matcher's measurement list carries 0.5 px (and no
    sigma) for them, not the matching precision of the pair."""
    from sargeo import match, simulate
    from sargeo.sensors import make_model
    b = simulate.simulate_block(simulate.preset("pair"), seed=3)
    images = list(simulate.render_images(b, looks=1))
    views = [match.View(make_model(sc, "rcd"), match.ImageSource(im))
             for sc, im in zip(b.scenes, images)]
    dem = simulate.block_dem(b)
    known = [k for k in np.flatnonzero(b.known)
             if {0, 1} <= set(b.meas_scene[b.meas_point == k])]
    assert len(known) >= 4
    ids = [b.point_ids[k] for k in known]
    ecef = b.known_ecef[np.searchsorted(np.flatnonzero(b.known), known)]
    ref = {}
    for n, k in enumerate(known):
        j = np.flatnonzero((b.meas_point == k) & (b.meas_scene == 0))[0]
        ref[b.point_ids[k]] = (b.scenes[0].id, float(b.meas_line[j]), float(b.meas_column[j]),
                               0.5 if n else float("nan"))
    o = match.MatchOptions(spacing_m=25.0)
    cand = match.known_candidates(views, dem, ids, ecef, o.reach_m, ref)
    res = match.match_block(views, dem, cand, o)
    at_ref = res.meas_view == 0
    assert at_ref.sum() >= 3
    for p, s in zip(res.meas_point[at_ref], res.meas_sigma[at_ref]):
        want = ref[cand.ids[p]][3]
        assert (np.isnan(s) and np.isnan(want)) or s == want, (cand.ids[p], s, want)
    # the transferred measurements have the pair's matching precision
    pair = res.pair_sigma[f"{b.scenes[0].id}>{b.scenes[1].id}"]
    assert np.allclose(res.meas_sigma[~at_ref], max(o.min_sigma_px, pair))


# 5. orient with swapped longitude and latitude
def test_orient_with_swapped_coordinates_exits_1_with_the_cause(tmp_path, capsys):
    rows = (SAMPLE / "gcps.csv").read_text().splitlines()
    swapped = tmp_path / "s.csv"
    lines = [rows[0]]
    for r in rows[1:]:
        f = r.split(",")
        lines.append(",".join([f[0], f[2], f[1]] + f[3:]))
    swapped.write_text("\n".join(lines) + "\n")
    code, _, err = run(capsys, "orient", SAMPLE / "scene.json", "--points", swapped,
                       "--measurements", SAMPLE / "measurements.csv", "--json",
                       tmp_path / "r.json")
    one_error(code, err, "look swapped", want=1)
    assert "nan" not in err.lower()


# 6. a resection without redundancy says so
@pytest.mark.parametrize("n_gcps", [3, 9])
def test_a_resection_reports_its_redundancy_and_warns_when_priors_fix_it(tmp_path, capsys,
                                                                         n_gcps):
    rows = (SAMPLE / "gcps.csv").read_text().splitlines()
    assert len(rows) - 1 >= n_gcps
    gcps = tmp_path / "g.csv"
    gcps.write_text("\n".join(rows[:n_gcps + 1]) + "\n")
    report = tmp_path / "r.json"
    code, _, err = run(capsys, "orient", SAMPLE / "scene.json", "--points", gcps,
                       "--measurements", SAMPLE / "measurements.csv", "--resect",
                       "--self-calibration", "--json", report)
    assert code == 0, err
    r = json.loads(report.read_text())["resection"]
    assert r["observations"]["image"] == 2 * n_gcps
    assert r["unknowns"] == 12                    # 10 Eq. 16 coefficients + dx0, dy0
    assert r["redundancy_without_priors"] == 2 * n_gcps - 12
    # the GCPs cannot determine more unknowns than they give observations
    assert 0 < r["unknowns_determined_by_gcps"] <= min(2 * n_gcps, 12) + 1e-9
    assert ("the POS priors fix the solution" in err) == (n_gcps == 3)


# 10. workers and schedulers that cannot serve
def test_too_many_workers_or_a_nonsense_scheduler_is_exit_2_at_once(tmp_path, capsys):
    import time
    cores = os.cpu_count() or 1
    base = [*ORTHO, "--out-dir", tmp_path / "o"]
    for extra, expect in ((["--workers", str(2 * cores + 1)], "--workers"),
                          (["--scheduler", "nonsense"], "tcp://HOST:PORT"),
                          (["--scheduler", "http://head:8786"], "tcp://HOST:PORT")):
        t0 = time.perf_counter()
        code, _, err = run(capsys, *base, *extra)
        one_error(code, err, expect)
        assert time.perf_counter() - t0 < 10
    assert not (tmp_path / "o").exists()


# 12. Sentinel-1 products as users download them
S3 = FIXTURES / "S1A_S3_SLC__1SDV_20210401T152855_20210401T152914_037258_04638E_6001.SAFE"
IW = FIXTURES / "S1A_IW_SLC__1SDH_20220414T102209_20220414T102236_042768_051AA4_E677.SAFE"
needs_safe = pytest.mark.skipif(not (S3.is_dir() and IW.is_dir()),
                                reason="no Sentinel-1 SAFE fixtures")


def _annotation(safe, pol):
    return next((safe / "annotation").glob(f"*-{pol}-*.xml"))


def _grid_points(annotation, path):
    """Ground points of the annotation's own geolocation grid (a CSV for --points)."""
    from sargeo.io.sentinel1 import read_geolocation_grid
    g = read_geolocation_grid(annotation)
    rows = ["id,x,y,z"] + [f"G{k},{lo:.10f},{la:.10f},{h:.4f}" for k, (lo, la, h) in
                           enumerate(zip(g.longitude_deg[::7], g.latitude_deg[::7],
                                         g.height_m[::7]))]
    path.write_text("\n".join(rows) + "\n")
    return path


def _zip_safe(safe, path, extra=()):
    with zipfile.ZipFile(path, "w") as z:
        for f in safe.rglob("*"):
            if f.is_file():
                z.write(f, f"{safe.name}/{f.relative_to(safe).as_posix()}")
        for name, data in extra:
            z.writestr(f"{safe.name}/{name}", data)
    return path


import zipfile  # noqa: E402


@needs_safe
def test_a_safe_folder_zip_or_manifest_is_a_scene(tmp_path, capsys):
    pts = _grid_points(_annotation(S3, "vv"), tmp_path / "p.csv")

    def project(scene, *extra, out="o.csv"):
        code, _, err = run(capsys, "project", scene, "--to", "image", "--points", pts,
                           "--model", "rd", "--out", tmp_path / out, *extra)
        return code, err, (tmp_path / out).read_text() if code == 0 else None
    code, err, want_vv = project(_annotation(S3, "vv"), out="vv.csv")
    assert code == 0, err
    code, err, want_vh = project(_annotation(S3, "vh"), out="vh.csv")
    assert code == 0, err
    # two images in the product: the flag that picks one is named, with the choices
    code, err, _ = project(S3)
    line = one_error(code, err, "--polarization")
    assert "S3 VH, S3 VV" in line
    zipped = _zip_safe(S3, tmp_path / "s3.zip")
    for scene in (S3, S3 / "manifest.safe", zipped):
        code, err, got = project(scene, "--polarization", "vv")
        assert code == 0, err
        assert got == want_vv, scene
    code, err, got = project(zipped, "--polarization", "VH", "--swath", "s3")
    assert code == 0 and got == want_vh, err
    code, err, _ = project(S3, "--polarization", "hh")
    one_error(code, err, "S3 VH, S3 VV")
    # one image: nothing to choose
    ipts = _grid_points(next((IW / "annotation").glob("*.xml")), tmp_path / "i.csv")
    code, _, err = run(capsys, "project", IW, "--to", "image", "--points", ipts, "--model",
                       "rd", "--out", tmp_path / "iw.csv")
    assert code == 0, err


@needs_safe
def test_the_image_of_a_zipped_safe_is_read_in_place(tmp_path):
    """A measurement TIFF inside the zip becomes the scene's raster (GDAL /vsizip/), and a
    block ortho of SAFE folders finds them as scenes."""
    from sargeo.io import read_scene
    from sargeo.production.job import _file_stat
    from sargeo_cli.common import raster_exists, scene_files
    a = _annotation(S3, "vh")
    tif = tmp_path / "m.tif"
    with rasterio.open(tif, "w", driver="GTiff", width=8, height=4, count=1,
                       dtype="complex64") as ds:
        ds.write(np.ones((1, 4, 8), np.complex64))
    zipped = _zip_safe(S3, tmp_path / "s3.zip",
                       [(f"measurement/{a.stem}.tiff", tif.read_bytes())])
    sc = read_scene(zipped, polarization="vh")
    assert sc.raster.startswith("/vsizip/") and raster_exists(sc.raster)
    with rasterio.open(sc.raster) as ds:
        assert (ds.width, ds.height) == (8, 4)
    assert _file_stat(sc.raster).st_size == zipped.stat().st_size
    assert str(zipped) in sc.source
    assert read_scene(zipped, polarization="vv").raster is None
    blk = tmp_path / "blk"
    blk.mkdir()
    (blk / "S3.SAFE").symlink_to(S3)
    shutil.copy(zipped, blk / "other.zip")
    assert scene_files([blk]) == [blk / "S3.SAFE", blk / "other.zip"]
    assert scene_files([S3]) == [S3]


# 13. a file of a product sargeo does not read says what it looks like
def _h5(path):
    import h5py
    with h5py.File(path, "w") as f:
        f["image"] = np.zeros((4, 4), np.float32)
    return path


def _s1_calibration():
    return next(iter(sorted(FIXTURES.glob("*.SAFE/annotation/calibration/*.xml"))), None)


@pytest.mark.parametrize("which,looks", [
    ("hdf5", "HDF5 file with image"),
    ("tiff", "TIFF image"),
    ("csv", "CSV table with columns id, x, y, z"),
    ("orientation", "give it to --orientation"),
    ("calibration", "Sentinel-1 calibration annotation"),
])
def test_an_unsupported_product_is_named_by_its_content(tmp_path, capsys, which, looks):
    f = {"hdf5": lambda: _h5(tmp_path / "x.h5"), "tiff": lambda: S / "image.tif",
         "csv": lambda: SAMPLE / "gcps.csv", "orientation": lambda: S / "orientation.json",
         "calibration": _s1_calibration}[which]()
    if f is None:
        pytest.skip("no fixture")
    code, _, err = run(capsys, "project", f, "--to", "image", "--points",
                       SAMPLE / "gcps.csv", "--out", tmp_path / "o.csv")
    line = one_error(code, err, "not a product sargeo reads")
    assert looks in line and "Sentinel-1 SAFE" in line, line


def test_describe_says_what_a_file_is(tmp_path):
    from sargeo.io.detect import describe
    odd = tmp_path / "odd.xml"
    odd.write_text('<?xml version="1.0"?>\n<Foo xmlns="urn:bar"><a/></Foo>\n')
    assert "root <Foo>" in describe(odd) and "urn:bar" in describe(odd)
    assert "--orientation" in describe(S / "orientation.json")
    assert "--points" in describe(SAMPLE / "gcps.csv")


# 14. the priors used, readable, in the log and the report
def test_adjust_logs_and_reports_the_priors_it_used(tmp_path, capsys):
    from sargeo import simulate
    b = tmp_path / "s"
    simulate.write_block(simulate.simulate_block(simulate.preset("small"), 2), b)
    report = tmp_path / "r.json"
    code, _, err = run(capsys, "adjust", b / "scenes", "--measurements", b / "measurements.csv",
                       "--points", b / "points.csv", "--control", "K001,K005,K021,K025,K013",
                       "--pos-sigma-m", "5", "--out", tmp_path / "o.json", "--report", report,
                       "--points-out", tmp_path / "p.csv")
    assert code in (0, 1), err
    line = next(ln for ln in err.splitlines() if "POS priors" in ln)
    assert "Priors(" not in line
    assert "position 5 m (--pos-sigma-m)" in line
    assert "strip position" not in line          # the flag drops the strip-common part
    assert "drift" in line and "pos_accuracy" in line
    pri = json.loads(report.read_text())["priors"]
    assert pri["pos_sigma_m"] == 5.0 and pri["from"]["pos_sigma_m"] == "--pos-sigma-m"
    assert pri["strip_pos_sigma_m"] == 0.0
    assert pri["from"]["pos_drift_sigma_mps"] == "scenes' pos_accuracy"
    assert pri["measurement_sigma_px"] == 0.5


# 15. bounds with latitude and longitude swapped; footprints at their precision
def test_swapped_lon_lat_bounds_are_named_and_footprints_keep_their_decimals(tmp_path,
                                                                              capsys):
    code, _, err = run(capsys, *ORTHO, "--out", tmp_path / "x.tif", "--bounds", "34.40",
                       "113.00", "34.50", "113.10", "--bounds-crs", "EPSG:4326")
    line = one_error(code, err, "lon_min lat_min lon_max lat_max")
    assert "look like lat/lon" in line
    code, _, err = run(capsys, *ORTHO, "--out", tmp_path / "x.tif", "--crs", "EPSG:4326",
                       "--bounds", "34.40", "113.00", "34.50", "113.10")
    one_error(code, err, "look like lat/lon")
    # a box that misses: the footprint in degrees, to 1e-6 deg (0.1 m)
    code, _, err = run(capsys, *ORTHO, "--out", tmp_path / "x.tif", "--crs", "EPSG:4326",
                       "--bounds", "100.0", "10.0", "100.1", "10.1")
    line = one_error(code, err, "overlaps the footprint")
    import re
    nums = re.search(r"footprint \(([-\d. ]+) in", line).group(1).split()
    assert all(len(v.split(".")[1]) == 6 for v in nums), line
    assert not (tmp_path / "x.tif").exists()


# 20. options that would be ignored are refused
def test_options_that_do_not_apply_are_refused(tmp_path, capsys):
    one = [*ORTHO, "--out", tmp_path / "x.tif"]
    blk = [*ORTHO, "--out-dir", tmp_path / "d"]
    cases = [([*one, "--resume"], "--resume"), ([*one, "--workers", "2"], "--workers"),
             ([*one, "--balance"], "--balance"), ([*one, "--feather-px", "4"], "--feather-px"),
             ([*one, "--scheduler", "tcp://127.0.0.1:9"], "--scheduler"),
             ([*one, "--keep-tiles"], "--keep-tiles"),
             ([*blk, "--quicklook", tmp_path / "q.png"], "--quicklook"),
             ([*ORTHO, "--out", tmp_path / "x.png"], ".tif or .tiff"),
             ([*blk, "--mosaic", tmp_path / "m.jpg"], ".tif or .tiff"),
             ([*one, "--quicklook", tmp_path / "q.tif"], ".png"),
             (["project", SAMPLE / "scene.json", "--to", "image", "--points",
               SAMPLE / "gcps.csv", "--height", "300", "--out", tmp_path / "o.csv"], "--height"),
             (["project", SAMPLE / "scene.json", "--to", "image", "--points",
               SAMPLE / "gcps.csv", "--dem", S / "dem.tif", "--out", tmp_path / "o.csv"],
              "--dem"),
             (["orient", SAMPLE / "scene.json", "--points", SAMPLE / "gcps.csv",
               "--measurements", SAMPLE / "measurements.csv", "--json", tmp_path / "r.json",
               "--orientation-out", tmp_path / "o.json"], "--orientation-out"),
             (["match", S / "scene.json", S / "scene.json", "--dem", S / "dem.tif",
               "--reference-measurements", SAMPLE / "measurements.csv", "--out",
               tmp_path / "m.csv"], "--reference-measurements")]
    for argv, flag in cases:
        code, _, err = run(capsys, *argv)
        one_error(code, err, flag)
    assert not list(tmp_path.iterdir()), "nothing written"


# 22. a simulated block is readable as any new folder is
def test_simulate_gives_the_block_the_usual_permissions(tmp_path, capsys):
    import stat
    old = os.umask(0o022)
    try:
        code, _, err = run(capsys, "simulate", "pair", "--out", tmp_path / "b")
    finally:
        os.umask(old)
    assert code == 0, err
    assert stat.S_IMODE((tmp_path / "b").stat().st_mode) == 0o755
    assert stat.S_IMODE((tmp_path / "b" / "scenes").stat().st_mode) == 0o755


# 23. small things a new user trips on
def test_help_and_docstrings_say_what_is_there(capsys):
    import sargeo
    doc = sargeo.__doc__.lower()
    for word in ("orthorectif", "adjust", "tie points", "sentinel-1", "resection", "mosaic"):
        assert word in doc, word
    code, out, _ = run(capsys, "project", "--help")
    flat = " ".join(out.split())
    assert code == 0 and "--to {image,ground} image: ground points" in flat


def test_progress_rates_keep_their_digits():
    from sargeo_cli.ortho import _rate
    assert _rate(4.2e4) == "42.0 k px/s"
    assert _rate(3.3e6) == "3.3 M px/s"
    assert _rate(12.0) == "12 px/s"


def test_no_two_readme_commands_write_the_same_file():
    import shlex
    from .test_80_readme import commands
    flags = ("--out", "--json", "--orientation-out", "--report", "--points-out", "--plot",
             "--mosaic", "--quicklook", "--out-dir")
    seen = {}
    for cmd in commands():
        argv = shlex.split(cmd)
        for k, a in enumerate(argv[:-1]):
            if a in flags and argv[1] != "simulate":
                assert argv[k + 1] not in seen, (cmd, seen.get(argv[k + 1]))
                seen[argv[k + 1]] = cmd
    assert len(seen) > 10


# 19. failures leave no output
def test_a_grid_that_cannot_hold_the_scene_is_refused_before_writing(tmp_path, capsys):
    for extra, expect in ((["--resolution", "100000"], "--resolution"),
                          (["--crs", "EPSG:4978"], "geocentric"),
                          (["--crs", "EPSG:5773"], "--crs")):
        code, _, err = run(capsys, *ORTHO, "--out", tmp_path / "x.tif", *extra)
        one_error(code, err, expect)
    assert not list(tmp_path.iterdir())


def test_an_ortho_without_data_pixels_leaves_no_file(tmp_path, capsys):
    """An image that is nodata everywhere: exit 1 and no all-nodata GeoTIFF."""
    with rasterio.open(S / "image.tif") as ds:
        prof = ds.profile
    prof.update(dtype="float32", nodata=None, compress="deflate")
    prof.pop("photometric", None)
    blank = tmp_path / "in" / "blank.tif"
    blank.parent.mkdir()
    with rasterio.open(blank, "w", **prof) as ds:
        ds.write(np.full((prof["count"], prof["height"], prof["width"]), np.nan, np.float32))
    out = tmp_path / "o" / "x.tif"
    code, _, err = run(capsys, *ORTHO, "--raster", blank, "--out", out, "--resolution", "4")
    line = one_error(code, err, "no output pixel has data", want=1)
    assert "pixels are nodata" in line
    assert not (tmp_path / "o").exists() or not list((tmp_path / "o").iterdir())


def test_an_unreachable_scheduler_writes_nothing_and_is_quick(tmp_path, capsys):
    import time
    t0 = time.perf_counter()
    code, _, err = run(capsys, *ORTHO, "--out-dir", tmp_path / "o", "--scheduler",
                       "tcp://127.0.0.1:9")
    one_error(code, err, "reachable")
    assert time.perf_counter() - t0 < 14, "README: exit 2 within 15 s"
    assert not (tmp_path / "o").exists()


# 8. Ctrl-C: `sargeo: interrupted`, exit 130, one line, nothing left behind
def _interrupt(argv, when, group=False, cwd=None, timeout=240, env=None):
    """Run the command, send SIGINT (to its process group, as a terminal's Ctrl-C does,
    with ``group``) once a stderr line contains ``when`` and a second has passed; return
    (exit status, stderr lines after the signal, all stderr)."""
    import signal
    import threading
    import time
    p = subprocess.Popen([sys.executable, "-m", "sargeo_cli.main", *map(str, argv)],
                         stderr=subprocess.PIPE, text=True, cwd=cwd,
                         start_new_session=group, env=env)
    lines, seen = [], threading.Event()

    def read():
        for ln in p.stderr:
            lines.append(ln.rstrip("\n"))
            if when in ln:
                seen.set()
    t = threading.Thread(target=read, daemon=True)
    t.start()
    assert seen.wait(timeout), "\n".join(lines)
    time.sleep(1.0)
    n = len(lines)
    if p.poll() is None:
        if group:
            os.killpg(p.pid, signal.SIGINT)
        else:
            p.send_signal(signal.SIGINT)
    p.wait(timeout=timeout)
    t.join(10)
    return p.returncode, lines[n:], "\n".join(lines)


SLOW = ["--resolution", "0.06", "--tile-size", "256", "-v"]


def test_ctrl_c_during_a_single_scene_ortho(tmp_path):
    for k in range(3):
        out = tmp_path / f"o{k}" / "x.tif"
        code, after, err = _interrupt([*ORTHO, "--out", out, *SLOW], "output grid")
        assert code == 130, err[-3000:]
        assert [ln for ln in after if ln.startswith("sargeo: ") and "debug" not in ln] == \
            ["sargeo: interrupted"], err[-3000:]
        assert "Traceback" not in err and "internal error" not in err
        assert not out.parent.exists() or not list(out.parent.iterdir()), "nothing left"


def test_ctrl_c_while_the_kernels_compile(tmp_path):
    """A first run on a machine compiles the kernels: a Ctrl-C that lands in numba's
    compiler (a callback into Python, where Python drops the KeyboardInterrupt) is still
    `interrupted`, exit 130."""
    env = dict(os.environ, SARGEO_CACHE_DIR=str(tmp_path / "cache"))
    out = tmp_path / "o" / "x.tif"
    code, after, err = _interrupt([*ORTHO, "--out", out, *SLOW], "output grid", env=env)
    assert code == 130, err[-3000:]
    assert [ln for ln in after if ln.startswith("sargeo: ") and "debug" not in ln] == \
        ["sargeo: interrupted"], err[-3000:]
    assert "Traceback" not in err and "internal error" not in err


def test_ctrl_c_during_a_block_ortho_with_workers(tmp_path):
    out = tmp_path / "blk"
    code, after, err = _interrupt([*ORTHO, "--out-dir", out, "--workers", "2", *SLOW[:-1]],
                                  "dask:", group=True)
    assert code == 130, err[-3000:]
    assert after == ["sargeo: interrupted"], err[-3000:]


# 7. which orientation each scene got is said; the README's block applies one
def test_ortho_says_which_orientation_each_scene_gets(tmp_path, capsys):
    base = ["ortho", S / "scene.json", "--dem", S / "dem.tif", "--resolution", "8"]
    code, _, err = run(capsys, *base, "--out", tmp_path / "a.tif")
    assert code == 0, err
    assert "S-01: the product's own (POS) geometry: no --orientation" in err
    code, _, err = run(capsys, *base, "--out", tmp_path / "b.tif", "--orientation",
                       S / "orientation.json")
    assert code == 0, err
    line = next(ln for ln in err.splitlines() if "S-01: " in ln)
    assert "group S-01's correction" in line and "orientation.json" in line


def test_the_readme_block_ortho_applies_an_adjusted_orientation():
    import shlex
    from .test_80_readme import commands
    cmds = [shlex.split(c) for c in commands()]
    blocks = [a for a in cmds if a[1] == "ortho" and "--out-dir" in a]
    assert blocks
    for a in blocks:
        o = a[a.index("--orientation") + 1] if "--orientation" in a else None
        assert o is not None, a
        made = [c for c in cmds if c[1] == "adjust" and c[c.index("--out") + 1] == o]
        assert made and cmds.index(made[0]) < cmds.index(a), "written by an earlier adjust"


# 16. --resume of a finished or interrupted block: nothing recomputed, every pixel counted
def _sample_job(tmp_path, tile=128):
    from sargeo.io import read_scene
    from sargeo.io.raster import DemSpec
    from sargeo.io.orientation_json import read_orientation
    from sargeo.ortho import OrthoOptions
    from sargeo.production import DemSource, plan_block
    from sargeo.production.plan import block_grid
    from sargeo.sensors import make_model
    m = make_model(read_scene(S / "scene.json"), "rcd", read_orientation(S / "orientation.json"))
    spec = DemSpec((str(S / "dem.tif"),))
    dem = spec.read()
    grid = block_grid([m], dem, resolution=2.0)
    return plan_block([m], [S / "image.tif"], dem, DemSource(spec), grid,
                      OrthoOptions(tile_size=tile), tmp_path / "o" / ".sargeo")


class _StopAfter:
    """An executor that computes ``n`` tasks and then stops as a Ctrl-C would."""

    workers = 1

    def __init__(self, n):
        self.n = n

    def run(self, fn, shared, items, key=None):
        for k, it in enumerate(items):
            if k == self.n:
                raise KeyboardInterrupt
            yield fn(shared, *it)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        pass


def test_resume_of_a_finished_or_interrupted_block(tmp_path):
    from sargeo.production import SerialExecutor, produce_block
    job = _sample_job(tmp_path)
    out = tmp_path / "o"
    n = len(job.tasks())
    assert n >= 6
    full = produce_block(job, out, SerialExecutor())
    assert full.tiles_computed == n and full.data_pixels > 0
    cog = Path(full.scene_paths["S-01"])
    stamp = cog.stat().st_mtime_ns
    again = produce_block(job, out, SerialExecutor(), resume=True)
    assert again.tiles_computed == 0 and again.tiles_skipped == n
    assert again.data_pixels == full.data_pixels
    assert cog.stat().st_mtime_ns == stamp, "the finished ortho is not written again"
    # interrupted half-way, then resumed: the kept tiles' pixels count too
    job2 = _sample_job(tmp_path / "p")
    part = tmp_path / "p" / "o"
    with pytest.raises(KeyboardInterrupt):
        produce_block(job2, part, _StopAfter(n // 2), keep_tiles=True)
    res = produce_block(job2, part, SerialExecutor(), resume=True)
    assert res.tiles_computed == n - n // 2 and res.tiles_skipped == n // 2
    assert res.data_pixels == full.data_pixels


# 18. an ETA from the rate of the work, not of the start-up
def test_the_eta_leaves_out_the_start_up():
    """30 s of start-up (planning, a cluster, the first tile's compilation), then a tile per
    second: after 10 of 100 tiles the ETA is 90 s, within 2 %."""
    from sargeo_cli.common import Progress
    bar = Progress("ortho", "tiles")
    assert bar.eta(0.0, 0, 100) is None                  # the count starts
    t = 30.0
    assert bar.eta(t, 1, 100) is None                    # the first tile: start-up in it
    for done in range(2, 11):
        t += 1.0
        e = bar.eta(t, done, 100)
    assert abs(e - 90.0) <= 0.02 * 90.0, e
    # a new stage (the mosaic) starts over
    assert bar.eta(t + 1, 0, 20) is None and bar.eta(t + 5, 1, 20) is None
    assert bar.eta(t + 7, 3, 20) == pytest.approx(17.0)


# 17. the default runs small blocks in this process
def test_the_default_executor_is_this_process_for_small_blocks(tmp_path, capsys):
    from sargeo_cli.ortho import default_workers
    assert default_workers(1e6, 2)[0] == 0
    assert default_workers(1e10, 2)[0] == 0
    assert default_workers(1e6, 16)[0] == 0
    assert default_workers(1e9, 16)[0] == 16
    code, _, err = run(capsys, *ORTHO, "--out-dir", tmp_path / "o", "--resolution", "4")
    assert code == 0, err
    assert "tasks in this process" in err and "dask:" not in err


def test_a_killed_ortho_leaves_nothing_the_next_run_keeps(tmp_path):
    """SIGKILL of a single-scene ortho half-way leaves its hidden tile folder; the next run
    for the same output removes it (a folder of a run still going stays)."""
    import signal
    import socket
    out = tmp_path / "x.tif"
    p = subprocess.Popen([sys.executable, "-m", "sargeo_cli.main", *map(str, ORTHO), "--out",
                          str(out), *SLOW], stderr=subprocess.PIPE, text=True)
    for ln in p.stderr:
        if "ortho: " in ln or "output grid" in ln:
            break
    import time
    t0 = time.time()
    while time.time() - t0 < 120 and not any(q.is_dir() for q in tmp_path.iterdir()):
        time.sleep(0.05)
    time.sleep(1.0)
    p.send_signal(signal.SIGKILL)
    p.wait(60)
    left = [q for q in tmp_path.iterdir() if q.name.startswith(".x.tif.")]
    assert left, "the killed run left its temporaries"
    live = tmp_path / f".x.tif.sargeo-{socket.gethostname()}-{os.getpid()}-live"
    live.mkdir()
    r = _cli(*ORTHO, "--out", out, "--resolution", "8")
    assert r.returncode == 0, r.stderr
    assert sorted(q.name for q in tmp_path.iterdir()) == sorted(["x.tif", live.name])


# 21. the output grid ends where the DEM does
def test_the_output_grid_is_cut_to_the_dem(tmp_path, capsys):
    """A DEM over the middle of the scene: the grid covers that DEM (not the whole
    footprint), and holds every data pixel of the uncut grid."""
    from rasterio.windows import Window
    with rasterio.open(S / "dem.tif") as ds:
        prof = ds.profile
        w = Window(105, 105, 50, 50)
        h = ds.read(1, window=w)
        prof.update(width=50, height=50, transform=ds.window_transform(w))
        prof.pop("blockysize", None)
        prof.pop("blockxsize", None)
        tags = ds.tags()
    small = tmp_path / "dem_small.tif"
    with rasterio.open(small, "w", **prof) as ds:
        ds.write(h[None])
        ds.update_tags(**tags)
    base = ["ortho", S / "scene.json", "--dem", small, "--orientation", S / "orientation.json",
            "--resolution", "1"]
    code, _, err = run(capsys, *base, "--out", tmp_path / "cut.tif")
    assert code == 0, err
    assert "cut to the DEM's extent" in err
    with rasterio.open(tmp_path / "cut.tif") as ds:
        cut = ds.read(1)
        b = ds.bounds
    with rasterio.open(small) as ds:
        d = ds.bounds
    assert b.left >= d.left - 1 and b.right <= d.right + 1
    assert b.bottom >= d.bottom - 1 and b.top <= d.top + 1
    # the uncut grid (the footprint's box, as the ortho on the whole DEM has it) has no data
    # pixel more
    code, _, err = run(capsys, *ORTHO, "--resolution", "1", "--out", tmp_path / "ref.tif")
    assert code == 0, err
    with rasterio.open(tmp_path / "ref.tif") as ds:
        f = ds.bounds
    code, _, err = run(capsys, *base, "--out", tmp_path / "whole.tif", "--bounds",
                       str(f.left), str(f.bottom), str(f.right), str(f.top))
    assert code == 0, err
    with rasterio.open(tmp_path / "whole.tif") as ds:
        whole = ds.read(1)
    assert whole.size > 1.5 * cut.size
    assert abs(int(np.isfinite(whole).sum()) - int(np.isfinite(cut).sum())) <= \
        0.01 * np.isfinite(cut).sum()


def test_library_errors_do_not_name_a_flag_twice(tmp_path):
    from sargeo.errors import InputError
    from sargeo.io import read_scene
    from sargeo.io.orientation_json import read_orientation
    from sargeo.sensors import make_model
    with pytest.raises(InputError) as e:
        make_model(read_scene(S / "scene.json"), "xyz")
    assert not str(e.value).startswith("--") and "model: model" not in str(e.value)
    o = json.loads((S / "orientation.json").read_text())
    o["model"] = "xyz"
    bad = tmp_path / "o.json"
    bad.write_text(json.dumps(o))
    with pytest.raises(InputError) as e:
        read_orientation(bad)
    assert str(e.value).startswith(f"{bad}: model: expected one of rd, leberl, rcd, rcp")


def test_complex_bands_are_described_as_such(tmp_path, capsys):
    from rasterio.transform import from_origin
    from sargeo.geodesy import from_ecef
    from sargeo.io import sicd
    from sargeo.sensors import sicd as sicd_projection
    f = SHARED_FIXTURES / "sicd" / "sicd_50x50.nitf"
    if not f.exists():
        pytest.skip("no SICD fixture")
    g = sicd.read_sicd(f)
    lon, lat, _ = from_ecef(sicd_projection.image_to_ground(g, [25.0], [25.0], 50.0))
    dem = tmp_path / "flat.tif"
    with rasterio.open(dem, "w", driver="GTiff", width=140, height=140, count=1,
                       dtype="float32", crs="EPSG:4979",
                       transform=from_origin(lon[0] - 0.035, lat[0] + 0.035, 0.0005,
                                             0.0005)) as ds:
        ds.write(np.full((1, 140, 140), 50.0, np.float32))
    for extra, want in (([], "complex DN (I + jQ)"), (["--amplitude"], "amplitude |DN|")):
        out = tmp_path / f"o{len(extra)}.tif"
        code, _, err = run(capsys, "ortho", f, "--dem", dem, "--out", out, "--resolution",
                           "4", *extra)
        assert code == 0, err
        with rasterio.open(out) as ds:
            assert ds.descriptions[0] == want


def test_no_deprecated_affine_arithmetic(tmp_path):
    """The terrain-flattening margins map coordinates without `Affine * tuple` (deprecated
    in affine 3): the gamma0-rtc ortho runs with that warning made an error."""
    r = subprocess.run([sys.executable, "-W",
                        "error::PendingDeprecationWarning:sargeo.radiometry.margins", "-m",
                        "sargeo_cli.main",
                        *map(str, ORTHO), "--out", str(tmp_path / "g.tif"), "--radiometry",
                        "gamma0-rtc", "--resolution", "4"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
