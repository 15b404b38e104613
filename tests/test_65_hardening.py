"""Layer 6b: a new user's trial (issue "hardening"). Careless inputs end in exit 2 (or 1 when
the work ran and made nothing) with one line naming the culprit, quickly and before any
output is written; progress and logging work when stderr is not a terminal; CSV files are
read and written as a user expects."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rasterio

from sargeo_cli.main import main

from .conftest import ROOT

SAMPLE = ROOT / "sample_data"
S = SAMPLE / "ortho"
ORTHO = ["ortho", S / "scene.json", "--dem", S / "dem.tif", "--orientation",
         S / "orientation.json"]


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def error_lines(err):
    return [ln for ln in err.strip().splitlines() if ": error:" in ln]


def one_error(code, err, expect, want=2):
    assert code == want, err
    errs = error_lines(err)
    assert len(errs) == 1 and expect in errs[0], err
    assert "Traceback" not in err and "internal error" not in err


# 1. output size
def test_a_huge_grid_is_refused_before_any_work(tmp_path, capsys):
    t0 = time.perf_counter()
    code, _, err = run(capsys, *ORTHO, "--out", tmp_path / "x.tif", "--resolution", "0.001")
    one_error(code, err, "--max-pixels")
    assert "pixels" in err and "GB" in err
    assert time.perf_counter() - t0 < 10
    assert not list(tmp_path.iterdir())


def test_an_output_larger_than_the_free_disk_is_refused(tmp_path):
    from sargeo.errors import InputError
    from sargeo_cli.common import check_free_space
    with pytest.raises(InputError, match="GB free"):
        check_free_space(tmp_path, 10 ** 18, "out.tif")


# 2. numeric flags
@pytest.mark.parametrize("flag,value", [("--resolution", "0"), ("--resolution", "-1"),
                                        ("--resolution", "nan"), ("--resolution", "inf"),
                                        ("--tile-size", "0"), ("--tile-size", "99999"),
                                        ("--feather-px", "-1"),
                                        ("--geoid-offset-m", "nan"), ("--max-pixels", "0")])
def test_zero_negative_or_non_finite_numbers_exit_2(tmp_path, capsys, flag, value):
    code, _, err = run(capsys, *ORTHO, "--out", tmp_path / "x.tif", flag, value)
    one_error(code, err, flag)
    assert not (tmp_path / "x.tif").exists()


def test_numeric_flags_of_the_other_commands(tmp_path, capsys):
    code, _, err = run(capsys, "project", SAMPLE / "scene.json", "--to", "ground", "--points",
                       SAMPLE / "measurements.csv", "--height", "nan", "--out", tmp_path / "g")
    one_error(code, err, "--height")
    code, _, err = run(capsys, "simulate", "pair", "--out", tmp_path / "p", "--looks", "0")
    one_error(code, err, "--looks")


# 3. an orientation without the scene
def test_an_orientation_without_the_scene_is_named(tmp_path, capsys):
    o = json.loads((S / "orientation.json").read_text())
    o["groups"] = {"X-99": dict(o["groups"]["S-01"], scenes=["X-99"])}
    other = tmp_path / "o.json"
    other.write_text(json.dumps(o))
    base = ["ortho", S / "scene.json", "--dem", S / "dem.tif", "--orientation", other]
    code, _, err = run(capsys, *base, "--out", tmp_path / "x.tif")
    one_error(code, err, "none for S-01")
    code, _, err = run(capsys, *base, "--out", tmp_path / "x.tif", "--allow-uncorrected",
                       "--resolution", "2")
    assert code == 0 and "calibration only" in err


# 4. bounds and resolution in the right units
def test_lon_lat_bounds_for_a_utm_grid_are_named(tmp_path, capsys):
    code, _, err = run(capsys, *ORTHO, "--out", tmp_path / "x.tif", "--bounds", "113.02",
                       "34.43", "113.03", "34.44")
    one_error(code, err, "--bounds-crs EPSG:4326")
    # the same box with its CRS given works
    code, _, err = run(capsys, *ORTHO, "--out", tmp_path / "ll.tif", "--resolution", "1",
                       "--bounds", "113.0", "34.4", "113.1", "34.5", "--bounds-crs",
                       "EPSG:4326")
    assert code == 0, err


def test_bounds_exactly_two_pixels_wide_pass(tmp_path, capsys):
    """A box two 0.31 m pixels wide whose difference of bounds rounds to 0.61999999999534 m
    (the smallest output the command makes) is not refused as less than two pixels."""
    code, _, err = run(capsys, *ORTHO, "--out", tmp_path / "two.tif", "--resolution", "0.31",
                       "--bounds", "686573", "3811221", "686573.62", "3811221.62")
    assert code == 0, err
    with rasterio.open(tmp_path / "two.tif") as ds:
        assert 2 <= ds.width <= 3 and 2 <= ds.height <= 3
        assert np.isfinite(ds.read(1)).all()


def test_a_grid_over_max_pixels_names_its_size_in_readable_units(tmp_path, capsys):
    """The refusal of a grid above --max-pixels gives its size in MB when it is below 0.1 GB
    (it said "0.0 GB")."""
    code, _, err = run(capsys, *ORTHO, "--out", tmp_path / "x.tif", "--resolution", "0.5",
                       "--max-pixels", "1000")
    one_error(code, err, "--max-pixels 1e+03")
    size = re.search(r"\(([0-9.]+) (kB|MB|GB) of float32\)", err)
    assert size is not None and size.group(2) in ("kB", "MB"), err


def test_a_large_box_around_a_small_footprint_is_not_missed(tmp_path, capsys):
    """The footprint is a few hundred metres inside a 20 km box (a 64 x 64 sample of the
    box would step over it)."""
    code, _, err = run(capsys, *ORTHO, "--out", tmp_path / "b.tif", "--resolution", "0.31",
                       "--max-pixels", "1e10", "--bounds", "676000", "3800000", "696000",
                       "3820000", "--compress", "zstd")
    assert code == 0, err
    with rasterio.open(tmp_path / "b.tif") as ds:
        assert ds.width > 60000
        ov = ds.read(1, out_shape=(ds.height // 64, ds.width // 64))
    assert np.isfinite(ov).any()


def test_a_geographic_grid_takes_metres_or_degrees(tmp_path, capsys):
    code, _, err = run(capsys, *ORTHO, "--out", tmp_path / "g.tif", "--crs", "EPSG:4326",
                       "--resolution", "1.5")
    assert code == 0, err
    assert "1.5 m = " in err and "deg" in err
    with rasterio.open(tmp_path / "g.tif") as ds:
        dlat = abs(ds.transform.e)
    assert dlat * 110900 == pytest.approx(1.5, rel=0.01)  # a degree of latitude at 34.4 N
    code, _, err = run(capsys, *ORTHO, "--out", tmp_path / "d.tif", "--crs", "EPSG:4326",
                       "--resolution", "2e-5deg")
    assert code == 0, err
    with rasterio.open(tmp_path / "d.tif") as ds:
        assert abs(ds.transform.a - 2e-5) < 1e-12
    code, _, err = run(capsys, *ORTHO, "--out", tmp_path / "u.tif", "--resolution", "1e-5deg")
    one_error(code, err, "--resolution")


# 5. a DEM that cannot serve
def _dem(path, values, crs="EPSG:32649", origin=(686000.0, 3812000.0)):
    from rasterio.transform import from_origin
    with rasterio.open(path, "w", driver="GTiff", width=values.shape[1],
                       height=values.shape[0], count=1, dtype="float32", crs=crs,
                       transform=from_origin(*origin, 10.0, 10.0), nodata=-9999.0) as ds:
        ds.write(values[None].astype(np.float32))


def test_a_dem_off_the_scene_or_all_nodata_is_named(tmp_path, capsys):
    far = tmp_path / "far.tif"
    _dem(far, np.full((50, 50), 300.0), origin=(600000.0, 3700000.0))
    base = ["ortho", S / "scene.json", "--orientation", S / "orientation.json"]
    code, _, err = run(capsys, *base, "--dem", far, "--out", tmp_path / "x.tif")
    one_error(code, err, "far.tif: extent")
    assert "lon" in err and "lat" in err
    empty = tmp_path / "empty.tif"
    _dem(empty, np.full((50, 50), -9999.0))
    code, _, err = run(capsys, *base, "--dem", empty, "--out", tmp_path / "x.tif")
    one_error(code, err, "every pixel is nodata")
    assert "RuntimeWarning" not in err
    assert not (tmp_path / "x.tif").exists()


# 6. outputs that cannot be written, and other errors that were "internal"
def test_unwritable_outputs_fail_first(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    for out, expect in [(tmp_path, "not a folder"), (f / "x.tif", "is a file")]:
        t0 = time.perf_counter()
        code, _, err = run(capsys, *ORTHO, "--out", out)
        one_error(code, err, expect)
        assert time.perf_counter() - t0 < 5, "the output is checked before the work"
    binary = tmp_path / "o.json"
    binary.write_bytes(bytes(range(256)) * 4)
    code, _, err = run(capsys, "ortho", S / "scene.json", "--dem", S / "dem.tif",
                       "--orientation", binary, "--out", tmp_path / "x.tif")
    one_error(code, err, "binary data")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_folder_is_named(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    code, _, err = run(capsys, *ORTHO, "--out", ro / "x.tif")
    one_error(code, err, "files can be written")


# 7. progress and logging in scripts
def _cli(*argv, **kw):
    return subprocess.run([sys.executable, "-m", "sargeo_cli.main", *map(str, argv)],
                          capture_output=True, text=True, **kw)


def test_progress_is_logged_when_not_on_a_terminal_and_quiet_silences_it(tmp_path):
    r = _cli(*ORTHO, "--out", tmp_path / "a.tif", "--tile-size", "256")
    assert r.returncode == 0, r.stderr
    assert "sargeo: info: ortho: " in r.stderr and "tiles" in r.stderr
    assert "\r" not in r.stderr
    r = _cli("--quiet", *ORTHO, "--out", tmp_path / "b.tif")
    assert r.returncode == 0 and r.stderr == ""
    log = tmp_path / "run.log"
    r = _cli(*ORTHO, "--out", tmp_path / "c.tif", "-q", "--log-file", log)
    assert r.returncode == 0 and r.stderr == ""
    text = log.read_text()
    assert "info sargeo" in text and text[:4].isdigit()  # time stamps


# 8. simulate: atomic block, no stale files
def test_simulate_refuses_a_used_folder_and_overwrite_replaces_it(tmp_path, capsys):
    d = tmp_path / "b"
    d.mkdir()
    (d / "stale.txt").write_text("old")
    code, _, err = run(capsys, "simulate", "pair", "--out", d)
    one_error(code, err, "--overwrite")
    # --overwrite never deletes a folder of other files (`--out sample_data --overwrite`
    # deleted the repository's sample data)
    code, _, err = run(capsys, "simulate", "pair", "--out", d, "--overwrite")
    one_error(code, err, "--overwrite")
    assert (d / "stale.txt").read_text() == "old" and not (d / "dem.tif").exists()
    (d / "stale.txt").unlink()
    code, _, err = run(capsys, "simulate", "pair", "--out", d)
    assert code == 0, err
    before = (d / "dem.tif").stat().st_mtime_ns
    code, _, err = run(capsys, "simulate", "pair", "--out", d, "--overwrite", "--seed", "1")
    assert code == 0, err             # a block is replaced (one with a user's files is not:
    assert (d / "dem.tif").stat().st_mtime_ns != before   # test_68)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize("block", [False, True])
def test_a_ctrl_c_after_the_output_is_written_does_not_kill_the_command(tmp_path, block):
    """SIGINT sent the moment the ortho says its output is written (single scene: "written
    to"; block: its summary line): the command is done, so it exits 0 with its output. It
    was killed by the signal while Python shut down (exit -2, no word), or said
    "interrupted" with the finished output in place (new users' trials)."""
    out = tmp_path / ("blk" if block else "o.tif")
    where = ["--out-dir", str(out)] if block else ["--out", str(out)]
    line = "scene ortho in" if block else "written to"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    for attempt in range(3):
        p = subprocess.Popen([sys.executable, "-m", "sargeo_cli.main", *map(str, ORTHO),
                              *where, "--resolution", "2"], stderr=subprocess.PIPE, env=env,
                             text=True)
        err = []
        for text in p.stderr:
            err.append(text)
            if line in text:
                p.send_signal(signal.SIGINT)
                break
        err += p.stderr.readlines()
        p.wait(timeout=300)
        text = "".join(err)
        assert p.returncode == 0, (attempt, p.returncode, text[-2000:])
        assert "Traceback" not in text and "interrupted" not in text, text[-2000:]
        assert (out / "S-01.tif").exists() if block else out.exists()
        if block:
            shutil.rmtree(out)
        else:
            out.unlink()


def test_an_interrupted_simulate_leaves_no_block(tmp_path):
    """Ctrl-C while the block is being written (images rendered into the temporary folder):
    no DIR, and the temporary folder is gone.

    Robust under load by design: no deadline shorter than minutes for the start (a loaded
    machine may take long to import and simulate), the signal sent while the block is
    written into its temporary folder, attempts that the writer won (it finished before the
    signal) made again, and the command itself turns a Ctrl-C anywhere (in a kernel, in
    numba's compiler, or while Python exits) into exit 130 with one line."""
    d = tmp_path / "blk"
    # the block is written (the temporary folder exists) for about a second; on a loaded
    # machine this test may not run again before the writer has finished: such an attempt
    # says nothing about the interrupt (a finished run is exit 0, rightly) and is made again
    late = 0
    for attempt in range(5):
        p = subprocess.Popen([sys.executable, "-m", "sargeo_cli.main", "simulate", "pair",
                              "--images", "--out", str(d)], stderr=subprocess.PIPE)
        t0 = time.time()
        while time.time() - t0 < 600 and p.poll() is None and not [
                q for q in tmp_path.iterdir() if q.name.startswith(".blk.")]:
            time.sleep(0.02)
        if p.poll() is not None:            # finished before the signal could be sent
            p.stderr.read()
            assert p.returncode == 0 and d.exists(), "no temporary folder, no block"
            shutil.rmtree(d)
            continue
        p.send_signal(signal.SIGINT)
        p.wait(timeout=300)
        err = p.stderr.read().decode()
        if p.returncode == 0 and d.exists():
            late += 1       # the signal came as the writer ended, or it was lost
            shutil.rmtree(d)
            continue
        break
    else:
        assert late == 0, (f"{late} of 5 signals sent while the block was being written "
                           "left the command at exit 0 with the block written")
        pytest.skip("the block was written before every signal (a machine too loaded)")
    assert p.returncode == 130, err[-2000:]
    assert err.strip().splitlines()[-1] == "sargeo: interrupted", err[-2000:]
    assert "Traceback" not in err and "error" not in err, err[-2000:]
    assert not d.exists()
    assert not list(tmp_path.iterdir()), "the temporary block is removed"


# 9. the adjustment log says which phase each line belongs to
def test_adjust_log_names_the_phases(tmp_path, capsys):
    from sargeo import simulate
    b = tmp_path / "s"
    simulate.write_block(simulate.simulate_block(simulate.preset("small"), 2), b)
    code, _, err = run(capsys, "adjust", b / "scenes", "--measurements", b / "measurements.csv",
                       "--points", b / "points.csv", "--out", tmp_path / "o.json", "--report",
                       tmp_path / "r.json", "--points-out", tmp_path / "p.csv")
    assert code == 0, err
    its = [ln for ln in err.splitlines() if "iteration" in ln]
    assert its and all(("Huber reweighting" in ln or "Gauss-Newton" in ln
                        or "rejection round" in ln or "re-admission" in ln) for ln in its)
    assert "converged after" in err and "relative" in err


# 12. help
def test_help_describes_scene_bounds_tile_size_and_sigma_defaults(capsys):
    for cmd, words in [("ortho", ["--bounds", "output CRS", "--tile-size",
                                  "default 1024 for one scene",
                                  "SCENE", "sargeo-scene/1"]),
                       ("orient", ["SCENE", "sargeo-scene/1", "default 10", "default 0.5"]),
                       ("adjust", ["default 10", "default 50"])]:
        code, out, _ = run(capsys, cmd, "--help")
        assert code == 0
        flat = " ".join(out.split())
        for w in words:
            assert w in flat, (cmd, w)


# 13. CSV files
def test_csv_header_only_case_and_swapped_coordinates(tmp_path, capsys):
    base = ["project", SAMPLE / "scene.json", "--to", "image", "--out", tmp_path / "o.csv"]
    empty = tmp_path / "e.csv"
    empty.write_text("id,x,y,z\n")
    code, _, err = run(capsys, *base, "--points", empty)
    one_error(code, err, "at least one data row")
    rows = (SAMPLE / "gcps.csv").read_text().splitlines()
    upper = tmp_path / "u.csv"
    upper.write_text("\n".join([rows[0].upper()] + rows[1:]) + "\n")
    code, _, err = run(capsys, *base, "--points", upper)
    assert code == 0, err
    swapped = tmp_path / "s.csv"
    lines = ["id,x,y,z"]
    for r in rows[1:]:
        i, x, y, z = r.split(",")[:4]
        lines.append(f"{i},{y},{x},{z}")
    swapped.write_text("\n".join(lines) + "\n")
    code, _, err = run(capsys, *base, "--points", swapped)
    one_error(code, err, "look swapped", want=1)


def test_csv_values_are_written_at_their_precision(tmp_path, capsys):
    out = tmp_path / "g.csv"
    code, _, err = run(capsys, "project", SAMPLE / "scene.json", "--to", "ground", "--points",
                       SAMPLE / "measurements.csv", "--height", "330", "--out", out)
    assert code == 0, err
    body = out.read_text().splitlines()[1:]
    for r in body:
        x, y, z = r.split(",")[1:4]
        assert z == "330.0000", r
        assert len(x.split(".")[1]) == 9 and len(y.split(".")[1]) == 9


# 14. GIS details
def test_quicklook_has_alpha_and_the_dem_tag_identifies_the_file(tmp_path, capsys):
    import cv2
    out, png = tmp_path / "o.tif", tmp_path / "o.png"
    code, _, err = run(capsys, *ORTHO, "--out", out, "--quicklook", png)
    assert code == 0, err
    q = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    assert q.ndim == 3 and q.shape[2] == 4
    with rasterio.open(out) as ds:
        tag = ds.tags()["SARGEO_DEM"]
    assert (q[..., 3] == 0).any() and (q[..., 3] == 255).any()
    assert str((S / "dem.tif").resolve()) in tag and "sha256" in tag
    import hashlib
    assert hashlib.sha256((S / "dem.tif").read_bytes()).hexdigest() in tag


# A Ctrl-C whose KeyboardInterrupt is swallowed on the way (a compiled kernel that checks
# signals and returns, a finaliser) must still end the command as interrupted, with nothing
# committed: the loop of issue 20 saw `simulate --images` finish with exit 0 after a SIGINT.
_SWALLOWING_SIMULATE = r"""
import os, signal, sys
import sargeo.simulate as sim
from sargeo_cli.main import main
write = sim.write_block

def write_block(block, folder, images=None):
    try:
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(1000):          # the handler runs at the next bytecode boundary
            pass
    except KeyboardInterrupt:
        pass                           # swallowed, as a kernel or finaliser may
    return write(block, folder, images)

sim.write_block = write_block
sys.argv = ["sargeo", "simulate", "pair", "--out", sys.argv[1]]
sys.exit(main())
"""


def test_a_swallowed_ctrl_c_still_interrupts_and_commits_nothing(tmp_path):
    d = tmp_path / "blk"
    p = subprocess.run([sys.executable, "-c", _SWALLOWING_SIMULATE, str(d)],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 130, p.stderr[-2000:]
    assert p.stderr.strip().splitlines()[-1] == "sargeo: interrupted", p.stderr[-2000:]
    assert "Traceback" not in p.stderr
    assert not d.exists() and not list(tmp_path.iterdir())


def test_atomic_output_is_not_committed_after_a_recorded_interrupt(tmp_path):
    from sargeo import errors
    from sargeo.io.atomic import atomic_path
    out = tmp_path / "a.txt"
    try:
        with pytest.raises(KeyboardInterrupt):
            with atomic_path(out) as tmp:
                tmp.write_text("complete-looking")
                errors.note_interrupt()        # the KeyboardInterrupt itself was lost
    finally:
        errors.clear_interrupt()
    assert not out.exists() and not list(tmp_path.iterdir())
    with atomic_path(out) as tmp:              # and once cleared, outputs commit again
        tmp.write_text("ok")
    assert out.read_text() == "ok"
