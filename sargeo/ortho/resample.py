"""Resampling one tile of a radar image onto the output grid (OpenCV remap of the source window
the tile needs, decimated by averaging when output pixels are much larger), and the band layout
of an ortho."""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..io.image import is_complex_dtype
from .options import RESAMPLING, OrthoOptions


#: per thread: the buffer the source windows of its tiles are read into (one window is in use
#: at a time: fresh memory per tile costs its page faults again, a few MB every tile)
_BUFFERS = threading.local()


#: the GDAL data types read into a buffer as they are (not complex_int16, which rasterio
#: reads as complex64)
_NUMPY_TYPES = {"uint8", "int8", "uint16", "int16", "uint32", "int32", "float32", "float64",
                "complex64", "complex128"}


def _window_buffer(shape, dtype) -> np.ndarray:
    """This thread's read buffer as an array of ``shape``: valid until its next call."""
    n = int(np.prod(shape))
    dtype = np.dtype(dtype)
    buf = getattr(_BUFFERS, "buf", None)
    if buf is None or buf.dtype != dtype or buf.size < n:
        buf = _BUFFERS.buf = np.empty(max(n, 1 << 20), dtype)
    return buf[:n].reshape(shape)


def _read_window(src, bands, r0, r1, c0, c1, fr, fc):
    """Source pixels rows r0..r1-1, cols c0..c1-1 of ``bands``, averaged by (fr, fc). The
    full-resolution window of a GDAL dataset is this thread's read buffer (used before the
    thread reads the next). Pixels GDAL cannot read (a truncated or damaged file) are an
    :class:`InputError` naming the file and the window."""
    from rasterio.errors import RasterioIOError
    try:
        return _read(src, bands, r0, r1, c0, c1, fr, fc)
    except RasterioIOError as exc:
        raise InputError(getattr(src, "name", "the image"),
                         f"pixels of rows {r0}..{r1 - 1}, columns {c0}..{c1 - 1}",
                         "pixels GDAL can read (is the file truncated or damaged?)",
                         got=_gdal_reason(exc)) from None


def _gdal_reason(exc) -> str:
    """GDAL's own words for a failed read: the innermost error of the exception's chain
    (rasterio's outermost one only says "See previous exception for details")."""
    reason, seen = str(exc), 0
    while exc is not None and seen < 10:
        text = str(exc).strip()
        if text and "See previous exception" not in text:
            reason = text
        exc = exc.__cause__ or exc.__context__
        seen += 1
    return reason


def _read(src, bands, r0, r1, c0, c1, fr, fc):
    from rasterio.enums import Resampling
    from rasterio.io import DatasetReaderBase
    from rasterio.windows import Window
    win = Window(c0, r0, c1 - c0, r1 - r0)
    out_shape = (len(bands), max(1, math.ceil((r1 - r0) / fr)), max(1, math.ceil((c1 - c0) / fc)))
    if fr == 1 and fc == 1:
        kinds = {src.dtypes[b - 1] for b in bands} if isinstance(src, DatasetReaderBase) \
            else ()
        if len(kinds) == 1 and next(iter(kinds)) in _NUMPY_TYPES:
            return src.read(bands, window=win, out=_window_buffer(out_shape, kinds.pop()))
        return src.read(bands, window=win)       # e.g. complex_int16: rasterio converts
    return src.read(bands, window=win, out_shape=out_shape, resampling=Resampling.average)


#: the source pixels (or multilook boxes) an OpenCV kernel reads beyond its sample point,
#: below and above: nearest and bilinear are given cubic's reach (the windows they had)
REACH = {"nearest": (1, 2), "bilinear": (1, 2), "cubic": (1, 2), "lanczos": (3, 4)}


def _align(a, b, f, n):
    """Grow [a, b) to whole f-pixel boxes of the image's box grid (boxes from pixel 0, so
    that every tile averages the same boxes) inside [0, n); the image's last, partial box
    is left out (f = 1 if no whole box is left)."""
    if f == 1:
        return a, b, 1
    a2 = a - a % f
    b2 = min(-(-b // f) * f, n - n % f)
    if b2 - a2 < f:
        return a, b, 1
    return a2, b2, f


def remap_tile(src, bands, line, col, resampling="bilinear", amplitude=False,
               looks=None, budget: int = 1 << 24, power=None, noise=None):
    """Resample ``bands`` of the open rasterio dataset ``src`` at (line, col) (pixel-centre
    based); returns (n_bands, rows, cols), NaN where line is NaN.

    With ``power`` (a function of source rows and columns, pixel-centre based, giving the
    calibration factor F, (rows, cols) or broadcastable to it) the source pixels become F |DN|^2 before anything
    else, so that averaging and interpolation happen in linear power; with ``noise`` too (the
    same kind of function giving the thermal noise power N) they become F (|DN|^2 - N),
    negative where the noise exceeds the signal (an unbiased estimate: averages stay right).

    The source window a block needs is read at full resolution; a block whose window would
    exceed ``budget`` pixels is split in four (memory stays bounded, geolocation stays exact).
    With ``looks`` (rows, columns: multilook, the scene's boxes of about one output pixel,
    :func:`sargeo.ortho.tile.scene_looks`) the window is first averaged in boxes of that many
    source pixels (less aliasing when output pixels are much larger than source pixels; box
    averages shift values near the image edges by up to half a box)."""
    import cv2
    valid = np.isfinite(line)
    shape = line.shape
    complex_src = is_complex_dtype(src.dtypes[0])
    out_dtype = np.complex64 if complex_src and not amplitude and power is None else np.float32
    # nodata: NaN, in both parts of a complex value
    nodata = complex(np.nan, np.nan) if out_dtype == np.complex64 else np.nan
    out = np.full((len(bands),) + shape, nodata, dtype=out_dtype)
    if not valid.any():
        return out
    from .. import ortho_kernels
    lmin, lmax, cmin, cmax = ortho_kernels.finite_bounds(line, col)
    fr, fc = looks if looks is not None else (1, 1)
    # the window: every pixel (box) the kernel reads for the tile's sample points, and one
    # more for the rounding of the boxes (short of it, OpenCV replicates the window's edge
    # and the values depend on the tile)
    lo, hi = REACH[resampling]
    r0 = max(int(math.floor(lmin)) - (lo + 1) * fr, 0)
    r1 = min(int(math.ceil(lmax)) + (hi + 1) * fr, src.height)
    c0 = max(int(math.floor(cmin)) - (lo + 1) * fc, 0)
    c1 = min(int(math.ceil(cmax)) + (hi + 1) * fc, src.width)
    if (r1 - r0) * (c1 - c0) / (fr * fc) > budget and min(shape) > 8:
        h2, w2 = shape[0] // 2, shape[1] // 2
        for rs in (slice(0, h2), slice(h2, None)):
            for cs in (slice(0, w2), slice(w2, None)):
                out[:, rs, cs] = remap_tile(src, bands, line[rs, cs], col[rs, cs], resampling,
                                            amplitude, looks, budget, power, noise)
        return out
    # whole multiples of the averaging factor, so every averaged pixel is an f x f box
    r0, r1, fr = _align(r0, r1, fr, src.height)
    c0, c1, fc = _align(c0, c1, fc, src.width)
    if power is None:
        data = _read_window(src, bands, r0, r1, c0, c1, fr, fc)
    else:
        data = _read_window(src, bands, r0, r1, c0, c1, 1, 1)
        if np.iscomplexobj(data):
            data = np.square(data.real, dtype=np.float32) + np.square(data.imag,
                                                                      dtype=np.float32)
        else:
            data = np.square(data, dtype=np.float32, out=data if data.dtype == np.float32
                             else None)
        if noise is not None:
            data -= noise(np.arange(r0, r1), np.arange(c0, c1))[None]
        data *= power(np.arange(r0, r1), np.arange(c0, c1))[None]
        if fr > 1 or fc > 1:
            nb_, h_, w_ = data.shape
            data = data[:, :h_ // fr * fr, :w_ // fc * fc].reshape(
                nb_, h_ // fr, fr, w_ // fc, fc).mean(axis=(2, 4))
        data = data.astype(np.float32, copy=False)
        complex_src = False
    sr = (r1 - r0) / data.shape[1]
    sc = (c1 - c0) / data.shape[2]
    invalid = ~valid
    interp = RESAMPLING[resampling]
    where = (np.ascontiguousarray(line, np.float64), np.ascontiguousarray(col, np.float64),
             float(r0), float(c0), float(sr), float(sc))
    # lanczos: OpenCV rounds float maps to its 1/32-pixel steps from float32; rounded here
    # from float64 instead, the step does not depend on where the window starts
    maps = (ortho_kernels.remap_maps(*where) if interp != cv2.INTER_LANCZOS4
            else ortho_kernels.remap_maps_fixed(*where))
    for b in range(data.shape[0]):
        arr = data[b]
        if complex_src:
            parts = [cv2.remap(np.ascontiguousarray(p, dtype=np.float32), *maps, interp,
                               borderMode=cv2.BORDER_REPLICATE) for p in (arr.real, arr.imag)]
            res = parts[0] + 1j * parts[1]
            res = np.abs(res) if amplitude else res
        else:
            # straight into the output band
            arr = np.ascontiguousarray(arr, dtype=np.float32)
            res = cv2.remap(arr, *maps, interp, dst=out[b], borderMode=cv2.BORDER_REPLICATE)
            if power is not None and noise is None and interp not in (cv2.INTER_NEAREST,
                                                                      cv2.INTER_LINEAR):
                # cubic and lanczos overshoot a power image below 0 beside bright pixels
                # (no power is negative without noise removal): bilinear there instead
                neg = res < 0
                if neg.any():
                    linear = maps if interp != cv2.INTER_LANCZOS4 else \
                        ortho_kernels.remap_maps(*where)
                    res[neg] = cv2.remap(arr, *linear, cv2.INTER_LINEAR,
                                         borderMode=cv2.BORDER_REPLICATE)[neg]
        if not np.shares_memory(res, out[b]):
            out[b] = res
        np.copyto(out[b], nodata, where=invalid)
    return out


@dataclass(frozen=True)
class BandLayout:
    """The bands of an ortho: image bands, then the requested layers; ``dtype`` float32 or
    complex64."""

    descriptions: tuple
    image_bands: int
    dtype: str

    @property
    def count(self) -> int:
        return len(self.descriptions)


def band_layout(src, options: OrthoOptions) -> BandLayout:
    complex_src = is_complex_dtype(src.dtypes[0])
    dtype = "complex64" if complex_src and not options.amplitude else "float32"
    if options.radiometry != "dn":
        dtype = "float32"
        unit = " (dB)" if options.db else ""
        desc = [f"{options.radiometry}{unit}" + (f" band {b + 1}" if src.count > 1 else "")
                for b in range(src.count)]
    else:
        # what the values are when the image names no band: complex DN, the amplitude of
        # complex DN, or DN
        what = ("complex DN (I + jQ)" if complex_src and not (options.amplitude or options.db)
                else "amplitude |DN|" if complex_src and not options.db else "DN")
        desc = [(src.descriptions[b] or what + (f" band {b + 1}" if src.count > 1 else ""))
                + (" (dB of |DN|^2)" if options.db else "")
                for b in range(src.count)]
        if options.db:
            dtype = "float32"
    if "lut" in options.layers:
        desc += ["line", "column"]
    if "incidence" in options.layers:
        desc += ["local_incidence_deg"]
    if "mask" in options.layers:
        desc += ["layover_shadow (0 visible, 1 layover, 2 shadow, 3 both)"]
    if "area" in options.layers:
        desc += ["area_ratio (A_gamma / A_beta: illuminated area over slant-plane pixel area)"]
    if dtype == "complex64" and len(desc) > src.count:
        raise InputError("--layers", "layers", "--amplitude with complex input (layers are real)")
    return BandLayout(tuple(desc), src.count, dtype)
