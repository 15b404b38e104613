"""Block ortho production: the plan, the tasks, the per-scene COGs and the mosaic, resumable."""

from __future__ import annotations

import json
import logging
import shutil
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from ..errors import InputError
from ..geocode.grid import OutputGrid, Tile
from ..geocode.terrain import flat_jacobian_sign
from ..ortho.options import OrthoOptions
from .execute import SerialExecutor
from .job import DemSource, OrthoJob, assemble_scene, compute_tile, scene_layout
from .plan import scene_window

log = logging.getLogger(__name__)

MANIFEST = "manifest.json"
WORK = ".sargeo"



def plan_block(models, rasters, dem, dem_source: DemSource, grid: OutputGrid,
               options: OrthoOptions, work_dir, mosaic: bool = False) -> OrthoJob:
    """The job of orthorectifying ``models`` (with their images ``rasters``) onto ``grid``;
    InputError naming every scene whose footprint misses the grid."""
    windows, missing = [], []
    signs = []
    h = float(np.nanmean(dem.heights_m)) if np.isfinite(dem.heights_m).any() else 0.0
    for k, m in enumerate(models):
        w = scene_window(k, m, dem, grid, options.tile_size)
        if not w.tiles:
            missing.append(m.scene.id)
        windows.append(w)
        signs.append(flat_jacobian_sign(m, grid, h))
    if missing:
        raise InputError(", ".join(missing[:5]) + (" ..." if len(missing) > 5 else ""),
                         "footprint", "a footprint that overlaps the output grid (check --bounds "
                         "and --crs)")
    return OrthoJob(tuple(models), tuple(str(r) for r in rasters), dem_source, grid,
                    tuple(windows), options, str(work_dir), tuple(signs), mosaic)


@dataclass
class Progress:
    """What the caller's progress callback receives: tiles done of total, pixels computed,
    seconds so far, and the current stage."""

    stage: str
    done: int
    total: int
    pixels: int
    seconds: float


@dataclass
class BlockOutputs:
    """What a block run wrote, and how much it computed (tiles skipped by ``resume`` are not
    counted as computed)."""

    scene_paths: dict
    mosaic_path: Optional[str]
    tiles_computed: int
    tiles_skipped: int
    data_pixels: int
    max_interpolation_error_px: float
    gains_db: Optional[list] = None
    seconds: dict = field(default_factory=dict)


class Manifest:
    """The work folder's record: the job digest, the finished tiles (with their data
    pixels, so that a resumed run counts every tile), the outputs, and whether the whole job
    completed (then a resumed run has nothing to do, though its tile files are gone)."""

    def __init__(self, path: Path, key: str):
        self.path, self.key = path, key
        self.tiles: set = set()
        self.outputs: dict = {}
        self.data_pixels: dict = {}
        self.complete = False
        self.summary: dict = {}
        self._written = 0.0

    @classmethod
    def load(cls, path: Path, key: str):
        m = cls(path, key)
        if path.exists():
            try:
                d = json.loads(path.read_text())
            except (OSError, ValueError):
                raise InputError(path, "(file)", "a sargeo ortho manifest (JSON)") from None
            if d.get("job") != key:
                raise InputError(path, "job", "the tiles of this same job (scenes, images, "
                                 "orientation, DEM, grid and options unchanged); run without "
                                 "--resume to start over", got="another job")
            m.tiles = set(d.get("tiles", []))
            m.outputs = d.get("outputs", {})
            m.data_pixels = d.get("data_pixels", {})
            m.complete = bool(d.get("complete", False))
            m.summary = d.get("summary", {})
        return m

    def write(self, force: bool = False):
        now = time.monotonic()
        if not force and now - self._written < 2.0:
            return
        from ..io.atomic import write_text
        write_text(self.path, json.dumps({"format": "sargeo-ortho-manifest/1", "job": self.key,
                                          "tiles": sorted(self.tiles),
                                          "data_pixels": self.data_pixels,
                                          "outputs": self.outputs, "complete": self.complete,
                                          "summary": self.summary}) + "\n")
        self._written = now


def _kept_data_pixels(manifest, job, ids, k, t) -> int:
    """The data pixels of a tile an earlier run finished: from the manifest, else (a run
    killed before it wrote them down) from the tile file's own tag."""
    name = _tile_name(ids[k], t)
    if name in manifest.data_pixels:
        return int(manifest.data_pixels[name])
    from ..io.cog import tile_tags
    return int(tile_tags(job.tile_path(k, t)).get("SARGEO_DATA_PIXELS", 0))


def _outputs_there(manifest, out_paths, write_scenes, mosaic_path, mosaic_options) -> bool:
    """Whether every output a completed run recorded is still on disk (the mosaic made with
    the same mosaic options)."""
    want = list(out_paths.values()) if write_scenes else []
    if any(not Path(p).is_file() for p in want):
        return False
    if mosaic_path is not None and not _mosaic_there(manifest, mosaic_path, mosaic_options):
        return False
    return True


def _mosaic_options(feather_px, balance, mosaic_layers) -> str:
    """What the mosaic depends on beyond the tiles (recorded, so that a resumed run with
    other mosaic options makes the mosaic again instead of keeping the old one)."""
    return json.dumps({"feather_px": float(feather_px), "balance": bool(balance),
                       "layers": sorted(mosaic_layers)}, sort_keys=True)


def _mosaic_there(manifest, mosaic_path, mosaic_options) -> bool:
    if not (manifest.outputs.get("_mosaic") and Path(mosaic_path).is_file()):
        return False
    if manifest.outputs.get("_mosaic_options") != mosaic_options:
        log.info("the mosaic options differ from those of the earlier run (%s, now %s): the "
                 "mosaic is made again", manifest.outputs.get("_mosaic_options", "unknown"),
                 mosaic_options)
        return False
    return True


def _tile_name(scene: str, tile: Tile) -> str:
    return f"{scene}/{tile.row0}/{tile.col0}"


def _finished(path: Path) -> bool:
    return path.is_file() and path.stat().st_size > 0


def produce_block(job: OrthoJob, out_dir, executor=None, mosaic_path=None,
                  feather_px: float = 8.0, balance: bool = False, mosaic_layers=(),
                  scene_tags=None, mosaic_tags=None, resume: bool = False,
                  keep_tiles: bool = False, write_scenes: bool = True,
                  progress: Optional[Callable] = None) -> BlockOutputs:
    """Run ``job``: per-scene COGs ``out_dir/<scene id>.tif`` and, with ``mosaic_path``, the
    mosaic COG. ``executor``: :class:`SerialExecutor` (default) or :class:`DaskExecutor`.
    ``scene_tags(k)`` and ``mosaic_tags`` give the GeoTIFF tags. With ``resume`` finished
    tiles (their files exist: tile files are written atomically) are not computed again."""
    executor = executor or SerialExecutor()
    if mosaic_path is not None and not job.want_score:
        job = replace(job, want_score=True)
    out_dir = Path(out_dir)
    work = Path(job.work_dir)
    if "source" in mosaic_layers and mosaic_path is None:
        raise InputError("--layers", "source", "--mosaic (the source band is a mosaic layer)")
    if mosaic_path is not None and any(scene_layout(job, k).dtype != "float32"
                                       for k in range(len(job.models))):
        raise InputError("--mosaic", "data", "real images (add --amplitude for complex input)")
    if not resume and work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True, exist_ok=True)
    for pattern in (".*.tif*", ".*.npy*", ".*.ref.json*"):
        for tmp in work.rglob(pattern):
            # temporaries of a killed run: never complete, never used
            tmp.unlink(missing_ok=True)
    manifest = Manifest.load(work / MANIFEST, job.key) if resume else Manifest(work / MANIFEST,
                                                                                job.key)
    t_start = time.perf_counter()
    seconds = {}
    ids = [m.scene.id for m in job.models]
    out_paths = {ids[k]: str(out_dir / f"{_safe_id(ids[k])}.tif") for k in range(len(ids))}
    mosaic_options = _mosaic_options(feather_px, balance, mosaic_layers)
    if resume and manifest.complete and _outputs_there(manifest, out_paths, write_scenes,
                                                      mosaic_path, mosaic_options):
        # the job ran to its end before: its outputs are there, its tiles (removed) are not
        # needed again
        n = len(job.tasks())
        log.info("the block was completed by an earlier run (%s): nothing to compute",
                 manifest.path)
        s = manifest.summary
        return BlockOutputs(out_paths if write_scenes else {}, str(mosaic_path) if mosaic_path
                            else None, 0, n, int(s.get("data_pixels", 0)),
                            float(s.get("max_error_px", 0.0)), s.get("gains_db"),
                            {"total": time.perf_counter() - t_start})
    manifest.complete = False
    manifest.write(force=True)
    todo, skipped = [], 0
    for k, t in job.tasks():
        name = _tile_name(ids[k], t)
        if resume and _finished(job.tile_path(k, t)):
            manifest.tiles.add(name)
            skipped += 1
        else:
            todo.append((k, t))
    total = len(todo) + skipped
    remaining = {k: 0 for k in range(len(ids))}
    for k, _ in todo:
        remaining[k] += 1
    # the tiles kept from an earlier run count with the data pixels it recorded
    data_px = sum(_kept_data_pixels(manifest, job, ids, k, t) for k, t in job.tasks()
                  if resume and _finished(job.tile_path(k, t)))
    done, pixels, max_err = skipped, 0, 0.0

    def report(stage, d, n):
        if progress is not None:
            progress(Progress(stage, d, n, pixels, time.perf_counter() - t_start))

    report("tiles", done, total)
    prefix = f"sargeo-tile-{job.key[:8]}"
    key = (lambda k, t: f"{prefix}-{k}-{t.row0}-{t.col0}")
    for r in executor.run(compute_tile, job, todo, key=key):
        k = r["scene"]
        name = _tile_name(ids[k], Tile(r["row0"], r["col0"], 0, 0))
        manifest.tiles.add(name)
        manifest.data_pixels[name] = int(r["data_pixels"])
        done += 1
        pixels += r["pixels"]
        data_px += r["data_pixels"]
        max_err = max(max_err, r["max_error_px"])
        manifest.write()
        report("tiles", done, total)
    seconds["tiles"] = time.perf_counter() - t_start
    # per-scene COGs: all of them, except on resume those already written from tiles that
    # this run did not compute; beside them, on the same workers, what the mosaic needs
    # first (the balance sums, the winner rows): they read the same finished tiles
    t1 = time.perf_counter()
    items = []
    if write_scenes:
        items = [("scene", k, out_paths[ids[k]], scene_tags(k) if scene_tags else {})
                 for k in range(len(ids))
                 if not (resume and remaining[k] == 0 and manifest.outputs.get(ids[k])
                         and Path(out_paths[ids[k]]).exists())]
    want_mosaic = mosaic_path is not None and not (
        resume and not todo and _mosaic_there(manifest, mosaic_path, mosaic_options))
    if want_mosaic:
        from . import mosaic as mz
        mtiles = list(job.grid.tiles(job.options.tile_size))
        if balance:
            items += [("stats", t) for t in mtiles]
        items += [("winners", r) for r in sorted({t.row0 for t in mtiles})
                  if not (resume and _finished(mz.winner_path(job, r)))]
    # the largest scene COGs first, so that the small tasks fill the workers' tails
    items.sort(key=lambda it: (it[0] != "scene",
                               -job.windows[it[1]].rows * job.windows[it[1]].cols
                               if it[0] == "scene" else 0))
    stats = []
    for kind, r in executor.run(_first_task, job, items):
        if kind == "scene":
            manifest.outputs[ids[r]] = out_paths[ids[r]]
            manifest.write()
        elif kind == "stats":
            stats += r
    seconds["scene_cogs"] = time.perf_counter() - t1
    gains = None
    if want_mosaic:
        if balance:
            gains = mz.solve_gains(len(ids), stats)
            log.info("gains (dB): %s", ", ".join(f"{i} {g:+.2f}" for i, g in zip(ids, gains)))
        secs = _mosaic(job, executor, mosaic_path, feather_px, gains, mosaic_layers,
                       mosaic_tags, report, resume)
        seconds.update(secs)
        manifest.outputs["_mosaic"] = str(mosaic_path)
        manifest.outputs["_mosaic_options"] = mosaic_options
    manifest.complete = True
    manifest.summary = {"data_pixels": int(data_px), "max_error_px": float(max_err),
                        "gains_db": None if gains is None else [float(g) for g in gains]}
    manifest.write(force=True)
    if not keep_tiles:
        shutil.rmtree(work / "tiles", ignore_errors=True)
        shutil.rmtree(work / "mosaic", ignore_errors=True)
        shutil.rmtree(work / "winners", ignore_errors=True)
    seconds["total"] = time.perf_counter() - t_start
    return BlockOutputs(out_paths if write_scenes else {}, str(mosaic_path) if mosaic_path
                        else None, len(todo), skipped, data_px, max_err,
                        None if gains is None else [float(g) for g in gains], seconds)


def _mosaic(job, executor, mosaic_path, feather_px, gains, mosaic_layers, mosaic_tags,
            report, resume=False):
    """The mosaic tiles (on ``resume``, those whose file a killed run finished are kept:
    scene tiles and gains are the same, so are they; the winner rows are there) and the
    mosaic COG, built here as the tiles come (row-major as far as they are finished) while
    the workers compute the others."""
    from ..io.cog import write_cog_from_tiles
    from ..io.cog_direct import CogBuilder, tile_done
    from . import mosaic as mz
    from .job import overview_kinds
    import tempfile
    seconds = {}
    ids = [m.scene.id for m in job.models]
    t1 = time.perf_counter()
    mtiles = list(job.grid.tiles(job.options.tile_size))
    mdir = Path(job.work_dir) / "mosaic"
    want_source = "source" in mosaic_layers
    items = [(t, feather_px, None if gains is None else tuple(gains), want_source,
              str(mdir / f"r{t.row0:07d}_c{t.col0:07d}.tif")) for t in mtiles]
    todo = [it for it in items if not (resume and tile_done(it[4]))]
    kept = len(items) - len(todo)
    layout = scene_layout(job, 0)
    desc = list(layout.descriptions[:layout.image_bands])
    if want_source:
        desc.append("source (scene index into SARGEO_SOURCES)")
    tags = dict(mosaic_tags or {})
    tags["SARGEO_SOURCES"] = json.dumps(ids)
    tags["SARGEO_MOSAIC_RULE"] = (f"no layover first; most radar samples per output pixel, "
                                  f"lowered within {mz.EDGE_PX:g} px of image borders; "
                                  f"feather {feather_px:g} px")
    if gains is not None:
        tags["SARGEO_GAINS_DB"] = json.dumps([round(float(g), 4) for g in gains])
    g = job.grid
    lay = mz.mosaic_layout(job, want_source)
    order = sorted(range(len(items)), key=lambda i: (mtiles[i].row0, mtiles[i].col0))
    pending = {it[4] for it in todo}
    done = {i for i, it in enumerate(items) if it[4] not in pending}
    where = {it[4]: i for i, it in enumerate(items)}
    from ..io.atomic import temp_prefix
    # named as this process's temporary for the mosaic (a killed run's is removed by the
    # next run's atomic write of the mosaic)
    with tempfile.TemporaryDirectory(prefix=temp_prefix(Path(mosaic_path).name),
                                     dir=Path(mosaic_path).parent) as tmpd:
        cb = None
        if lay is not None:
            cb = CogBuilder(lay, overview_kinds(job.options, layout.image_bands, len(desc)),
                            tmpd)
        nxt = 0

        def feed():
            nonlocal nxt
            while cb is not None and nxt < len(order) and order[nxt] in done:
                t = mtiles[order[nxt]]
                cb.add_file(items[order[nxt]][4], t.row0, t.col0, t.rows, t.cols)
                nxt += 1
        feed()
        for n, r in enumerate(executor.run(_mosaic_task, job, todo), start=kept + 1):
            done.add(where[r["path"]])
            feed()
            report("mosaic", n, len(items))
        feed()
        seconds["mosaic_tiles"] = time.perf_counter() - t1
        if cb is not None:
            cb.finish(mosaic_path, g.crs.to_wkt(), g.transform, desc, tags)
        else:
            tiles = [(it[4], t.row0, t.col0, t.rows, t.cols) for it, t in zip(items, mtiles)]
            write_cog_from_tiles(mosaic_path, g.width, g.height, g.crs.to_wkt(), g.transform,
                                 "float32", desc, tiles, job.options.compress, tags)
    seconds["mosaic"] = time.perf_counter() - t1
    return seconds


def _first_task(job, kind, *args):
    """The tasks after the tiles: a scene COG, a tile's balance sums, a row of winners."""
    if kind == "scene":
        return kind, _assemble_task(job, *args)
    if kind == "stats":
        return kind, _stats_task(job, *args)
    return kind, _winner_task(job, *args)


def _assemble_task(job, k, path, tags):
    assemble_scene(job, k, path, tags)
    return k


def _safe_id(sid: str) -> str:
    from .job import _safe
    return _safe(sid)


def _stats_task(job, tile):
    from .mosaic import overlap_stats
    return overlap_stats(job, tile)


def _winner_task(job, row0):
    from .mosaic import winner_row
    return winner_row(job, row0)


def _mosaic_task(job, tile, feather_px, gains, want_source, path):
    from .mosaic import mosaic_tile
    return dict(mosaic_tile(job, tile, feather_px, None if gains is None else np.asarray(gains),
                            want_source, path), path=path)


