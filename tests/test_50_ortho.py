"""Layer 5: orthorectification. Ramps in, (line, column) out: an independent projection of each
output pixel centre (rasterio's own centre convention, pyproj, an analytic DEM plane) must be
what the orthoimage holds; this catches every half-pixel and corner/centre slip."""

import numpy as np
import pyproj
import pytest
import rasterio
from rasterio.transform import from_origin

from sargeo import sensors, geocode, production, synthetic
from sargeo.errors import InputError
from sargeo.geodesy import from_ecef, geodetic_to_ecef, transform_xy, utm_crs
from sargeo.io.raster import read_dem
from sargeo.orientation import SceneCorrection
from sargeo.projection import image_to_ground

LINES, COLS = 1200, 1600
SLOPE_X, SLOPE_Y, H0, DEM_PX = 0.05, -0.03, 300.0, 10.0


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("ortho")
    sc = synthetic.airborne_scene(lines=LINES, columns=COLS, doppler_hz=(-322.0,),
                                  near_range_m=3400.0)
    centre = image_to_ground(sensors.SensorModel(sc, "rd"), [LINES / 2], [COLS / 2],
                             height=H0).ecef
    lon, lat, _ = from_ecef(centre)
    crs = utm_crs(lon[0], lat[0])
    x0, y0 = transform_xy(lon, lat, "EPSG:4326", crs)
    tr = from_origin(float(x0[0]) - 2500, float(y0[0]) + 2500, DEM_PX, DEM_PX)
    cols, rows = np.meshgrid(np.arange(500), np.arange(500))
    h = H0 + SLOPE_X * cols * DEM_PX + SLOPE_Y * rows * DEM_PX
    with rasterio.open(d / "dem.tif", "w", driver="GTiff", width=500, height=500, count=1,
                       dtype="float64", crs=crs.to_wkt(), transform=tr) as ds:
        ds.write(h[None])
    ll, cc = np.meshgrid(np.arange(LINES, dtype=np.float32), np.arange(COLS, dtype=np.float32),
                         indexing="ij")
    with rasterio.open(d / "ramp.tif", "w", driver="GTiff", width=COLS, height=LINES, count=2,
                       dtype="float32", crs=crs.to_wkt(),
                       transform=from_origin(0, 0, 1, 1)) as ds:
        ds.write(np.stack([ll, cc]))
    return d, sc, crs, tr


def expected(model, out_path, crs, dem_tr):
    """(line, column) of every output pixel centre, computed without sargeo's grid code."""
    with rasterio.open(out_path) as ds:
        data = ds.read()
        t = ds.transform
        r, c = np.meshgrid(np.arange(ds.height), np.arange(ds.width), indexing="ij")
        xs, ys = rasterio.transform.xy(t, r.ravel(), c.ravel(), offset="center")
    xs, ys = np.asarray(xs), np.asarray(ys)
    lon, lat = transform_xy(xs, ys, crs, "EPSG:4326")
    # the DEM plane through its pixel centres
    h = H0 + SLOPE_X * (xs - (dem_tr.c + DEM_PX / 2)) + SLOPE_Y * ((dem_tr.f - DEM_PX / 2) - ys)
    p = model.ground_to_image(geodetic_to_ecef(np.radians(lat), np.radians(lon), h))
    return data, p.line.reshape(data.shape[1:]), p.column.reshape(data.shape[1:])


@pytest.mark.parametrize("exact", [False, True], ids=["interpolated", "exact"])
@pytest.mark.parametrize("corrected", [False, True])
def test_ramps_come_out_as_the_geolocation(setup, tmp_path, corrected, exact):
    d, sc, crs, dem_tr = setup
    corr = SceneCorrection(t_ref_s=8.0, a=(3.0, 0.02), b=(-2.0, 0.0), c=(1.0, 0.0),
                           f=(np.radians(0.3), 0.0), g=(np.radians(-0.2), 0.0), dx0_px=0.4,
                           dy0_px=-7.3) if corrected else None
    model = sensors.SensorModel(sc, "rcd", corr)
    dem = read_dem(d / "dem.tif")
    grid = geocode.output_grid(model, dem, 0.7)
    out = tmp_path / "o.tif"
    summary = production.orthorectify(model, d / "ramp.tif", dem, grid, out, "bilinear",
                                 tile_size=300, exact=exact)
    assert summary.max_interpolation_error_px <= 0.01
    data, line, col = expected(model, out, crs, dem_tr)
    inside = (line >= 0) & (line <= LINES - 1) & (col >= 0) & (col <= COLS - 1)
    m = 0.0 if exact else 0.01  # interpolated positions may cross the border by their error
    outside = ~((line >= -0.5 - m) & (line <= LINES - 0.5 + m) & (col >= -0.5 - m)
                & (col <= COLS - 0.5 + m))
    ok = np.isfinite(data[0])
    assert inside.sum() > 0.3 * inside.size
    assert np.all(ok[inside]), "pixels inside the footprint must be data"
    assert not np.any(ok[outside]), "pixels outside the footprint must be nodata"
    el = np.abs(data[0][inside] - line[inside])
    ec = np.abs(data[1][inside] - col[inside])
    assert el.max() < 0.05 and ec.max() < 0.05
    assert el.mean() < 0.01 and ec.mean() < 0.01
    with rasterio.open(out) as ds:
        assert ds.crs is not None and np.isnan(ds.nodata)
        assert ds.overviews(1), "overviews expected"
        assert ds.profile["tiled"]


def test_lut_layer_and_partial_dem(setup, tmp_path):
    d, sc, crs, dem_tr = setup
    model = sensors.SensorModel(sc, "rd")
    dem = read_dem(d / "dem.tif")
    # a DEM with a hole: those pixels must be nodata, the rest untouched
    holed = type(dem)(np.ascontiguousarray(dem.heights_m.copy()), dem.transform, dem.crs)
    holed.heights_m[246:254, 246:254] = np.nan
    grid = geocode.output_grid(model, dem, 2.0)
    out = tmp_path / "o.tif"
    production.orthorectify(model, d / "ramp.tif", holed, grid, out, "nearest", layers=("lut",))
    frac, cov = geocode.coverage(model, grid, holed)
    assert 0 < cov < 1
    data, line, col = expected(model, out, crs, dem_tr)
    assert data.shape[0] == 4
    ok = np.isfinite(data[2])
    # the interpolated geometry is checked to 0.01 px per tile (nodes spaced for 0.003 px)
    assert np.abs(data[2][ok] - line[ok]).max() < 0.01
    assert np.abs(data[3][ok] - col[ok]).max() < 0.01
    # nearest neighbour: an integer ramp value of a pixel within half a pixel (OpenCV rounds
    # map positions to 1/32 px)
    assert np.all(data[0][ok] == np.round(data[0][ok]))
    assert np.abs(data[0][ok] - line[ok]).max() <= 0.5 + 1 / 32


def test_bad_inputs(setup, tmp_path):
    d, sc, crs, _ = setup
    model = sensors.SensorModel(sc, "rd")
    dem = read_dem(d / "dem.tif")
    grid = geocode.output_grid(model, dem, 2.0)
    wrong = tmp_path / "wrong.tif"
    with rasterio.open(wrong, "w", driver="GTiff", width=10, height=10, count=1,
                       dtype="float32") as ds:
        ds.write(np.zeros((1, 10, 10), np.float32))
    with pytest.raises(InputError, match="lines x"):
        production.orthorectify(model, wrong, dem, grid, tmp_path / "x.tif")
    far = geocode.output_grid(model, dem, 2.0, bounds=(100000.0, 100000.0, 101000.0, 101000.0))
    with pytest.raises(InputError, match="overlap"):
        production.orthorectify(model, d / "ramp.tif", dem, far, tmp_path / "y.tif")
    assert not (tmp_path / "x.tif").exists() and not (tmp_path / "y.tif").exists()
    with pytest.raises(InputError):
        production.orthorectify(model, tmp_path / "missing.tif", dem, grid, tmp_path / "z.tif")


def test_ortho_of_a_rendered_scene_lands_on_the_reflectivity_truth(setup, tmp_path):
    """Forward-rendered image (radar pixel -> DEM -> reflectivity) orthorectified backward:
    phase correlation with the reflectivity map on the output grid finds no shift."""
    import cv2
    from sargeo.geodesy import enu_basis, geodetic
    from sargeo.render import reflectivity, render_amplitude
    d, _, crs, dem_tr = setup
    sc = synthetic.airborne_scene(lines=700, columns=800, doppler_hz=(-322.0,),
                                  near_range_m=3500.0)
    model = sensors.SensorModel(sc, "rcd")
    dem = read_dem(d / "dem.tif")
    centre = image_to_ground(model, [350.0], [400.0], dem=dem).ecef[0]
    amp = render_amplitude(model, dem, centre, seed=3, looks=8)
    img = tmp_path / "img.tif"
    with rasterio.open(img, "w", driver="GTiff", width=sc.image.columns, height=sc.image.lines,
                       count=1, dtype="float32", crs=crs.to_wkt(),
                       transform=from_origin(0, 0, 1, 1)) as ds:
        ds.write(amp[None])
    grid = geocode.output_grid(model, dem, 0.5)
    out = tmp_path / "o.tif"
    production.orthorectify(model, img, dem, grid, out)
    with rasterio.open(out) as ds:
        a = ds.read(1)
        t = ds.transform
    r, c = np.meshgrid(np.arange(a.shape[0]), np.arange(a.shape[1]), indexing="ij")
    xs, ys = rasterio.transform.xy(t, r.ravel(), c.ravel(), offset="center")
    lon, lat = transform_xy(np.asarray(xs), np.asarray(ys), crs, "EPSG:4326")
    h = dem.sample_geodetic(lon, lat)
    p = geodetic_to_ecef(np.radians(lat), np.radians(lon), h)
    g0 = geodetic(centre)[0]
    enu = (p - centre) @ enu_basis(g0[0], g0[1]).T
    truth = np.sqrt(reflectivity(enu[:, 0], enu[:, 1], 0)).reshape(a.shape)
    # the largest centred window that is all data
    ok = np.isfinite(a)
    rr, cc = np.flatnonzero(ok.any(1)), np.flatnonzero(ok.any(0))
    r0, r1, c0, c1 = rr[0], rr[-1] + 1, cc[0], cc[-1] + 1
    while not ok[r0:r1, c0:c1].all():
        dr, dc = max(1, (r1 - r0) // 40), max(1, (c1 - c0) // 40)
        r0, r1, c0, c1 = r0 + dr, r1 - dr, c0 + dc, c1 - dc
    win = (slice(r0, r1), slice(c0, c1))
    assert ok[win].all() and a[win].size > 10000
    shift, response = cv2.phaseCorrelate(truth[win].astype(np.float64),
                                         a[win].astype(np.float64))
    assert response > 0.05
    assert np.hypot(*shift) < 0.1, shift


def test_overlapping_scenes_coincide_after_adjustment(tmp_path):
    """Two overlapping simulated scenes (east- and west-flying), images rendered forward with
    their true geometry: orthorectified with the adjusted orientation they coincide within
    0.3 px on their overlap, with the POS orientation they do not."""
    import cv2
    from sargeo import adjustment, simulate
    from sargeo.resection import Priors
    b = simulate.simulate_block(simulate.preset("pair", lines=900, columns=1100,
                                                tie_points=1500), seed=3)
    images = simulate.render_images(b, looks=4)
    paths = []
    for sc, im in zip(b.scenes, images):
        paths.append(tmp_path / f"{sc.id}.tif")
        with rasterio.open(paths[-1], "w", driver="GTiff", width=im.shape[1], height=im.shape[0],
                           count=1, dtype="float32", transform=from_origin(0, 0, 1, 1)) as ds:
            ds.write(im[None])
    n_p = len(b.point_ids)
    known = np.full((n_p, 3), np.nan)
    known[b.known] = b.known_ecef
    prob = adjustment.BlockProblem(b.scenes, b.point_ids, known, np.tile([0.05, 0.05, 0.08],
                                                                        (n_p, 1)),
                                   np.isin(b.point_ids, b.gcp_layouts["15"]), b.meas_point,
                                   b.meas_scene, b.meas_line, b.meas_column,
                                   np.full(b.meas_point.size, 0.5))
    res = adjustment.adjust(prob, adjustment.AdjustmentOptions(self_calibration=True, priors=Priors(
        pos_sigma_m=5.0, pos_drift_sigma_mps=0.05, att_sigma_deg=0.1,
        att_drift_sigma_degps=0.01, cal_sigma_px=20.0)))
    assert res.converged
    dem = simulate.block_dem(b)

    truth = [simulate.truth_model(b, k) for k in range(2)]
    g0 = geocode.output_grid(truth[0], dem, 0.5)
    g1 = geocode.output_grid(truth[1], dem, 0.5, g0.crs)
    x0 = max(g.transform.c for g in (g0, g1))
    x1 = min(g.transform.c + g.width * 0.5 for g in (g0, g1))
    y1 = min(g.transform.f for g in (g0, g1))
    y0 = max(g.transform.f - g.height * 0.5 for g in (g0, g1))
    assert x1 > x0 and y1 > y0, "the scenes must overlap"
    grid = geocode.output_grid(truth[0], dem, 0.5, g0.crs, (x0, y0, x1, y1))

    def ortho_of(k, model):
        out = tmp_path / f"o{k}.tif"
        production.orthorectify(model, paths[k], dem, grid, out)
        with rasterio.open(out) as ds:
            return ds.read(1)

    def shift(a, c):
        ok = np.isfinite(a) & np.isfinite(c)
        rr, cc = np.flatnonzero(ok.any(1)), np.flatnonzero(ok.any(0))
        r0, r1, c0, c1 = rr[0], rr[-1] + 1, cc[0], cc[-1] + 1
        while not ok[r0:r1, c0:c1].all():
            dr, dc = max(1, (r1 - r0) // 40), max(1, (c1 - c0) // 40)
            r0, r1, c0, c1 = r0 + dr, r1 - dr, c0 + dc, c1 - dc
        assert (r1 - r0) * (c1 - c0) > 20000
        s, _ = cv2.phaseCorrelate(a[r0:r1, c0:c1].astype(np.float64),
                                  c[r0:r1, c0:c1].astype(np.float64))
        return np.array(s)

    # each scene's ortho under the true geometry is where that image belongs; the shift of an
    # ortho against it is its misplacement (same image, same radiometry: no bias from the
    # different illumination of east- and west-looking scenes)
    reference = [ortho_of(k, truth[k]) for k in range(2)]

    def misregistration(orientation):
        s = [shift(reference[k], ortho_of(k, sensors.make_model(b.scenes[k], "rcd",
                                                                orientation)))
             for k in range(2)]
        return float(np.hypot(*(s[0] - s[1])))

    adjusted = misregistration(res.orientation)
    pos = misregistration(None)
    print("misregistration adjusted %.3f px, POS %.3f px" % (adjusted, pos))
    # the geometric misregistration of the adjusted pair is about 0.15 px; phase correlation
    # of the textured speckled orthos measures it with about 0.1 px noise
    assert adjusted < 0.3
    assert pos > 10 * adjusted and pos > 0.5


def test_complex_input_stays_complex_or_becomes_amplitude(setup, tmp_path):
    d, sc, crs, dem_tr = setup
    ll, cc = np.meshgrid(np.arange(LINES, dtype=np.float32), np.arange(COLS, dtype=np.float32),
                         indexing="ij")
    slc = tmp_path / "slc.tif"
    with rasterio.open(slc, "w", driver="GTiff", width=COLS, height=LINES, count=1,
                       dtype="complex64", transform=from_origin(0, 0, 1, 1)) as ds:
        ds.write((ll + 1j * cc)[None].astype(np.complex64))
    model = sensors.SensorModel(sc, "rd")
    dem = read_dem(d / "dem.tif")
    grid = geocode.output_grid(model, dem, 1.0)
    out = tmp_path / "c.tif"
    production.orthorectify(model, slc, dem, grid, out)
    data, line, col = expected(model, out, crs, dem_tr)
    assert np.iscomplexobj(data)
    with rasterio.open(out) as ds:          # the gaps are NaN and tagged so, as for real bands
        assert ds.nodata is not None and np.isnan(ds.nodata)
    assert np.isnan(data[0].real).any()
    # nodata is NaN in both parts (nan+0j looked like a value to code that tests the
    # imaginary part or takes a magnitude)
    np.testing.assert_array_equal(np.isnan(data[0].real), np.isnan(data[0].imag))
    inside = (line >= 0) & (line <= LINES - 1) & (col >= 0) & (col <= COLS - 1)
    assert np.abs(data[0].real[inside] - line[inside]).max() < 0.05
    assert np.abs(data[0].imag[inside] - col[inside]).max() < 0.05
    amp = tmp_path / "a.tif"
    production.orthorectify(model, slc, dem, grid, amp, amplitude=True)
    with rasterio.open(amp) as ds:
        a = ds.read(1)
        assert ds.dtypes[0] == "float32"
    ok = np.isfinite(a) & inside
    assert np.abs(a[ok] - np.hypot(line[ok], col[ok])).max() < 0.05


@pytest.mark.parametrize("resampling", ["bilinear", "cubic", "lanczos"])
def test_multilooked_amplitude_of_complex_input_averages_power(setup, tmp_path, resampling):
    """Speckle: a constant amplitude A with an independent random phase per pixel, orthos of
    1.5 m pixels (about 5 x 6 radar pixels each). Multilooked, the pixels are detected first
    (|DN|^2 averaged and resampled as power): the amplitude is A at every output pixel and
    its dB 20 log10 A, whatever the resampling; averaging I + jQ first and taking the
    magnitude after (the old way) averages the phases away (about a fifth of A)."""
    d, sc, crs, dem_tr = setup
    amp = 40.0
    phase = np.random.default_rng(5).uniform(0, 2 * np.pi, (LINES, COLS))
    model = sensors.SensorModel(sc, "rd")
    dem = read_dem(d / "dem.tif")
    grid = geocode.output_grid(model, dem, 1.5)

    def amplitude_and_db(amplitude):
        """The multilooked amplitude and dB orthos of an SLC of ``amplitude`` x e^(i phase)."""
        slc = tmp_path / "speckle.tif"
        with rasterio.open(slc, "w", driver="GTiff", width=COLS, height=LINES, count=1,
                           dtype="complex64", transform=from_origin(0, 0, 1, 1)) as ds:
            ds.write((amplitude * np.exp(1j * phase))[None].astype(np.complex64))
        out = []
        for name, kind in (("a.tif", dict(amplitude=True)), ("db.tif", dict(db=True))):
            production.orthorectify(model, slc, dem, grid, tmp_path / name, multilook=True,
                                    resampling=resampling, **kind)
            with rasterio.open(tmp_path / name) as ds:
                out.append(ds.read(1))
        return out

    a, db = amplitude_and_db(amp)
    ok = np.isfinite(a)
    assert ok.sum() > 0.5 * a.size
    np.testing.assert_array_equal(ok, np.isfinite(db))
    assert np.abs(a[ok] / amp - 1).max() < 1e-5
    assert np.abs(db[ok] - 20 * np.log10(amp)).max() < 1e-4
    # bright scatterers (1 % of the pixels 300 times brighter): cubic and lanczos overshoot
    # the power below 0 beside them, where the bilinear value is taken instead: no holes in
    # the dB ortho, no zero amplitude
    a, db = amplitude_and_db(
        np.where(np.random.default_rng(6).random((LINES, COLS)) < 0.01, 300.0, 1.0))
    np.testing.assert_array_equal(np.isfinite(a), ok)
    np.testing.assert_array_equal(np.isfinite(db), ok)
    assert a[ok].min() > 0


@pytest.mark.parametrize("resampling, multilook, res", [
    ("lanczos", False, 0.3), ("cubic", False, 0.3), ("bilinear", False, 0.3),
    ("lanczos", True, 1.5), ("bilinear", True, 1.5)])
def test_exact_orthos_do_not_depend_on_the_tile_size(setup, tmp_path, resampling, multilook,
                                                     res):
    """With per-pixel geometry (exact) the tiles are only units of work: a random image
    (every pixel independent, so a source window short of the kernel's reach shows at once:
    OpenCV replicates the window's edge) comes out the same with tiles of 96, 128 and 512 px,
    seams included. Lanczos reaches 3 pixels below and 4 above the sample point, cubic 1 and
    2; multilooked, as many boxes."""
    d, sc, crs, dem_tr = setup
    model = sensors.SensorModel(sc, "rd")
    dem = read_dem(d / "dem.tif")
    grid = geocode.output_grid(model, dem, res)
    img = tmp_path / "noise.tif"
    with rasterio.open(img, "w", driver="GTiff", width=COLS, height=LINES, count=1,
                       dtype="float32", transform=from_origin(0, 0, 1, 1)) as ds:
        ds.write(np.random.default_rng(9).uniform(0, 100, (1, LINES, COLS)).astype(np.float32))
    out = {}
    for size in (512, 128, 96):
        production.orthorectify(model, img, dem, grid, tmp_path / f"t{size}.tif",
                                resampling=resampling, multilook=multilook, exact=True,
                                tile_size=size)
        with rasterio.open(tmp_path / f"t{size}.tif") as ds:
            out[size] = ds.read(1)
    ok = np.isfinite(out[512])
    assert ok.sum() > 0.3 * ok.size
    for size in (128, 96):
        np.testing.assert_array_equal(np.isfinite(out[size]), ok)
        # DN of 0..100 noise: a replicated edge pixel moves a value by several DN; 0.01 DN
        # is 1e-4 px of the exact solutions' convergence
        assert np.abs(out[size][ok] - out[512][ok]).max() < 0.01, size


def test_layover_and_shadow_mask_around_a_ridge(tmp_path):
    """An east-west ridge 60 m high on flat ground, seen from the north (an east-flying,
    right-looking scene): shadow lies south of it, layover on and north of it, nothing far
    from it."""
    sc = synthetic.airborne_scene(lines=2000, columns=3000, doppler_hz=(0.0,),
                                  near_range_m=3300.0)
    model = sensors.SensorModel(sc, "rd")
    centre = image_to_ground(model, [1000.0], [1500.0], height=300.0).ecef
    lon, lat, _ = from_ecef(centre)
    crs = utm_crs(lon[0], lat[0])
    x0, y0 = transform_xy(lon, lat, "EPSG:4326", crs)
    n = 400
    tr = from_origin(float(x0[0]) - n * 2.5, float(y0[0]) + n * 2.5, 5.0, 5.0)
    rows = np.arange(n)[:, None] * np.ones((1, n))
    yy = tr.f - (rows + 0.5) * 5.0                    # northing of each DEM row
    ridge_n = float(y0[0])
    h = 300.0 + 60.0 * (np.abs(yy - ridge_n) < 20.0)  # a 40 m wide wall, 60 m high
    with rasterio.open(tmp_path / "dem.tif", "w", driver="GTiff", width=n, height=n, count=1,
                       dtype="float64", crs=crs.to_wkt(), transform=tr) as ds:
        ds.write(h[None])
    img = tmp_path / "img.tif"
    with rasterio.open(img, "w", driver="GTiff", width=3000, height=2000, count=1,
                       dtype="float32", transform=from_origin(0, 0, 1, 1)) as ds:
        ds.write(np.ones((1, 2000, 3000), np.float32))
    dem = read_dem(tmp_path / "dem.tif")
    grid = geocode.output_grid(model, dem, 2.0, crs)
    out = tmp_path / "m.tif"
    production.orthorectify(model, img, dem, grid, out, layers=("mask",))
    with rasterio.open(out) as ds:
        mask = ds.read(2)
        t = ds.transform
    north = t.f - (np.arange(mask.shape[0]) + 0.5) * 2.0
    rel = (north - ridge_n)[:, None] * np.ones((1, mask.shape[1]))
    ok = np.isfinite(mask)
    shadow = ok & (mask >= 2)
    layover = ok & ((mask == 1) | (mask == 3))
    assert shadow.any() and layover.any()
    assert np.all(rel[shadow] < -15.0), "shadow lies behind (south of) the ridge"
    assert np.all(rel[shadow] > -20.0 - 150.0)
    assert np.all(rel[layover] > -25.0), "layover is on or in front of the ridge"
    far = ok & (np.abs(rel) > 250.0)
    assert far.any() and np.all(mask[far] == 0)


def _cint32_vrt(path, ll, cc):
    """A CInt32 raster (rasterio cannot write the type): raw interleaved int32 pairs behind a
    VRT."""
    raw = path.with_suffix(".raw")
    np.stack([ll, cc], -1).astype("<i4").tofile(raw)
    path.write_text(f"""<VRTDataset rasterXSize="{COLS}" rasterYSize="{LINES}">
  <VRTRasterBand dataType="CInt32" band="1" subClass="VRTRawRasterBand">
    <SourceFilename relativetoVRT="1">{raw.name}</SourceFilename>
    <ImageOffset>0</ImageOffset><PixelOffset>8</PixelOffset><LineOffset>{8 * COLS}</LineOffset>
    <ByteOrder>LSB</ByteOrder>
  </VRTRasterBand>
</VRTDataset>""")


@pytest.mark.parametrize("dtype", ["complex_int16", "complex_int32", "complex64", "int16",
                                   "uint16"])
def test_integer_and_complex_integer_rasters_are_read(setup, tmp_path, dtype):
    """Real SLC measurements are CInt16 (CInt32, CFloat32 elsewhere); detected products
    UInt16 or Int16."""
    d, sc, crs, dem_tr = setup
    ll, cc = np.meshgrid(np.arange(LINES), np.arange(COLS), indexing="ij")
    img = tmp_path / "img.tif"
    data = (ll + 1j * cc) if dtype.startswith("complex") else ll
    if dtype == "complex_int32":
        img = tmp_path / "img.vrt"
        _cint32_vrt(img, ll, cc)
    else:
        with rasterio.open(img, "w", driver="GTiff", width=COLS, height=LINES, count=1,
                           dtype=dtype, transform=from_origin(0, 0, 1, 1)) as ds:
            ds.write(data[None].astype(np.complex64 if dtype.startswith("complex") else dtype))
    with rasterio.open(img) as ds:   # rasterio names GDAL's CInt32 complex64
        assert ds.dtypes[0] == (dtype if dtype != "complex_int32" else "complex64")
    model = sensors.SensorModel(sc, "rd")
    dem = read_dem(d / "dem.tif")
    grid = geocode.output_grid(model, dem, 2.0)
    out = tmp_path / "o.tif"
    production.orthorectify(model, img, dem, grid, out, "nearest")
    got, line, col = expected(model, out, crs, dem_tr)
    inside = (line >= 0) & (line <= LINES - 1) & (col >= 0) & (col <= COLS - 1)
    assert inside.sum() > 1000
    assert np.abs(np.real(got[0][inside]) - line[inside]).max() <= 0.5 + 1 / 32
    if dtype.startswith("complex"):
        assert np.iscomplexobj(got)
        assert np.abs(np.imag(got[0][inside]) - col[inside]).max() <= 0.5 + 1 / 32


@pytest.mark.parametrize("kind", ["grd", "iw-slc"])
def test_interpolated_geometry_matches_exact_across_records_and_bursts(tmp_path, kind):
    """Sentinel-1 IW GRD (ground-to-slant records switch along azimuth) and IW SLC (bursts):
    the default interpolated (line, column) equals the exact solution within 0.01 px at every
    cell of a grid over the whole scene on a hilly DEM; interpolating the lines and columns
    themselves crosses the switches (errors of several columns)."""
    import glob
    from sargeo.io.sentinel1 import read_scene
    from .conftest import FIXTURES
    pat = {"grd": "*GRD*", "iw-slc": "*IW_SLC*"}[kind]
    files = sorted(glob.glob(str(FIXTURES / pat / "annotation" / "*.xml")))
    if not files:
        pytest.skip("no Sentinel-1 fixture")
    model = sensors.SensorModel(read_scene(files[0]), "rd")
    lon, lat = geocode.footprint(model, None)
    x0, x1 = lon.min() - 0.3, lon.max() + 0.3
    y0, y1 = lat.min() - 0.3, lat.max() + 0.3
    step = 0.005
    nx, ny = int((x1 - x0) / step) + 1, int((y1 - y0) / step) + 1
    xx, yy = np.meshgrid(np.arange(nx) * step, np.arange(ny) * step)
    h = 1200 + 900 * np.sin(xx * 9.0) * np.cos(yy * 7.0) + 300 * np.sin(xx * 40 + yy * 31)
    with rasterio.open(tmp_path / "dem.tif", "w", driver="GTiff", width=nx, height=ny, count=1,
                       dtype="float32", crs="EPSG:4326",
                       transform=from_origin(x0, y1, step, step)) as ds:
        ds.write(h[None].astype(np.float32))
    dem = read_dem(tmp_path / "dem.tif")
    # fine enough for the interpolation to hold (coarser grids fall back to the exact
    # solution tile by tile); a 24 km wide band across the whole azimuth extent
    res = {"grd": 100.0, "iw-slc": 60.0}[kind]
    full = geocode.output_grid(model, dem, res)
    cx = full.transform.c + full.width * res / 2
    grid = geocode.output_grid(model, dem, res, full.crs,
                             (cx - 12000.0, full.transform.f - full.height * res, cx + 12000.0,
                              full.transform.f))
    worst, cells, interpolated, tiles = 0.0, 0, 0, 0
    for tile in grid.tiles(128):
        fl, fc, checked = geocode.geocode_tile_fast(model, grid, tile, dem)
        tiles += 1
        interpolated += checked > 0    # 0: the tile fell back to the exact solution
        el, ec, _ = geocode.geocode_tile(model, grid, tile, dem)
        both = np.isfinite(fl) & np.isfinite(el)
        cells += int(both.sum())
        if both.any():
            worst = max(worst, float(np.abs(fl[both] - el[both]).max()),
                        float(np.abs(fc[both] - ec[both]).max()))
        # the two agree on what is inside, but for cells at the image border
        assert np.mean(np.isfinite(fl) != np.isfinite(el)) < 0.02
    print(f"{kind}: {cells} cells, {interpolated} of {tiles} tiles interpolated, largest "
          f"difference interpolated - exact {worst:.5f} px")
    assert cells > 50000
    assert interpolated >= 0.5 * tiles, "the interpolation must be what is tested"
    assert worst <= 0.01


def test_near_range_tiles_stay_interpolated_with_a_finer_node_grid(tmp_path):
    """A wide airborne swath (near range 3 km, 20,200 columns): the default node step is set
    for the mid range, and at the near range its interpolation errs by just over 0.01 px;
    the tile is interpolated again with a finer node spacing (not computed exactly, 30x
    slower), and every one of its pixels then equals the exact solution within 0.01 px."""
    from sargeo.geocode import tile as geotile
    sc = synthetic.airborne_scene(lines=16329, columns=20200, doppler_hz=(-322.0,),
                                  near_range_m=3000.0, heading_deg=0.0)
    model = sensors.SensorModel(sc, "rcd")
    centre = image_to_ground(model, [16329 / 2], [20200 / 2], height=330.0).ecef
    lon, lat, _ = from_ecef(centre)
    crs = utm_crs(lon[0], lat[0])
    x0, y0 = transform_xy(lon, lat, "EPSG:4326", crs)
    n = 810
    xx, yy = np.meshgrid(np.arange(n) * 10.0, np.arange(n) * 10.0)
    h = 330 + 40 * np.sin(xx / 400.0) * np.cos(yy / 300.0)
    with rasterio.open(tmp_path / "dem.tif", "w", driver="GTiff", width=n, height=n, count=1,
                       dtype="float32", crs=crs.to_wkt(),
                       transform=from_origin(float(x0[0]) - n * 5, float(y0[0]) + n * 5,
                                             10.0, 10.0)) as ds:
        ds.write(h[None].astype(np.float32))
    dem = read_dem(tmp_path / "dem.tif")
    res = 0.5
    full = geocode.output_grid(model, dem, res)
    cx = full.transform.c + full.width * res / 2
    cy = full.transform.f - full.height * res / 2
    grid = geocode.output_grid(model, dem, res, full.crs,
                               (cx - 2500.0, cy - 2500.0, cx + 2500.0, cy + 2500.0))
    tile = geocode.Tile(0, 0, 512, 512)
    el, ec, _ = geocode.geocode_tile(model, grid, tile, dem)
    assert np.isfinite(el).all() and ec.max() < 0.15 * sc.image.columns   # the near range
    step = geocode.node_step(model, grid)
    _, _, err_default = geotile._interpolated(model, grid, tile, dem, step, 64,
                                              np.random.default_rng(0))
    assert 0.01 < err_default < 0.16      # what the retry is for: a few times the tolerance
    fl, fc, err = geocode.geocode_tile_fast(model, grid, tile, dem)
    assert 0.0 < err <= 0.01              # interpolated (0 would be the exact fallback)
    worst = max(np.abs(fl - el).max(), np.abs(fc - ec).max())
    print(f"default step {step}: checked error {err_default:.4f} px; finer nodes: checked "
          f"{err:.4f} px, every pixel within {worst:.4f} px of the exact solution")
    assert worst <= 0.01



@pytest.fixture(scope="module")
def sample_flat():
    """The ortho sample scene and its DEM's grid (the window the CLI reads) with every height
    350 m, and the same with 400 m spikes (one DEM pixel each) on a lattice."""
    from pathlib import Path
    from sargeo.io import read_scene
    from sargeo.io.raster import Dem
    sample = Path(__file__).resolve().parents[1] / "sample_data" / "ortho"
    model = sensors.make_model(read_scene(sample / "scene.json"), "rcd", None)
    dem = read_dem(sample / "dem.tif", bounds=geocode.dem_window([model]))
    flat = np.full(dem.heights_m.shape, 350.0)
    spiky = flat.copy()
    spiky[5::23, 7::19] = 750.0
    return model, {k: Dem(h, dem.transform, dem.crs) for k, h in
                   (("flat", flat), ("spikes", spiky))}


@pytest.mark.parametrize("kind", ["flat", "spikes"])
@pytest.mark.parametrize("compiled", [False, True], ids=["image_to_ground", "image_to_dem"])
def test_image_to_dem_solves_every_pixel_of_a_flat_or_spiky_dem(sample_flat, kind, compiled):
    """A flat DEM (the start at its height is an exact root, which the bracketed Newton threw
    away by a bisection off the DEM: 53 of 100 points unsolved) and one with spikes
    (bisections of [0, pi/2] landed off the DEM): every point of a grid over the image
    solves, on the DEM surface, back at its pixel."""
    from sargeo.render import image_to_dem
    model, dems = sample_flat
    dem = dems[kind]
    im = model.scene.image
    ll, cc = np.meshgrid(np.linspace(0, im.lines - 1, 61), np.linspace(0, im.columns - 1, 81),
                         indexing="ij")
    ll, cc = ll.ravel(), cc.ravel()
    g = (image_to_dem(model, ll, cc, dem) if compiled
         else image_to_ground(model, ll, cc, dem=dem))
    assert g.converged.all(), f"{(~g.converged).sum()} of {ll.size} points unsolved"
    lon, lat, h = from_ecef(g.ecef)
    np.testing.assert_allclose(h, dem.sample_geodetic(lon, lat), atol=0.01)
    back = model.ground_to_image(g.ecef)
    assert back.valid.all()
    assert np.max(np.hypot(back.line - ll, back.column - cc)) < 1e-3


def test_dem_coverage_of_a_flat_dem_is_the_whole_image(sample_flat):
    """The ortho's 'the DEM covers x % of the image' estimate uses image -> DEM: a flat DEM
    under the whole image covers all of it (it said 62.1 % for the ortho sample)."""
    model, dems = sample_flat
    for dem in dems.values():
        assert geocode.dem_coverage(model, dem).fraction == 1.0


@pytest.mark.parametrize("spike", ["centre_2000", "outside_2000", "centre_32767",
                                   "outside_32767", "centre_3500"])
@pytest.mark.parametrize("compiled", [False, True], ids=["image_to_ground", "image_to_dem"])
def test_image_to_dem_with_a_single_spike_solves_every_other_point(sample_flat, spike,
                                                                   compiled):
    """The flat 350 m DEM with ONE pixel raised: 2000 m at the image centre or at the DEM's
    corner (outside the footprint), an unflagged nodata value 32767, or 3500 m (above the
    sensor). The bracket's high end from the DEM's maximum reached look angles whose ground
    points lie off the DEM (NaN), and a trial point there dropped the point: 21 of 49 unsolved
    at 2000 m, 42 at 32767, all at 3500 m. Every point whose flat-DEM solution is not within
    a few pixels of the spike solves, on the DEM surface, back at its pixel."""
    from sargeo.io.raster import Dem
    from sargeo.render import image_to_dem
    model, dems = sample_flat
    flat = dems["flat"]
    where, value = spike.split("_")
    h = np.array(flat.heights_m, dtype=float, copy=True)
    r, c = (130, 130) if where == "centre" else (0, 0)
    h[r, c] = float(value)
    dem = Dem(h, flat.transform, flat.crs)
    im = model.scene.image
    ll, cc = np.meshgrid(np.linspace(0, im.lines - 1, 7), np.linspace(0, im.columns - 1, 7),
                         indexing="ij")
    ll, cc = ll.ravel(), cc.ravel()
    solve = (lambda d: image_to_dem(model, ll, cc, d)) if compiled else (
        lambda d: image_to_ground(model, ll, cc, dem=d))
    g0 = solve(flat)
    assert g0.converged.all()
    # the flat solutions' DEM pixel (row, column); those within 3 pixels of the spike may
    # rightly meet its flanks (or miss it) and are not judged
    lon0, lat0, _ = from_ecef(g0.ecef)
    x, y = transform_xy(lon0, lat0, pyproj.CRS.from_epsg(4326), flat.crs)
    col, row = flat.index_of(x, y)
    judged = np.hypot(row - r, col - c) > 3
    assert judged.sum() >= 45
    g = solve(dem)
    bad = judged & ~g.converged
    assert not bad.any(), f"{bad.sum()} of {judged.sum()} points unsolved"
    lon, lat, hh = from_ecef(g.ecef[judged])
    np.testing.assert_allclose(hh, dem.sample_geodetic(lon, lat), atol=0.01)
    back = model.ground_to_image(g.ecef[judged])
    assert back.valid.all()
    assert np.max(np.hypot(back.line - ll[judged], back.column - cc[judged])) < 1e-3
