"""Sentinel-1 SAFE annotation XML -> :class:`sargeo.scene.Scene` (stripmap/IW/EW SLC, GRD).

All ESA-specific conventions live here (see ``shared/fixtures/sentinel1/README.md``):

* zero-Doppler geometry, annotated state vectors interpolated as SPEC section 2;
* the IPF's bulk bistatic correction: image line time = zero-Doppler time - (tau - tau_ref)/2,
  with tau_ref the mid-range time of the image for stripmap. For IW/EW the reference is the
  mid-range time of another sub-swath (not in the annotation), so it is estimated from the
  product's own geolocation grid (one number, least squares over all grid points);
* TOPS bursts: line time = burst azimuth time + (line - b * linesPerBurst) * interval;
* GRD: ground range <-> slant range by the nearest ``coordinateConversion`` record.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..accuracy import orbit_accuracy
from ..calibration import S1_VECTORS, Calibration, NoiseBlock, NoiseLut
from ..errors import InputError, scene_checks_of
from .xmldoc import XmlDoc, has_root, seconds
from ..scene import (SPEED_OF_LIGHT, Burst, Doppler, GroundRangeRecord, ImageGrid, Radar, Scene,
                     Trajectory)


@dataclass(frozen=True, eq=False)
class GeolocationGrid:
    """The annotation's geolocation grid: times in seconds after the scene epoch."""

    azimuth_time_s: np.ndarray
    slant_range_time_s: np.ndarray
    line: np.ndarray
    pixel: np.ndarray
    latitude_deg: np.ndarray
    longitude_deg: np.ndarray
    height_m: np.ndarray


def is_annotation(path) -> bool:
    return has_root(path, b"product")


def _Doc(path, root_tag="product"):
    return XmlDoc(path, root_tag, "Sentinel-1")


_seconds = seconds


def read_geolocation_grid(path, epoch=None) -> GeolocationGrid:
    """The geolocation grid of an annotation; times relative to ``epoch`` (default: the
    product's first line time, the epoch :func:`read_scene` uses)."""
    doc = _Doc(path)
    return _grid(doc, epoch if epoch is not None else
                 doc.time("imageAnnotation/imageInformation/productFirstLineUtcTime"))


def _grid(doc: _Doc, epoch) -> GeolocationGrid:
    pts = doc.root.findall("geolocationGrid/geolocationGridPointList/geolocationGridPoint")
    if not pts:
        raise InputError(doc.path, "geolocationGrid/geolocationGridPointList",
                         "at least one geolocationGridPoint")
    cols = {k: [] for k in ("az", "rt", "line", "pixel", "lat", "lon", "h")}
    for p in pts:
        cols["az"].append(_seconds(doc.time("azimuthTime", p), epoch))
        cols["rt"].append(doc.float("slantRangeTime", p))
        cols["line"].append(doc.float("line", p))
        cols["pixel"].append(doc.float("pixel", p))
        cols["lat"].append(doc.float("latitude", p))
        cols["lon"].append(doc.float("longitude", p))
        cols["h"].append(doc.float("height", p))
    a = {k: np.array(v) for k, v in cols.items()}
    return GeolocationGrid(a["az"], a["rt"], a["line"], a["pixel"], a["lat"], a["lon"], a["h"])


def calibration_path(annotation) -> Path:
    """The calibration annotation of a product annotation: ``calibration/calibration-<name>``
    in the same folder (SAFE layout)."""
    a = Path(annotation)
    return a.parent / "calibration" / f"calibration-{a.name}"


def noise_path(annotation) -> Path:
    """The noise annotation of a product annotation: ``calibration/noise-<name>``."""
    a = Path(annotation)
    return a.parent / "calibration" / f"noise-{a.name}"


def read_noise(path):
    """ESA's thermal noise annotation as a :class:`sargeo.calibration.NoiseLut`: the range
    vectors (``noiseRangeVectorList/noiseRangeVector``: line, pixel, noiseRangeLut; before
    IPF 2.9 ``noiseVectorList/noiseVector`` with noiseLut) and the azimuth blocks
    (``noiseAzimuthVectorList/noiseAzimuthVector``: first/last azimuth line and range
    sample, line, noiseAzimuthLut)."""
    doc = _Doc(path, "noise")
    nodes = doc.root.findall("noiseRangeVectorList/noiseRangeVector")
    tag, list_tag = "noiseRangeLut", "noiseRangeVector"
    if not nodes:
        nodes = doc.root.findall("noiseVectorList/noiseVector")
        tag, list_tag = "noiseLut", "noiseVector"
    if not nodes:
        raise InputError(path, "noiseRangeVectorList", "at least one noise range vector")
    lines = np.array([doc.float("line", n) for n in nodes])
    pixels = [doc.floats("pixel", n) for n in nodes]
    values = [doc.floats(tag, n) for n in nodes]
    for k, (p, v) in enumerate(zip(pixels, values)):
        if p.size < 1 or np.any(np.diff(p) <= 0):
            raise InputError(path, f"{list_tag}[{k}]/pixel", "increasing pixels")
        if v.size != p.size or not np.all(np.isfinite(v)) or np.any(v < 0):
            raise InputError(path, f"{list_tag}[{k}]/{tag}",
                             f"{p.size} values >= 0, one per pixel")
    if np.any(np.diff(lines) <= 0):
        raise InputError(path, f"{list_tag}/line", "increasing lines")
    blocks = []
    for k, n in enumerate(doc.root.findall("noiseAzimuthVectorList/noiseAzimuthVector")):
        bl = doc.floats("line", n)
        bv = doc.floats("noiseAzimuthLut", n)
        if bl.size < 1 or bv.size != bl.size or np.any(np.diff(bl) <= 0) or not np.all(
                np.isfinite(bv)) or np.any(bv < 0):
            raise InputError(path, f"noiseAzimuthVector[{k}]/noiseAzimuthLut",
                             "one value >= 0 per increasing line")
        blocks.append(NoiseBlock(int(doc.float("firstAzimuthLine", n)),
                                 int(doc.float("lastAzimuthLine", n)),
                                 int(doc.float("firstRangeSample", n)),
                                 int(doc.float("lastRangeSample", n)), bl, bv))
    return NoiseLut(lines, pixels, values, tuple(blocks), source=str(path))


def measurement_path(annotation):
    """The measurement image of a product annotation in its SAFE (``measurement/<name>.tiff``
    beside the ``annotation`` folder), or None when the SAFE has none."""
    a = Path(annotation)
    for suffix in (".tiff", ".tif"):
        m = a.parent.parent / "measurement" / (a.stem + suffix)
        if m.is_file():
            return m
    return None


def read_calibration(path):
    """ESA's calibration vectors (``calibrationVectorList/calibrationVector``: line, pixel,
    sigmaNought, betaNought, gamma, dn) as a :class:`sargeo.calibration.Calibration`."""
    doc = _Doc(path, "calibration")
    nodes = doc.root.findall("calibrationVectorList/calibrationVector")
    if len(nodes) < 2:
        raise InputError(path, "calibrationVectorList", "at least two calibration vectors",
                         got=len(nodes))
    lines = np.array([doc.float("line", n) for n in nodes])
    pixels = [doc.floats("pixel", n) for n in nodes]
    vectors = {q: [doc.floats(tag, n) for n in nodes] for q, tag in S1_VECTORS.items()}
    for k, p in enumerate(pixels):
        if p.size < 2 or np.any(np.diff(p) <= 0):
            raise InputError(path, f"calibrationVector[{k}]/pixel", "increasing pixels")
        for q, v in vectors.items():
            if v[k].size != p.size or not np.all(np.isfinite(v[k])) or np.any(v[k] <= 0):
                raise InputError(path, f"calibrationVector[{k}]/{S1_VECTORS[q]}",
                                 f"{p.size} positive values, one per pixel")
    if np.any(np.diff(lines) <= 0):
        raise InputError(path, "calibrationVector/line", "increasing lines")
    return Calibration("vectors", lines, pixels, vectors, source=str(path))


def read_scene(path) -> Scene:
    """Read a Sentinel-1 annotation XML as a zero-Doppler :class:`Scene` (with its calibration
    vectors when the SAFE has them)."""
    doc = _Doc(path)
    ii = "imageAnnotation/imageInformation/"
    epoch = doc.time(ii + "productFirstLineUtcTime")
    mode = doc.text("adsHeader/mode")
    product_type = doc.text("adsHeader/productType")
    swath = doc.text("adsHeader/swath")
    pinfo = "generalAnnotation/productInformation/"
    fs = doc.positive(pinfo + "rangeSamplingRate", "sampling rate", "Hz")
    f0 = doc.positive(pinfo + "radarFrequency", "frequency", "Hz")
    tau0 = doc.positive(ii + "slantRangeTime", "two-way range time", "s")
    ati = doc.positive(ii + "azimuthTimeInterval", "time", "s")
    lines = doc.count(ii + "numberOfLines")
    samples = doc.count(ii + "numberOfSamples")
    rps = doc.positive(ii + "rangePixelSpacing", "spacing", "m")
    aps = doc.positive(ii + "azimuthPixelSpacing", "spacing", "m")

    orbits = doc.root.findall("generalAnnotation/orbitList/orbit")
    if len(orbits) < 2:
        raise InputError(doc.path, "generalAnnotation/orbitList", "at least two orbit state vectors")
    times = np.array([_seconds(doc.time("time", o), epoch) for o in orbits])
    pos = np.array([[doc.float(f"position/{c}", o) for c in "xyz"] for o in orbits])
    vel = np.array([[doc.float(f"velocity/{c}", o) for c in "xyz"] for o in orbits])
    order = np.argsort(times)
    times, pos, vel = times[order], pos[order], vel[order]
    keep = np.concatenate([[True], np.diff(times) > 0])
    times, pos, vel = times[keep], pos[keep], vel[keep]

    bursts = None
    burst_nodes = doc.root.findall("swathTiming/burstList/burst")
    if burst_nodes:
        lpb = doc.count("swathTiming/linesPerBurst")
        bursts = tuple(Burst(b * lpb, lpb, _seconds(doc.time("azimuthTime", n), epoch))
                       for b, n in enumerate(burst_nodes))

    ground_range = None
    ground_pixel = None
    if product_type == "GRD":
        recs = []
        for n in doc.root.findall("coordinateConversion/coordinateConversionList/"
                                  "coordinateConversion"):
            recs.append(GroundRangeRecord(_seconds(doc.time("azimuthTime", n), epoch),
                                          doc.float("gr0", n), doc.floats("srgrCoefficients", n),
                                          doc.float("sr0", n), doc.floats("grsrCoefficients", n)))
        if not recs:
            raise InputError(doc.path, "coordinateConversion/coordinateConversionList",
                             "conversion records in a GRD product")
        ground_range = tuple(recs)
        ground_pixel = rps

    applied = doc.root.find("imageAnnotation/processingInformation/"
                            "bistaticDelayCorrectionApplied")
    bistatic = applied is None or applied.text.strip().lower() == "true"
    ref_range = None
    if bistatic:
        if mode in ("SM",) or mode.startswith("S"):
            tau_ref = tau0 + (samples - 1) / (2.0 * fs)
        else:
            tau_ref = _estimate_tau_ref(doc, epoch, ati, bursts)
        ref_range = 0.5 * SPEED_OF_LIGHT * tau_ref

    with scene_checks_of(path):
        image = ImageGrid(lines=lines, columns=samples, first_line_time_s=0.0,
                          line_interval_s=ati, near_range_m=0.5 * SPEED_OF_LIGHT * tau0,
                          range_pixel_m=SPEED_OF_LIGHT / (2.0 * fs), azimuth_pixel_m=aps,
                          bistatic_reference_range_m=ref_range, ground_range=ground_range,
                          ground_pixel_m=ground_pixel, bursts=bursts)
    mission = doc.text("adsHeader/missionId")
    scene_id = Path(path).stem
    # errors in the calibration and noise files name those files
    cal_file = calibration_path(path)
    cal = read_calibration(cal_file) if cal_file.exists() else None
    if cal is not None and noise_path(path).exists():
        cal = replace(cal, noise=read_noise(noise_path(path)))
    with scene_checks_of(path):
        meas = measurement_path(path)
        orbit_source = doc.root.findtext("imageAnnotation/processingInformation/orbitSource")
        return Scene(id=scene_id, sensor=f"{mission}-{swath}", epoch=str(epoch) + "Z",
                     radar=Radar(SPEED_OF_LIGHT / f0, "right"), image=image,
                     doppler=Doppler.zero(), trajectory=Trajectory(times, pos, vel),
                     source=str(path), calibration=cal,
                     pos_accuracy=orbit_accuracy("sentinel-1", orbit_source or ""),
                     raster=f"../measurement/{meas.name}" if meas is not None else None)


def _estimate_tau_ref(doc: _Doc, epoch, ati: float, bursts) -> float:
    """IW/EW bistatic reference time: the grid tabulates zero-Doppler azimuth times against
    image lines, and line time = azimuth time - (tau - tau_ref)/2 gives tau_ref per point."""
    g = _grid(doc, epoch)
    if bursts is None:
        t_line = g.line * ati
    else:
        lpb = bursts[0].lines
        b = np.clip((g.line // lpb).astype(int), 0, len(bursts) - 1)
        t0 = np.array([x.first_line_time_s for x in bursts])
        t_line = t0[b] + (g.line - b * lpb) * ati
    return float(np.median(g.slant_range_time_s - 2.0 * (g.azimuth_time_s - t_line)))
