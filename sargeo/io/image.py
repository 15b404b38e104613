"""Radar images as the ortho reads them: a raster opened with rasterio and checked against its
scene, and the two-band I/Q layout of a SICD NITF read as one complex band."""

from __future__ import annotations

import threading

import numpy as np

from ..errors import InputError


def is_complex_dtype(name: str) -> bool:
    """True for GDAL complex types as rasterio names them (complex64, complex_int16, ...)."""
    return str(name).startswith("complex")


_OPEN_LOCK = threading.Lock()

#: GDAL's block cache while an ortho reads its source windows (MB): about two rows of tiles'
#: windows of a wide scene. GDAL's default (5 % of the memory) kept a copy of every block of
#: the image (each block is read for one or two tiles), which cost the memory of the image
#: and the page faults of filling it: 1.3 GB and a third of the system time of
#: bench_ortho.py's ortho
SOURCE_CACHE_MB = 256


def source_reads():
    """The environment of the reads of an ortho's source windows (within it, GDAL's block
    cache is :data:`SOURCE_CACHE_MB`). Enter it in one thread of a process at a time."""
    import rasterio
    return rasterio.Env(GDAL_CACHEMAX=SOURCE_CACHE_MB)


def open_source(raster_path, scene):
    """The scene's image, opened with rasterio (or, for an image inside a container file,
    a NISAR HDF5, with :func:`sargeo.io.nisar.open_image`), its size checked against the
    scene."""
    import warnings

    if getattr(scene, "raster_dataset", None) is not None:
        from .nisar import open_image
        return open_image(raster_path, scene.raster_dataset, scene)
    import rasterio
    try:
        # one thread at a time: catch_warnings swaps the process's filters
        with _OPEN_LOCK, warnings.catch_warnings():
            # radar-geometry images have no map georeferencing, by design
            warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
            src = rasterio.open(raster_path)
    except rasterio.errors.RasterioIOError as exc:
        raise InputError(raster_path, "(file)", "a readable raster",
                         got=str(exc).split("\n")[0]) from None
    im = scene.image
    if (src.height, src.width) != (im.lines, im.columns):
        src.close()
        raise InputError(raster_path, "size", f"{im.lines} lines x {im.columns} columns as "
                         "the scene says", got=f"{src.height} x {src.width}")
    if src.count == 2 and [src.tags(b).get("NITF_ISUBCAT") for b in (1, 2)] == ["I", "Q"]:
        return _IQSource(src)
    return src


class _IQSource:
    """A complex image stored as two bands, in-phase and quadrature (a SICD NITF), read as
    one complex64 band."""

    count = 1
    dtypes = ("complex64",)
    descriptions = (None,)

    def __init__(self, ds):
        self._ds = ds
        self.height, self.width = ds.height, ds.width

    def read(self, bands=None, **kw):
        if kw.get("out_shape") is not None:
            kw["out_shape"] = (2,) + tuple(kw["out_shape"])[-2:]
        iq = self._ds.read([1, 2], **kw).astype(np.float32)
        out = (iq[0] + 1j * iq[1]).astype(np.complex64)
        return out[None] if bands is None or not np.isscalar(bands) else out

    def close(self):
        self._ds.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class ImageSource:
    """An amplitude (or complex) SAR image in radar geometry: a numpy array or a raster path,
    read window by window. Zero pixels are taken as not imaged."""

    def __init__(self, data):
        self._ds = None
        if isinstance(data, np.ndarray):
            arr = np.abs(data) if np.iscomplexobj(data) else data
            self._array = np.asarray(arr, dtype=np.float32)
            self.shape = self._array.shape[-2:]
        else:
            import warnings
            import rasterio
            try:
                with warnings.catch_warnings():  # radar-geometry images have no georeferencing
                    warnings.simplefilter("ignore", rasterio.errors.NotGeoreferencedWarning)
                    self._ds = rasterio.open(data)
            except Exception as exc:  # rasterio raises several types
                raise InputError(str(data), "raster", "a readable image", got=str(exc)) from None
            self._array = None
            self.shape = (self._ds.height, self._ds.width)
            # a SICD NITF's I and Q bands: the amplitude is that of I + jQ
            self._iq = self._ds.count == 2 and [self._ds.tags(b).get("NITF_ISUBCAT")
                                                 for b in (1, 2)] == ["I", "Q"]

    def close(self):
        if self._ds is not None:
            self._ds.close()

    def read(self, r0, r1, c0, c1, f: int = 1) -> np.ndarray:
        """Amplitude of rows r0..r1-1, columns c0..c1-1, box-averaged by ``f`` (in intensity)."""
        if self._array is not None:
            a = self._array[r0:r1, c0:c1].astype(np.float64)
        else:
            from rasterio.windows import Window
            win = Window(c0, r0, c1 - c0, r1 - r0)
            if self._iq:
                iq = self._ds.read([1, 2], window=win).astype(np.float64)
                a = np.hypot(iq[0], iq[1])
            else:
                a = np.abs(self._ds.read(1, window=win)).astype(np.float64)
        if f > 1:
            h, w = (a.shape[0] // f) * f, (a.shape[1] // f) * f
            i = a[:h, :w] ** 2
            zero = (a[:h, :w] == 0).reshape(h // f, f, w // f, f).any(axis=(1, 3))
            a = np.sqrt(i.reshape(h // f, f, w // f, f).mean(axis=(1, 3)))
            a[zero] = 0.0
        return a
