"""Layer 6: the command line: outputs, round trips through files, exit codes and messages."""

import csv
import json
import shutil

import numpy as np
import pytest

from sargeo.io import read_scene as load_scene
from sargeo.scene import SPEED_OF_LIGHT
from sargeo_cli.main import main

from .conftest import ROOT, s1_annotations

SAMPLE = ROOT / "sample_data"


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def read_rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_orient_sample_reports_table1_models_and_resection(tmp_path, capsys):
    rep = tmp_path / "r.json"
    ori = tmp_path / "o.json"
    code, _, err = run(capsys, "orient", SAMPLE / "scene.json", "--points", SAMPLE / "gcps.csv",
                       "--measurements", SAMPLE / "measurements.csv", "--resect",
                       "--self-calibration", "--json", rep, "--orientation-out", ori)
    assert code == 0, err
    d = json.loads(rep.read_text())
    assert set(d["models"]) == {"leberl", "rd", "rcp", "rcd"}
    for a, b in zip(d["models"]["rd"]["points"], d["models"]["rcd"]["points"]):
        assert abs(a["v_x"] - b["v_x"]) < 1e-6
    assert d["models"]["leberl"]["rms_x"] > 100 * d["models"]["rd"]["rms_x"] / 10
    r = d["resection"]
    assert r["converged"]
    # the simulated measurement noise is 0.5 px: the adjusted residuals are at that level
    assert r["after"]["rms_x"] < 1.5 and r["after"]["rms_y"] < 1.5
    assert r["before"]["rms_y"] > 4.0
    o = json.loads(ori.read_text())
    assert o["format"] == "sargeo-orientation/1" and "E1-03" in o["groups"]
    # the estimated orientation, applied by project, moves the GCPs onto their measurements
    img = tmp_path / "img.csv"
    code, _, err = run(capsys, "project", SAMPLE / "scene.json", "--to", "image", "--points",
                       SAMPLE / "gcps.csv", "--orientation", ori, "--out", img)
    assert code == 0, err
    meas = {m["point_id"]: m for m in read_rows(SAMPLE / "measurements.csv")}
    dl = [float(p["line"]) - float(meas[p["id"]]["line"]) for p in read_rows(img)]
    dc = [float(p["column"]) - float(meas[p["id"]]["column"]) for p in read_rows(img)]
    assert np.sqrt(np.mean(np.square(dl))) < 1.5 and np.sqrt(np.mean(np.square(dc))) < 1.5


def _write_plane_dem(path, crs="EPSG:32649"):
    import rasterio
    from rasterio.transform import from_origin
    from sargeo.geodesy import from_ecef, to_ecef
    x0, y0 = from_ecef(to_ecef([113.06], [34.47], [0.0]), crs)[:2]
    tr = from_origin(float(x0[0]) - 20000, float(y0[0]) + 20000, 25.0, 25.0)
    cols, rows = np.meshgrid(np.arange(1600), np.arange(1600))
    h = 300.0 + 0.004 * cols * 25.0 - 0.002 * rows * 25.0
    with rasterio.open(path, "w", driver="GTiff", width=1600, height=1600, count=1,
                       dtype="float64", crs=crs, transform=tr) as ds:
        ds.write(h[None])
    return tr


def test_project_round_trip_through_files_on_a_dem(tmp_path, capsys):
    from sargeo.io.raster import read_dem
    dem_path = tmp_path / "dem.tif"
    _write_plane_dem(dem_path)
    dem = read_dem(dem_path)
    rng = np.random.default_rng(3)
    # image points -> ground on the DEM -> image again
    img = tmp_path / "img.csv"
    with open(img, "w") as fh:
        fh.write("id,line,column\n")
        for k in range(40):
            fh.write(f"Q{k},{rng.uniform(0, 15999)},{rng.uniform(2000, 19999)}\n")
        fh.write("NEAR,100.0,1.0\n")  # closer than the terrain is below: no solution
    gnd = tmp_path / "gnd.csv"
    code, _, err = run(capsys, "project", SAMPLE / "scene.json", "--to", "ground", "--points",
                       img, "--dem", dem_path, "--out", gnd)
    assert code == 0, err
    assert "1 of 41 points have no ground solution" in err
    rows = read_rows(gnd)
    assert rows[-1]["id"] == "NEAR" and rows[-1]["x"] == ""
    ok = rows[:-1]
    lon = np.array([float(r["x"]) for r in ok])
    lat = np.array([float(r["y"]) for r in ok])
    h = np.array([float(r["z"]) for r in ok])
    assert np.abs(dem.sample_geodetic(lon, lat) - h).max() < 1e-3
    gcsv = tmp_path / "g.csv"
    with open(gcsv, "w") as fh:
        fh.write("id,x,y,z\n")
        for r in ok:
            fh.write(f"{r['id']},{r['x']},{r['y']},{r['z']}\n")
    back = tmp_path / "back.csv"
    code, _, err = run(capsys, "project", SAMPLE / "scene.json", "--to", "image", "--points",
                       gcsv, "--out", back)
    assert code == 0, err
    src = {r["id"]: r for r in read_rows(img)}
    # the files carry ground coordinates to 0.1 mm (1e-9 deg, 1e-4 m): 0.1 mm is 4e-4 of a
    # 0.25 m range pixel, and slant range and height errors add up across the geometry
    for r in read_rows(back):
        assert abs(float(r["line"]) - float(src[r["id"]]["line"])) < 2e-3
        assert abs(float(r["column"]) - float(src[r["id"]]["column"])) < 2e-3


def test_project_keeps_rows_without_solution(tmp_path, capsys):
    pts = tmp_path / "p.csv"
    pts.write_text("id,x,y,z\nA,113.05,34.45,300\nFAR,10.0,50.0,100\n")
    out = tmp_path / "o.csv"
    code, _, err = run(capsys, "project", SAMPLE / "scene.json", "--to", "image", "--points",
                       pts, "--out", out)
    assert code == 0
    rows = read_rows(out)
    assert [r["id"] for r in rows] == ["A", "FAR"]
    assert rows[1]["line"] == "" and rows[0]["line"] != ""
    assert "1 of 2 points have no image position" in err


@pytest.mark.skipif(not s1_annotations(), reason="Sentinel-1 fixtures not found")
def test_project_accepts_sentinel1_annotation(tmp_path, capsys):
    from sargeo.io.sentinel1 import read_geolocation_grid
    f = s1_annotations()[1]
    g = read_geolocation_grid(f)
    pts = tmp_path / "p.csv"
    with open(pts, "w") as fh:
        fh.write("id,x,y,z\n")
        for k in range(0, g.line.size, 50):
            fh.write(f"G{k},{float(g.longitude_deg[k])!r},{float(g.latitude_deg[k])!r},"
                     f"{float(g.height_m[k])!r}\n")
    out = tmp_path / "o.csv"
    code, _, err = run(capsys, "project", f, "--to", "image", "--points", pts, "--model", "rd",
                       "--out", out)
    assert code == 0, err
    scene = load_scene(f)
    epoch = np.datetime64(scene.epoch.rstrip("Z"), "ns")
    ati = scene.image.line_interval_s
    for r in read_rows(out):
        k = int(r["id"][1:])
        assert abs(float(r["line"]) - g.line[k]) < 0.01
        assert abs(float(r["column"]) - g.pixel[k]) < 0.01
        # the zero-Doppler times and ranges: ESA's grid within 0.01 line / 0.01 px
        t = (np.datetime64(r["azimuth_time"].rstrip("Z"), "ns") - epoch) / np.timedelta64(1, "s")
        assert abs(t - g.azimuth_time_s[k]) < 0.01 * ati
        assert abs(float(r["slant_range_m"]) - SPEED_OF_LIGHT * g.slant_range_time_s[k] / 2) \
            < 0.01 * scene.image.range_pixel_m


@pytest.mark.parametrize("case, expect", [
    ("missing-scene", "nope.json"),
    ("unknown-key", "image.colour"),
    ("bad-crs", "--crs"),
    ("bad-number", "row 3, column 'y'"),
    ("bad-model-list", "--models"),
    ("bad-orientation", "groups.E1-03.f_dg"),
    ("nan-in-scene", "doppler.coefficients_hz[0]"),
])
def test_bad_input_exit_2_with_one_clear_line(tmp_path, capsys, case, expect):
    scene = tmp_path / "scene.json"
    shutil.copy(SAMPLE / "scene.json", scene)
    pts = tmp_path / "p.csv"
    pts.write_text("id,x,y,z\nA,113.05,34.45,300\nB,113.05,north,300\n"
                   if case == "bad-number" else "id,x,y,z\nA,113.05,34.45,300\n")
    out = tmp_path / "out.csv"
    args = ["project", scene, "--to", "image", "--points", pts, "--out", out]
    if case == "missing-scene":
        args[1] = tmp_path / "nope.json"
    elif case == "unknown-key":
        d = json.loads(scene.read_text())
        d["image"]["colour"] = "grey"
        scene.write_text(json.dumps(d))
    elif case == "bad-crs":
        args += ["--crs", "EPSG:99999999"]
    elif case == "bad-orientation":
        o = tmp_path / "o.json"
        o.write_text(json.dumps({"format": "sargeo-orientation/1", "model": "rcd", "groups": {
            "E1-03": {"scenes": ["E1-03"], "t_ref_s": 20.0, "f_dg": [0.1, 0.0]}}}))
        args += ["--orientation", o]
    elif case == "nan-in-scene":
        scene.write_text(scene.read_text().replace('"coefficients_hz": [\n   -322.0',
                                                   '"coefficients_hz": [\n   NaN'))
    elif case == "bad-model-list":
        args = ["orient", scene, "--points", pts, "--measurements", SAMPLE / "measurements.csv",
                "--models", "rd,xyz", "--json", out]
    code, _, err = run(capsys, *args)
    assert code == 2
    lines = [ln for ln in err.strip().splitlines() if ln]
    assert len(lines) == 1 and expect in lines[0] and "Traceback" not in err
    assert not out.exists()


@pytest.fixture(scope="module")
def small_block(tmp_path_factory):
    out = tmp_path_factory.mktemp("block")
    assert main(["simulate", "small", "--out", str(out), "--seed", "5"]) == 0
    return out


def test_simulate_writes_the_spec_layout(small_block):
    for name in ("scenes", "dem.tif", "points.csv", "measurements.csv", "gcp_layouts.json",
                 "truth/points.csv", "truth/scenes", "truth/errors.json", "README.md"):
        assert (small_block / name).exists(), name
    layouts = json.loads((small_block / "gcp_layouts.json").read_text())
    assert [len(layouts[k]) for k in ("0", "1", "4", "5", "9", "15")] == [0, 1, 4, 5, 9, 15]


def test_adjust_end_to_end_and_orientation_feeds_project(small_block, tmp_path, capsys):
    b = small_block
    layouts = json.loads((b / "gcp_layouts.json").read_text())
    ctrl = tmp_path / "ctrl.json"
    ctrl.write_text(json.dumps(layouts["9"]))
    args = ["adjust", b / "scenes", "--measurements", b / "measurements.csv", "--points",
            b / "points.csv", "--control-file", ctrl, "--self-calibration", "--pos-sigma-m", "5",
            "--att-sigma-deg", "0.1", "--out", tmp_path / "o.json", "--report",
            tmp_path / "r.json", "--points-out", tmp_path / "adj.csv", "--plot",
            tmp_path / "plot.png"]
    code, out, err = run(capsys, *args)
    assert code == 0, err
    rep = json.loads((tmp_path / "r.json").read_text())
    for key in ("model", "converged", "iterations", "sigma0", "observations", "unknowns",
                "redundancy", "image_residuals", "control", "check", "calibration", "rejected"):
        assert key in rep
    assert rep["converged"] and abs(rep["sigma0"] - 1) < 0.15
    assert rep["control"]["count"] == 9 and rep["check"]["count"] == 16
    assert rep["check"]["rms_plane_m"] < 0.5 and rep["check"]["rms_height_m"] < 0.5
    assert "check" in out and (tmp_path / "plot.png").stat().st_size > 1000
    # adjusted points against the truth
    truth = {r["id"]: r for r in read_rows(b / "truth" / "points.csv")}
    from sargeo.geodesy import to_ecef
    adj = [r for r in read_rows(tmp_path / "adj.csv") if r["x"]]
    a = to_ecef(*(np.array([float(r[c]) for r in adj]) for c in "xyz"))
    t = to_ecef(*(np.array([float(truth[r["id"]][c]) for r in adj]) for c in "xyz"))
    assert np.sqrt(np.mean(np.sum((a - t) ** 2, axis=1))) < 0.6
    # the adjusted orientation puts the check points onto their measurements
    meas = [m for m in read_rows(b / "measurements.csv") if m["point_id"] in truth]
    sid = meas[0]["scene_id"]
    pts = tmp_path / "pts.csv"
    with open(pts, "w") as fh:
        fh.write("id,x,y,z\n")
        for m in meas:
            if m["scene_id"] == sid:
                r = truth[m["point_id"]]
                fh.write(f"{m['point_id']},{r['x']},{r['y']},{r['z']}\n")
    for orientation, limit in ((None, None), (tmp_path / "o.json", 1.5)):
        extra = ["--orientation", orientation] if orientation else []
        code, _, err = run(capsys, "project", b / "scenes" / f"{sid}.json", "--to", "image",
                           "--points", pts, "--out", tmp_path / "img.csv", *extra)
        assert code == 0, err
        got = {r["id"]: r for r in read_rows(tmp_path / "img.csv")}
        d = [np.hypot(float(got[m["point_id"]]["line"]) - float(m["line"]),
                      float(got[m["point_id"]]["column"]) - float(m["column"]))
             for m in meas if m["scene_id"] == sid]
        rms = np.sqrt(np.mean(np.square(d)))
        if limit is None:
            before = rms
        else:
            assert rms < limit and rms < before / 3


@pytest.mark.parametrize("case, expect", [
    ("unknown-scene", "scene_id"),
    ("unknown-control", "--control"),
    ("infinite-sigma", "--pos-sigma-m: expected a sigma > 0 and at most 100000 m, got 'inf'"),
])
def test_adjust_bad_input(small_block, tmp_path, capsys, case, expect):
    b = small_block
    meas = b / "measurements.csv"
    args = ["adjust", b / "scenes", "--measurements", meas, "--points", b / "points.csv",
            "--out", tmp_path / "o.json", "--report", tmp_path / "r.json", "--points-out",
            tmp_path / "p.csv"]
    if case == "unknown-scene":
        bad = tmp_path / "m.csv"
        bad.write_text(meas.read_text() + "T00001,NOPE-01,10.0,10.0,0.5\n")
        args[3] = bad
    elif case == "unknown-control":
        args += ["--control", "K001,ZZZ"]
    else:
        args += ["--pos-sigma-m", "inf"]
    code, _, err = run(capsys, *args)
    assert code == 2
    assert expect in err and "Traceback" not in err
    assert not (tmp_path / "o.json").exists()


def test_ortho_main_job_on_the_sample(tmp_path, capsys):
    """The README's main job: the bundled scene, image, DEM and orientation."""
    import rasterio
    s = SAMPLE / "ortho"
    out, png = tmp_path / "ortho.tif", tmp_path / "ortho.png"
    code, _, err = run(capsys, "ortho", s / "scene.json", "--dem", s / "dem.tif", "--orientation",
                       s / "orientation.json", "--out", out, "--quicklook", png)
    assert code == 0, err
    with rasterio.open(out) as ds:
        a = ds.read(1)
        tags = ds.tags()
        assert ds.crs.to_epsg() == 32649 and ds.overviews(1)
    ok = np.isfinite(a)
    assert ok.mean() > 0.8
    assert a[ok].std() > 0.2 * a[ok].mean()  # an image, not a constant
    assert tags["SARGEO_SCENE"] == "S-01" and tags["SARGEO_MODEL"] == "rcd"
    assert "ellipsoidal" in tags["SARGEO_HEIGHTS"] and png.stat().st_size > 1000
    code, _, err = run(capsys, "ortho", s / "scene.json", "--dem", s / "dem.tif", "--crs",
                       "EPSG:99999999", "--out", tmp_path / "bad.tif")
    assert code == 2 and "--crs" in err and not (tmp_path / "bad.tif").exists()


@pytest.fixture(scope="module")
def pair_block(tmp_path_factory):
    """`sargeo simulate pair --images` (single-look), written once for the match tests."""
    from sargeo import simulate
    d = tmp_path_factory.mktemp("pair")
    b = simulate.simulate_block(simulate.preset("pair"), seed=5)
    simulate.write_block(b, d, simulate.render_images(b, looks=1))
    return d


def test_match_writes_measurements_that_adjust_reads(pair_block, tmp_path, capsys):
    d = pair_block
    out, rep, png = tmp_path / "m.csv", tmp_path / "r.json", tmp_path / "p.png"
    code, text, err = run(capsys, "match", d / "scenes", "--dem", d / "dem.tif", "--out", out,
                          "--spacing", 30, "--template-m", 80, "--points", d / "points.csv",
                          "--reference-measurements", d / "measurements.csv",
                          "--report", rep, "--plot", png)
    assert code == 0, err
    assert "tie points per overlap" in text and "points/s" in text
    rows = read_rows(out)
    assert {r["scene_id"] for r in rows} == {"E1-01", "W1-01"}
    assert all(float(r["sigma_px"]) > 0 for r in rows)
    ties = {r["point_id"] for r in rows if r["point_id"].startswith("M")}
    known = {r["point_id"] for r in rows if r["point_id"].startswith("K")}
    assert len(ties) >= 15 and len(known) >= 5
    d_rep = json.loads(rep.read_text())
    assert d_rep["overlaps"][0]["tie_points"] >= 20
    assert len(d_rep["attempts"]) == d_rep["pair_attempts"]
    assert png.stat().st_size > 1000
    # the reference measurement of a known point is kept as given
    given = {(r["point_id"], r["scene_id"]): r for r in read_rows(d / "measurements.csv")}
    for r in rows:
        g = given.get((r["point_id"], r["scene_id"]))
        if g is not None and r["point_id"] in known:
            break
    else:
        pytest.fail("no known point kept its reference measurement")
    assert abs(float(r["line"]) - float(g["line"])) < 1e-6
    lay = json.loads((d / "gcp_layouts.json").read_text())
    code, _, err = run(capsys, "adjust", d / "scenes", "--measurements", out, "--points",
                       d / "points.csv", "--control", ",".join(lay["5"]), "--self-calibration",
                       "--out", tmp_path / "o.json", "--report", tmp_path / "a.json",
                       "--points-out", tmp_path / "p.csv")
    assert code == 0, err


def test_match_bad_input_is_named_and_the_rest_is_matched(pair_block, tmp_path, capsys):
    d = tmp_path / "b"
    shutil.copytree(pair_block, d)
    # a third scene far off the DEM: reported, the pair still matched
    far = json.loads((d / "scenes" / "W1-01.json").read_text())
    far["id"] = "FAR"
    far["trajectory"]["positions_m"] = [[x + 30000.0, y, z] for x, y, z in
                                        far["trajectory"]["positions_m"]]
    (d / "scenes" / "FAR.json").write_text(json.dumps(far))
    code, _, err = run(capsys, "match", d / "scenes", "--dem", d / "dem.tif", "--out",
                       tmp_path / "m.csv", "--spacing", 60)
    assert code == 0, err
    assert "FAR.json" in err and "does not cover" in err
    # an image missing: one scene left, nothing to match with
    (d / "images" / "W1-01.tif").unlink()
    (d / "scenes" / "FAR.json").unlink()
    code, _, err = run(capsys, "match", d / "scenes", "--dem", d / "dem.tif", "--out",
                       tmp_path / "m2.csv", "--spacing", 60)
    assert code == 2
    assert "W1-01.tif does not exist" in err and "at least two scenes" in err
    assert "Traceback" not in err and not (tmp_path / "m2.csv").exists()
    code, _, err = run(capsys, "match", d / "scenes", "--dem", tmp_path / "none.tif", "--out",
                       tmp_path / "m3.csv")
    assert code == 2 and "none.tif" in err
    code, _, err = run(capsys, "match", d / "scenes", "--dem", d / "dem.tif", "--out",
                       tmp_path / "m3.csv", "--spacing", -5)
    assert code == 2 and "--spacing" in err
