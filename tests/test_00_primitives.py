"""Layer 0: geodesy, trajectory interpolation (SPEC 2), scene validation (SPEC 7)."""

import json

import numpy as np
import pyproj
import pytest

from sargeo import kernels, synthetic, trajectory
from sargeo.errors import InputError
from sargeo.geodesy import from_ecef, geodetic, geodetic_to_ecef, to_ecef
from sargeo.io.scene_json import read_scene, scene_to_dict, write_scene


def test_geodetic_kernel_matches_pyproj(rng):
    lat = rng.uniform(-89.9, 89.9, 2000)
    lon = rng.uniform(-180, 180, 2000)
    h = rng.uniform(-500, 900e3, 2000)
    tr = pyproj.Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)
    xyz = np.stack(tr.transform(lon, lat, h), axis=1)
    g = geodetic(xyz)
    assert np.abs(np.degrees(g[:, 0]) - lat).max() < 1e-9
    assert np.abs(np.degrees(g[:, 1]) - lon).max() < 1e-9
    assert np.abs(g[:, 2] - h).max() < 1e-5
    back = geodetic_to_ecef(g[:, 0], g[:, 1], g[:, 2])
    assert np.abs(back - xyz).max() < 1e-5


def test_ellipsoid_normal_is_the_geodetic_normal(rng):
    xyz = geodetic_to_ecef(np.radians(rng.uniform(-80, 80, 500)),
                           np.radians(rng.uniform(-180, 180, 500)), rng.uniform(0, 800e3, 500))
    g = geodetic(xyz)
    for p, (la, lo, _) in zip(xyz, g):
        u = kernels.ellipsoid_normal(*p)
        want = [np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)]
        assert np.abs(np.array(u) - want).max() < 1e-11


def test_crs_round_trip_projected_and_geographic(rng):
    lon = rng.uniform(112.9, 113.1, 50)
    lat = rng.uniform(34.3, 34.5, 50)
    h = rng.uniform(200, 500, 50)
    x = to_ecef(lon, lat, h)
    e, n, z = from_ecef(x, "EPSG:32649")  # UTM 49N, 2D: z is ellipsoidal height
    x2 = to_ecef(e, n, z, "EPSG:32649")
    assert np.abs(x2 - x).max() < 1e-6


def _lagrange_reference(times, values, t):
    """Independent 8-point Lagrange in extended precision (SPEC 2 window rule)."""
    n = times.size
    j = min(np.searchsorted(times, t, side="right") - 1, n - 2)
    s = int(np.clip(j - 3, 0, n - 8))
    tw = times[s:s + 8].astype(np.longdouble)
    y = values[s:s + 8].astype(np.longdouble)
    t = np.longdouble(t)
    out = np.zeros(values.shape[1], dtype=np.longdouble)
    for k in range(8):
        w = np.longdouble(1)
        for q in range(8):
            if q != k:
                w *= (t - tw[q]) / (tw[k] - tw[q])
        out += w * y[k]
    return out.astype(float)


def test_trajectory_interpolation_is_spec_lagrange(rng):
    sc = synthetic.spaceborne_scene()
    tr = sc.trajectory
    t = np.concatenate([rng.uniform(tr.times_s[0], tr.times_s[-1], 300), tr.times_s[[0, 5, -1]]])
    p, v, _ = trajectory.interpolate(tr, t)
    for k, ti in enumerate(t):
        assert np.abs(p[k] - _lagrange_reference(tr.times_s, tr.positions_m, ti)).max() < 1e-6
        assert np.abs(v[k] - _lagrange_reference(tr.times_s, tr.velocities_mps, ti)).max() < 1e-9
    # and it reproduces the analytic orbit it sampled (10 s spacing) to a millimetre
    pt, vt = synthetic.orbit_track(t, u0_deg=40.0)
    assert np.abs(p - pt).max() < 1e-3
    assert np.abs(v - vt).max() < 1e-5


def test_acceleration_is_derivative_of_velocity_interpolant():
    sc = synthetic.spaceborne_scene()
    t = np.array([-41.7, 15.3, 55.0])
    h = 1e-3
    _, vp, _ = trajectory.interpolate(sc.trajectory, t + h)
    _, vm, _ = trajectory.interpolate(sc.trajectory, t - h)
    _, _, a = trajectory.interpolate(sc.trajectory, t)
    assert np.abs((vp - vm) / (2 * h) - a).max() < 1e-8


def test_short_trajectory_and_outside_span_is_nan():
    sc = synthetic.spaceborne_scene()
    tr = sc.trajectory
    from sargeo.scene import Trajectory
    short = Trajectory(tr.times_s[:4], tr.positions_m[:4], tr.velocities_mps[:4])
    p, _, _ = trajectory.interpolate(short, [tr.times_s[1] + 1.0, tr.times_s[0] - 1.0])
    assert np.all(np.isfinite(p[0])) and np.all(np.isnan(p[1]))


@pytest.fixture
def scene_file(tmp_path):
    path = tmp_path / "s.json"
    write_scene(path, synthetic.airborne_scene(lines=2000, columns=3000,
                                               attitude_deg=(-0.785, -3.44)))
    return path


def test_scene_json_round_trip(scene_file):
    sc = read_scene(scene_file)
    assert sc.image.lines == 2000 and sc.radar.look_side == "right"
    assert np.allclose(np.degrees(sc.attitude.yaw_rad), -3.44)
    assert scene_to_dict(sc) == json.loads(scene_file.read_text())


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d.update(colour="red"), "colour"),
    (lambda d: d["image"].update(lines=-5), "image.lines"),
    (lambda d: d["radar"].update(look_side="up"), "radar.look_side"),
    (lambda d: d["radar"].update(wavelength_m=float("nan")), "radar.wavelength_m"),
    (lambda d: d["trajectory"]["times_s"].reverse(), "trajectory.times_s"),
    (lambda d: d["trajectory"]["positions_m"].pop(), "trajectory.positions_m"),
    (lambda d: d["doppler"].pop("coefficients_hz"), "doppler.coefficients_hz"),
    (lambda d: d.update(format="sargeo-scene/9"), "format"),
    (lambda d: d.update(epoch="yesterday"), "epoch"),
])
def test_scene_validation_names_file_and_field(scene_file, mutate, field):
    d = json.loads(scene_file.read_text())
    mutate(d)
    scene_file.write_text(json.dumps(d))
    with pytest.raises(InputError) as exc:
        read_scene(scene_file)
    assert str(scene_file) in str(exc.value)
    assert field in str(exc.value)


def test_finite_indices_are_the_ranked_finite_entries():
    from sargeo import ortho_kernels
    rng = np.random.default_rng(0)
    for trial in range(50):
        a = rng.random(int(rng.integers(1, 5000)))     # (blocks of 1024 entries)
        a[rng.random(a.size) < rng.random()] = np.nan
        a[rng.random(a.size) < 0.01] = np.inf
        idx = np.flatnonzero(np.isfinite(a))
        counts = ortho_kernels.finite_counts(a)
        assert counts[-1] == idx.size
        if idx.size:
            ranks = rng.integers(0, idx.size, 64)
            np.testing.assert_array_equal(ortho_kernels.finite_indices(a, counts, ranks),
                                          idx[ranks])


def _lut_reference(nr, nc, nodes, dem, off, levels, lines, columns, rows, cols):
    """interpolated_lut's definition in numpy: node layers bilinear to every pixel, the DEM
    bilinear at the interpolated index, the quadratic in height through the three levels."""
    from scipy.interpolate import RegularGridInterpolator
    rr, cc = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    pts = np.stack([rr.ravel(), cc.ravel()], axis=1)
    lay = [RegularGridInterpolator((nr, nc), nodes[k])(pts).reshape(rows, cols) for k in range(8)]
    x, y = lay[0], lay[1]
    inside_dem = (x >= 0) & (y >= 0) & (x <= dem.shape[1] - 1) & (y <= dem.shape[0] - 1)
    h = np.full((rows, cols), np.nan)
    h[inside_dem] = RegularGridInterpolator(
        (np.arange(dem.shape[0]), np.arange(dem.shape[1])), dem)(
        np.stack([y[inside_dem], x[inside_dem]], axis=1))
    h = h + off
    h0, h1, h2 = levels
    w0 = (h - h1) * (h - h2) / ((h0 - h1) * (h0 - h2))
    w1 = (h - h0) * (h - h2) / ((h1 - h0) * (h1 - h2))
    w2 = (h - h0) * (h - h1) / ((h2 - h0) * (h2 - h1))
    ln = w0 * lay[2] + w1 * lay[3] + w2 * lay[4]
    cl = w0 * lay[5] + w1 * lay[6] + w2 * lay[7]
    ok = (ln >= -0.5) & (ln <= lines - 0.5) & (cl >= -0.5) & (cl <= columns - 0.5)
    return np.where(ok, ln, np.nan), np.where(ok, cl, np.nan)


@pytest.mark.parametrize("serial", [True, False])
def test_interpolated_lut_against_its_definition(serial):
    """The compiled per-pixel geometry interpolation equals its definition in numpy (scipy's
    interpolators) to 1e-9 px, NaN where the DEM has no height or the position is outside
    the image, for node spacings from 2 to 31 px and tiles of any size."""
    from sargeo import ortho_kernels
    rng = np.random.default_rng(3)
    for trial in range(12):
        step = int(rng.integers(2, 32))
        rows, cols = int(rng.integers(3, 300)), int(rng.integers(3, 300))
        nr = np.unique(np.r_[np.arange(0, rows, step), rows - 1])
        nc = np.unique(np.r_[np.arange(0, cols, step), cols - 1])
        dem = 300 + 40 * rng.random((60, 60))
        dem[rng.random(dem.shape) < 0.03] = np.nan
        R, C = np.meshgrid(nr, nc, indexing="ij")
        nodes = np.empty((8, nr.size, nc.size))
        nodes[0] = 1 + C * rng.uniform(0.02, 0.2) + R * 0.01
        nodes[1] = 4 + R * rng.uniform(0.02, 0.2) - C * 0.01
        for k in range(3):
            nodes[2 + k] = rng.uniform(-5, 50) + R * 1.6 + C * 0.1 + 3 * k + rng.normal(0, 0.2, R.shape)
            nodes[5 + k] = rng.uniform(-5, 50) + C * 2.0 - R * 0.05 + 40 * k + rng.normal(0, 0.2, R.shape)
        args = (nr, nc, nodes, dem, 0.7, 290.0, 320.0, 350.0, 400.0, 500.0, rows, cols)
        if serial:
            with kernels.serial_kernels():
                line, col = ortho_kernels.interpolated_lut(*args)
        else:
            line, col = ortho_kernels.interpolated_lut(*args)
        ref_l, ref_c = _lut_reference(nr, nc, nodes, dem, 0.7, (290.0, 320.0, 350.0), 400.0,
                                      500.0, rows, cols)
        both = np.isfinite(ref_l) & np.isfinite(line)
        # NaN alike except where a position within rounding of the image edge is called
        # inside by one and outside by the other
        edge = (np.abs(ref_l + 0.5) < 1e-6) | (np.abs(ref_l - 399.5) < 1e-6) | \
            (np.abs(ref_c + 0.5) < 1e-6) | (np.abs(ref_c - 499.5) < 1e-6)
        assert np.all((np.isfinite(ref_l) == np.isfinite(line)) | edge)
        assert both.sum() > 0.2 * line.size
        np.testing.assert_allclose(line[both], ref_l[both], atol=1e-9, rtol=0)
        np.testing.assert_allclose(col[both], ref_c[both], atol=1e-9, rtol=0)
