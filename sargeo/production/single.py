"""One scene, one ortho: the single-scene case of block production."""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from pathlib import Path
from typing import Callable, Optional

from ..errors import InputError
from ..geocode.grid import OutputGrid
from ..io.raster import Dem
from ..ortho.options import SINGLE_TILE, OrthoOptions, OrthoSummary
from ..sensors import SensorModel
from .block import plan_block
from .job import (DemSource, OrthoJob, assemble_scene, cog_layout, overview_kinds,
                  scene_layout, tile_record, tile_values, write_tile_file)
from .plan import SceneWindow

log = logging.getLogger(__name__)

#: the most bytes of tile results computed ahead of the COG builder (single-scene ortho)
AHEAD_BYTES = 256 << 20


def orthorectify(model: SensorModel, raster_path, dem: Dem, grid: OutputGrid, out_path,
                 resampling: str = "bilinear", layers=(), amplitude: bool = False,
                 tile_size: int = SINGLE_TILE, tags: Optional[dict] = None, multilook: bool = False,
                 exact: bool = False, compress: str = "deflate",
                 progress: Optional[Callable] = None, radiometry: str = "dn",
                 db: bool = False, noise_removal: bool = False) -> OrthoSummary:
    """Write the orthoimage of ``raster_path`` on ``grid`` to ``out_path`` as a Cloud
    Optimized GeoTIFF (tiled, overviews, NaN nodata), atomically. ``layers``: extra bands
    ``lut`` (line and column), ``incidence`` (local incidence angle, deg) and ``mask``
    (layover/shadow); ``radiometry``, ``db`` and ``noise_removal`` as :class:`OrthoOptions`.
    The same tile
    computation as the block production (:mod:`sargeo.production`), run in this process."""
    options = OrthoOptions(resampling, tuple(layers), amplitude, multilook, exact, tile_size,
                           compress, radiometry, db, noise_removal)
    return single_scene_ortho(model, raster_path, dem, grid, out_path, options, tags or {},
                              progress)


def single_scene_ortho(model, raster_path, dem, grid: OutputGrid, out_path,
                       options: OrthoOptions, tags: dict, progress=None) -> OrthoSummary:
    """One scene on ``grid``, in this process: the block production's tiles and COG
    assembly, tiles in a temporary folder beside the output."""
    import tempfile

    from ..io.atomic import remove_stale, temp_prefix
    out_path = Path(out_path)
    folder = out_path.parent if str(out_path.parent) else Path(".")
    folder.mkdir(parents=True, exist_ok=True)
    gone = remove_stale(folder, out_path.name)       # what a killed run left (SIGKILL)
    if gone:
        log.info("removed %d temporary folder(s) of a killed run for %s", gone, out_path)
    from ..io.image import source_reads
    with tempfile.TemporaryDirectory(prefix=temp_prefix(out_path.name), dir=folder) as tmp, \
            source_reads():
        src = DemSource(None, dem)
        job = plan_single(model, raster_path, dem, src, grid, options, tmp)
        n = len(job.windows[0].tiles)
        done = data_px = foot_px = 0
        max_err = 0.0
        layout = scene_layout(job, 0)
        cog = cog_layout(job, 0, layout)
        builder = None
        if cog is not None and (cog.width, cog.height) == (grid.width, grid.height):
            # the COG built as the tiles come: no tile files, overviews row by row
            from ..io.cog_direct import CogBuilder
            builder = CogBuilder(cog, overview_kinds(options, layout.image_bands,
                                                     layout.count), tmp)
        try:
            if builder is not None:
                records = _threaded_tiles(job, builder)
            else:
                records = _threaded_tile_files(job)
            for r in records:
                done += 1
                data_px += r["data_pixels"]
                foot_px += r["footprint_pixels"]
                max_err = max(max_err, r["max_error_px"])
                if progress is not None:
                    progress(done, n)
            if builder is not None:
                builder.finish(out_path, grid.crs.to_wkt(), grid.transform,
                               layout.descriptions, tags)
            else:
                assemble_scene(job, 0, out_path, tags)
        finally:
            if builder is not None:
                builder.close()
    if not options.exact:
        log.info("interpolated geometry: largest checked interpolation error %.4f px", max_err)
    return OrthoSummary(grid, data_px, foot_px, max_err)


def _threaded_tiles(job: OrthoJob, builder):
    """The records of the job's tiles, computed by one thread per core (each tile's kernels
    serial: the tiles are the parallel work; the GIL is free in the kernels, OpenCV, GDAL
    and PROJ) and given to ``builder`` in the job's order, the order the COG needs."""
    from ..kernels import core_threads
    workers = core_threads()
    # tiles computed ahead of the one the builder takes next: a row of tiles more than the
    # threads need, so that they go on while the builder folds a finished row of tiles into
    # the overviews (up to 0.1 s per row, on this thread), within AHEAD_BYTES of results
    size = job.options.tile_size
    per_row = -(-job.grid.width // size)
    tile_bytes = size * size * 4 * max(1, builder.layout.bands)
    ahead = max(2 * workers, min(per_row + 2 * workers, AHEAD_BYTES // tile_bytes))

    def one(k, t):
        t0 = time.perf_counter()
        res, _ = tile_values(job, k, t)
        return t, res, tile_record(k, t, res, t0)

    for t, res, record in _in_tile_threads(job, one, workers, ahead):
        builder.add(res.data, t.row0, t.col0)
        yield record


def _threaded_tile_files(job: OrthoJob):
    """The records of the job's tiles, each computed and written as a tile file by one thread
    per core, for the outputs the COG builder does not take (complex values; a tile size that
    is not a multiple of the COG block), which the COG driver then copies."""
    from ..kernels import core_threads
    workers = core_threads()

    def one(k, t):
        t0 = time.perf_counter()
        res, layout = tile_values(job, k, t)
        write_tile_file(job, k, t, res, layout)
        return tile_record(k, t, res, t0)

    yield from _in_tile_threads(job, one, workers, 2 * workers)


def _in_tile_threads(job: OrthoJob, one, workers: int, ahead: int):
    """``one(scene index, tile)`` of every task of the job, in the job's order, computed by
    ``workers`` threads at most ``ahead`` tasks ahead of the one taken (each tile's kernels
    serial, BLAS single-threaded: the tiles are the parallel work; the GIL is free in the
    kernels, OpenCV, GDAL and PROJ)."""
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor
    from itertools import islice

    from threadpoolctl import threadpool_limits

    from ..kernels import serial_kernels

    def serial(k, t):
        with serial_kernels():
            return one(k, t)

    # BLAS single-threaded as well (the small products of the geometry): its own threads
    # beside the tile threads spin on the cores the tiles need
    with threadpool_limits(limits=1, user_api="blas"):
        pool = ThreadPoolExecutor(workers, thread_name_prefix="sargeo-tile")
        try:
            tasks = iter(job.tasks())
            queue = deque(pool.submit(serial, k, t) for k, t in islice(tasks, ahead))
            while queue:
                out = queue.popleft().result()
                nxt = next(tasks, None)
                if nxt is not None:
                    queue.append(pool.submit(serial, *nxt))
                yield out
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def plan_single(model, raster_path, dem, dem_source, grid, options, work_dir) -> OrthoJob:
    """A one-scene job on ``grid`` (the scene's window is the whole grid)."""
    from ..io.image import is_complex_dtype, open_source
    with open_source(raster_path, model.scene) as src:
        if options.amplitude and not is_complex_dtype(src.dtypes[0]):
            # (in a block, --amplitude is for the complex scenes among others)
            raise InputError("--amplitude", "image", "a complex (SLC) image (real pixels "
                             "are written as they are)", got=f"{src.dtypes[0]} {raster_path}")
    job = plan_block([model], [raster_path], dem, dem_source, grid, options, work_dir)
    w = job.windows[0]
    whole = SceneWindow(0, w.scene_id, 0, 0, grid.height, grid.width, w.tiles)
    return replace(job, windows=(whole,))
