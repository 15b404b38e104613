"""Capella Space SAR product (the ``*_extended.json`` beside the GeoTIFF, or the GeoTIFF whose
``TIFFTAG_IMAGEDESCRIPTION`` holds the same JSON) -> :class:`sargeo.scene.Scene`.

The conventions read here (Capella SAR Imagery Products Format; the field descriptions of
capellaspace/capella-reader): times are UTC; the scene epoch is ``collect.start_timestamp``;
``collect.image.rows`` are the image lines (azimuth), ``columns`` the samples (range).

* ``image_geometry.type`` ``slant_plane`` (stripmap, sliding spotlight): line ``l`` at
  ``first_line_time + l * delta_line_time``, column ``c`` at slant range
  ``range_to_first_sample + c * delta_range_sample``, the lines at the Doppler of
  ``doppler_centroid_polynomial`` ("used to compute the image geometry"): a 2-D polynomial
  ``sum c[i][j] t^i R^j``, t seconds since ``first_line_time``, R the slant range in metres.
  sargeo's Doppler is a polynomial in range only; a polynomial whose time terms change the
  Doppler by less than 0.001 Hz over the image (the fixture's is zero: a zero-Doppler grid)
  becomes one exactly, re-centred on the mid range. One with real time terms is not
  supported (an InputError says so). The orbit: ``collect.state.state_vectors``. They end
  before the image's last lines (0.04 s in the stripmap fixture), and their velocities
  disagree with the positions' derivative by 1.5 mm/s (7 mm/s in the spotlight fixture): the
  velocities are the ones that put the scene-centre target on the centre pixel (0.000 lines;
  the positions' derivative 0.135 lines off). The trajectory is
  :func:`sargeo.io.orbitfit.smooth_trajectory` with the velocities held to 1e-6 m/s and the
  positions to 0.1 mm (fixed, not estimated from their scatter; degree 5) (SPEC 9.8),
  reaching up to 2 s beyond the vectors (its modelled acceleration moves the fixtures'
  orbits by 0.3 um and 0.8 um/s at most);
* ``pfa`` (spotlight): the polar-format grid is SICD's RGAZIM/PFA grid
  (:class:`sargeo.sicd_grid.SicdGeometry`): ``scene_reference_point_row_col`` (grid row =
  range, grid column = azimuth), ``row_direction``/``col_direction`` and their sample
  spacings, the ``antenna_reference_point_polynomial`` (seconds since the collect start),
  ``polar_angle_polynomial``, ``spatial_frequency_scale_factor_polynomial`` and a constant
  centre-of-aperture time ``center_of_aperture.time``. The GeoTIFF holds the grid
  transposed (its lines are the grid's columns): ``transposed`` is set;
* ``geotransform`` / ``surface`` (GEO, GEC): already map-projected, with no radar grid to
  project into: refused (InputError), for ortho and everything else;
* radiometry: ``radiometry`` ``beta_nought`` with ``scale_factor`` s: beta0 = s^2 |DN|^2
  (a Calibration of kind 'constant'); other radiometries are not calibrated (logged).
"""

from __future__ import annotations

import json
import logging
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..errors import InputError, scene_checks_of
from ..scene import SPEED_OF_LIGHT, Doppler, ImageGrid, Radar, Scene, Trajectory
from .detect import head as head_bytes
from .xmldoc import count, positive, seconds

log = logging.getLogger(__name__)

GEOMETRIES = ("slant_plane", "pfa")
GEOCODED = ("geotransform", "surface")
_P = np.polynomial.polynomial




def is_product(path) -> bool:
    """A Capella extended JSON (a JSON object with ``collect`` naming Capella), or a TIFF
    whose image description is one."""
    p = Path(path)
    head = head_bytes(p, 4096)
    if head.lstrip()[:1] == b"{":
        return b'"collect"' in head and (b"apella" in head or b"capella-" in head)
    if head[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
        return _tiff_json(p) is not None
    return False


def _tiff_json(path):
    try:
        import rasterio
        with rasterio.open(path) as ds:
            text = ds.tags().get("TIFFTAG_IMAGEDESCRIPTION", "")
    except Exception:      # noqa: BLE001 - any unreadable TIFF is simply not a Capella one
        return None
    if '"collect"' not in text:
        return None
    try:
        return json.loads(text)
    except ValueError:
        return None


class _Json:
    """Typed look-ups in the JSON whose failures name the file and the key path."""

    def __init__(self, path):
        self.path = str(path)
        p = Path(path)
        if head_bytes(p, 4096).lstrip()[:1] == b"{":
            try:
                self.data = json.loads(p.read_text())
            except (OSError, ValueError) as exc:
                raise InputError(path, "(file)", "a readable Capella extended JSON",
                                 got=str(exc)) from None
        else:
            self.data = _tiff_json(p)
            if self.data is None:
                raise InputError(path, "TIFFTAG_IMAGEDESCRIPTION", "Capella's metadata JSON")
        if not isinstance(self.data, dict) or not isinstance(self.data.get("collect"), dict):
            raise InputError(path, "collect", "Capella's collect object")

    def get(self, key, base=None):
        node = self.data if base is None else base
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node or node[part] is None:
                raise InputError(self.path, key, "this key")
            node = node[part]
        return node

    def has(self, key) -> bool:
        try:
            self.get(key)
            return True
        except InputError:
            return False

    def float(self, key, base=None) -> float:
        v = self.get(key, base)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise InputError(self.path, key, "a finite number", got=v)
        return float(v)

    def positive(self, key, quantity: str, unit: str, base=None) -> float:
        """:meth:`float` that must be > 0 (:func:`sargeo.io.xmldoc.positive`)."""
        return positive(self.path, key, self.float(key, base), quantity, unit)

    def count(self, key, minimum: int = 1) -> int:
        """A whole number >= ``minimum`` (:func:`sargeo.io.xmldoc.count`)."""
        return count(self.path, key, self.float(key), minimum)

    def vector(self, key, n=None, base=None) -> np.ndarray:
        v = self.get(key, base)
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise InputError(self.path, key, "an array of numbers") from None
        if not np.all(np.isfinite(a)) or (n is not None and a.shape != (n,)):
            raise InputError(self.path, key, f"{n} finite numbers" if n else "finite numbers",
                             got=f"shape {a.shape}")
        return a

    def poly(self, key, ndim) -> np.ndarray:
        kind = self.get(key + ".type") if self.has(key + ".type") else "standard"
        if kind != "standard":
            raise InputError(self.path, key + ".type", "standard (power series)", got=kind)
        c = self.vector(key + ".coefficients")
        if c.ndim != ndim or c.size == 0:
            raise InputError(self.path, key + ".coefficients", f"a {ndim}-D array",
                             got=f"shape {c.shape}")
        return c

    def time(self, key, base=None) -> np.datetime64:
        t = self.get(key, base)
        try:
            return np.datetime64(str(t).rstrip("Z"), "ns")
        except ValueError:
            raise InputError(self.path, key, "an ISO 8601 UTC time", got=t) from None

    def choice(self, key, allowed) -> str:
        v = self.get(key)
        if v not in allowed:
            raise InputError(self.path, key, "one of " + ", ".join(allowed), got=v)
        return v


def _trajectory(js: _Json, epoch, cover_s) -> Trajectory:
    """The state vectors through :func:`sargeo.io.orbitfit.smooth_trajectory`: the
    velocities held to 1e-6 m/s, the positions to 0.1 mm (module docstring)."""
    from .orbitfit import smooth_trajectory
    svs = js.get("collect.state.state_vectors")
    if not isinstance(svs, list) or len(svs) < 3:
        raise InputError(js.path, "collect.state.state_vectors", "at least 3 state vectors")
    t = np.array([seconds(js.time("time", s), epoch) for s in svs])
    pos = np.array([js.vector("position", 3, s) for s in svs])
    vel = np.array([js.vector("velocity", 3, s) for s in svs])
    order = np.argsort(t)
    t, pos, vel = t[order], pos[order], vel[order]
    keep = np.concatenate([[True], np.diff(t) > 0])
    traj, _ = smooth_trajectory(js.path + ": collect.state", t[keep], pos[keep], vel[keep],
                                cover_s, degree=5, window=11, position_sigma_m=1e-4,
                                velocity_sigma_mps=1e-6)
    return traj


def _range_doppler(js: _Json, lines: int, interval: float, r0: float, r1: float) -> Doppler:
    """The image geometry's Doppler as a polynomial in range (module docstring)."""
    key = "collect.image.image_geometry.doppler_centroid_polynomial"
    c = js.poly(key, 2)
    tt = np.linspace(0.0, (lines - 1) * interval, 9)
    rr = np.linspace(r0, r1, 9)
    r_mid = 0.5 * (r0 + r1)
    grid = _P.polygrid2d(tt, rr, c)
    spread = float(np.max(np.ptp(grid, axis=0)))
    if spread > 1e-3:
        raise InputError(js.path, key, "a Doppler constant in time over the image (sargeo's "
                         "Doppler is a polynomial in range only)",
                         got=f"a change of {spread:.3g} Hz over the lines")
    # the range polynomial at t = 0, re-centred on the mid range
    centred = np.polynomial.Polynomial(c[0])(np.polynomial.Polynomial([r_mid, 1.0])).coef
    if np.all(centred == 0):
        return Doppler.zero()
    return Doppler(r_mid, centred)


def _calibration(js: _Json):
    from ..calibration import Calibration
    radiometry = js.get("collect.image.radiometry") if js.has("collect.image.radiometry") \
        else None
    if radiometry != "beta_nought":
        log.warning("%s: radiometry %s: no calibration to beta0 (only beta_nought products "
                    "are calibrated)", js.path, radiometry)
        return None
    s = js.float("collect.image.scale_factor")
    if s <= 0:
        raise InputError(js.path, "collect.image.scale_factor", "a positive number", got=s)
    return Calibration("constant", beta0_scale=s * s, source=js.path)


def _raster(path: Path):
    """The GeoTIFF of an extended JSON (``<name>.tif`` for ``<name>_extended.json``)."""
    if not path.name.endswith(".json"):
        return path.name          # the TIFF itself
    stem = path.name[:-len("_extended.json")] if path.name.endswith("_extended.json") \
        else path.stem
    for suffix in (".tif", ".tiff"):
        if (path.parent / (stem + suffix)).is_file():
            return stem + suffix
    return None


def read_scene(path) -> Scene:
    """The scene of a Capella extended JSON or GeoTIFF (module docstring)."""
    p = Path(path)
    js = _Json(p)
    geo_key = "collect.image.image_geometry.type"
    gtype = js.get(geo_key)
    if gtype in GEOCODED:
        raise InputError(js.path, geo_key, "slant_plane or pfa (a radar image geometry); this "
                         f"is a geocoded product ({js.data.get('product_type', 'GEO/GEC')}, "
                         "already map-projected: orthorectify its SLC instead)", got=gtype)
    if gtype not in GEOMETRIES:
        raise InputError(js.path, geo_key, "one of " + ", ".join(GEOMETRIES), got=gtype)
    epoch = js.time("collect.start_timestamp")
    f0 = js.positive("collect.radar.center_frequency", "frequency", "Hz")
    look = js.choice("collect.radar.pointing", ("left", "right"))
    lines = js.count("collect.image.rows", 2)
    columns = js.count("collect.image.columns")
    cal = _calibration(js)
    raster = _raster(p)
    platform = js.get("collect.platform") if js.has("collect.platform") else "capella"
    mode = js.get("collect.mode") if js.has("collect.mode") else "sar"
    scene_id = p.name[:-len("_extended.json")] if p.name.endswith("_extended.json") else p.stem
    sensor = f"{platform}-{mode}"
    if gtype == "pfa":
        return _pfa_scene(js, p, epoch, f0, look, lines, columns, cal, raster, scene_id,
                          sensor)
    g = "collect.image.image_geometry."
    t0 = seconds(js.time(g + "first_line_time"), epoch)
    interval = js.float(g + "delta_line_time")
    r0 = js.positive(g + "range_to_first_sample", "range", "m")
    dr = js.positive(g + "delta_range_sample", "spacing", "m")
    if interval == 0:
        raise InputError(js.path, g + "delta_line_time", "a non-zero line time (s)",
                         got=interval)
    doppler = _range_doppler(js, lines, interval, r0, r0 + (columns - 1) * dr)
    with scene_checks_of(js.path):
        image = ImageGrid(lines=lines, columns=columns, first_line_time_s=t0,
                          line_interval_s=interval, near_range_m=r0, range_pixel_m=dr,
                          azimuth_pixel_m=js.positive("collect.image.pixel_spacing_row",
                                                      "spacing", "m"))
        return Scene(id=scene_id, sensor=sensor, epoch=str(epoch) + "Z",
                     radar=Radar(SPEED_OF_LIGHT / f0, look), image=image, doppler=doppler,
                     trajectory=_trajectory(js, epoch, (image.time_span_s[0] - 0.5,
                                                        image.time_span_s[1] + 0.5)),
                     raster=raster, source=str(p),
                     calibration=cal)


def _pfa_scene(js, p, epoch, f0, look, lines, columns, cal, raster, scene_id, sensor):
    from ..sicd_grid import SicdGeometry
    from .sicd import to_scene
    g = "collect.image.image_geometry."
    scp_rc = js.vector(g + "scene_reference_point_row_col", 2)
    polys = [js.poly(g + f"antenna_reference_point_polynomial.{a}", 1) for a in "xyz"]
    arp = np.zeros((3, max(c.size for c in polys)))
    for k, c in enumerate(polys):
        arp[k, :c.size] = c
    u_row = js.vector(g + "row_direction", 3)
    u_col = js.vector(g + "col_direction", 3)
    for key, u in (("row_direction", u_row), ("col_direction", u_col)):
        if abs(np.linalg.norm(u) - 1.0) > 1e-6:
            raise InputError(js.path, g + key, "a unit vector", got=float(np.linalg.norm(u)))
    geo = SicdGeometry(
        source=str(p), rows=columns, cols=lines, first_row=0, first_col=0,
        scp_pixel=scp_rc, scp=js.vector(g + "scene_reference_point_ecef", 3),
        u_row=u_row, u_col=u_col,
        row_ss=js.positive(g + "row_sample_spacing", "spacing", "m"),
        col_ss=js.positive(g + "col_sample_spacing", "spacing", "m"),
        grid_type="RGAZIM", ifa="PFA",
        time_coa=np.array([[js.float(g + "center_of_aperture.time")]]), arp=arp,
        look=1.0 if look == "left" else -1.0, collect_start=str(epoch) + "Z",
        wavelength_m=SPEED_OF_LIGHT / f0, raster=raster, radiometric=None,
        image_plane="SLANT",
        polar_ang=js.poly(g + "polar_angle_polynomial", 1),
        ksf=js.poly(g + "spatial_frequency_scale_factor_polynomial", 1), transposed=True)
    with scene_checks_of(js.path):
        scene = to_scene(geo)
    return replace(scene, id=scene_id, sensor=sensor, calibration=cal)
