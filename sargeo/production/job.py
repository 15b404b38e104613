"""A block ortho job as a value: the scenes, the grid, the options and where tiles go; and the
tasks it consists of (one per scene and output tile), computable on any worker that sees the
same paths.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import threading
import time
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Optional

import numpy as np

from ..geocode.grid import OutputGrid, Tile
from ..io.image import open_source
from ..ortho.options import OrthoOptions
from ..ortho.resample import band_layout
from ..ortho.tile import render_tile

log = logging.getLogger(__name__)

@dataclass(frozen=True)
class DemSource:
    """How a worker gets the DEM: a :class:`sargeo.io.raster.DemSpec` (read once per worker
    process); or, in this process only, the Dem itself."""

    spec: Optional[object]
    dem: object = field(default=None, compare=False, repr=False)

    def load(self):
        if self.dem is not None:
            return self.dem
        return self.spec.read()

    def __getstate__(self):
        # a Dem in memory stays in this process; workers read the files
        state = dict(self.__dict__)
        if state["spec"] is not None:
            state["dem"] = None
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)


@dataclass(frozen=True)
class OrthoJob:
    """Everything a worker needs to compute any tile of a block: picklable, small (scene
    metadata, not images or DEM)."""

    models: tuple               # SensorModel per scene, orientation applied
    rasters: tuple              # image path per scene
    dem: DemSource
    grid: OutputGrid            # the block grid
    windows: tuple              # SceneWindow per scene
    options: OrthoOptions
    work_dir: str               # tiles go to work_dir/tiles/<scene id>/
    flat_signs: tuple = ()
    want_score: bool = False    # tile files carry the mosaic score as a last band

    @property
    def scenes(self) -> tuple:
        return tuple(m.scene for m in self.models)

    @cached_property
    def key(self) -> str:
        """A digest of what determines the tiles' content (for --resume); computed once."""
        h = hashlib.sha256()
        for sc, r in zip(self.scenes, self.rasters):
            st = _file_stat(r)
            # the files themselves, however their paths were spelled (relative, absolute,
            # through links): the same job from another folder resumes
            h.update(f"{sc.id}|{_canonical(sc.source)}|{_canonical(r)}|{st.st_size}|"
                     f"{st.st_mtime_ns}".encode())
            from ..io.scene_json import scene_to_dict
            d = scene_to_dict(sc)
            d.pop("raster", None)            # the image: its canonical path above
            h.update(json.dumps(d, sort_keys=True, default=str).encode())
        for m in self.models:
            h.update(repr((m.kind, m.correction)).encode())
        if self.dem.spec is not None:
            h.update(self.dem.spec.identity().encode())
        else:
            h.update(f"{self.dem.dem.source}|{self.dem.dem.geoid_offset_m}".encode())
        h.update(f"{self.options}|{self.want_score}".encode())
        g = self.grid
        h.update(f"{g.crs.to_wkt()}|{tuple(g.transform)}|{g.width}|{g.height}".encode())
        return h.hexdigest()[:32]

    def tile_path(self, scene_index: int, tile: Tile) -> Path:
        sid = self.scenes[scene_index].id
        return Path(self.work_dir) / "tiles" / _safe(sid) / f"r{tile.row0:07d}_c{tile.col0:07d}.tif"

    def tasks(self):
        """(scene index, block tile) of every tile to compute, scene by scene."""
        return [(w.index, t) for w in self.windows for t in w.tiles]


def _canonical(path) -> str:
    """A file's path with links and relative parts resolved (inside a ``/vsizip/{archive}``
    path, the archive's); other GDAL virtual paths and None as they are."""
    if path is None:
        return ""
    p = str(path)
    archive = _archive_of(p)
    if archive is not None:
        return "/vsizip/{" + os.path.realpath(archive) + p[p.index("}"):]
    if p.startswith("/vsi"):
        return p
    return os.path.realpath(p)


def _archive_of(path: str):
    """The archive of a ``/vsizip/{archive}/...`` path (as :mod:`sargeo.io.safe` names the
    image of a zipped SAFE), else None."""
    if path.startswith("/vsizip/{") and "}" in path:
        return path[len("/vsizip/{"):path.index("}")]
    return None


def _file_stat(path):
    """``os.stat`` of an image, or of the archive that holds it (``/vsizip/{archive}/...``,
    as :mod:`sargeo.io.safe` names the image of a zipped SAFE)."""
    p = str(path)
    return os.stat(_archive_of(p) or p)


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)


# per worker process: the DEM of the job it works on (read once, not once per task)
_DEM: dict = {}
_DEM_LOCK = threading.Lock()


def _dem(job: OrthoJob):
    key = (job.dem.spec, id(job.dem.dem))
    with _DEM_LOCK:
        if key not in _DEM:
            _DEM.clear()
            _DEM[key] = job.dem.load()
        return _DEM[key]


# per worker thread: the images its last tasks read, kept open (a scene's tiles mostly come
# one after the other; an open dataset is not shared between threads)
_LOCAL = threading.local()


def _source(path, scene):
    """The open image of ``scene`` (the same file, unchanged since it was opened), this
    thread's own."""
    try:
        st = os.stat(path)
        stamp = (st.st_ino, st.st_size, st.st_mtime_ns)
    except OSError:
        stamp = None
    sources = getattr(_LOCAL, "sources", None)
    if sources is None:
        sources = _LOCAL.sources = {}
    key = (str(path), scene.id, getattr(scene, "raster_dataset", None), stamp)
    src = sources.pop(key, None)
    if src is None:
        src = open_source(path, scene)
    sources[key] = src           # the most recent last
    while len(sources) > 4:
        sources.pop(next(iter(sources))).close()
    return src


def tile_values(job: OrthoJob, scene_index: int, tile: Tile):
    """(TileResult, BandLayout) of one (scene, block tile): geometry, resampling and layers
    (:func:`sargeo.ortho.tile.render_tile`)."""
    dem = _dem(job)
    model = job.models[scene_index]
    window = job.windows[scene_index]
    grid = window.grid(job.grid)
    src = _source(job.rasters[scene_index], model.scene)
    layout = band_layout(src, job.options)
    res = render_tile(model, src, layout, dem, grid, window.local(tile), job.options,
                      job.flat_signs[scene_index] if job.flat_signs else 1.0,
                      job.want_score)
    return res, layout


def tile_record(scene_index: int, tile: Tile, res, t0: float) -> dict:
    """What a computed tile reports: pixels, data pixels, largest checked interpolation
    error, seconds."""
    return dict(scene=scene_index, row0=tile.row0, col0=tile.col0,
                pixels=tile.rows * tile.cols,
                data_pixels=int(np.isfinite(res.data[0].real).sum()),
                footprint_pixels=res.footprint_pixels,
                max_error_px=res.max_error_px, seconds=time.perf_counter() - t0)


def compute_tile(job: OrthoJob, scene_index: int, tile: Tile) -> dict:
    """Compute one (scene, block tile) and write its tile file atomically; returns a small
    record (pixels, data pixels, largest checked interpolation error, seconds)."""
    from ..io.image import source_reads
    t0 = time.perf_counter()
    with source_reads():
        res, layout = tile_values(job, scene_index, tile)
    write_tile_file(job, scene_index, tile, res, layout)
    return tile_record(scene_index, tile, res, t0)


def write_tile_file(job: OrthoJob, scene_index: int, tile: Tile, res, layout) -> None:
    """The tile file of a computed (scene, block tile), written atomically: the scene COG's
    blocks and the raw values, or a GeoTIFF of the values (and the mosaic score)."""
    data = res.data
    if res.score is not None:
        data = np.concatenate([data, res.score[None].astype(data.dtype)])
    n_data = int(np.isfinite(res.data[0].real).sum())
    # the count goes with the tile, so that a resumed run counts the tiles it keeps
    tags = {"SARGEO_DATA_PIXELS": n_data}
    cog = cog_layout(job, scene_index, layout)
    if cog is not None:   # the scene COG's blocks, compressed here, and the raw values
        from ..io.cog_direct import write_tile_blocks
        write_tile_blocks(job.tile_path(scene_index, tile), res.data, cog, raw=data,
                          tags=tags)
    else:
        from ..io.cog import write_tile
        write_tile(job.tile_path(scene_index, tile), data, tags)


def scene_layout(job: OrthoJob, scene_index: int):
    src = open_source(job.rasters[scene_index], job.scenes[scene_index])
    with src:
        return band_layout(src, job.options)


def direct_layout(width: int, height: int, bands: int, dtype: str, options: OrthoOptions,
                  interleave: str = "pixel"):
    """The COG layout (:class:`sargeo.io.cog_direct.CogLayout`) of an output whose tiles
    carry its blocks, or None where the COG is copied by GDAL's COG driver instead (complex
    data; a tile size that is not a multiple of the COG block size)."""
    from ..io.cog_direct import layout_for
    if dtype != "float32":
        return None
    lay = layout_for(width, height, bands, options.compress, interleave)
    return lay if options.tile_size % lay.block == 0 else None


def cog_layout(job: OrthoJob, scene_index: int, layout=None):
    """:func:`direct_layout` of scene ``scene_index``'s COG (its window of the block grid)."""
    layout = layout or scene_layout(job, scene_index)
    w = job.windows[scene_index]
    return direct_layout(w.cols, w.rows, layout.count, layout.dtype, job.options)


def overview_kinds(options: OrthoOptions, image_bands: int, bands: int) -> list:
    """How each band's overviews are made: image bands averaged (dB values as linear power),
    layers by nearest neighbour."""
    from .. import raster_kernels as rk
    img = rk.OVR_DB if options.db else rk.OVR_MEAN
    return [img] * image_bands + [rk.OVR_NEAREST] * (bands - image_bands)


def assemble_scene(job: OrthoJob, scene_index: int, out_path, tags: dict,
                   threads: str = "ALL_CPUS") -> str:
    """The per-scene COG from its tile files (the scene window of the block grid): written
    in its final layout from the tiles' compressed blocks (:mod:`sargeo.io.cog_direct`), or
    copied by GDAL's COG driver from a VRT of them."""
    w = job.windows[scene_index]
    grid = w.grid(job.grid)
    layout = scene_layout(job, scene_index)
    tiles = [(job.tile_path(scene_index, t), t.row0 - w.row0, t.col0 - w.col0, t.rows, t.cols)
             for t in w.tiles]
    cog = cog_layout(job, scene_index, layout)
    if cog is not None and (cog.width, cog.height) == (grid.width, grid.height):
        from ..io.cog_direct import assemble
        assemble(out_path, cog, tiles, grid.crs.to_wkt(), grid.transform, layout.descriptions,
                 overview_kinds(job.options, layout.image_bands, layout.count), tags)
        return str(out_path)
    from ..io.cog import write_cog_from_tiles
    write_cog_from_tiles(out_path, grid.width, grid.height, grid.crs.to_wkt(), grid.transform,
                         layout.dtype, layout.descriptions, tiles, job.options.compress, tags,
                         threads=threads)
    return str(out_path)
