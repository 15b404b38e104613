"""Layer 6e: a fourth new user's trial (issue 20, on a fresh clone): an orientation applied
under another model, --overwrite of a folder of other files, a folder of rasters given as
--dem that holds an ortho, a point without an image position in orient, an output that
cannot be replaced."""

import json
import shutil

import numpy as np
import pytest

from .conftest import ROOT, one_error, run_cli as run

SAMPLE = ROOT / "sample_data"
S = SAMPLE / "ortho"


def _lines(path):
    rows = [ln.split(",") for ln in path.read_text().splitlines()[1:]]
    return np.array([[float(r[1]), float(r[2])] for r in rows])


def test_an_orientation_is_applied_under_its_own_model(tmp_path, capsys):
    """An rd resection projected without --model uses rd (it was applied under rcd, the
    default: 2 lines off); an explicit other --model is exit 2 naming the file's model."""
    sc, gcps = SAMPLE / "scene.json", SAMPLE / "gcps.csv"
    o = tmp_path / "or.json"
    code, _, err = run(capsys, "orient", sc, "--points", gcps, "--measurements",
                       SAMPLE / "measurements.csv", "--resect", "--model", "rd",
                       "--self-calibration", "--json", tmp_path / "r.json",
                       "--orientation-out", o)
    assert code == 0, err
    assert json.loads(o.read_text())["model"] == "rd"
    base = ["project", sc, "--to", "image", "--points", gcps, "--orientation", o]
    code, _, err = run(capsys, *base, "--out", tmp_path / "a.csv")
    assert code == 0, err
    code, _, err = run(capsys, *base, "--out", tmp_path / "b.csv", "--model", "rd")
    assert code == 0, err
    a, b = _lines(tmp_path / "a.csv"), _lines(tmp_path / "b.csv")
    assert np.abs(a - b).max() < 1e-6                     # px
    code, _, err = run(capsys, *base, "--out", tmp_path / "c.csv", "--model", "rcd")
    line = one_error(code, err, "model")
    assert "rd" in line and str(o) in line
    assert not (tmp_path / "c.csv").exists()
    # the same for the ortho of the sample with its (rcd) orientation
    code, _, err = run(capsys, "ortho", S / "scene.json", "--dem", S / "dem.tif",
                       "--orientation", S / "orientation.json", "--model", "rd",
                       "--out", tmp_path / "o.tif")
    one_error(code, err, "model")
    assert not (tmp_path / "o.tif").exists()


def test_a_sargeo_ortho_is_no_dem(tmp_path, capsys):
    """A folder given as --dem that also holds an earlier ortho (which sorts first) used its
    amplitudes as heights, exit 0; now exit 2 naming the ortho, nothing written."""
    d = tmp_path / "d"
    d.mkdir()
    shutil.copy(S / "dem.tif", d / "dem.tif")
    code, _, err = run(capsys, "ortho", S / "scene.json", "--dem", S / "dem.tif",
                       "--orientation", S / "orientation.json", "--out", d / "a_ortho.tif")
    assert code == 0, err
    out = tmp_path / "o.tif"
    code, _, err = run(capsys, "ortho", S / "scene.json", "--dem", d,
                       "--orientation", S / "orientation.json", "--out", out)
    line = one_error(code, err, "a_ortho.tif")
    assert "SARGEO_SCENE" in line and not out.exists()
    code, _, err = run(capsys, "project", SAMPLE / "scene.json", "--to", "ground",
                       "--points", SAMPLE / "measurements.csv", "--dem", d / "a_ortho.tif",
                       "--out", tmp_path / "g.csv")
    one_error(code, err, "a DEM")


def test_orient_leaves_out_a_point_without_image_position(tmp_path, capsys):
    """One GCP that no model places (latitude 95) among the sample's: named in a warning and
    left out; the residuals' RMS and the resection are those of the other points (the RMS
    was NaN and the log line a 'Logging error' traceback)."""
    sc = SAMPLE / "scene.json"
    g, m = tmp_path / "g.csv", tmp_path / "m.csv"
    g.write_text((SAMPLE / "gcps.csv").read_text() + "PX,113.04,95,400,0.05,0.05,0.08\n")
    m.write_text((SAMPLE / "measurements.csv").read_text() + "PX,E1-03,100,100,0.5\n")
    reports = []
    for pts, meas, name in ((SAMPLE / "gcps.csv", SAMPLE / "measurements.csv", "a"),
                            (g, m, "b")):
        code, _, err = run(capsys, "orient", sc, "--points", pts, "--measurements", meas,
                           "--resect", "--json", tmp_path / f"{name}.json",
                           "--orientation-out", tmp_path / f"{name}o.json")
        assert code == 0, err
        assert "Traceback" not in err and "Logging error" not in err and " nan " not in err
        reports.append(json.loads((tmp_path / f"{name}.json").read_text()))
    assert "PX" in err and "left out" in err
    a, b = reports
    for mdl in a["models"]:
        assert b["models"][mdl]["rms_y"] == pytest.approx(a["models"][mdl]["rms_y"], abs=1e-9)
    assert b["resection"]["after"]["rms_y"] == pytest.approx(a["resection"]["after"]["rms_y"],
                                                             abs=1e-6)


def test_an_output_that_cannot_be_replaced_is_one_line(tmp_path, capsys, monkeypatch):
    """The rename over an existing output fails (an immutable file: EPERM): exit 2 naming
    the output, not an internal error, and no temporary left."""
    import os
    out = tmp_path / "img.csv"
    out.write_text("keep\n")
    real = os.replace

    def refuse(src, dst):
        if str(dst) == str(out):
            raise PermissionError(1, "Operation not permitted")
        return real(src, dst)
    monkeypatch.setattr(os, "replace", refuse)
    code, _, err = run(capsys, "project", SAMPLE / "scene.json", "--to", "image", "--points",
                       SAMPLE / "gcps.csv", "--out", out)
    one_error(code, err, str(out))
    assert out.read_text() == "keep\n" and [p.name for p in tmp_path.iterdir()] == ["img.csv"]


def test_project_to_ground_names_points_outside_the_image_and_other_scenes(tmp_path,
                                                                          capsys):
    """A (line, column) beyond the image (column 1e7 of 20000: 2500 km away) is solved but
    named in a warning, as --to image does; rows of other scenes are counted, not dropped
    silently; the batch is written."""
    m = tmp_path / "m.csv"
    m.write_text((SAMPLE / "measurements.csv").read_text() + "FARC,E1-03,100,1e7,0.5\n"
                 "OTHER,XX-99,100,100,0.5\n")
    out = tmp_path / "g.csv"
    code, _, err = run(capsys, "project", SAMPLE / "scene.json", "--to", "ground", "--points",
                       m, "--height", 300, "--out", out)
    assert code == 0, err
    warn = [ln for ln in err.splitlines() if "warning" in ln]
    assert any("outside the image" in ln and "FARC" in ln for ln in warn), err
    assert any("1 rows of other scenes" in ln for ln in warn), err
    n = len((SAMPLE / "measurements.csv").read_text().splitlines()) - 1
    assert len(out.read_text().splitlines()) == 1 + n + 1


def test_a_resection_that_does_not_converge_is_exit_1(tmp_path, capsys, monkeypatch):
    """The report is written and says converged false, the orientation is not (project
    applied a non-converged one silently), the exit code is 1 (it was 0 after the
    warning)."""
    import sargeo.resection as rs
    real = rs.resect
    monkeypatch.setattr(rs, "resect", lambda *a, **k: real(*a, **{**k, "maxiter": 1}))
    code, _, err = run(capsys, "orient", SAMPLE / "scene.json", "--points",
                       SAMPLE / "gcps.csv", "--measurements", SAMPLE / "measurements.csv",
                       "--resect", "--json", tmp_path / "r.json",
                       "--orientation-out", tmp_path / "o.json")
    assert code == 1, err
    assert "did not converge" in err and "Traceback" not in err
    assert json.loads((tmp_path / "r.json").read_text())["resection"]["converged"] is False
    assert not (tmp_path / "o.json").exists()    # other commands would apply it silently


@pytest.mark.parametrize("crs", ["EPSG:32649", "EPSG:3857", "EPSG:4978"])
def test_degrees_given_under_a_metric_crs_are_named(tmp_path, capsys, crs):
    """lon/lat read as metres of a projected or geocentric --crs: the likely cause is said
    (it was 'no point has an image position' alone)."""
    code, _, err = run(capsys, "project", SAMPLE / "scene.json", "--to", "image", "--points",
                       SAMPLE / "gcps.csv", "--crs", crs, "--out", tmp_path / "x.csv")
    assert code == 1 and "look like longitude and latitude" in err and crs in err, err
    assert not (tmp_path / "x.csv").exists()


def test_targets_refuses_options_that_would_mislead(tmp_path, capsys):
    """--crs with a corner-reflector CSV (WGS84 by its layout) was ignored silently, and a
    --search-px beyond half the chip searched the chip's edge: both exit 2, nothing
    written."""
    from .conftest import SHARED_FIXTURES
    nisar = SHARED_FIXTURES / "nisar"
    if not (nisar / "calib_slc_pass1_5mhz.h5").exists():
        pytest.skip("no NISAR fixture")
    base = ["targets", nisar / "calib_slc_pass1_5mhz.h5", "--points",
            nisar / "ree_corner_reflectors_nisar.csv", "--out", tmp_path / "t.csv"]
    code, _, err = run(capsys, *base, "--crs", "EPSG:32610")
    one_error(code, err, "--crs")
    code, _, err = run(capsys, *base, "--chip", "64", "--search-px", "1000")
    one_error(code, err, "--search-px")
    assert not list(tmp_path.iterdir())
    code, _, err = run(capsys, *base, "--chip", "64", "--search-px", "8")
    assert code in (0, 1) and "internal error" not in err, err


def test_a_latitude_beyond_90_is_named(tmp_path, capsys):
    """Latitude 95 among good points: named as such, its row empty, the batch written."""
    g = tmp_path / "g.csv"
    g.write_text((SAMPLE / "gcps.csv").read_text() + "PX,113.04,95,400,0.05,0.05,0.08\n")
    code, _, err = run(capsys, "project", SAMPLE / "scene.json", "--to", "image", "--points",
                       g, "--out", tmp_path / "x.csv")
    assert code == 0, err
    assert any("latitude beyond" in ln and "PX" in ln for ln in err.splitlines()), err
    rows = (tmp_path / "x.csv").read_text().splitlines()
    assert len(rows) == 11 and rows[-1].startswith("PX,,")


def test_simulate_overwrite_keeps_what_a_user_added(tmp_path, capsys, monkeypatch):
    """A block with a user's files added, the current folder and a link to a block: exit 2,
    nothing deleted (the files were deleted with the block, '.' was an internal EBUSY, the
    link was replaced by a folder)."""
    d = tmp_path / "blk"
    code, _, err = run(capsys, "-q", "simulate", "pair", "--out", d)
    assert code == 0, err
    (d / "my_notes.txt").write_text("precious\n")
    code, _, err = run(capsys, "simulate", "pair", "--out", d, "--overwrite")
    one_error(code, err, "my_notes.txt")
    assert (d / "my_notes.txt").read_text() == "precious\n"
    (d / "my_notes.txt").unlink()
    link = tmp_path / "link"
    link.symlink_to(d)
    code, _, err = run(capsys, "simulate", "pair", "--out", link, "--overwrite")
    one_error(code, err, "symbolic link")
    assert link.is_symlink()
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    code, _, err = run(capsys, "simulate", "pair", "--out", ".")
    one_error(code, err, "current folder")
    assert not list(here.iterdir())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blk", "here", "link"]


def test_orient_says_which_ground_points_have_no_measurement(tmp_path, capsys):
    g = tmp_path / "g.csv"
    g.write_text((SAMPLE / "gcps.csv").read_text() + "P99,113.04,34.42,400,0.05,0.05,0.08\n")
    code, _, err = run(capsys, "orient", SAMPLE / "scene.json", "--points", g,
                       "--measurements", SAMPLE / "measurements.csv", "--json",
                       tmp_path / "r.json")
    assert code == 0, err
    assert any("no measurement" in ln and "P99" in ln for ln in err.splitlines()), err


def test_a_plain_adjustment_far_beyond_its_sigmas_is_warned_about(tmp_path, capsys):
    """--no-robust over a block with 3 % blunders converges with sigma0 of several: said in
    a warning that points at the robust default (it was silent, exit 0)."""
    from sargeo import simulate
    b = tmp_path / "s"
    simulate.write_block(simulate.simulate_block(
        simulate.preset("small", blunder_fraction=0.03), 2), b)
    outs = ["--out", tmp_path / "o.json", "--report", tmp_path / "r.json", "--points-out",
            tmp_path / "p.csv"]
    base = ["adjust", b / "scenes", "--measurements", b / "measurements.csv", "--points",
            b / "points.csv", "--control", "K001,K009", *outs]
    code, _, err = run(capsys, *base, "--no-robust")
    s0 = json.loads((tmp_path / "r.json").read_text())["sigma0"]
    assert s0 > 3, s0
    assert any("sigma0" in ln and "robust" in ln for ln in err.splitlines()
               if "warning" in ln), err
    code, _, err = run(capsys, *base)           # robust: sigma0 near 1, no such warning
    assert code == 0, err
    assert json.loads((tmp_path / "r.json").read_text())["sigma0"] < 1.5
    assert not any("times the measurements' sigmas" in ln for ln in err.splitlines())


@pytest.mark.parametrize("address", ["nonsense", "http://head:8786", "tcp://head",
                                     "tcp://head:8786/path"])
def test_a_scheduler_that_is_no_address_is_refused_before_any_client(tmp_path, capsys,
                                                                     monkeypatch, address):
    """No dask Client is made for a --scheduler that is no address: a failed Client,
    garbage-collected while the next one started, deadlocked the test loop for good."""
    import dask.distributed

    def no_client(*a, **k):
        raise AssertionError("a Client was made")
    monkeypatch.setattr(dask.distributed, "Client", no_client)
    code, _, err = run(capsys, "ortho", S / "scene.json", "--dem", S / "dem.tif",
                       "--out-dir", tmp_path / "o", "--scheduler", address)
    one_error(code, err, "tcp://HOST:PORT")
    assert not (tmp_path / "o").exists()
