"""What the fifth new-user trial found in --resume: a finished block resumed with other mosaic
options kept the old mosaic (exit 0, its tag still naming the old feather), and the same job
given with its paths spelled another way (relative instead of absolute, another working
folder) was refused as another job."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import rasterio

S = Path(__file__).resolve().parents[1] / "sample_data" / "ortho"


def _job(tmp_path, scene, image, dem, resolution=4.0, tile_size=128):
    from sargeo.io import read_scene
    from sargeo.io.orientation_json import read_orientation
    from sargeo.io.raster import DemSpec
    from sargeo.ortho import OrthoOptions
    from sargeo.production import DemSource, plan_block
    from sargeo.production.plan import block_grid
    from sargeo.sensors import make_model
    m = make_model(read_scene(scene), "rcd", read_orientation(S / "orientation.json"))
    spec = DemSpec((str(dem),))
    d = spec.read()
    grid = block_grid([m], d, resolution=resolution)
    return plan_block([m], [image], d, DemSource(spec), grid,
                      OrthoOptions(tile_size=tile_size), tmp_path / "o" / ".sargeo")


def _rule(path):
    with rasterio.open(path) as ds:
        return ds.tags()["SARGEO_MOSAIC_RULE"]


def test_a_finished_block_resumed_with_another_feather_makes_its_mosaic_again(tmp_path):
    from sargeo.production import SerialExecutor, produce_block
    job = _job(tmp_path, S / "scene.json", S / "image.tif", S / "dem.tif")
    out, mosaic = tmp_path / "o", tmp_path / "o" / "mosaic.tif"
    first = produce_block(job, out, SerialExecutor(), mosaic_path=mosaic, feather_px=8.0)
    assert first.tiles_computed == len(job.tasks())
    assert "feather 8 px" in _rule(mosaic)
    # the same options: nothing to do, the mosaic untouched
    stamp = mosaic.stat().st_mtime_ns
    same = produce_block(job, out, SerialExecutor(), mosaic_path=mosaic, feather_px=8.0,
                         resume=True)
    assert same.tiles_computed == 0 and mosaic.stat().st_mtime_ns == stamp
    # another feather: the mosaic of that feather, as a fresh run makes it
    again = produce_block(job, out, SerialExecutor(), mosaic_path=mosaic, feather_px=4.0,
                          resume=True)
    assert "feather 4 px" in _rule(mosaic)
    fresh_job = _job(tmp_path / "f", S / "scene.json", S / "image.tif", S / "dem.tif")
    fresh = tmp_path / "f" / "mosaic.tif"
    produce_block(fresh_job, tmp_path / "f" / "o", SerialExecutor(), mosaic_path=fresh,
                  feather_px=4.0)
    with rasterio.open(mosaic) as a, rasterio.open(fresh) as b:
        assert (a.read(1).tobytes() == b.read(1).tobytes())
    assert again.data_pixels == first.data_pixels


def test_the_same_job_with_its_paths_spelled_another_way_resumes(tmp_path, monkeypatch):
    """The job's key is that of the files: absolute paths, relative paths from another
    working folder and a symbolic link to the image give one key; another image does not."""
    absolute = _job(tmp_path, S / "scene.json", S / "image.tif", S / "dem.tif").key
    monkeypatch.chdir(S.parent)
    relative = _job(tmp_path, Path("ortho/scene.json"), Path("ortho/image.tif"),
                    Path("ortho/dem.tif")).key
    link = tmp_path / "link.tif"
    os.symlink(S / "image.tif", link)
    linked = _job(tmp_path, S / "scene.json", link, S / "dem.tif").key
    assert absolute == relative == linked
    other = tmp_path / "copy.tif"
    shutil.copy(S / "image.tif", other)
    os.utime(other, ns=(1, 1))
    assert _job(tmp_path, S / "scene.json", other, S / "dem.tif").key != absolute
