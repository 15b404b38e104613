"""How a scene is orthorectified (:class:`OrthoOptions`), the choices each option takes, and the
summary of a finished ortho."""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import InputError
from ..geocode.grid import OutputGrid

RESAMPLING = {"nearest": 0, "bilinear": 1, "cubic": 2, "lanczos": 4}  # cv2.INTER_* values


#: GeoTIFF compression choices: deflate (read everywhere), zstd (3x faster to write, needs a
#: GDAL-based reader), lzw, none
COMPRESSION = {"deflate": dict(compress="deflate", zlevel=1),
               "zstd": dict(compress="zstd", zstd_level=1),
               "lzw": dict(compress="lzw"), "none": {}}


LAYERS = ("lut", "incidence", "mask", "area")


#: the default tile side (px) of block production: the unit of each task, of its tile file and
#: of the scenes' windows on the block grid
BLOCK_TILE = 512
#: the default tile side (px) of a single-scene ortho (--out): the unit of work only; larger
#: tiles spread each tile's fixed costs (its node solutions, its checks, the Python between
#: its kernels) over four times the pixels: 10-13 % less time than 512 px on the benchmark
#: grid (2048 px tiles are slower again: their arrays leave the caches)
SINGLE_TILE = 1024
#: the tile sides (px) an ortho takes
TILE_RANGE = (16, 8192)


@dataclass(frozen=True)
class OrthoSummary:
    """What an ortho run produced: grid and pixel counts."""

    grid: OutputGrid
    data_pixels: int
    footprint_pixels: int
    max_interpolation_error_px: float = 0.0


@dataclass(frozen=True)
class OrthoOptions:
    """How a scene is orthorectified: resampling, extra layers, amplitude of complex input,
    multilooking, exact geometry, output tile size and compression (SPEC section 9)."""

    resampling: str = "bilinear"
    layers: tuple = ()
    amplitude: bool = False
    multilook: bool = False
    exact: bool = False
    #: output tile side (px): the block production's default (:data:`BLOCK_TILE`); the
    #: single-scene ortho takes :data:`SINGLE_TILE` unless told
    tile_size: int = BLOCK_TILE
    compress: str = "deflate"
    radiometry: str = "dn"
    db: bool = False
    #: subtract the product's thermal noise (Sentinel-1 noise annotation) from |DN|^2 first
    noise_removal: bool = False

    def __post_init__(self):
        from ..calibration import QUANTITIES
        if self.noise_removal and self.radiometry == "dn":
            raise InputError("--noise-removal", "--radiometry",
                             "beta0, sigma0, gamma0 or gamma0-rtc with it")
        if self.radiometry not in QUANTITIES:
            raise InputError("--radiometry", "value", "one of " + ", ".join(QUANTITIES),
                             got=self.radiometry)
        # options the output would ignore (README: exit 2)
        if self.amplitude and self.db:
            raise InputError("--amplitude", "with --db", "one of the two (--db writes 10 log10 "
                             "of the power; --amplitude writes |DN|)")
        if self.amplitude and self.radiometry != "dn":
            raise InputError("--amplitude", "with --radiometry", "--radiometry dn (the "
                             "radiometric quantities are powers; --db writes them in dB)",
                             got=self.radiometry)
        if self.resampling not in RESAMPLING:
            raise InputError("--resampling", "value", "one of " + ", ".join(RESAMPLING),
                             got=self.resampling)
        if self.compress not in COMPRESSION:
            raise InputError("--compress", "value", "one of " + ", ".join(COMPRESSION),
                             got=self.compress)
        for layer in self.layers:
            if layer not in LAYERS:
                raise InputError("--layers", "layer", "names among " + ", ".join(LAYERS),
                                 got=layer)
        lo, hi = TILE_RANGE
        if not (isinstance(self.tile_size, int) and lo <= self.tile_size <= hi):
            raise InputError("--tile-size", "value", f"an integer from {lo} to {hi} pixels",
                             got=self.tile_size)
