"""RADARSAT Constellation Mission (RCM) product -> :class:`sargeo.scene.Scene` (SLC, GRD).

An RCM product is a folder: ``metadata/product.xml`` (namespace ``rcmGsProductSchema``, root
``<product>``), ``imagery/*.tif`` (one file per polarisation, named by
``sceneAttributes/imageAttributes/ipdf`` relative to the XML) and ``metadata/calibration/``
(the LUTs named by ``imageReferenceAttributes/lookupTableFileName``). The folder or its
product.xml is a SCENE. The conventions read here (RCM Product Specification RCM-SP-53-0419):

* zero-Doppler geometry (``bistaticCorrectionApplied`` true: the annotated times are the
  zero-Doppler times); ``zeroDopplerTimeFirstLine`` is the time of image line 0 and
  ``zeroDopplerTimeLastLine`` of the last line; the lines are ``sampledLineSpacingTime``
  apart (the stated spacing, where the two disagree: the products' tie points follow it). With ``lineTimeOrdering`` Decreasing line 0 is
  the *latest* line: the grid's ``line_interval_s`` is then negative (line l at
  ``t(0) + l * line_interval_s`` as SPEC 1 writes it) and the image stays as it is on disk.
  The epoch is the earlier of the two times;
* ``pixelTimeOrdering`` Decreasing: column 0 is the far range; the ground (or slant) range
  then counts from the last column;
* GRD: ``imageGenerationParameters/slantRangeToGroundRange`` records (zero-Doppler time,
  ``groundRangeOrigin``, ``groundToSlantRangeCoefficients``: slant range in metres as a
  polynomial of ground range minus the origin, ground range being the pixel's distance from
  the near edge at ``sampledPixelSpacing``); each pixel takes the record nearest in time (as
  Sentinel-1 GRD, SPEC 9.1). The product carries no ground-from-slant polynomial: one is
  fitted for the inverse mapping (:mod:`sargeo.io.groundrange`);
* SLC: slant range ``slantRangeNearEdge`` + column x ``sampledPixelSpacing``;
* the orbit: ``sourceAttributes/orbitAndAttitude/orbitInformation/stateVector``. They are
  not smooth, and not in one way: the fixture's positions scatter by ~0.2 m about a smooth
  orbit while its velocities are smooth to ~0.3 mm/s, a public RCM-3 spotlight product's
  velocities scatter by ~0.2 m/s; and the image may outlast them (the fixture's by 0.46 s):
  the trajectory is the least-squares fit of :mod:`sargeo.io.orbitfit` (SPEC 9.8), each
  group weighted by its own scatter, the degree chosen by cross-validation, held to the
  modelled acceleration of an Earth-fixed orbit;
* the Doppler centroid (``dopplerCentroid/dopplerCentroidEstimate``) is the data's, not the
  geometry's: the scene's Doppler is zero (SPEC 4); :func:`read_doppler_centroid` returns it;
* ``atmosphericPropagationDelay`` is annotated with ``atmosphericCorrection`` false: the
  product's geolocation (its tie points) leaves it out, and so does this scene (it is logged);
* calibration: ``calibration/lutBeta_<pol>.xml`` (Beta Nought), ``lutSigma``, ``lutGamma``:
  ``gains`` A at range samples ``pixelFirstLutValue + k * stepSize``, linear between them;
  a detected product's value is (DN^2 + offset) / A, a complex one's |DN|^2 / A^2. They become
  a Calibration of kind 'vectors' (two equal vectors, first and last line: the LUT has no
  azimuth dependence) with A' = sqrt(A) for detected products, A for complex ones.
"""

from __future__ import annotations

import logging
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import InputError, scene_checks_of
from ..scene import SPEED_OF_LIGHT, Doppler, GroundRangeRecord, ImageGrid, Radar, Scene
from .detect import head as head_bytes
from .groundrange import record_from_grsr
from .orbitfit import smooth_trajectory
from .xmldoc import XmlDoc, seconds

log = logging.getLogger(__name__)

NAMESPACE = b"rcmGsProductSchema"
PRODUCT_TYPES = ("GRD", "GRC", "SLC", "MLC")
_LUT_QUANTITY = {"Beta Nought": "beta0", "Sigma Nought": "sigma0", "Gamma": "gamma0"}
_P = np.polynomial.polynomial




def is_product(path) -> bool:
    """An RCM product.xml (by its namespace), or a folder holding one as
    ``metadata/product.xml`` or ``product.xml``, or a folder named and laid out as an RCM
    product (``RCM*`` with ``metadata/``) without it (:func:`product_xml` then names what is
    missing)."""
    p = Path(path)
    if p.is_dir():
        return (any(is_product(x) for x in (p / "metadata" / "product.xml", p / "product.xml"))
                or (p.name.upper().startswith("RCM") and (p / "metadata").is_dir()))
    if p.suffix.lower() != ".xml":
        return False
    head = head_bytes(p, 2048)
    return NAMESPACE in head and b"<product" in head


def product_xml(path) -> Path:
    """The product.xml of an RCM product folder (or the file itself)."""
    p = Path(path)
    if not p.is_dir():
        return p
    for cand in (p / "metadata" / "product.xml", p / "product.xml"):
        if cand.is_file():
            return cand
    raise InputError(p, "metadata/product.xml",
                     "the product XML of an RCM product folder (metadata/product.xml)")


class RcmDoc(XmlDoc):
    """product.xml (or a LUT) with the namespace taken off every tag."""

    def __init__(self, path, root_tag: str = "product", kind: str = "RCM"):
        self.path = str(path)
        try:
            self.root = ET.parse(path).getroot()
        except (OSError, ET.ParseError) as exc:
            raise InputError(path, "(file)", f"a readable {kind} <{root_tag}> XML",
                             got=str(exc)) from None
        for e in self.root.iter():
            if isinstance(e.tag, str):
                e.tag = re.sub(r"^\{.*\}", "", e.tag)
        if self.root.tag != root_tag:
            raise InputError(path, "(root)", f"a <{root_tag}> {kind} XML", got=self.root.tag)

    def choice(self, xpath, allowed, base=None) -> str:
        v = self.text(xpath, base)
        if v not in allowed:
            raise InputError(self.path, xpath, "one of " + ", ".join(allowed), got=v)
        return v


def _times(doc: RcmDoc):
    sp = "imageGenerationParameters/sarProcessingInformation/"
    first = doc.time(sp + "zeroDopplerTimeFirstLine")
    last = doc.time(sp + "zeroDopplerTimeLastLine")
    return first, last, min(first, last)


def read_doppler_centroid(path):
    """The data's Doppler centroid estimates: a list of (time_s after the scene epoch,
    :class:`Doppler` in slant range)."""
    doc = RcmDoc(product_xml(path))
    _, _, epoch = _times(doc)
    out = []
    for k, n in enumerate(doc.root.findall("dopplerCentroid/dopplerCentroidEstimate")):
        t = seconds(doc.time("timeOfDopplerCentroidEstimate", n), epoch)
        tau0 = doc.float("dopplerCentroidReferenceTime", n)
        c = doc.floats("dopplerCentroidCoefficients", n)
        if c.size == 0 or not np.all(np.isfinite(c)):
            raise InputError(doc.path, f"dopplerCentroidEstimate[{k}]/dopplerCentroidCoefficients",
                             "finite coefficients")
        # f = sum c_k (tau - tau0)^k, tau = 2 R / c
        out.append((t, Doppler(0.5 * SPEED_OF_LIGHT * tau0,
                               c * (2.0 / SPEED_OF_LIGHT) ** np.arange(c.size))))
    return out


def _ground_records(doc: RcmDoc, epoch, columns: int, spacing: float, decreasing: bool):
    nodes = doc.root.findall("imageGenerationParameters/slantRangeToGroundRange")
    if not nodes:
        raise InputError(doc.path, "imageGenerationParameters/slantRangeToGroundRange",
                         "at least one ground-to-slant record in a ground-range product")
    recs = []
    for k, n in enumerate(nodes):
        name = f"slantRangeToGroundRange[{k}]"
        t = seconds(doc.time("zeroDopplerAzimuthTime", n), epoch)
        gr0 = doc.float("groundRangeOrigin", n)
        a = doc.floats("groundToSlantRangeCoefficients", n)
        if decreasing:
            # ground range from the near edge is (columns - 1 - c) * spacing
            origin = (columns - 1) * spacing - gr0
            a = a * (-1.0) ** np.arange(a.size)
        else:
            origin = gr0
        recs.append(record_from_grsr(doc.path, f"{name}/groundToSlantRangeCoefficients", t,
                                     origin, a, (columns - 1) * spacing))
    recs.sort(key=lambda rec: rec.time_s)
    return tuple(recs)


def _slant_record(near_m: float, columns: int, spacing: float):
    """Decreasing pixel order of a slant-range image: range = far - c * spacing, as a
    ground-range record on the column axis (c * spacing counted from column 0)."""
    far = near_m + (columns - 1) * spacing
    return GroundRangeRecord(0.0, 0.0, np.array([0.0, -1.0]), far, np.array([far, -1.0]))


def read_calibration(path, pole: str, complex_data: bool, lines: int, columns: int):
    """The LUTs of ``pole`` named in product.xml (``calibration/`` beside it) as a
    Calibration of kind 'vectors', or None when the product has none."""
    from ..calibration import Calibration
    doc = RcmDoc(product_xml(path))
    folder = Path(doc.path).parent / "calibration"
    vectors = {}
    sources = []
    for n in doc.root.findall("imageReferenceAttributes/lookupTableFileName"):
        q = _LUT_QUANTITY.get(n.get("sarCalibrationType", ""))
        if q is None or n.get("pole", pole) != pole or not (n.text or "").strip():
            continue
        f = folder / n.text.strip()
        if not f.is_file():
            continue
        vectors[q] = _lut(f, columns, complex_data)
        sources.append(str(f))
    if not vectors:
        return None
    pixels = np.arange(columns, dtype=float)
    return Calibration("vectors", np.array([0.0, max(lines - 1.0, 1.0)]), [pixels, pixels],
                       {q: [v, v] for q, v in vectors.items()}, source="; ".join(sources))


def _lut(path, columns: int, complex_data: bool) -> np.ndarray:
    """A per-column A' of one LUT file (value = |DN|^2 / A'^2)."""
    doc = RcmDoc(path, "lut", "RCM LUT")
    first = doc.float("pixelFirstLutValue")
    step = doc.float("stepSize")
    gains = doc.floats("gains")
    offset = float(doc.root.findtext("offset") or 0.0)
    n = int(doc.float("numberOfValues"))
    if gains.size != n or n < 1 or step == 0:
        raise InputError(path, "gains", f"numberOfValues ({n}) gains and a non-zero stepSize",
                         got=f"{gains.size} gains, stepSize {step:g}")
    if not np.all(np.isfinite(gains)) or np.any(gains <= 0):
        raise InputError(path, "gains", "positive gains")
    at = first + step * np.arange(n)
    order = np.argsort(at)
    a = np.interp(np.arange(columns, dtype=float), at[order], gains[order])
    if offset != 0.0:
        log.warning("%s: offset %g is not applied (sargeo calibrates |DN|^2 / A)", path, offset)
    return a if complex_data else np.sqrt(a)


def read_scene(path) -> Scene:
    """The scene of an RCM product folder or its product.xml (module docstring)."""
    xml = product_xml(path)
    doc = RcmDoc(xml)
    gp = "imageGenerationParameters/generalProcessingInformation/"
    sp = "imageGenerationParameters/sarProcessingInformation/"
    ra = "imageReferenceAttributes/rasterAttributes/"
    ia = "sceneAttributes/imageAttributes"
    ptype = doc.choice(gp + "productType", PRODUCT_TYPES)
    if len(doc.root.findall(ia)) != 1:
        raise InputError(doc.path, ia, "one image (ScanSAR SLC bursts are not supported)",
                         got=len(doc.root.findall(ia)))
    line_order = doc.choice(ra + "lineTimeOrdering", ("Increasing", "Decreasing"))
    pixel_order = doc.choice(ra + "pixelTimeOrdering", ("Increasing", "Decreasing"))
    look = doc.text("sourceAttributes/radarParameters/antennaPointing").lower()
    if look not in ("left", "right"):
        raise InputError(doc.path, "sourceAttributes/radarParameters/antennaPointing",
                         "Left or Right", got=look)
    bistatic = doc.root.findtext(sp + "bistaticCorrectionApplied", "true").strip().lower()
    if bistatic != "true":
        log.warning("%s: bistaticCorrectionApplied is %s: the annotated times are taken as "
                    "zero-Doppler times all the same", doc.path, bistatic)
    first, last, epoch = _times(doc)
    lines = doc.count(ia + "/numLines", 2)
    columns = doc.count(ia + "/samplesPerLine")
    t0 = seconds(first, epoch)
    t1 = seconds(last, epoch)
    if (t1 < t0) != (line_order == "Decreasing") or t0 == t1:
        raise InputError(doc.path, sp + "zeroDopplerTimeLastLine",
                         f"a time {'before' if line_order == 'Decreasing' else 'after'} "
                         f"zeroDopplerTimeFirstLine (lineTimeOrdering {line_order})")
    stated = doc.positive(ra + "sampledLineSpacingTime", "time", "s")
    # line l is at zeroDopplerTimeFirstLine + l * sampledLineSpacingTime (signed by the line
    # ordering): the products' own tie points follow the stated spacing where the last line's
    # time disagrees with it (a public RCM-3 spotlight GRD, 5e-5 relative, one line over the
    # image: its tie points spread by 1.2 lines with the first/last times, 0.29 with this)
    interval = math.copysign(stated, t1 - t0)
    spanned = (t1 - t0) / (lines - 1)
    if abs(abs(spanned) - stated) > 1e-6 * stated:
        log.warning("%s: sampledLineSpacingTime %.9g s differs from the first/last line times' "
                    "%.9g s (%.3g lines over the image); the stated spacing is used",
                    doc.path, stated, abs(spanned), (abs(spanned) - stated) * (lines - 1) / stated)
    spacing = doc.positive(ra + "sampledPixelSpacing", "spacing", "m")
    azimuth_px = doc.positive(ra + "sampledLineSpacing", "spacing", "m")
    f0 = doc.positive("sourceAttributes/radarParameters/radarCenterFrequency", "frequency", "Hz")
    complex_data = ptype in ("SLC",)
    ground_range = None
    ground_pixel = None
    near = doc.positive(ia + "/slantRangeNearEdge", "range", "m")
    range_pixel = spacing
    if ptype in ("SLC",):
        if pixel_order == "Decreasing":
            ground_range, ground_pixel = (_slant_record(near, columns, spacing),), spacing
    else:
        ground_range = _ground_records(doc, epoch, columns, spacing, pixel_order == "Decreasing")
        ground_pixel = spacing
        range_pixel = 0.5 * SPEED_OF_LIGHT * doc.positive(ra + "sampledPixelSpacingTime",
                                                          "time", "s")
    delay = doc.root.find(sp + "atmosphericPropagationDelay")
    if delay is not None and (delay.text or "").strip():
        log.debug("%s: atmosphericPropagationDelay %s us annotated with atmosphericCorrection "
                 "%s: not applied (the product's geolocation leaves it out)", doc.path,
                 delay.text.strip(), doc.root.findtext(sp + "atmosphericCorrection", "?"))
    with scene_checks_of(doc.path):
        image = ImageGrid(lines=lines, columns=columns, first_line_time_s=t0,
                          line_interval_s=interval, near_range_m=near, range_pixel_m=range_pixel,
                          azimuth_pixel_m=azimuth_px, ground_range=ground_range,
                          ground_pixel_m=ground_pixel)
    svs = doc.root.findall("sourceAttributes/orbitAndAttitude/orbitInformation/stateVector")
    if len(svs) < 3:
        raise InputError(doc.path, "sourceAttributes/orbitAndAttitude/orbitInformation/"
                         "stateVector", "at least 3 state vectors", got=len(svs))
    ts = np.array([seconds(doc.time("timeStamp", s), epoch) for s in svs])
    pos = np.array([[doc.float(f"{a}Position", s) for a in "xyz"] for s in svs])
    vel = np.array([[doc.float(f"{a}Velocity", s) for a in "xyz"] for s in svs])
    order = np.argsort(ts)
    ts, pos, vel = ts[order], pos[order], vel[order]
    keep = np.concatenate([[True], np.diff(ts) > 0])
    lo, hi = image.time_span_s
    trajectory, _ = smooth_trajectory(doc.path, ts[keep], pos[keep], vel[keep],
                                      (lo - 0.5, hi + 0.5))
    ipdfs = doc.root.findall(ia + "/ipdf")
    pole = ipdfs[0].get("pole", "") if ipdfs else ""
    raster = None
    if ipdfs and (ipdfs[0].text or "").strip():
        cand = (xml.parent / ipdfs[0].text.strip())
        raster = ipdfs[0].text.strip() if cand.is_file() else None
    cal = read_calibration(xml, pole, complex_data, lines, columns)
    folder = xml.parent.parent.name if xml.parent.name == "metadata" else xml.parent.name
    sensor = (f"{doc.text('sourceAttributes/satellite')}-"
              f"{doc.root.findtext('sourceAttributes/beamModeMnemonic', '').strip() or 'SAR'}")
    with scene_checks_of(doc.path):
        return Scene(id=folder or xml.stem, sensor=sensor, epoch=str(epoch) + "Z",
                     radar=Radar(SPEED_OF_LIGHT / f0, look), image=image,
                     doppler=Doppler.zero(), trajectory=trajectory, raster=raster,
                     source=str(xml), calibration=cal)
