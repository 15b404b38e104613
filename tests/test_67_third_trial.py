"""Layer 6d: a third new user's trial (issue 20, on a fresh clone). Output names that say
another format, absurd numbers, folders that hold other sargeo outputs, control points
without measurements and failed runs: exit 2 with one line before any work, or nothing
written."""

import json
import shutil
import warnings

import numpy as np
import pytest

from sargeo_cli.main import main

from .conftest import ROOT, SHARED_FIXTURES, one_error, run_cli as run

SAMPLE = ROOT / "sample_data"
S = SAMPLE / "ortho"
ORTHO = ["ortho", S / "scene.json", "--dem", S / "dem.tif", "--orientation",
         S / "orientation.json"]
NISAR = SHARED_FIXTURES / "nisar"


def _files(folder):
    return sorted(p for p in folder.rglob("*"))


# 1. an output whose name says another format than the one written
def test_output_names_of_another_format_are_refused_by_every_command(tmp_path, capsys):
    o = tmp_path / "o"
    o.mkdir()
    dem = o / "dem.tif"                  # an existing file that a wrong --plot would replace
    shutil.copy(S / "dem.tif", dem)
    keep = dem.read_bytes()
    sc, gcps, meas = SAMPLE / "scene.json", SAMPLE / "gcps.csv", SAMPLE / "measurements.csv"
    adjust = ["adjust", sc, "--measurements", meas, "--points", gcps, "--control",
              "P01,P02,P03"]
    good = {"--out": o / "o.json", "--report": o / "r.json", "--points-out": o / "p.csv"}
    cases = []
    for flag, bad in (("--plot", dem), ("--report", o / "r.csv"), ("--out", o / "o.txt"),
                      ("--points-out", o / "p.json")):
        outs = {**good, flag: bad}
        cases.append(([*adjust, *[a for kv in outs.items() for a in kv]], flag, ".png"
                      if flag == "--plot" else ".csv" if flag == "--points-out" else ".json"))
    cases += [
        (["project", sc, "--to", "image", "--points", gcps, "--out", o / "i.json"], "--out",
         ".csv"),
        (["orient", sc, "--points", gcps, "--measurements", meas, "--json", o / "r.csv"],
         "--json", ".json"),
        (["orient", sc, "--points", gcps, "--measurements", meas, "--json", o / "r.json",
          "--resect", "--orientation-out", o / "x.csv"], "--orientation-out", ".json"),
        (["match", S / "scene.json", sc, "--dem", S / "dem.tif", "--out", o / "t.json"],
         "--out", ".csv"),
        (["match", S / "scene.json", sc, "--dem", S / "dem.tif", "--out", o / "t.csv",
          "--report", o / "r.csv"], "--report", ".json"),
        (["match", S / "scene.json", sc, "--dem", S / "dem.tif", "--out", o / "t.csv",
          "--plot", o / "p.tif"], "--plot", ".png"),
        (["targets", NISAR / "REE_RSLC_out17.h5", "--points", NISAR / "REE_CR_INFO_out17.csv",
          "--out", o / "t.json"], "--out", ".csv"),
    ]
    for argv, flag, want in cases:
        code, _, err = run(capsys, *argv)
        line = one_error(code, err, flag)
        assert f"a name ending {want}" in line, line
    assert dem.read_bytes() == keep
    assert _files(o) == [dem], "nothing written"


# 9. an --out-dir (or a simulated block's --out) named like a file
def test_an_output_folder_named_like_a_file_is_refused(tmp_path, capsys):
    for argv, flag in (([*ORTHO, "--out-dir", tmp_path / "x.tif"], "--out-dir"),
                       ([*ORTHO, "--out-dir", tmp_path / "m.png", "--mosaic",
                         tmp_path / "m.tif"], "--out-dir"),
                       (["simulate", "pair", "--out", tmp_path / "b.json"], "--out")):
        code, _, err = run(capsys, *argv)
        line = one_error(code, err, flag)
        assert "a folder name" in line, line
    f = tmp_path / "afile"
    f.write_text("x")
    code, _, err = run(capsys, *ORTHO, "--out-dir", f)
    one_error(code, err, "a folder (it is a file)")
    assert _files(tmp_path) == [f]
    # a folder that exists keeps working whatever its name
    d = tmp_path / "old.tif"
    d.mkdir()
    code, _, err = run(capsys, *ORTHO, "--out-dir", d, "--resolution", "8", "-q")
    assert code == 0, err
    assert (d / "S-01.tif").is_file()


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """The README's simulated pair with its images."""
    d = tmp_path_factory.mktemp("pair") / "pair"
    assert main(["-q", "simulate", "pair", "--out", str(d), "--images"]) == 0
    return d


# 2. a --spacing that would make more candidates than fit
def test_a_match_spacing_that_makes_too_many_candidates_is_refused(pair, tmp_path, capsys):
    import re
    for spacing in ("1e-9", "0.1"):
        code, _, err = run(capsys, "match", pair / "scenes", "--dem", pair / "dem.tif", "--out",
                           tmp_path / "t.csv", "--spacing", spacing)
        line = one_error(code, err, "--spacing")
        assert "1,000,000 candidate grid nodes" in line, line
        least = float(re.search(r"at least ([\d.e+-]+) m", line).group(1))
        w, h = (float(v) * 1e3 for v in re.search(r"\(([\d.]+) x ([\d.]+) km", line).groups())
        # the pair overlaps on some 0.5 x 0.7 km: a 1e6-node grid there is about 0.6 m
        assert 0.3e3 < w < 1e3 and 0.3e3 < h < 1e3, line
        assert 0.99 < least / np.sqrt(w * h / 1e6) < 1.1, line
    # a spacing beyond the block's extent: named as such (it was "scenes that overlap")
    code, _, err = run(capsys, "match", pair / "scenes", "--dem", pair / "dem.tif", "--out",
                       tmp_path / "t.csv", "--spacing", "1e9")
    line = one_error(code, err, "--spacing")
    assert "below the block's extent" in line, line
    assert not list(tmp_path.iterdir()), "nothing written"


# 11. the SICD projection of points far off the image: NaN without floating-point warnings
def test_sicd_projection_far_off_the_image_is_nan_without_warnings():
    from sargeo.geodesy import parse_crs, to_ecef
    from sargeo.io import read_scene
    from sargeo.sensors.sicd import ground_to_image, image_to_ground
    files = [p for p in sorted((SHARED_FIXTURES / "sicd").glob("*.sicd.xml"))][:1] + \
        [SHARED_FIXTURES / "sicd" / "sicd_50x50.nitf"]
    files = [f for f in files if f.exists()]
    if not files:
        pytest.skip("no SICD fixture")
    lon, lat = np.meshgrid(np.linspace(-180, 180, 25), np.linspace(-85, 85, 17))
    world = to_ecef(lon.ravel(), lat.ravel(), np.zeros(lon.size), parse_crs("EPSG:4979"))
    for f in files:
        geo = read_scene(f).sicd
        with warnings.catch_warnings():
            warnings.simplefilter("error")          # overflow in multiply was printed
            row, col, ok = ground_to_image(geo, world)
            assert np.isnan(row[~ok]).all() and np.isnan(col[~ok]).all()
            g = image_to_ground(geo, np.array([1e200, -1e300, 1e300]),
                                np.array([1e200, 1e300, 0.0]), 0.0)
            assert np.isnan(g).all()
            # the scene reference point still maps to its pixel (to 1e-6 px)
            r0, c0, ok0 = ground_to_image(geo, geo.scp[None])
        assert ok0[0], f
        want = geo.scp_pixel - np.array([geo.first_row, geo.first_col])
        assert abs(r0[0] - want[0]) < 1e-6 and abs(c0[0] - want[1]) < 1e-6, f


# 3. a folder of scenes that also holds sargeo's own outputs
def test_a_scene_folder_counts_only_its_products(pair, tmp_path, capsys):
    scenes = tmp_path / "scenes"
    shutil.copytree(pair / "scenes", scenes)
    ids = [ln.split(",")[0] for ln in (pair / "points.csv").read_text().splitlines()[1:5]]
    argv = ["adjust", scenes, "--measurements", pair / "measurements.csv", "--points",
            pair / "points.csv", "--control", ",".join(ids)]
    outs = {"--out": scenes / "orientation.json", "--report": scenes / "report.json",
            "--points-out": tmp_path / "adjusted.csv"}
    code, _, err = run(capsys, *argv, *[a for kv in outs.items() for a in kv])
    assert code == 0, err
    (scenes / "ties.csv").write_text("point_id,scene_id,line,column\n")
    (scenes / "notes.xml").write_text("<notes/>\n")
    # the same command again, over a folder that now holds its outputs
    o = tmp_path / "o"
    code, _, err = run(capsys, "-v", *argv, "--out", o / "o.json", "--report", o / "r.json",
                       "--points-out", o / "p.csv")
    assert code == 0, err
    skipped = next(ln for ln in err.splitlines() if "not scenes skipped" in ln)
    assert "notes.xml, orientation.json, report.json" in skipped, skipped
    rep = json.loads((o / "r.json").read_text())
    first = json.loads((scenes / "report.json").read_text())
    assert rep["redundancy"] == first["redundancy"]          # the same two scenes
    assert json.loads((o / "o.json").read_text())["groups"].keys() == \
        json.loads((scenes / "orientation.json").read_text())["groups"].keys()
    # a folder of no scene at all is named with what it holds
    other = tmp_path / "other"
    other.mkdir()
    shutil.copy(scenes / "report.json", other)
    code, _, err = run(capsys, *argv[:1], other, *argv[2:], "--out", tmp_path / "x.json",
                       "--report", tmp_path / "y.json", "--points-out", tmp_path / "z.csv")
    line = one_error(code, err, str(other))
    assert "folder of scene files" in line and "report.json" in line, line
    assert not (tmp_path / "x.json").exists()


# 4. control points without a measurement
def test_control_points_without_measurements_are_named(pair, tmp_path, capsys):
    lines = (pair / "points.csv").read_text().splitlines()
    header, rows = lines[0], lines[1:]
    ids = [r.split(",")[0] for r in rows]
    # two more known points that no scene measures
    extra = [",".join([f"X{k}", *r.split(",")[1:]]) for k, r in enumerate(rows[:2])]
    pts = tmp_path / "points.csv"
    pts.write_text("\n".join([header, *rows, *extra]) + "\n")
    o = tmp_path / "o"

    def adjust(control):
        return run(capsys, "adjust", pair / "scenes", "--measurements",
                   pair / "measurements.csv", "--points", pts, "--control", control, "--out",
                   o / "o.json", "--report", o / "r.json", "--points-out", o / "p.csv")
    code, _, err = adjust(",".join(ids[:4] + ["X0", "X1"]))
    assert code == 0, err
    warn = [ln for ln in err.splitlines() if "control points have no measurement" in ln]
    assert len(warn) == 1 and "2 of 6" in warn[0] and "X0, X1" in warn[0], err
    rep = json.loads((o / "r.json").read_text())
    assert rep["control"]["count"] == 4
    shutil.rmtree(o)
    code, _, err = adjust("X0,X1")
    line = one_error(code, err, "--control")
    assert "none of the 2 is measured" in line and "X0" in line, line
    assert not o.exists(), "nothing written"


# 5. heights off the Earth's surface
def test_project_heights_off_the_earth_are_refused(tmp_path, capsys):
    for h in ("1e12", "-20000", "10001"):
        code, _, err = run(capsys, "project", SAMPLE / "scene.json", "--to", "ground",
                           "--points", SAMPLE / "measurements.csv", "--height", h, "--out",
                           tmp_path / "g.csv")
        line = one_error(code, err, "--height")
        assert "-12000 to 10000 m" in line, line
    code, _, err = run(capsys, *ORTHO, "--out", tmp_path / "x.tif", "--geoid-offset-m", "1e9")
    one_error(code, err, "--geoid-offset-m")
    assert not list(tmp_path.iterdir())
    # the limits themselves are heights: the airborne sample (3 km) sees no ground at 9 km,
    # and says so with the sensor's height
    code, _, err = run(capsys, "project", SAMPLE / "scene.json", "--to", "ground", "--points",
                       SAMPLE / "measurements.csv", "--height", "9000", "--out",
                       tmp_path / "g.csv")
    line = one_error(code, err, "no point has a ground solution", want=1)
    assert "sensor (at about 3,000 m)" in line and "--height 9000 m" in line, line


def _csv_rows(path):
    import csv
    with open(path) as fh:
        return list(csv.DictReader(fh))


# 10. a project run that fails writes nothing; one bad point does not sink the batch
def test_project_that_fails_writes_nothing_and_bad_rows_are_named(tmp_path, capsys):
    meas = _csv_rows(SAMPLE / "measurements.csv")
    gcps = _csv_rows(SAMPLE / "gcps.csv")
    out = tmp_path / "g.csv"
    code, _, err = run(capsys, "project", SAMPLE / "scene.json", "--to", "ground", "--points",
                       SAMPLE / "measurements.csv", "--height", "9000", "--out", out)
    assert code == 1 and "not written" in err, err
    swapped = tmp_path / "swapped.csv"
    swapped.write_text("id,x,y,z\n" + "".join(f"{r['id']},{r['y']},{r['x']},{r['z']}\n"
                                              for r in gcps))
    code, _, err = run(capsys, "project", SAMPLE / "scene.json", "--to", "image", "--points",
                       swapped, "--out", tmp_path / "i.csv")
    line = one_error(code, err, "no point has an image position", want=1)
    assert "swapped" in line, line
    assert not list(tmp_path.glob("[gi].csv")), "nothing written"
    # one point far off the image in a batch: its row is empty and named, the others hold
    bad = tmp_path / "m.csv"
    bad.write_text("point_id,scene_id,line,column,sigma_px\n" + "".join(
        f"{r['point_id']},{r['scene_id']},{'-5e5' if k == 0 else r['line']},{r['column']},"
        f"{r['sigma_px']}\n" for k, r in enumerate(meas)))
    code, _, err = run(capsys, "project", SAMPLE / "scene.json", "--to", "ground", "--points",
                       bad, "--height", "300", "--out", out)
    assert code == 0, err
    warn = next(ln for ln in err.splitlines() if "no ground solution" in ln)
    assert f"1 of {len(meas)} points" in warn and warn.endswith(meas[0]["point_id"]), warn
    rows = _csv_rows(out)
    assert [r["id"] for r in rows] == [r["point_id"] for r in meas]
    assert rows[0]["x"] == "" and all(r["x"] and abs(float(r["z"]) - 300) < 1e-3
                                      for r in rows[1:])


def _ree():
    product, refl = NISAR / "REE_RSLC_out17.h5", NISAR / "REE_CR_INFO_out17.csv"
    if not product.exists():
        pytest.skip("no NISAR fixture")
    r = _csv_rows(refl)[0]
    return product, float(r["Longitude (deg)"]), float(r["Latitude (deg)"])


# 6. a reflector list with longitude and latitude swapped
def test_targets_with_swapped_lon_lat_names_the_file_and_the_order(tmp_path, capsys):
    product, lon, lat = _ree()
    out = tmp_path / "t.csv"
    for name, (x, y), expect in (("swapped.csv", (lat, lon), "look swapped"),
                                 ("far.csv", (10.0, 45.0), "far from the scene")):
        refl = tmp_path / name
        refl.write_text(f"id,x,y,z\nCR1,{x!r},{y!r},0\n")
        code, _, err = run(capsys, "targets", product, "--points", refl, "--out", out)
        line = one_error(code, err, str(refl), want=1)
        assert "no reflector" in line and "inside the image" in line and expect in line, line
        # the scene is where the survey says (within 0.001 deg)
        import re
        c_lon, c_lat = map(float, re.search(r"lon ([-\d.]+), lat ([-\d.]+)", line).groups())
        assert abs(c_lon - lon) < 1e-3 and abs(c_lat - lat) < 1e-3, line
        assert not out.exists(), "nothing written"
    refl = tmp_path / "right.csv"
    refl.write_text(f"id,x,y,z\nCR1,{lon!r},{lat!r},0\n")
    code, _, err = run(capsys, "targets", product, "--points", refl, "--out", out)
    assert code == 0, err
    assert _csv_rows(out)[0]["status"] == "ok"


# 7. chip sizes that no image or memory holds
def test_targets_chip_sizes_are_bounded(tmp_path, capsys):
    product, _, _ = _ree()
    refl = NISAR / "REE_CR_INFO_out17.csv"
    out = tmp_path / "t.csv"
    for chip in ("100000", "64x2000", "4"):
        code, _, err = run(capsys, "targets", product, "--points", refl, "--out", out,
                           "--chip", chip)
        line = one_error(code, err, "--chip")
        assert "from 8 to 1024" in line, line
    # larger than the 129 x 129 image: named with the image's size, before any work
    code, _, err = run(capsys, "targets", product, "--points", refl, "--out", out, "--chip",
                       "200x64")
    line = one_error(code, err, "--chip")
    assert "129 lines x 129 columns" in line and "200x64" in line, line
    assert not out.exists()
    code, _, err = run(capsys, "targets", product, "--points", refl, "--out", out, "--chip",
                       "128")
    assert code == 0, err


# 8. sigmas beyond any physical meaning
@pytest.mark.parametrize("command,flag,value,limit", [
    ("targets", "--sigma-floor-px", "1e300", "at most 10 px"),
    ("targets", "--sigma-floor-px", "-1", "at most 10 px"),
    ("adjust", "--pos-sigma-m", "1e300", "at most 100000 m"),
    ("adjust", "--att-sigma-deg", "200", "at most 180 deg"),
    ("adjust", "--cal-sigma-px", "1e6", "at most 100000 px"),
    ("adjust", "--sigma-px", "1e300", "at most 1000 px"),
    ("adjust", "--gcp-sigma-m", "1e300", "at most 10000 m"),
    ("orient", "--pos-drift-sigma-mps", "1e300", "at most 1000 m/s"),
    ("orient", "--att-drift-sigma-degps", "100", "at most 10 deg/s"),
    ("orient", "--vel-sigma-mps", "1e300", "at most 1000 m/s"),
    ("match", "--pos-sigma-m", "1e300", "at most 1000 m"),
    ("match", "--range-sigma-m", "5000", "at most 1000 m"),
    ("simulate", "--noise-px", "1e9", "at most 100 px"),
])
def test_sigma_options_are_bounded(tmp_path, capsys, command, flag, value, limit):
    sc, gcps, meas = SAMPLE / "scene.json", SAMPLE / "gcps.csv", SAMPLE / "measurements.csv"
    o = tmp_path / "o"
    argv = {
        "targets": ["targets", NISAR / "REE_RSLC_out17.h5", "--points",
                    NISAR / "REE_CR_INFO_out17.csv", "--out", o / "t.csv"],
        "adjust": ["adjust", sc, "--measurements", meas, "--points", gcps, "--control",
                   "P01,P02,P03", "--out", o / "o.json", "--report", o / "r.json",
                   "--points-out", o / "p.csv"],
        "orient": ["orient", sc, "--points", gcps, "--measurements", meas, "--json",
                   o / "r.json", "--resect"],
        "match": ["match", S / "scene.json", sc, "--dem", S / "dem.tif", "--out", o / "t.csv"],
        "simulate": ["simulate", "pair", "--out", o / "b"],
    }[command]
    code, _, err = run(capsys, *argv, flag + "=" + value)
    line = one_error(code, err, flag)
    assert limit in line, line
    assert not o.exists()


def test_the_sigma_floor_at_its_limit_is_the_sigma_written(tmp_path, capsys):
    product, _, _ = _ree()
    meas = tmp_path / "m.csv"
    code, _, err = run(capsys, "targets", product, "--points", NISAR / "REE_CR_INFO_out17.csv",
                       "--out", tmp_path / "t.csv", "--measurements-out", meas,
                       "--sigma-floor-px", "10")
    assert code == 0, err
    # the noise-free simulation's clutter-limited sigma is far below a pixel: the floor rules
    s = float(_csv_rows(meas)[0]["sigma_px"])
    assert 10.0 <= s < 10.01, s


# (found on the way) adjust of the one-scene sample: no point to intersect was an
# OverflowError in the initial intersection (numpy's bincount of nothing is int)
def test_adjust_of_one_scene_with_nothing_to_intersect(tmp_path, capsys):
    o = tmp_path / "o"
    code, _, err = run(capsys, "adjust", SAMPLE / "scene.json", "--measurements",
                       SAMPLE / "measurements.csv", "--points", SAMPLE / "gcps.csv",
                       "--control", "P01,P02,P03", "--out", o / "o.json", "--report",
                       o / "r.json", "--points-out", o / "p.csv")
    assert code == 0, err
    rep = json.loads((o / "r.json").read_text())
    # three GCPs of sigma 5 cm plane, 8 cm height hold the scene to a few centimetres
    assert rep["control"]["count"] == 3 and rep["control"]["rms_plane_m"] < 0.1
    assert rep["control"]["rms_height_m"] < 0.15


# (found on the way: test_an_interrupted_simulate_leaves_no_block failed under load) a
# Ctrl-C that lands the moment the temporary block folder exists leaves no folder behind
def test_an_interrupt_as_the_temporary_block_is_made_leaves_nothing(tmp_path, monkeypatch):
    import os
    from sargeo_cli.simulate import _write_atomically
    real = os.mkdir

    def mkdir(path, *a, **k):
        real(path, *a, **k)
        if os.path.basename(os.fspath(path)).startswith(".blk."):
            raise KeyboardInterrupt
    monkeypatch.setattr(os, "mkdir", mkdir)
    with pytest.raises(KeyboardInterrupt):
        _write_atomically(tmp_path / "blk", lambda tmp: (tmp / "x").write_text("x"))
    monkeypatch.undo()
    assert not list(tmp_path.iterdir())
    # and a block written in full has the permissions of any new folder
    _write_atomically(tmp_path / "blk", lambda tmp: (tmp / "x").write_text("x"))
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "blk").stat().st_mode & 0o777 == 0o777 & ~umask
    assert [p.name for p in tmp_path.iterdir()] == ["blk"]
