"""Commercial constellations (RCM, ICEYE, Capella): each reader against the truth its own
product carries (``shared/fixtures/commercial/README.md``), the CLI on them, bad input.

Figures measured on the fixtures (README, "Formats"):

* RCM GRD, 252 ``imageTiePoint``s: columns within 0.0051 px; lines +0.153 .. +0.164 px: all
  0.16 lines (57 us, or 0.41 m along track) late, the spread 0.011 px (0.03 px with the
  orbit fit before it was held to the modelled acceleration). Excluded as causes: the
  pixel-centre convention (it would move the columns by 0.5 too), the ground-range record
  (one; the columns fit), light time / a bistatic shift (R/c is 7 lines, its change across
  the swath 0.15 lines; the offset changes by 0.008 lines across it), the annotated
  ``atmosphericPropagationDelay`` (range only: 1.7 px in columns), the orbit interpolation
  (SPEC 2 on the annotated vectors, a position-weighted fit and the velocity-weighted fit all
  leave it) and the orbit's extension past the last vector (the tie points inside the
  vectors' span are as late). Excluded too: Earth rotation during the light time (the
  inertial two-way stationary point is within 1.7 us of the ECEF zero-Doppler time, the
  Sagnac range term 0.2 mm), any line convention (centre/edge of a line, tie points at pixel
  corners in azimuth only: these move lines by the same sign in *lines* whatever
  ``lineTimeOrdering``, while a second public RCM-2 GRD, 16M5 with lines Increasing and a
  definitive orbit, Terradue/Stars 88d092b, is as late in *time*: 71-99 us, a clean plane in
  line and column). The RPC is no check: the schema (rcm_prod_product.xsd, ``rationalFunctions``)
  says it is computed from the tie points, and it matches them within 0.0005 px. The schema
  names no azimuth time offset (``zeroDopplerTimeFirstLine``: the zero-Doppler time of the first
  line, the same for all polarizations; ``lineOffset``/``pixelOffset``: COPG origins, 0 here;
  ``attitudeOffsetsApplied``: attitude angles only; ``rawDataStartTime``: the first raw line).
  What remains is a timing or along-track offset between the annotated orbit and the
  processor's, which the product does not state; a shift of PRI/4, 3 x pulseLength or a
  constant 70 us would fit both products, none is documented;
* ICEYE GRD: the RPC within 0.10 lines and 0.001 samples over the image at heights 0 and
  ``avg_scene_height``; the corners within 0.19 lines and 0.8 samples at their sea-surface
  height (both with the annotated tropo delay taken as already applied, as the metadata
  says; taking it out again moves them by 3.4-3.9 px). ICEYE's metadata table
  (iceye-ltd/product-documentation, docs/productFormats/metadata.md at 9907f4a):
  ``avg_scene_height`` "Average elevation over ellipsoid"; ``gcp_terrain_model`` "WGS84 for
  Ellipsoid, EGM96 for GEOID, DEM for DEM based" (this product: DEM, so the corners at sea lie
  on the sea surface, and the centre, on Providencia's terrain, needs 139 m to reach its
  column); ``tropo_range_delay`` "Mean signal path length correction (one way) that has been
  applied";
* Capella stripmap and spotlight: the scene-centre target on the centre pixel (rows // 2,
  columns // 2) within 2e-5 px, at its line / centre-of-aperture time.
"""

from __future__ import annotations

import csv
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from sargeo.errors import InputError
from sargeo.geodesy import from_ecef, to_ecef
from sargeo.io import iceye, rcm, read_scene
from sargeo.scene import SPEED_OF_LIGHT
from sargeo.sensors import make_model
from sargeo_cli.main import main

from .conftest import SHARED_FIXTURES

COMMERCIAL = SHARED_FIXTURES / "commercial"
RCM_DIRS = sorted(p for p in (COMMERCIAL / "rcm").glob("*") if p.is_dir())
ICEYE_XMLS = sorted((COMMERCIAL / "iceye").glob("*.xml"))
CAPELLA_JSONS = sorted((COMMERCIAL / "capella").glob("*_extended.json"))

pytestmark = pytest.mark.skipif(not (RCM_DIRS and ICEYE_XMLS and CAPELLA_JSONS),
                                reason="commercial fixtures not found")


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def read_rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


# -- RCM ------------------------------------------------------------------------------------

def _tie_points(xml):
    doc = rcm.RcmDoc(xml)
    tps = doc.root.findall("imageReferenceAttributes/geographicInformation/geolocationGrid/"
                           "imageTiePoint")
    g = lambda k: np.array([float(t.find(k).text) for t in tps])  # noqa: E731
    return (g("imageCoordinate/line"), g("imageCoordinate/pixel"),
            to_ecef(g("geodeticCoordinate/longitude"), g("geodeticCoordinate/latitude"),
                    g("geodeticCoordinate/height")))


def _copy_rcm(tmp_path, edit=None):
    """A copy of the RCM fixture folder, product.xml passed through ``edit(text)``."""
    src = RCM_DIRS[0]
    dst = tmp_path / src.name
    shutil.copytree(src, dst)
    xml = dst / "metadata" / "product.xml"
    if edit is not None:
        xml.chmod(0o644)
        xml.write_text(edit(xml.read_text()))
    return dst


@pytest.mark.parametrize("as_folder", [True, False])
def test_rcm_tie_points_project_onto_their_pixels(as_folder):
    """Every imageTiePoint (latitude, longitude, height) -> its (line, pixel): columns within
    0.05 px; lines within 0.05 px of each other, all 0.15-0.18 px late (see the module
    docstring; not the pixel-centre convention, which would move columns as well)."""
    folder = RCM_DIRS[0]
    scene = read_scene(folder if as_folder else folder / "metadata" / "product.xml")
    line, pixel, ecef = _tie_points(folder / "metadata" / "product.xml")
    assert line.size == 252
    proj = make_model(scene, "rd").ground_to_image(ecef)
    assert proj.valid.all()
    dl, dc = proj.line - line, proj.column - pixel
    assert np.max(np.abs(dc)) < 0.05, np.max(np.abs(dc))
    assert np.ptp(dl) < 0.05 and np.max(np.abs(dl)) < 0.2, (dl.min(), dl.max())


def test_rcm_line_zero_is_the_first_line_time_and_decreasing_order_runs_backwards():
    from sargeo.io.xmldoc import seconds
    folder = RCM_DIRS[0]
    scene = read_scene(folder)
    doc = rcm.RcmDoc(folder / "metadata" / "product.xml")
    sp = "imageGenerationParameters/sarProcessingInformation/"
    epoch = np.datetime64(scene.epoch.rstrip("Z"), "ns")
    first = seconds(doc.time(sp + "zeroDopplerTimeFirstLine"), epoch)
    last = seconds(doc.time(sp + "zeroDopplerTimeLastLine"), epoch)
    assert doc.text("imageReferenceAttributes/rasterAttributes/lineTimeOrdering") == "Decreasing"
    im = scene.image
    assert im.line_interval_s < 0
    dt = doc.float("imageReferenceAttributes/rasterAttributes/sampledLineSpacingTime")
    assert abs(im.line_interval_s + dt) < 1e-15
    # the stated spacing and the last line's time agree to 1.3e-7 s (4e-4 lines) here
    assert abs(im.line_to_time(0) - first) < 1e-9 and abs(im.line_to_time(im.lines - 1) - last) < 1e-6
    lo, hi = im.time_span_s
    assert abs(lo - last) < 1e-6 and hi == im.line_to_time(0)


def test_rcm_lines_follow_the_stated_spacing_where_the_last_line_time_disagrees(tmp_path, caplog):
    """A product whose zeroDopplerTimeLastLine is a line away from first + (n - 1) x
    sampledLineSpacingTime (as a public RCM-3 spotlight GRD's is, 5e-5 relative): the tie
    points still land within 0.05 px of each other (by the last line time they would drift by a
    line across the image), and the disagreement is logged."""
    def edit(text):
        dt = float(re.search(r"<sampledLineSpacingTime[^>]*>(.*?)</", text).group(1))
        last = np.datetime64(re.search(r"<zeroDopplerTimeLastLine>(.*?)Z?</", text).group(1),
                             "ns")
        last = last - np.timedelta64(int(round(dt * 1e9)), "ns")     # a line earlier still
        return re.sub(r"<zeroDopplerTimeLastLine>.*?</",
                      f"<zeroDopplerTimeLastLine>{np.datetime_as_string(last, unit='ns')}Z</",
                      text)
    folder = _copy_rcm(tmp_path, edit)
    with caplog.at_level("WARNING", logger="sargeo.io.rcm"):
        scene = read_scene(folder)
    assert "the stated spacing is used" in caplog.text
    line, pixel, ecef = _tie_points(folder / "metadata" / "product.xml")
    proj = make_model(scene, "rd").ground_to_image(ecef)
    dl, dc = proj.line - line, proj.column - pixel
    assert np.max(np.abs(dc)) < 0.05, np.max(np.abs(dc))
    assert np.ptp(dl) < 0.05 and np.max(np.abs(dl)) < 0.2, (dl.min(), dl.max())


def _rcm_vectors(folder):
    """(scene, t, positions, velocities) of the annotated state vectors of an RCM product."""
    from sargeo.io.xmldoc import seconds
    scene = read_scene(folder)
    doc = rcm.RcmDoc(folder / "metadata" / "product.xml")
    epoch = np.datetime64(scene.epoch.rstrip("Z"), "ns")
    svs = doc.root.findall("sourceAttributes/orbitAndAttitude/orbitInformation/stateVector")
    t = np.array([seconds(doc.time("timeStamp", s), epoch) for s in svs])
    pos = np.array([[doc.float(f"{a}Position", s) for a in "xyz"] for s in svs])
    vel = np.array([[doc.float(f"{a}Velocity", s) for a in "xyz"] for s in svs])
    return scene, t, pos, vel


def test_rcm_orbit_fit_is_what_puts_the_columns_right():
    """The annotated positions scatter by ~0.2 m: interpolated as they are (SPEC 2) the tie
    points miss their columns by more than 0.1 px where the fitted orbit (the reader's) puts
    them within 0.05 px. Compared on the lines the annotated vectors cover."""
    from dataclasses import replace

    from sargeo.scene import Trajectory
    folder = RCM_DIRS[0]
    scene, t, pos, vel = _rcm_vectors(folder)
    im = scene.image
    first = int(np.ceil((t[-1] - 0.05 - im.first_line_time_s) / im.line_interval_s))
    sub = replace(im, lines=im.lines - first, first_line_time_s=im.line_to_time(first))
    raw = replace(scene, image=sub, trajectory=Trajectory(t, pos, vel))
    fitted = replace(scene, image=sub)
    line, pixel, ecef = _tie_points(folder / "metadata" / "product.xml")
    keep = line >= first
    errs = []
    for sc in (raw, fitted):
        proj = make_model(sc, "rd").ground_to_image(ecef[keep])
        errs.append(np.max(np.abs(proj.column - pixel[keep])))
    assert errs[1] < 0.05 < 0.1 < errs[0], errs


def test_rcm_modelled_acceleration_is_the_annotated_velocities_rate():
    """orbitfit.gravity_ecef at the fixture's vectors equals the central differences of its
    annotated velocities (smooth to ~0.3 mm/s, 1 s apart) within 1e-3 m/s^2, against a total
    of ~8 m/s^2 of which J2 is ~0.01 and the Coriolis term ~1 m/s^2: each term and its sign
    is checked by the product's own numbers."""
    from sargeo.io import orbitfit
    _, t, pos, vel = _rcm_vectors(RCM_DIRS[0])
    rate = (vel[2:] - vel[:-2]) / (t[2:] - t[:-2])[:, None]
    model = orbitfit.gravity_ecef(pos[1:-1], vel[1:-1])
    assert np.max(np.linalg.norm(model - rate, axis=1)) < 1e-3
    saved = orbitfit.J2
    try:
        orbitfit.J2 = 0.0
        no_j2 = orbitfit.gravity_ecef(pos[1:-1], vel[1:-1])
    finally:
        orbitfit.J2 = saved
    assert np.min(np.linalg.norm(no_j2 - rate, axis=1)) > 5e-3


def _orbit_against(scene, reference, trajectory, ecef):
    """Largest |position| (m) and |velocity| (m/s) difference over the image's lines, and of
    the tie points' (line, column) between two trajectories of ``scene``."""
    from dataclasses import replace

    from sargeo.trajectory import interpolate
    tt = np.linspace(*scene.image.time_span_s, 101)
    p0, v0 = interpolate(reference, tt)[:2]
    p1, v1 = interpolate(trajectory, tt)[:2]
    a = make_model(replace(scene, trajectory=reference), "rd").ground_to_image(ecef)
    b = make_model(replace(scene, trajectory=trajectory), "rd").ground_to_image(ecef)
    return (np.max(np.linalg.norm(p1 - p0, axis=1)), np.max(np.linalg.norm(v1 - v0, axis=1)),
            np.max(np.abs(b.line - a.line)), np.max(np.abs(b.column - a.column)))


def test_rcm_orbit_fit_with_noisy_velocities_stays_on_the_noise_free_fit():
    """The fixture's vectors with +-0.5 m/s added to the velocities, alternating in sign from
    vector to vector (the pattern of an RCM-3 spotlight product's): the fit stays within
    0.2 m and 0.05 m/s of the fit to the vectors as they are over the image, and the tie
    points within 1 line and 0.1 px in range (the positions' own 0.13 m scatter, no longer
    helped by the velocities, is what is left: ~0.6 lines). The velocities' sigma is
    estimated as the noise's (0.5 / sqrt 3 per axis); with the former fixed weights (0.1 m,
    1e-4 m/s, no acceleration model) the same data move the tie points by more than 10
    lines."""
    from sargeo.io import orbitfit
    folder = RCM_DIRS[0]
    scene, t, pos, vel = _rcm_vectors(folder)
    _, _, ecef = _tie_points(folder / "metadata" / "product.xml")
    lo, hi = scene.image.time_span_s
    cover = (lo - 0.5, hi + 0.5)
    reference, _ = orbitfit.smooth_trajectory("ref", t, pos, vel, cover)
    noise = 0.5 * (-1.0) ** np.arange(t.size)[:, None] * np.ones(3) / np.sqrt(3.0)
    noisy, fit = orbitfit.smooth_trajectory("noisy", t, pos, vel + noise, cover)
    dp, dv, dl, dc = _orbit_against(scene, reference, noisy, ecef)
    assert dp < 0.2 and dv < 0.05 and dl < 1.0 and dc < 0.1, (dp, dv, dl, dc)
    assert fit.estimated == (True, True)
    assert abs(fit.velocity_sigma_mps / (0.5 / np.sqrt(3.0)) - 1.0) < 0.1, fit
    rng = np.random.default_rng(5)
    noisy, fit = orbitfit.smooth_trajectory("random", t, pos,
                                            vel + rng.normal(0.0, 0.5, vel.shape), cover)
    dp, dv, dl, dc = _orbit_against(scene, reference, noisy, ecef)
    assert dp < 0.2 and dv < 0.05 and dl < 1.0 and dc < 0.1, (dp, dv, dl, dc)
    fixed, _ = orbitfit.smooth_trajectory("fixed", t, pos, vel + noise, cover, degree=4,
                                          position_sigma_m=0.1, velocity_sigma_mps=1e-4,
                                          acceleration_sigma_mps2=None)
    assert _orbit_against(scene, reference, fixed, ecef)[2] > 10.0


def test_rcm_orbit_fit_with_noisy_positions_stays_on_the_orbit():
    """A smooth orbit (the fit to the fixture's vectors, at their times) with 0.2 m of random
    noise added to each position coordinate, velocities exact: the fit stays within 0.2 m of
    the orbit over the image (the noise is 0.35 m per vector) and the tie points within 0.05
    px; the positions' sigma is estimated within 30 % of the noise's, the velocities' sits on
    its floor. The vectors of that orbit as they are give sigmas on their floors and the
    orbit back within 1 mm."""
    from sargeo.io import orbitfit
    folder = RCM_DIRS[0]
    scene, t, pos, vel = _rcm_vectors(folder)
    _, _, ecef = _tie_points(folder / "metadata" / "product.xml")
    lo, hi = scene.image.time_span_s
    cover = (lo - 0.5, hi + 0.5)
    orbit, _ = orbitfit.smooth_trajectory("orbit", t, pos, vel, cover)
    k = np.searchsorted(orbit.times_s, t - 1e-6)
    assert np.allclose(orbit.times_s[k], t)
    true_p, true_v = orbit.positions_m[k], orbit.velocities_mps[k]
    exact, fit = orbitfit.smooth_trajectory("exact", t, true_p, true_v, cover)
    assert (fit.position_sigma_m, fit.velocity_sigma_mps) == (orbitfit.POSITION_FLOOR_M,
                                                               orbitfit.VELOCITY_FLOOR_MPS)
    assert _orbit_against(scene, orbit, exact, ecef)[0] < 1e-3
    noisy_p = true_p + np.random.default_rng(0).normal(0.0, 0.2, true_p.shape)
    noisy, fit = orbitfit.smooth_trajectory("noisy", t, noisy_p, true_v, cover)
    dp, dv, dl, dc = _orbit_against(scene, orbit, noisy, ecef)
    assert dp < 0.2 and dl < 0.05 and dc < 0.05, (dp, dv, dl, dc)
    assert abs(fit.position_sigma_m / 0.2 - 1.0) < 0.3, fit
    assert fit.velocity_sigma_mps == orbitfit.VELOCITY_FLOOR_MPS


def _flip_lines(text, lines):
    """The same product written with lineTimeOrdering Increasing."""
    a = re.search(r"<zeroDopplerTimeFirstLine>(.*?)</", text).group(1)
    b = re.search(r"<zeroDopplerTimeLastLine>(.*?)</", text).group(1)
    text = text.replace(f"<zeroDopplerTimeFirstLine>{a}<", f"<zeroDopplerTimeFirstLine>{b}<")
    text = text.replace(f"<zeroDopplerTimeLastLine>{b}<", f"<zeroDopplerTimeLastLine>{a}<")
    text = text.replace(">Decreasing</lineTimeOrdering>", ">Increasing</lineTimeOrdering>")
    return re.sub(r"(<imageCoordinate>\s*<line>)([^<]*)(</line>)",
                  lambda m: f"{m.group(1)}{lines - 1 - float(m.group(2))!r}{m.group(3)}", text)


def _flip_pixels(text, columns):
    """The same product written with pixelTimeOrdering Decreasing."""
    text = text.replace(">Increasing</pixelTimeOrdering>", ">Decreasing</pixelTimeOrdering>")
    return re.sub(r"(<pixel>)([^<]*)(</pixel>)",
                  lambda m: f"{m.group(1)}{columns - 1 - float(m.group(2))!r}{m.group(3)}", text)


@pytest.mark.parametrize("variant", ["lines increasing", "pixels decreasing"])
def test_rcm_the_other_orderings_give_the_same_fit(tmp_path, variant):
    base = read_scene(RCM_DIRS[0])
    n, m = base.image.lines, base.image.columns
    edit = (lambda s: _flip_lines(s, n)) if variant == "lines increasing" else \
        (lambda s: _flip_pixels(s, m))
    folder = _copy_rcm(tmp_path, edit)
    scene = read_scene(folder)
    line, pixel, ecef = _tie_points(folder / "metadata" / "product.xml")
    proj = make_model(scene, "rd").ground_to_image(ecef)
    ref_line, ref_pixel, _ = _tie_points(RCM_DIRS[0] / "metadata" / "product.xml")
    ref = make_model(base, "rd").ground_to_image(ecef)
    # the residuals map onto the original ones (a flipped axis flips their sign)
    s_l = -1.0 if variant == "lines increasing" else 1.0
    s_c = -1.0 if variant == "pixels decreasing" else 1.0
    assert np.max(np.abs((proj.line - line) - s_l * (ref.line - ref_line))) < 1e-3
    assert np.max(np.abs((proj.column - pixel) - s_c * (ref.column - ref_pixel))) < 1e-3
    if variant == "lines increasing":
        assert scene.image.line_interval_s > 0


def _write_lut(path, first, step, gains, offset=0.0):
    path.write_text('<?xml version="1.0" encoding="UTF-8"?>\n<lut xmlns="rcmGsProductSchema">'
                    f"<pixelFirstLutValue>{first}</pixelFirstLutValue><stepSize>{step}"
                    f"</stepSize><numberOfValues>{len(gains)}</numberOfValues><offset>{offset}"
                    f"</offset><gains>{' '.join(repr(float(g)) for g in gains)}</gains></lut>")


@pytest.mark.parametrize("step", [4, -4])
def test_rcm_luts_calibrate_as_the_specification_says(tmp_path, step):
    """Detected: beta0 = DN^2 / A, A linear between the LUT's range samples
    (pixelFirstLutValue + k stepSize, a negative step counting down from the far end)."""
    folder = _copy_rcm(tmp_path)
    scene0 = read_scene(folder)
    assert scene0.calibration is None            # the fixture has no calibration folder
    m = scene0.image.columns
    cal = folder / "metadata" / "calibration"
    cal.mkdir()
    k = np.arange((m + 3) // 4 + 1)
    first = 0 if step > 0 else (k.size - 1) * 4
    samples = first + step * k
    gains = {"Beta": 1000.0 + 0.5 * samples, "Sigma": 2000.0 + 0.1 * samples,
             "Gamma": 3000.0 - 0.05 * samples}
    for name, g in gains.items():
        _write_lut(cal / f"lut{name}_HH.xml", first, step, g)
    _write_lut(cal / "lutBeta_VV.xml", first, step, 7.0 + 0 * samples)   # another pole
    scene = read_scene(folder)
    assert scene.calibration is not None and scene.calibration.kind == "vectors"
    cols = np.array([0.0, 1.0, 2.0, 3.0, 101.0, m - 1.0])
    rows = np.array([0.0, 5000.0, scene.image.lines - 1.0])
    for q, name, a0, slope in (("beta0", "Beta", 1000.0, 0.5), ("sigma0", "Sigma", 2000.0, 0.1),
                               ("gamma0", "Gamma", 3000.0, -0.05)):
        f = scene.calibration.factor(q, rows, cols)
        expect = 1.0 / (a0 + slope * cols)
        assert np.allclose(f, expect[None, :], rtol=1e-12), q


def test_rcm_project_writes_time_and_range_of_the_product(tmp_path, capsys):
    """`project --to image` on the folder: azimuth_time and slant_range_m as the product's own
    line times and ground-to-slant polynomial give them at the tie points' pixels."""
    folder = RCM_DIRS[0]
    xml = folder / "metadata" / "product.xml"
    line, pixel, ecef = _tie_points(xml)
    lon, lat, h = from_ecef(ecef)
    pts = tmp_path / "p.csv"
    with open(pts, "w") as fh:
        fh.write("id,x,y,z\n")
        for i in range(0, line.size, 25):
            fh.write(f"T{i},{float(lon[i])!r},{float(lat[i])!r},{float(h[i])!r}\n")
    out = tmp_path / "o.csv"
    code, _, err = run(capsys, "project", folder, "--to", "image", "--points", pts, "--out", out)
    assert code == 0, err
    rows = read_rows(out)
    doc = rcm.RcmDoc(xml)
    sp = "imageGenerationParameters/sarProcessingInformation/"
    t_first = doc.time(sp + "zeroDopplerTimeFirstLine")
    dt = doc.float("imageReferenceAttributes/rasterAttributes/sampledLineSpacingTime")
    rec = doc.root.find("imageGenerationParameters/slantRangeToGroundRange")
    a = doc.floats("groundToSlantRangeCoefficients", rec)
    dx = doc.float("imageReferenceAttributes/rasterAttributes/sampledPixelSpacing")
    for r in rows:
        i = int(r["id"][1:])
        t = np.datetime64(r["azimuth_time"].rstrip("Z"), "ns")
        t_tie = t_first - np.timedelta64(int(round(line[i] * dt * 1e9)), "ns")
        assert abs((t - t_tie) / np.timedelta64(1, "ns")) * 1e-9 < 0.2 * dt
        r_tie = np.polynomial.polynomial.polyval(pixel[i] * dx, a)
        assert abs(float(r["slant_range_m"]) - r_tie) < 0.05 * dx


def _crop_rcm(tmp_path, lines=400, columns=300):
    """The fixture's product cut to its first ``lines`` x ``columns`` (the first line time
    and the ground range origin stay), with a synthetic HH image: 1000 everywhere, a target
    of 60000 at (lines / 2, columns / 2) in a ring of 30000."""
    import rasterio

    def edit(text):
        first = np.datetime64(re.search(r"<zeroDopplerTimeFirstLine>(.*?)Z?</", text).group(1),
                              "ns")
        dt = float(re.search(r"<sampledLineSpacingTime[^>]*>(.*?)</", text).group(1))
        last = first - np.timedelta64(int(round((lines - 1) * dt * 1e9)), "ns")
        text = re.sub(r"<zeroDopplerTimeLastLine>.*?</",
                      f"<zeroDopplerTimeLastLine>{np.datetime_as_string(last, unit='ns')}Z</",
                      text)
        text = re.sub(r"<numLines>.*?</", f"<numLines>{lines}</", text)
        return re.sub(r"<samplesPerLine>.*?</", f"<samplesPerLine>{columns}</", text)
    folder = _copy_rcm(tmp_path, edit)
    img = np.full((lines, columns), 1000, np.uint16)
    img[lines // 2 - 1:lines // 2 + 2, columns // 2 - 1:columns // 2 + 2] = 30000
    img[lines // 2, columns // 2] = 60000
    (folder / "imagery").mkdir()
    with rasterio.open(folder / "imagery" / "1486712_1_HH.tif", "w", driver="GTiff",
                       width=columns, height=lines, count=1, dtype="uint16") as ds:
        ds.write(img[None])
    return folder


def _flat_dem(path, lon, lat, height, half_deg=0.03):
    import rasterio
    from rasterio.transform import from_origin
    n = 301
    step = 2 * half_deg / (n - 1)
    tr = from_origin(lon - half_deg - step / 2, lat + half_deg + step / 2, step, step)
    with rasterio.open(path, "w", driver="GTiff", width=n, height=n, count=1,
                       dtype="float64", crs="EPSG:4326", transform=tr) as ds:
        ds.write(np.full((1, n, n), height))


def test_rcm_ortho_of_a_synthetic_image_puts_the_target_back(tmp_path, capsys):
    """ortho of a cropped copy (the decreasing line times included) with a LUT, as beta0:
    the bright target's centroid projects back onto its image position within 0.3 px, the
    background is DN^2 / A."""
    import rasterio
    from sargeo.geodesy import transform_xy
    folder = _crop_rcm(tmp_path)
    cal = folder / "metadata" / "calibration"
    cal.mkdir()
    _write_lut(cal / "lutBeta_HH.xml", 0, 50, np.full(8, 100.0))
    scene = read_scene(folder)
    assert scene.raster is not None and scene.image.lines == 400
    line, pixel, ecef = _tie_points(folder / "metadata" / "product.xml")
    lon, lat, h = from_ecef(ecef[:1])
    dem = tmp_path / "dem.tif"
    _flat_dem(dem, float(lon[0]), float(lat[0]), float(h[0]))
    out = tmp_path / "ortho.tif"
    code, _, err = run(capsys, "ortho", folder, "--dem", dem, "--resolution", "2.5", "--out",
                       out, "--radiometry", "beta0")
    assert code == 0, err
    with rasterio.open(out) as ds:
        a = ds.read(1)
        tr, crs = ds.transform, ds.crs
        tags = ds.tags()
    assert np.isfinite(a).mean() > 0.3
    w = np.where(np.isfinite(a), a - np.nanmedian(a), 0.0)
    w[w < 0.5 * np.nanmax(w)] = 0.0
    rr, cc = np.indices(a.shape)
    x, y = tr @ ((w * cc).sum() / w.sum() + 0.5, (w * rr).sum() / w.sum() + 0.5)
    lo, la = transform_xy([x], [y], crs, "EPSG:4326")
    proj = make_model(scene, "rcd").ground_to_image(to_ecef(lo, la, h[:1]))
    assert abs(proj.line[0] - 200) < 0.3 and abs(proj.column[0] - 150) < 0.3
    # beta0 = DN^2 / A with A = 100 from the LUT: 1000^2 / 100 away from the target
    assert abs(np.nanmedian(a) - 1e4) < 1.0 and "calibration vectors" in tags["SARGEO_RADIOMETRY"]


def test_rcm_and_iceye_doppler_centroids_in_range():
    """The annotated Doppler centroid polynomials (in two-way range time) as sargeo Dopplers
    in slant range: the same values at the same ranges."""
    doc = rcm.RcmDoc(RCM_DIRS[0] / "metadata" / "product.xml")
    n = doc.root.find("dopplerCentroid/dopplerCentroidEstimate")
    tau0 = doc.float("dopplerCentroidReferenceTime", n)
    c = doc.floats("dopplerCentroidCoefficients", n)
    (_, dop), = rcm.read_doppler_centroid(RCM_DIRS[0])
    tau = tau0 + np.array([-3e-5, 0.0, 4e-5])
    assert np.allclose(dop.hz(0.5 * SPEED_OF_LIGHT * tau),
                       np.polynomial.polynomial.polyval(tau - tau0, c), rtol=1e-12, atol=1e-9)
    assert read_scene(RCM_DIRS[0]).doppler.is_zero
    est = iceye.read_doppler_centroid(ICEYE_XMLS[0])
    x = iceye._Xml(ICEYE_XMLS[0])
    node = x.doc.root.find("Doppler_Centroid_Coefficients/dc_coefficients_list")
    tau0 = x.doc.float("reference_pixel_time", node)
    cc = x._coefficients(node, "dc")
    tau = tau0 + np.array([-2e-5, 1e-5])
    assert len(est) == 9
    assert np.allclose(est[0][1].hz(0.5 * SPEED_OF_LIGHT * tau),
                       np.polynomial.polynomial.polyval(tau - tau0, cc), rtol=1e-12)


# -- ICEYE ----------------------------------------------------------------------------------

CORNERS = ("coord_first_near", "coord_first_far", "coord_last_near", "coord_last_far")


def _coords(xml, names=CORNERS):
    doc = iceye._Xml(xml)
    c = np.array([doc.floats(n) for n in names])
    # (1-based pixel, 1-based line, latitude, longitude)
    return c[:, 1] - 1.0, c[:, 0] - 1.0, c[:, 2], c[:, 3], doc


def test_iceye_corners_at_their_sea_surface():
    """The four corners (at sea: their height is the EGM96 geoid's, 0.06-1.1 m) within
    1 px (the annotated tropo delay is in the range times already). The centre
    line too (its column is not checked: the centre lies on the island's terrain)."""
    from sargeo.geoid import resolve, undulation
    xml = ICEYE_XMLS[0]
    line, col, lat, lon, doc = _coords(xml)
    n = undulation(lon, lat, resolve("egm96"))
    scene = read_scene(xml)
    proj = make_model(scene, "rd").ground_to_image(to_ecef(lon, lat, n))
    assert np.max(np.abs(proj.line - line)) < 1.0 and np.max(np.abs(proj.column - col)) < 1.0
    cl, cc, clat, clon, _ = _coords(xml, ("coord_center",))
    pc = make_model(scene, "rd").ground_to_image(
        to_ecef(clon, clat, [doc.float("avg_scene_height")]))
    assert abs(pc.line[0] - cl[0]) < 2.0


def test_iceye_tropo_delay_is_not_applied_a_second_time():
    """ICEYE's metadata says the tropo delay "has been applied" in the range times: reading
    with or without propagation corrections gives the same range axis, and the corners at
    their sea-surface heights land within 1 px with it (they would be 3.4-3.9 px off with
    the delay taken out again)."""
    from sargeo.geoid import resolve, undulation
    xml = ICEYE_XMLS[0]
    line, col, lat, lon, doc = _coords(xml)
    assert doc.float("tropo_range_delay") > 1.0          # the fixture has one (2.55 m)
    on, off = read_scene(xml), read_scene(xml, propagation=False)
    assert on.image.near_range_m == off.image.near_range_m
    assert on.image.range_delay_m == 0.0
    n = undulation(lon, lat, resolve("egm96"))
    proj = make_model(on, "rd").ground_to_image(to_ecef(lon, lat, n))
    assert np.max(np.abs(proj.column - col)) < 1.0
    # the delay taken out again would be visible: it moves the columns by delay * dc/dr
    dcdr = on.image.dcolumn_drange(proj.range_m, proj.time_s)
    assert np.min(np.abs(doc.float("tropo_range_delay") * dcdr)) > 3.0


def _rpc(doc, lon, lat, h):
    """(line, sample) of the product's RPC (RPC00B term order, 0-based pixel centres)."""
    g = lambda k: doc.float("RPC/" + k)  # noqa: E731
    L = (lon - g("LONG_OFF")) / g("LONG_SCALE")
    P = (lat - g("LAT_OFF")) / g("LAT_SCALE")
    H = (h - g("HEIGHT_OFF")) / g("HEIGHT_SCALE")
    t = np.stack([np.ones_like(L), L, P, H, L * P, L * H, P * H, L * L, P * P, H * H, P * L * H,
                  L ** 3, L * P * P, L * H * H, L * L * P, P ** 3, P * H * H, L * L * H,
                  P * P * H, H ** 3])
    c = {k: doc.floats("RPC/" + k) for k in ("LINE_NUM_COEFF", "LINE_DEN_COEFF",
                                              "SAMP_NUM_COEFF", "SAMP_DEN_COEFF")}
    line = (c["LINE_NUM_COEFF"] @ t) / (c["LINE_DEN_COEFF"] @ t) * g("LINE_SCALE") + \
        g("LINE_OFF")
    samp = (c["SAMP_NUM_COEFF"] @ t) / (c["SAMP_DEN_COEFF"] @ t) * g("SAMP_SCALE") + \
        g("SAMP_OFF")
    return line, samp


@pytest.mark.parametrize("height", ["zero", "average"])
def test_iceye_ground_to_image_equals_the_rpc_over_the_image(height):
    """A 15 x 15 grid over the whole image -> ground at the height -> image by the RPC:
    within 0.15 lines and 0.01 samples (with the range axis as annotated; its
    height terms are poor away from the scene height, hence the two heights near it)."""
    from sargeo.projection import image_to_ground
    xml = ICEYE_XMLS[0]
    doc = iceye._Xml(xml)
    scene = read_scene(xml)
    model = make_model(scene, "rd")
    ll, cc = np.meshgrid(np.linspace(0, scene.image.lines - 1, 15),
                         np.linspace(0, scene.image.columns - 1, 15))
    ll, cc = ll.ravel(), cc.ravel()
    h = 0.0 if height == "zero" else doc.float("avg_scene_height")
    sol = image_to_ground(model, ll, cc, height=h)
    assert sol.converged.all()
    lon, lat, hh = from_ecef(sol.ecef)
    rl, rs = _rpc(doc, lon, lat, hh)
    assert np.max(np.abs(rl - ll)) < 0.15 and np.max(np.abs(rs - cc)) < 0.01


def test_iceye_hdf5_slc_reads_the_same_items(tmp_path):
    """An SLC HDF5 written from the fixture's items (ICEYE's HDF5 layout: the items as root
    datasets, the orbit as arrays): its slant-range grid and orbit are those items."""
    h5py = pytest.importorskip("h5py")
    xml = ICEYE_XMLS[0]
    doc = iceye._Xml(xml)
    vecs = doc.doc.root.findall("Orbit_State_Vectors/orbit_vector")
    f = tmp_path / "ICEYE_SLC.h5"
    with h5py.File(f, "w") as h:
        for k in ("satellite_name", "product_name", "look_side", "zerodoppler_start_utc",
                  "acquisition_mode", "data_orientation"):
            h[k] = np.bytes_(doc.text(k))
        h["product_level"] = np.bytes_("SLC")
        for k in ("number_of_azimuth_samples", "number_of_range_samples",
                  "azimuth_time_interval", "first_pixel_time", "range_sampling_rate",
                  "carrier_frequency", "calibration_factor", "tropo_range_delay",
                  "azimuth_spacing"):
            h[k] = doc.float(k)
        h["state_vector_time_utc"] = np.array([[np.bytes_(v.findtext("time"))] for v in vecs])
        for a in ("posX", "posY", "posZ", "velX", "velY", "velZ"):
            h[a] = np.array([float(v.findtext(a)) for v in vecs])
        h["s_i"] = np.zeros((2, 2), np.int16)
        h["s_q"] = np.zeros((2, 2), np.int16)
    assert iceye.is_product(f)
    scene = read_scene(f)
    im = scene.image
    assert im.ground_range is None and im.lines == int(doc.float("number_of_azimuth_samples"))
    c = SPEED_OF_LIGHT
    assert abs(im.near_range_m - 0.5 * c * doc.float("first_pixel_time")) < 1e-6
    assert abs(im.range_pixel_m - 0.5 * c / doc.float("range_sampling_rate")) < 1e-12
    assert scene.trajectory.times_s.size == len(vecs)
    assert scene.calibration.beta0_scale == doc.float("calibration_factor")
    assert scene.radar.look_side == "left" and scene.raster is None


# -- Capella --------------------------------------------------------------------------------

def _target(path):
    d = json.loads(Path(path).read_text())
    im = d["collect"]["image"]
    return np.array(im["center_pixel"]["target_position"]), im


@pytest.mark.parametrize("path", CAPELLA_JSONS, ids=lambda p: p.name.split("_")[2])
def test_capella_scene_centre_target_projects_to_the_centre(path):
    """The scene-centre target -> the centre pixel (rows // 2, columns // 2) within 0.01 px,
    at the time of that pixel within 1e-5 s, at the range |target - ARP(t)| within 0.05 m,
    the ARP taken independently of sargeo's interpolation (a cubic Hermite spline through the
    state vectors; the product's own polynomial for PFA)."""
    from scipy.interpolate import CubicHermiteSpline
    scene = read_scene(path)
    x, im = _target(path)
    model = make_model(scene, "rd")
    proj = model.ground_to_image(x[None])
    assert proj.valid.all()
    assert abs(proj.line[0] - im["rows"] // 2) < 0.01
    assert abs(proj.column[0] - im["columns"] // 2) < 0.01
    t_centre = np.ravel(model.image_times(np.array([im["rows"] // 2]),
                                          np.array([im["columns"] // 2]))[0])
    assert abs(proj.time_s[0] - t_centre[0]) < 1e-5
    geo = im["image_geometry"]
    if geo["type"] == "pfa":
        assert scene.sicd is not None and scene.sicd.transposed
        arp = np.array([np.polynomial.polynomial.polyval(
            proj.time_s[0], geo["antenna_reference_point_polynomial"][a]["coefficients"])
            for a in "xyz"])
        assert abs(proj.time_s[0] - geo["center_of_aperture"]["time"]) < 1e-9
    else:
        assert scene.sicd is None
        d = json.loads(Path(path).read_text())["collect"]
        epoch = np.datetime64(d["start_timestamp"].rstrip("Z"), "ns")
        sv = d["state"]["state_vectors"]
        ts = np.array([(np.datetime64(s["time"].rstrip("Z"), "ns") - epoch)
                       / np.timedelta64(1, "ns") * 1e-9 for s in sv])
        spline = CubicHermiteSpline(ts, [s["position"] for s in sv],
                                    [s["velocity"] for s in sv], extrapolate=True)
        arp = spline(proj.time_s[0])
        assert abs(geo["range_to_first_sample"] + proj.column[0] * geo["delta_range_sample"]
                   - proj.range_m[0]) < 1e-6
    assert abs(proj.range_m[0] - np.linalg.norm(x - arp)) < 0.05


def test_capella_calibration_is_the_scale_factor_squared():
    for path in CAPELLA_JSONS:
        _, im = _target(path)
        scene = read_scene(path)
        f = scene.calibration.factor("beta0", np.array([0.0, 10.0]), np.array([0.0, 7.0]))
        assert np.allclose(f, im["scale_factor"] ** 2, rtol=1e-15)


def _edit_capella(tmp_path, path, change):
    d = json.loads(Path(path).read_text())
    change(d)
    f = tmp_path / Path(path).name
    f.write_text(json.dumps(d))
    return f


def test_capella_doppler_polynomial_in_range_and_time(tmp_path):
    """A range-only Doppler polynomial (absolute range, as Capella writes it) becomes the
    scene's Doppler exactly; a time-varying one is refused, naming the key."""
    path = next(p for p in CAPELLA_JSONS if "_SM_" in p.name)
    key = "doppler_centroid_polynomial"

    def rng(d):
        c = np.zeros((4, 4))
        c[0, 0], c[0, 1] = 30.0, 2e-5
        d["collect"]["image"]["image_geometry"][key]["coefficients"] = c.tolist()
    scene = read_scene(_edit_capella(tmp_path, path, rng))
    r = np.array([733000.0, 734500.0])
    assert np.allclose(scene.doppler.hz(r), 30.0 + 2e-5 * r, rtol=1e-12)

    def tim(d):
        c = np.zeros((4, 4))
        c[1, 0] = 5.0
        d["collect"]["image"]["image_geometry"][key]["coefficients"] = c.tolist()
    with pytest.raises(InputError, match=key):
        read_scene(_edit_capella(tmp_path, path, tim))


# -- bad input ------------------------------------------------------------------------------

def _pts(tmp_path):
    p = tmp_path / "p.csv"
    p.write_text("id,x,y,z\nA,79.4,30.5,3000.0\n")
    return p


def test_a_product_folder_without_its_xml_exits_2_naming_it(tmp_path, capsys):
    folder = tmp_path / "RCM2_SOMETHING_GRD"
    (folder / "metadata").mkdir(parents=True)
    (folder / "imagery").mkdir()
    code, _, err = run(capsys, "project", folder, "--to", "image", "--points", _pts(tmp_path),
                       "--out", tmp_path / "o.csv")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert "metadata/product.xml" in lines[0] and folder.name in lines[0]
    code, _, err = run(capsys, "ortho", folder, "--dem", tmp_path / "x.tif", "--out",
                       tmp_path / "o.tif")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "product.xml" in err


@pytest.mark.parametrize("product, field", [("rcm", "productType"), ("iceye", "product_level"),
                                            ("capella", "image_geometry.type")])
def test_an_unknown_product_type_exits_2_naming_the_field(tmp_path, capsys, product, field):
    if product == "rcm":
        target = _copy_rcm(tmp_path, lambda s: s.replace("<productType>GRD<",
                                                         "<productType>XYZ<"))
    elif product == "iceye":
        target = tmp_path / ICEYE_XMLS[0].name
        target.write_text(ICEYE_XMLS[0].read_text().replace("<product_level>GRD<",
                                                            "<product_level>XYZ<"))
    else:
        def change(d):
            d["collect"]["image"]["image_geometry"]["type"] = "xyz"
        target = _edit_capella(tmp_path, CAPELLA_JSONS[0], change)
    code, _, err = run(capsys, "project", target, "--to", "image", "--points", _pts(tmp_path),
                       "--out", tmp_path / "o.csv")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert field in lines[0] and "XYZ".lower() in lines[0].lower()
    assert not (tmp_path / "o.csv").exists()


def test_a_geocoded_product_given_to_ortho_exits_2(tmp_path, capsys):
    def change(d):
        d["product_type"] = "GEO"
        d["collect"]["image"]["image_geometry"] = {
            "type": "geotransform", "geotransform": [500000.0, 0.5, 0.0, 4e6, 0.0, -0.5],
            "coordinate_system": {"type": "utm", "wkt": "EPSG:32617"}}
    f = _edit_capella(tmp_path, CAPELLA_JSONS[0], change)
    code, _, err = run(capsys, "ortho", f, "--dem", tmp_path / "dem.tif", "--out",
                       tmp_path / "o.tif")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert "geocoded" in lines[0] and "GEO" in lines[0] and f.name in lines[0]
    assert not (tmp_path / "o.tif").exists()


@pytest.mark.parametrize("content, looks", [
    ('{"software_version": "1", "features": []}', "JSON object with keys software_version"),
    ('<?xml version="1.0"?><gml:Foo xmlns:gml="http://www.opengis.net/gml"/>', "root <Foo>"),
    (b"PK\x03\x04" + b"\x00" * 40, "zip archive"),
    (b"\x89HDF\r\n\x1a\n", "HDF5"),
    (b"II*\x00" + b"\x00" * 40, "TIFF"),
])
def test_an_unknown_file_says_what_it_looks_like(tmp_path, capsys, content, looks):
    f = tmp_path / "thing.dat"
    if isinstance(content, bytes):
        if content.startswith(b"\x89HDF"):
            h5py = pytest.importorskip("h5py")
            with h5py.File(f, "w") as h:
                h["foo"] = 1
        else:
            f.write_bytes(content)
    else:
        f.write_text(content)
    code, _, err = run(capsys, "project", f, "--to", "image", "--points", _pts(tmp_path),
                       "--out", tmp_path / "o.csv")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert "not a product sargeo reads" in lines[0] and looks in lines[0]
    assert "supported are" in lines[0] and "Capella" in lines[0] and f.name in lines[0]


def _crop_capella(tmp_path, path, half=60):
    """A copy of a Capella product cut to 2 half x 2 half pixels around its centre pixel
    (the grid moved accordingly), with a synthetic GeoTIFF beside it: 1000 everywhere, a
    target of 60000 at the centre pixel (half, half) in a ring of 30000."""
    import rasterio
    d = json.loads(Path(path).read_text())
    im = d["collect"]["image"]
    g = im["image_geometry"]
    l0, c0 = im["rows"] // 2 - half, im["columns"] // 2 - half
    if g["type"] == "pfa":
        r, c = g["scene_reference_point_row_col"]
        g["scene_reference_point_row_col"] = [r - c0, c - l0]   # grid row = range = column
    else:
        epoch = np.datetime64(g["first_line_time"].rstrip("Z"), "ns")
        t = epoch + np.timedelta64(int(round(l0 * g["delta_line_time"] * 1e9)), "ns")
        g["first_line_time"] = np.datetime_as_string(t, unit="ns") + "Z"
        g["range_to_first_sample"] += c0 * g["delta_range_sample"]
    im["rows"] = im["columns"] = 2 * half
    f = tmp_path / Path(path).name
    f.write_text(json.dumps(d))
    img = np.full((2 * half, 2 * half), 1000.0 + 0j, np.complex64)
    img[half - 1:half + 2, half - 1:half + 2] = 30000
    img[half, half] = 60000
    with rasterio.open(tmp_path / (f.name[:-len("_extended.json")] + ".tif"), "w",
                       driver="GTiff", width=2 * half, height=2 * half, count=1,
                       dtype="complex64") as ds:
        ds.write(img[None])
    return f


@pytest.mark.parametrize("path", CAPELLA_JSONS, ids=lambda p: p.name.split("_")[2])
def test_capella_ortho_of_a_synthetic_crop_puts_the_target_back(tmp_path, capsys, path):
    """ortho (beta0) of a 120 x 120 crop around the centre: the centre target is the bright
    pixel; the bright blob's centroid lies within 0.3 m of the target, the background is
    s^2 DN^2."""
    import rasterio
    from sargeo.geodesy import transform_xy
    f = _crop_capella(tmp_path, path)
    scene = read_scene(f)
    x, im = _target(path)
    assert scene.raster is not None and scene.image.lines == 120
    proj = make_model(scene, "rd").ground_to_image(x[None])
    assert abs(proj.line[0] - 60) < 0.01 and abs(proj.column[0] - 60) < 0.01
    lon, lat, h = from_ecef(x[None])
    dem = tmp_path / "dem.tif"
    _flat_dem(dem, float(lon[0]), float(lat[0]), float(h[0]), half_deg=0.01)
    out = tmp_path / "ortho.tif"
    code, _, err = run(capsys, "ortho", f, "--dem", dem, "--resolution", "0.25", "--out", out,
                       "--radiometry", "beta0")
    assert code == 0, err
    with rasterio.open(out) as ds:
        a = ds.read(1)
        tr, crs = ds.transform, ds.crs
    # the centroid of the bright blob (weights: power above the background)
    w = np.where(np.isfinite(a), a - np.nanmedian(a), 0.0)
    w[w < 0.5 * np.nanmax(w)] = 0.0
    rr, cc = np.indices(a.shape)
    xo, yo = tr @ ((w * cc).sum() / w.sum() + 0.5, (w * rr).sum() / w.sum() + 0.5)
    xt, yt = transform_xy(lon, lat, "EPSG:4326", crs)
    assert np.hypot(xo - xt[0], yo - yt[0]) < 0.3
    assert abs(np.nanmedian(a) / (im["scale_factor"] ** 2 * 1e6) - 1.0) < 1e-3


def test_capella_geotiff_with_its_metadata_is_a_scene(tmp_path):
    """The GeoTIFF alone (its TIFFTAG_IMAGEDESCRIPTION holds the JSON) reads as the JSON
    does, with itself as the raster."""
    import rasterio
    path = next(p for p in CAPELLA_JSONS if "_SM_" in p.name)
    tif = tmp_path / "capella.tif"
    with rasterio.open(tif, "w", driver="GTiff", width=4, height=3, count=1,
                       dtype="complex64") as ds:
        ds.write(np.zeros((1, 3, 4), np.complex64))
        ds.update_tags(TIFFTAG_IMAGEDESCRIPTION=path.read_text())
    a, b = read_scene(tif), read_scene(path)
    assert a.raster == tif.name and b.raster is None
    assert a.image.lines == b.image.lines and a.image.near_range_m == b.image.near_range_m
    assert np.array_equal(a.trajectory.positions_m, b.trajectory.positions_m)
