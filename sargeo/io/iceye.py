"""ICEYE Level-1 product (the product XML ``<Metadata>``, or the HDF5 of an SLC product whose
metadata live there) -> :class:`sargeo.scene.Scene` (SLC, GRD).

The conventions read here (ICEYE Level 1 Product Format Specification, v2.1; the HDF5 holds
the same items as datasets of the same names at its root, the orbit as ``state_vector_time_utc``
and ``posX`` .. ``velZ`` arrays, the Doppler centroid as ``dc_estimate_time_utc`` and
``dc_estimate_coeffs``):

* zero-Doppler geometry; line ``l`` at ``zerodoppler_start_utc + l * azimuth_time_interval``
  (the epoch); ``data_orientation`` must be ``native`` (lines in time order, columns in range
  order);
* SLC: column ``c`` at two-way range time ``first_pixel_time + c / range_sampling_rate``;
* GRD: column ``c`` at ground range ``c * range_spacing``, slant range by the ``GRSR``
  polynomial of ground range minus ``ground_range_origin`` (``GRSR_Coefficients``, the record
  nearest in time when there are several, SPEC 9.1); the inverse is fitted
  (:mod:`sargeo.io.groundrange`);
* the orbit: ``Orbit_State_Vectors`` as annotated (SPEC 2);
* ``tropo_range_delay`` (one-way, metres) is, in ICEYE's metadata description, the "mean
  signal path length correction (one way) that has been applied": the processor has taken it
  out of the annotated range times already, and the product's own corner coordinates and RPC
  agree only without it (subtracting it again moves every pixel by the delay, 3.4-3.9 px on
  the GRD fixture). It is therefore checked and logged, not applied a second time; the range
  axis is the annotated one, with or without ``propagation``;
* the Doppler centroid (``Doppler_Centroid_Coefficients``: per ``zero_doppler_time`` a
  polynomial of two-way range time minus ``reference_pixel_time``) is the data's: the scene's
  Doppler is zero (SPEC 4); :func:`read_doppler_centroid` returns it;
* ``calibration_factor`` K: beta0 = K |DN|^2 (a Calibration of kind 'constant');
* the image: ``product_file`` beside the XML (GRD GeoTIFF, or the SLC's HDF5, whose I/Q
  datasets ``s_i``/``s_q`` sargeo does not read as a raster: give ``--raster``).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..errors import InputError, scene_checks_of
from ..scene import SPEED_OF_LIGHT, Doppler, ImageGrid, Radar, Scene, Trajectory
from .detect import head as head_bytes
from .xmldoc import XmlDoc, count, positive, seconds

log = logging.getLogger(__name__)

LEVELS = ("SLC", "GRD")
_P = np.polynomial.polynomial
_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"




def is_product(path) -> bool:
    """An ICEYE product XML (``<Metadata>`` with ICEYE's orbit block) or an ICEYE HDF5 (an
    HDF5 file holding ``satellite_name`` and ``product_level``/``s_i``)."""
    p = Path(path)
    head = head_bytes(p, 4096)
    if p.suffix.lower() == ".xml":
        return b"<Metadata" in head and (b"<Orbit_State_Vectors" in head
                                         or b"<spec_version" in head)
    if head.startswith(_HDF5_MAGIC):
        try:
            import h5py
            with h5py.File(p, "r") as h:
                return "satellite_name" in h and ("product_level" in h or "s_i" in h)
        except (ImportError, OSError):
            return False
    return False


class _Xml:
    """Item look-ups in the product XML."""

    def __init__(self, path):
        self.doc = XmlDoc(path, "Metadata", "ICEYE")
        self.path = self.doc.path

    def has(self, name) -> bool:
        return self.doc.root.find(name) is not None

    def text(self, name) -> str:
        return self.doc.text(name)

    def float(self, name) -> float:
        return self.doc.float(name)

    def floats(self, name) -> np.ndarray:
        try:
            return self.doc.floats(name)
        except ValueError:
            raise InputError(self.path, name, "numbers") from None

    def time(self, name):
        return self.doc.time(name)

    def orbit(self):
        vecs = self.doc.root.findall("Orbit_State_Vectors/orbit_vector")
        if len(vecs) < 2:
            raise InputError(self.path, "Orbit_State_Vectors/orbit_vector",
                             "at least 2 orbit vectors", got=len(vecs))
        t = [self.doc.time("time", v) for v in vecs]
        pos = np.array([[self.doc.float(f"pos{a}", v) for a in "XYZ"] for v in vecs])
        vel = np.array([[self.doc.float(f"vel{a}", v) for a in "XYZ"] for v in vecs])
        return t, pos, vel

    def _coefficients(self, node, name):
        coef = {}
        for c in node.findall("coefficient"):
            try:
                coef[int(c.findtext("number"))] = float(c.findtext("value"))
            except (TypeError, ValueError):
                raise InputError(self.path, f"{name}/coefficient", "a number and a value") \
                    from None
        if not coef or min(coef) < 1:
            raise InputError(self.path, f"{name}/coefficient", "coefficients numbered from 1")
        out = np.zeros(max(coef))
        for k, v in coef.items():
            out[k - 1] = v
        return out

    def grsr(self):
        """[(time, ground_range_origin, coefficients)] of the GRSR records."""
        out = []
        for n in self.doc.root.findall("GRSR_Coefficients"):
            out.append((self.doc.time("zero_doppler_time", n),
                        self.doc.float("ground_range_origin", n),
                        self._coefficients(n, "GRSR_Coefficients")))
        return out

    def doppler(self):
        """[(time, reference two-way range time, coefficients)] of the DC estimates."""
        out = []
        for n in self.doc.root.findall("Doppler_Centroid_Coefficients/dc_coefficients_list"):
            out.append((self.doc.time("zero_doppler_time", n),
                        self.doc.float("reference_pixel_time", n),
                        self._coefficients(n, "dc_coefficients_list")))
        return out


class _Hdf5:
    """Item look-ups in an ICEYE HDF5 (datasets at the root)."""

    def __init__(self, path):
        self.path = str(path)
        try:
            import h5py
        except ImportError:
            raise InputError(path, "(file)", "h5py installed to read ICEYE HDF5 (pip install "
                             "h5py)") from None
        try:
            self.h = h5py.File(path, "r")
        except OSError as exc:
            raise InputError(path, "(file)", "a readable ICEYE HDF5", got=str(exc)) from None

    def close(self):
        self.h.close()

    def has(self, name) -> bool:
        return name in self.h

    def _get(self, name):
        if name not in self.h:
            raise InputError(self.path, name, "this dataset")
        return self.h[name][()]

    @staticmethod
    def _str(v) -> str:
        if isinstance(v, np.ndarray):
            v = v.ravel()[0] if v.size else b""
        if isinstance(v, bytes):
            v = v.decode("utf-8", "replace")
        return str(v).strip()

    def text(self, name) -> str:
        return self._str(self._get(name))

    def float(self, name) -> float:
        v = self._get(name)
        try:
            return float(np.asarray(v, dtype=float).ravel()[0])
        except (TypeError, ValueError, IndexError):
            raise InputError(self.path, name, "a number", got=self._str(v)) from None

    def floats(self, name) -> np.ndarray:
        try:
            return np.asarray(self._get(name), dtype=float)
        except (TypeError, ValueError):
            raise InputError(self.path, name, "numbers") from None

    def _time(self, v, name):
        t = self._str(v)
        try:
            return np.datetime64(t.rstrip("Z"), "ns")
        except ValueError:
            raise InputError(self.path, name, "an ISO 8601 UTC time", got=t) from None

    def time(self, name):
        return self._time(self._get(name), name)

    def _times(self, name):
        return [self._time(v, name) for v in np.asarray(self._get(name)).ravel()]

    def orbit(self):
        t = self._times("state_vector_time_utc")
        pos = np.stack([self.floats(f"pos{a}").ravel() for a in "XYZ"], axis=1)
        vel = np.stack([self.floats(f"vel{a}").ravel() for a in "XYZ"], axis=1)
        if len(t) < 2 or pos.shape[0] != len(t) or vel.shape[0] != len(t):
            raise InputError(self.path, "state_vector_time_utc",
                             "at least 2 state vectors, as many as posX..velZ", got=len(t))
        return t, pos, vel

    def grsr(self):
        return []           # the HDF5 holds SLC products only

    def doppler(self):
        if not self.has("dc_estimate_coeffs"):
            return []
        c = np.atleast_2d(self.floats("dc_estimate_coeffs"))
        t = self._times("dc_estimate_time_utc")
        # the reference range time of the HDF5's estimates: the swath centre
        ref = (self.float("first_pixel_time") + 0.5 * self.float("number_of_range_samples")
               / _positive(self, "range_sampling_rate", "sampling rate", "Hz"))
        return [(tk, ref, ck) for tk, ck in zip(t, c)]


def _positive(src, name, quantity: str, unit: str) -> float:
    """The item ``name`` of an XML or HDF5 source, a finite number > 0."""
    return positive(src.path, name, src.float(name), quantity, unit)


def _open(path):
    p = Path(path)
    return _Hdf5(p) if head_bytes(p, 8).startswith(_HDF5_MAGIC) else _Xml(p)


def _close(src):
    if isinstance(src, _Hdf5):
        src.close()


def read_doppler_centroid(path):
    """The data's Doppler centroid estimates: a list of (time_s after the scene epoch,
    :class:`Doppler` in slant range)."""
    src = _open(path)
    try:
        epoch = src.time("zerodoppler_start_utc")
        out = []
        for t, tau0, c in src.doppler():
            out.append((seconds(t, epoch), Doppler(0.5 * SPEED_OF_LIGHT * tau0,
                                                   c * (2.0 / SPEED_OF_LIGHT)
                                                   ** np.arange(c.size))))
        return out
    finally:
        _close(src)


def _grd_records(src, epoch, columns: int, spacing: float, delay_m: float):
    from .groundrange import record_from_grsr
    recs = []
    for k, (t, g0, a) in enumerate(src.grsr()):
        name = "GRSR_Coefficients" + (f"[{k}]" if k else "")
        a = np.asarray(a, float) - np.eye(1, np.size(a))[0] * delay_m
        recs.append(record_from_grsr(src.path, name, seconds(t, epoch), g0, a,
                                     (columns - 1) * spacing))
    if not recs:
        raise InputError(src.path, "GRSR_Coefficients",
                         "a ground-to-slant range polynomial in a GRD product")
    recs.sort(key=lambda rec: rec.time_s)
    return tuple(recs)


def read_scene(path, propagation: bool = True) -> Scene:
    """The scene of an ICEYE product XML or HDF5 (module docstring). ``propagation`` has no
    effect: the annotated ``tropo_range_delay`` is already applied in the product's range
    times."""
    src = _open(path)
    try:
        return _scene(src, Path(path), propagation)
    finally:
        _close(src)


def _scene(src, path: Path, propagation: bool) -> Scene:
    level = src.text("product_level").upper()
    if level not in LEVELS:
        raise InputError(src.path, "product_level", "one of " + ", ".join(LEVELS), got=level)
    look = src.text("look_side").lower()
    if look not in ("left", "right"):
        raise InputError(src.path, "look_side", "left or right", got=look)
    orientation = src.text("data_orientation").lower() if src.has("data_orientation") \
        else "native"
    if orientation != "native":
        raise InputError(src.path, "data_orientation",
                         "native (lines in time order, columns in range order; other "
                         "orientations are not supported)", got=orientation)
    epoch = src.time("zerodoppler_start_utc")
    lines = count(src.path, "number_of_azimuth_samples", src.float("number_of_azimuth_samples"))
    columns = count(src.path, "number_of_range_samples", src.float("number_of_range_samples"))
    interval = _positive(src, "azimuth_time_interval", "time", "s")
    tau0 = _positive(src, "first_pixel_time", "two-way range time", "s")
    fs = _positive(src, "range_sampling_rate", "sampling rate", "Hz")
    f0 = _positive(src, "carrier_frequency", "frequency", "Hz")
    delay = 0.0
    if src.has("tropo_range_delay"):
        d = src.float("tropo_range_delay")
        if not np.isfinite(d) or abs(d) > 100.0:
            raise InputError(src.path, "tropo_range_delay", "a one-way delay in metres",
                             got=d)
        log.info("%s: tropo_range_delay %.3f m is already applied in the product's range "
                 "times (ICEYE metadata); not applied again", src.path, d)
    near = 0.5 * SPEED_OF_LIGHT * tau0 - delay
    ground_range = None
    ground_pixel = None
    if level == "GRD":
        ground_pixel = _positive(src, "range_spacing", "spacing", "m")
        ground_range = _grd_records(src, epoch, columns, ground_pixel, delay)
    t, pos, vel = src.orbit()
    ts = np.array([seconds(x, epoch) for x in t])
    order = np.argsort(ts)
    ts, pos, vel = ts[order], pos[order], vel[order]
    keep = np.concatenate([[True], np.diff(ts) > 0])
    with scene_checks_of(src.path):
        image = ImageGrid(lines=lines, columns=columns, first_line_time_s=0.0,
                          line_interval_s=interval, near_range_m=near,
                          range_pixel_m=0.5 * SPEED_OF_LIGHT / fs,
                          azimuth_pixel_m=_positive(src, "azimuth_spacing", "spacing", "m"),
                          ground_range=ground_range, ground_pixel_m=ground_pixel,
                          range_delay_m=delay)
    cal = None
    if src.has("calibration_factor"):
        from ..calibration import Calibration
        cal = Calibration("constant", beta0_scale=src.float("calibration_factor"),
                          source=src.path)
    raster = None
    if src.has("product_file"):
        name = src.text("product_file")
        if (path.parent / name).is_file() and not name.lower().endswith((".h5", ".hdf5")):
            raster = name
    sensor = src.text("satellite_name") + "-" + (src.text("acquisition_mode")
                                                 if src.has("acquisition_mode") else level)
    scene_id = src.text("product_name") if src.has("product_name") else path.stem
    with scene_checks_of(src.path):
        return Scene(id=scene_id, sensor=sensor, epoch=str(epoch) + "Z",
                     radar=Radar(SPEED_OF_LIGHT / f0, look), image=image,
                     doppler=Doppler.zero(), trajectory=Trajectory(ts[keep], pos[keep],
                                                                  vel[keep]),
                     raster=raster, source=str(path), calibration=cal)
