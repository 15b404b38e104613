"""TerraSAR-X / TanDEM-X / PAZ L1B product XML (``level1Product``) -> :class:`sargeo.scene.Scene`.

DLR's conventions (TX-GS-DD-3302, the L1B product specification), as read here:

* zero-Doppler geometry; times are UTC; the scene epoch is ``sceneInfo/start/timeUTC``;
* the orbit: ``ANNOTATION/GEOREF.xml`` states how the processor interpolated it ("Chebyshev
  shifted to SAR antenna phase center", ``orbitPolDegree``). The reader fits a polynomial of
  that degree to the annotated positions and replaces the state vectors by the fit's positions
  and derivatives (SPEC 9.8): the annotated velocities are rounded to 1 mm/s;
* SSC: line ``l`` at ``start + l * rowSpacing`` (seconds), column ``c`` at two-way range time
  ``firstPixel + c * columnSpacing``;
* MGD: ground-range columns at ``columnSpacing`` metres; ``slantToGroundRangeProjection`` gives
  ground range as a polynomial of ``tau - referencePoint``, inverted per pixel;
* EEC / GEC (map-projected): the image is already geocoded, so the scene is the SAR geometry the
  product was made from, on the PRF x RSF grid of the focused data (``commonPRF``,
  ``commonRSF``): for projection in time (``project --to image`` writes azimuth time and
  slant range), not for ortho;
* the signal-propagation corrections of GEOREF's ``signalPropagationEffects``: the grid's range
  times include the ``rangeDelay`` terms and its azimuth times the ``azimuthShift``. They are
  applied by default (:class:`sargeo.scene.ImageGrid` ``range_delay_m``, ``azimuth_shift_s``)
  and can be switched off (``propagation=False``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..accuracy import orbit_accuracy
from ..errors import InputError, scene_checks_of
from ..scene import (SPEED_OF_LIGHT, Doppler, GroundRangeRecord, ImageGrid, Radar, Scene,
                     Trajectory)
from .xmldoc import XmlDoc, has_root, seconds

log = logging.getLogger(__name__)

_VARIANTS = ("SSC", "MGD", "GEC", "EEC")


def is_product(path) -> bool:
    return has_root(path, b"level1Product")


@dataclass(frozen=True, eq=False)
class GeorefGrid:
    """GEOREF's geolocation grid: times in seconds after the scene epoch, two-way range time in
    seconds, geodetic WGS84 coordinates."""

    azimuth_time_s: np.ndarray
    range_time_s: np.ndarray
    latitude_deg: np.ndarray
    longitude_deg: np.ndarray
    height_m: np.ndarray


@dataclass(frozen=True)
class Propagation:
    """GEOREF's signal-propagation corrections: two-way range delay (s) per source, azimuth
    shift (s), and the orbit interpolation degree the processor states."""

    range_delays_s: dict
    azimuth_shift_s: float
    orbit_degree: int

    @property
    def range_delay_m(self) -> float:
        return 0.5 * SPEED_OF_LIGHT * sum(self.range_delays_s.values())


def _exponent_poly(doc: XmlDoc, node, name: str):
    """(referencePoint, coefficients) of a DLR polynomial: ``coefficient exponent=k``
    elements in powers of ``tau - referencePoint``."""
    ref = doc.float("referencePoint", node)
    coef = {}
    for c in node.findall("coefficient"):
        try:
            coef[int(c.get("exponent"))] = float(c.text)
        except (TypeError, ValueError):
            raise InputError(doc.path, f"{name}/coefficient", "a number with an integer exponent",
                             got=c.text) from None
    if not coef:
        raise InputError(doc.path, f"{name}/coefficient", "at least one coefficient")
    c = np.zeros(max(coef) + 1)
    for k, v in coef.items():
        c[k] = v
    return ref, c


def _polynomial_mean(doc: XmlDoc, node, lo: float, hi: float, name: str) -> float:
    """The mean over [lo, hi] of a GEOREF polynomial; a variation above 1 mm of range is
    logged."""
    ref, c = _exponent_poly(doc, node, name)
    tau = np.linspace(lo, hi, 101) - ref
    vals = np.polynomial.polynomial.polyval(tau, c)
    if 0.5 * SPEED_OF_LIGHT * np.ptp(vals) > 1e-3:
        log.warning("%s: %s varies by %.4f m over the swath; its mean is applied", doc.path,
                    name, 0.5 * SPEED_OF_LIGHT * np.ptp(vals))
    return float(np.mean(vals))


def _georef_path(doc: XmlDoc) -> Path:
    for a in doc.root.findall("productComponents/annotation"):
        if (a.findtext("type") or "").strip() == "GEOREF":
            loc = a.find("file/location")
            if loc is None:
                break
            return Path(doc.path).parent / (loc.findtext("path") or ".").strip() / \
                (loc.findtext("filename") or "").strip()
    return Path(doc.path).parent / "ANNOTATION" / "GEOREF.xml"


def _georef(doc: XmlDoc) -> XmlDoc:
    path = _georef_path(doc)
    if not path.is_file():
        raise InputError(doc.path, "productComponents/annotation[GEOREF]",
                         f"the GEOREF annotation at {path} (signal-propagation corrections and "
                         "orbit interpolation; or read without the corrections)")
    return XmlDoc(path, "geoReference", "TerraSAR-X GEOREF")


def read_propagation(path) -> Propagation:
    """The signal-propagation corrections and orbit degree of a product's GEOREF."""
    doc = XmlDoc(path, "level1Product", "TerraSAR-X")
    return _propagation(_georef(doc))


def _propagation(g: XmlDoc) -> Propagation:
    delays = {}
    shift = 0.0
    spe = g.root.find("signalPropagationEffects")
    if spe is None:
        raise InputError(g.path, "signalPropagationEffects", "this element")
    for node in spe:
        lo = g.float("validityRangeMin", node)
        hi = g.float("validityRangeMax", node)
        label = f"{node.tag}[{node.get('source', '')}/{node.get('modelName', '')}]"
        if node.tag == "rangeDelay":
            delays[label] = _polynomial_mean(g, node, lo, hi, label)
        elif node.tag == "azimuthShift":
            shift += _polynomial_mean(g, node, lo, hi, label)
    degree = int(round(g.float("platformParameterProcessing/orbitPolDegree")))
    return Propagation(delays, shift, degree)


def read_georef_grid(path, epoch=None) -> GeorefGrid:
    """GEOREF's geolocation grid of a product XML; times after ``epoch`` (default: the scene
    epoch, ``sceneInfo/start/timeUTC``)."""
    doc = XmlDoc(path, "level1Product", "TerraSAR-X")
    g = _georef(doc)
    if epoch is None:
        epoch = doc.time("productInfo/sceneInfo/start/timeUTC")
    t_ref = g.time("geolocationGrid/gridReferenceTime/tReferenceTimeUTC")
    tau_ref = g.float("geolocationGrid/gridReferenceTime/tauReferenceTime")
    cols = {k: [] for k in ("t", "tau", "lat", "lon", "height")}
    for p in g.root.findall("geolocationGrid/gridPoint"):
        for k in cols:
            cols[k].append(g.float(k, p))
    if not cols["t"]:
        raise InputError(g.path, "geolocationGrid/gridPoint", "at least one grid point")
    a = {k: np.array(v) for k, v in cols.items()}
    return GeorefGrid(a["t"] + seconds(t_ref, epoch), a["tau"] + tau_ref, a["lat"], a["lon"],
                      a["height"])


def _orbit(doc: XmlDoc, epoch, degree: int | None) -> Trajectory:
    vecs = doc.root.findall("platform/orbit/stateVec")
    if len(vecs) < 2:
        raise InputError(doc.path, "platform/orbit/stateVec", "at least 2 state vectors",
                         got=len(vecs))
    t = np.array([seconds(doc.time("timeUTC", v), epoch) for v in vecs])
    pos = np.array([[doc.float(f"pos{a}", v) for a in "XYZ"] for v in vecs])
    vel = np.array([[doc.float(f"vel{a}", v) for a in "XYZ"] for v in vecs])
    if degree is None or len(vecs) <= degree:
        return Trajectory(t, pos, vel)
    # the processor's interpolation: a polynomial of the stated degree through the positions;
    # velocities are its derivative (the annotated ones are rounded to 1 mm/s)
    fits = [np.polynomial.Chebyshev.fit(t, pos[:, k], degree) for k in range(3)]
    fit_pos = np.stack([f(t) for f in fits], axis=1)
    misfit = float(np.max(np.abs(fit_pos - pos)))
    if misfit > 0.05:
        log.warning("%s: a degree-%d orbit fit misses the state vectors by %.3f m; the "
                    "annotated state vectors are used as they are", doc.path, degree, misfit)
        return Trajectory(t, pos, vel)
    fit_vel = np.stack([f.deriv()(t) for f in fits], axis=1)
    log.debug("%s: degree-%d orbit fit, largest position misfit %.4f m, velocity change "
              "%.4f m/s", doc.path, degree, misfit, float(np.max(np.abs(fit_vel - vel))))
    return Trajectory(t, fit_pos, fit_vel)


def _mgd_record(doc: XmlDoc, tau0: float, tau1: float) -> GroundRangeRecord:
    base = "productSpecific/projectedImageInfo/slantToGroundRangeProjection"
    node = doc.root.find(base)
    if node is None:
        raise InputError(doc.path, base, "this element (MGD ground-range conversion)")
    ref, c = _exponent_poly(doc, node, base)
    # ground range = sum c_k (tau - ref)^k with tau = 2 r / c: coefficients in (r - r_ref)
    srgr = c * (2.0 / SPEED_OF_LIGHT) ** np.arange(c.size)
    sr0 = 0.5 * SPEED_OF_LIGHT * ref
    # a start polynomial for ground -> slant (refined by Newton steps in the scene model)
    r = 0.5 * SPEED_OF_LIGHT * np.linspace(tau0, tau1, 64)
    g = np.polynomial.polynomial.polyval(r - sr0, srgr)
    if np.any(np.diff(g) <= 0):
        raise InputError(doc.path, base, "a ground range increasing with slant range")
    grsr = np.polynomial.polynomial.polyfit(g, r, min(5, c.size + 2))
    return GroundRangeRecord(0.0, 0.0, srgr, sr0, grsr)


def read_scene(path, propagation: bool = True) -> Scene:
    """The scene of a TerraSAR-X / TanDEM-X / PAZ L1B product XML (module docstring), with the
    GEOREF's signal-propagation corrections unless ``propagation`` is False."""
    with scene_checks_of(path):       # the Scene's own checks name the product XML
        return _scene(path, propagation)


def _scene(path, propagation: bool) -> Scene:
    doc = XmlDoc(path, "level1Product", "TerraSAR-X")
    pi = "productInfo/"
    mission = doc.text(pi + "missionInfo/mission")
    variant = doc.text(pi + "productVariantInfo/productVariant")
    if variant not in _VARIANTS:
        raise InputError(doc.path, pi + "productVariantInfo/productVariant",
                         "one of " + ", ".join(_VARIANTS), got=variant)
    geometry = doc.text("processing/geometry/geometryCoordinateType")
    if geometry != "ZERODOPPLER":
        raise InputError(doc.path, "processing/geometry/geometryCoordinateType", "ZERODOPPLER",
                         got=geometry)
    look = doc.text(pi + "acquisitionInfo/lookDirection").lower()
    if look not in ("left", "right"):
        raise InputError(doc.path, pi + "acquisitionInfo/lookDirection", "LEFT or RIGHT",
                         got=look)
    epoch = doc.time(pi + "sceneInfo/start/timeUTC")
    t_stop = seconds(doc.time(pi + "sceneInfo/stop/timeUTC"), epoch)
    if not t_stop > 0:
        raise InputError(doc.path, pi + "sceneInfo/stop/timeUTC",
                         "a time after sceneInfo/start/timeUTC", got=f"{t_stop:g} s after it")
    tau0 = doc.positive(pi + "sceneInfo/rangeTime/firstPixel", "two-way range time", "s")
    tau1 = doc.positive(pi + "sceneInfo/rangeTime/lastPixel", "two-way range time", "s")
    if not tau1 > tau0:
        raise InputError(doc.path, pi + "sceneInfo/rangeTime/lastPixel",
                         "a range time after sceneInfo/rangeTime/firstPixel", got=tau1)
    f0 = doc.positive("instrument/radarParameters/centerFrequency", "frequency", "Hz")
    cii = "productSpecific/complexImageInfo/"
    prf = doc.positive(cii + "commonPRF", "pulse repetition frequency", "Hz")
    rsf = doc.positive(cii + "commonRSF", "sampling rate", "Hz")
    az_px = doc.positive(cii + "projectedSpacingAzimuth", "spacing", "m")
    raster_info = pi + "imageDataInfo/imageRaster/"

    georef = _propagation(_georef(doc)) if propagation else None
    degree = georef.orbit_degree if georef is not None else _stated_degree(doc)
    delay_m = georef.range_delay_m if georef is not None else 0.0
    shift_s = georef.azimuth_shift_s if georef is not None else 0.0
    # line and column hold the image's own axes; the geometry is that of the signal without
    # the propagation effects: zero-Doppler time = axis time - shift, range = axis - delay
    common = dict(first_line_time_s=-shift_s, azimuth_pixel_m=az_px,
                  range_delay_m=delay_m, azimuth_shift_s=shift_s)
    raster = None
    if variant in ("SSC", "MGD"):
        start = doc.text(cii + "imageDataStartWith") if variant == "SSC" else \
            doc.root.findtext(cii + "imageDataStartWith", "EARLYAZNEARRG").strip()
        if start != "EARLYAZNEARRG":
            raise InputError(doc.path, cii + "imageDataStartWith",
                             "EARLYAZNEARRG (other orientations are not supported)", got=start)
        rows = doc.count(raster_info + "numberOfRows")
        cols = doc.count(raster_info + "numberOfColumns")
        raster = _image_file(doc)
    if variant == "SSC":
        image = ImageGrid(lines=rows, columns=cols,
                          line_interval_s=doc.positive(raster_info + "rowSpacing", "time",
                                                       "s"),
                          near_range_m=0.5 * SPEED_OF_LIGHT * tau0 - delay_m,
                          range_pixel_m=0.5 * SPEED_OF_LIGHT * doc.positive(
                              raster_info + "columnSpacing", "two-way range time", "s"),
                          **common)
    elif variant == "MGD":
        rec = _mgd_record(doc, tau0, tau1)
        rec = GroundRangeRecord(rec.time_s, rec.gr0_m, rec.srgr, rec.sr0_m - delay_m,
                                rec.grsr - np.eye(1, rec.grsr.size)[0] * delay_m)
        image = ImageGrid(lines=rows, columns=cols,
                          line_interval_s=t_stop / max(rows - 1, 1),
                          near_range_m=0.5 * SPEED_OF_LIGHT * tau0 - delay_m,
                          range_pixel_m=0.5 * SPEED_OF_LIGHT / rsf,
                          ground_range=(rec,),
                          ground_pixel_m=doc.positive(raster_info + "columnSpacing",
                                                      "spacing", "m"), **common)
    else:
        image = ImageGrid(lines=int(round(t_stop * prf)) + 1,
                          columns=int(round((tau1 - tau0) * rsf)) + 1,
                          line_interval_s=1.0 / prf,
                          near_range_m=0.5 * SPEED_OF_LIGHT * tau0 - delay_m,
                          range_pixel_m=0.5 * SPEED_OF_LIGHT / rsf, **common)
    trajectory = _orbit(doc, epoch, degree)
    scene_id = Path(path).stem
    if variant in ("GEC", "EEC"):
        log.info("%s: %s is map-projected; its scene is the SAR geometry it was made from (for "
                 "projection in time, not ortho)", doc.path, variant)
    return Scene(id=scene_id, sensor=f"{mission}-{doc.text(pi + 'acquisitionInfo/imagingMode')}",
                 epoch=str(epoch) + "Z", radar=Radar(SPEED_OF_LIGHT / f0, look), image=image,
                 doppler=Doppler.zero(), trajectory=trajectory, raster=raster, source=str(path),
                 pos_accuracy=_orbit_accuracy(doc))


def _orbit_accuracy(doc: XmlDoc):
    """The orbit's documented accuracy by its type (``orbitHeader/accuracy``: SCIE, RAPD,
    PRED), the velocity as the product states it (``velocityAccuracyMargin``)."""
    head = "platform/orbit/orbitHeader/"

    def num(name):
        try:
            return float(doc.root.findtext(head + name))
        except (TypeError, ValueError):
            return None
    vel = num("velocityAccuracyMargin")
    return orbit_accuracy("terrasar-x", doc.root.findtext(head + "accuracy") or "",
                          velocity_mps=vel, margin_m=num("positionAccuracyMargin"),
                          velocity_source="the product's orbitHeader/velocityAccuracyMargin")


def _stated_degree(doc: XmlDoc) -> int | None:
    """The orbit interpolation degree the product XML states (``recPolDegree``), if any."""
    text = doc.root.findtext("platform/orbit/orbitHeader/recPolDegree")
    try:
        return int(text)
    except (TypeError, ValueError):
        return None


def _image_file(doc: XmlDoc):
    """The first image layer's file (``productComponents/imageData``), if it exists."""
    loc = doc.root.find("productComponents/imageData/file/location")
    if loc is None:
        return None
    p = Path(doc.path).parent / (loc.findtext("path") or ".").strip() / \
        (loc.findtext("filename") or "").strip()
    return str(p) if p.is_file() else None
