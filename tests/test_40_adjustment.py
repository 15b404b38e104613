"""Layer 4: block adjustment on simulated blocks (truth recovery, statistics, robustness)."""


import numpy as np
import pytest

from sargeo import adjustment, sensors, simulate
from sargeo.errors import SolverError
from sargeo.geodesy import enu_basis, geodetic
from sargeo.orientation import group_reference_time
from sargeo.resection import Priors

WEAK = Priors(pos_sigma_m=100.0, pos_drift_sigma_mps=10.0, att_sigma_deg=5.0,
              att_drift_sigma_degps=1.0, vel_sigma_mps=10.0, cal_sigma_px=1000.0)
POS = Priors(pos_sigma_m=5.0, pos_drift_sigma_mps=0.05, att_sigma_deg=0.1,
             att_drift_sigma_degps=0.01, cal_sigma_px=20.0)


@pytest.fixture(scope="module")
def block():
    return simulate.simulate_block(simulate.preset("small"), seed=7)


def problem_of(b, layout="5", meas=None, sigma_px=0.5):
    n_p = len(b.point_ids)
    known = np.full((n_p, 3), np.nan)
    known[b.known] = b.known_ecef
    ctrl = np.isin(b.point_ids, b.gcp_layouts[layout])
    mp, ms, ml, mc = meas if meas is not None else (b.meas_point, b.meas_scene, b.meas_line,
                                                   b.meas_column)
    return adjustment.BlockProblem(b.scenes, b.point_ids, known,
                                   np.tile([0.05, 0.05, 0.08], (n_p, 1)), ctrl, mp, ms, ml, mc,
                                   np.full(mp.size, sigma_px))


def enu_errors(b, res, mask):
    d = res.points_ecef[mask] - b.point_truth_ecef[mask]
    g = geodetic(b.point_truth_ecef[mask])
    return np.einsum("nij,nj->ni", enu_basis(g[:, 0], g[:, 1]), d)


@pytest.mark.parametrize("model", ["rcd", "rd"])
def test_noise_free_modelled_errors_recover_points_to_1mm(block, model, rng):
    """POS errors exactly of the Eq. 16 form per scene, self-calibration offsets, no noise,
    weak priors, 5 GCPs given at their true coordinates: every point to 1 mm."""
    b = block
    kind = sensors.model_kind(model)
    truth = {}
    mp, ms, ml, mc = [], [], [], []
    for k, sc in enumerate(b.scenes):
        x = np.concatenate([rng.normal(0, 2.0, 6) * [1, 0.01, 1, 0.01, 1, 0.01],
                            rng.normal(0, 1e-3, 4) * [1, 1e-2, 1, 1e-2] if kind.attitude_params
                            else rng.normal(0, 0.05, 3)])
        from sargeo.resection import _correction
        base = sensors.SensorModel(sc, kind).correction.replace(t_ref_s=group_reference_time([sc]))
        corr = _correction(base, kind.orientation_names + ("dx0", "dy0"),
                           np.concatenate([x, [-0.4, 9.2]]))
        truth[sc.id] = corr
        proj = sensors.SensorModel(sc, kind, corr).ground_to_image(b.point_truth_ecef)
        inside = proj.valid & (proj.line >= 0) & (proj.line <= sc.image.lines - 1) & (
            proj.column >= 0) & (proj.column <= sc.image.columns - 1)
        idx = np.flatnonzero(inside)
        mp.append(idx)
        ms.append(np.full(idx.size, k))
        ml.append(proj.line[idx])
        mc.append(proj.column[idx])
    meas = tuple(np.concatenate(a) for a in (mp, ms, ml, mc))
    prob = problem_of(b, "5", meas)
    known = prob.known_ecef.copy()
    known[b.known] = b.point_truth_ecef[b.known]
    prob = adjustment.BlockProblem(prob.scenes, prob.point_ids, known,
                                   np.full_like(prob.known_sigma_enu, 1e-4), prob.control,
                                   *meas, prob.meas_sigma)
    res = adjustment.adjust(prob, adjustment.AdjustmentOptions(
        model=model, self_calibration=True, priors=WEAK, robust=False))
    assert res.converged
    ok = res.used_points
    assert ok.sum() > 0.95 * len(b.point_ids)
    err = np.linalg.norm(res.points_ecef[ok] - b.point_truth_ecef[ok], axis=1)
    assert err.max() < 1e-3
    assert np.abs(res.v_x[np.isfinite(res.v_x)]).max() < 1e-3


def test_sigma0_and_precision_match_the_simulated_noise(block):
    b = block
    res = adjustment.adjust(problem_of(b, "9"), adjustment.AdjustmentOptions(
        self_calibration=True, priors=POS))
    assert res.converged
    assert abs(res.sigma0 - 1.0) < 0.1
    chk = b.known & ~np.isin(b.point_ids, b.gcp_layouts["9"]) & res.used_points
    err = enu_errors(b, res, chk)
    ratio = np.sqrt(np.mean(err ** 2, axis=0)) / np.sqrt(np.mean(res.point_sd_enu[chk] ** 2,
                                                                 axis=0))
    assert np.all((ratio > 0.5) & (ratio < 1.8)), ratio


def test_blunders_are_rejected_and_do_not_spoil_the_result():
    clean = simulate.simulate_block(simulate.preset("small"), seed=11)
    dirty = simulate.simulate_block(simulate.preset("small", blunder_fraction=0.03), seed=11)
    opts = adjustment.AdjustmentOptions(self_calibration=True, priors=POS)
    rc = adjustment.adjust(problem_of(clean, "9"), opts)
    rd = adjustment.adjust(problem_of(dirty, "9"), opts)
    assert rc.converged and rd.converged
    blunder = dirty.meas_blunder
    assert blunder.sum() > 20
    assert rd.rejected[blunder].mean() >= 0.9
    assert rd.rejected[~blunder].mean() <= 0.01
    chk = clean.known & ~np.isin(clean.point_ids, clean.gcp_layouts["9"])
    both = chk & rc.used_points & rd.used_points
    # a point that lost its only cross-direction ray to a rejected blunder is weak, and says so
    # in its precision; compare the points whose precision the rejection left intact
    sd_c = np.linalg.norm(rc.point_sd_enu, axis=1)
    sd_d = np.linalg.norm(rd.point_sd_enu, axis=1)
    both &= sd_d < 3 * sd_c
    assert both.sum() >= 12
    rms_c = np.sqrt(np.mean(enu_errors(clean, rc, both) ** 2))
    rms_d = np.sqrt(np.mean(enu_errors(dirty, rd, both) ** 2))
    assert rms_d < 1.2 * rms_c


def test_free_network_needs_a_datum(block):
    prob = problem_of(block, "0")
    res = adjustment.adjust(prob, adjustment.AdjustmentOptions(priors=POS, robust=False))
    assert res.converged
    with pytest.raises(SolverError, match="no datum"):
        adjustment.adjust(prob, adjustment.AdjustmentOptions(
            priors=Priors(pos_sigma_m=float("inf")), robust=False))


def test_adjustment_beats_pos_and_more_gcps_help(block):
    b = block
    check = {}
    for layout in ("1", "9"):
        res = adjustment.adjust(problem_of(b, layout), adjustment.AdjustmentOptions(
            self_calibration=True, priors=POS))
        m = b.known & ~np.isin(b.point_ids, b.gcp_layouts["9"]) & res.used_points
        check[layout] = np.sqrt(np.mean(enu_errors(b, res, m)[:, :2] ** 2))
    pos_pts = adjustment.initial_points(problem_of(b, "9"), adjustment.AdjustmentOptions())
    m = b.known & ~np.isin(b.point_ids, b.gcp_layouts["9"])
    unknown = problem_of(b, "9")
    # intersection with the POS orientation (no adjustment): tie/check points treated as new
    prob = adjustment.BlockProblem(unknown.scenes, unknown.point_ids,
                                   np.full_like(unknown.known_ecef, np.nan),
                                   unknown.known_sigma_enu, np.zeros_like(unknown.control),
                                   unknown.meas_point, unknown.meas_scene, unknown.meas_line,
                                   unknown.meas_column, unknown.meas_sigma)
    pos_pts = adjustment.initial_points(prob, adjustment.AdjustmentOptions(), height=330.0)
    d = pos_pts[m] - b.point_truth_ecef[m]
    g = geodetic(b.point_truth_ecef[m])
    pos_plane = np.sqrt(np.mean(np.einsum("nij,nj->ni", enu_basis(g[:, 0], g[:, 1]),
                                          d)[:, :2] ** 2))
    assert check["9"] < check["1"] < pos_plane


@pytest.mark.parametrize("priors", ["independent", "strip-correlated"])
@pytest.mark.parametrize("band_bytes", [1 << 30, 0], ids=["banded", "sparse-lu"])
def test_large_block_solvers_match_dense(block, monkeypatch, band_bytes, priors):
    """Large blocks solve the reduced system by banded Cholesky after reverse Cuthill-McKee
    (or, when the band is too wide, sparse LU); on a small block every path gives the dense
    solution, and the banded path the dense path's precisions (Takahashi's band of the
    inverse with the calibration border); with priors correlated within strips too."""
    pri = POS if priors == "independent" else Priors.from_scenes(block.scenes)
    opts = adjustment.AdjustmentOptions(self_calibration=True, priors=pri, robust=False)
    dense = adjustment.adjust(problem_of(block, "5"), opts)
    monkeypatch.setattr(adjustment.normal, "DENSE_LIMIT", 0)
    monkeypatch.setattr(adjustment.normal, "BAND_BYTES", band_bytes)
    large = adjustment.adjust(problem_of(block, "5"), opts)
    assert dense.converged and large.converged
    ok = dense.used_points
    assert np.abs(dense.points_ecef[ok] - large.points_ecef[ok]).max() < 1e-5
    assert abs(dense.sigma0 - large.sigma0) < 1e-6
    if band_bytes:
        np.testing.assert_allclose(large.point_sd_enu[ok], dense.point_sd_enu[ok], rtol=1e-6)
        for gd, gl in zip(dense.orientation.groups.values(), large.orientation.groups.values()):
            for key in gd.sd:
                np.testing.assert_allclose(gl.sd[key], gd.sd[key], rtol=1e-6)
        for cd, cl in zip(dense.orientation.calibration.values(),
                          large.orientation.calibration.values()):
            assert abs(cl.sd_dx0_px - cd.sd_dx0_px) <= 1e-6 * cd.sd_dx0_px
            assert abs(cl.sd_dy0_px - cd.sd_dy0_px) <= 1e-6 * cd.sd_dy0_px


@pytest.mark.parametrize("model, selfcal", [("rcd", True), ("rd", True), ("leberl", False)])
def test_batched_linearisation_equals_the_scene_by_scene_models(model, selfcal):
    """The compiled all-scenes residual pass gives the residuals and Jacobian blocks of
    SensorModel.residuals, scene by scene, to rounding (orientation and calibration away
    from zero)."""
    from sargeo.adjustment import AdjustmentOptions, initial_points
    from sargeo.adjustment.normal import _Solver
    b = simulate.simulate_block(simulate.preset("small"), 1)
    prob = simulate.problem_with_ties(b, "5")
    o = AdjustmentOptions(model=model, self_calibration=selfcal)
    batched, by_scene = _Solver(prob, o), _Solver(prob, o)
    by_scene._batch = False
    x = np.random.default_rng(0).normal(0, 0.1, batched.lay.n) * batched.lay.prior_sd
    pts = initial_points(prob, o)
    act = np.isfinite(pts[prob.meas_point, 0])
    for part in (True, "point", False):
        got = batched.linearise(x, pts, act, None, part)
        ref = by_scene.linearise(x, pts, act, None, part)
        assert batched._batch and not by_scene._batch
        for g, r in zip(got, ref):
            np.testing.assert_allclose(g, r, rtol=1e-10, atol=1e-12 * np.nanmax(np.abs(r)))


# -- gross errors: far-off, swapped and outside-image measurements ------------------------------
GROSS_OPTS = adjustment.AdjustmentOptions()


def _two_gcps(b):
    ids = list(b.point_ids)
    return [ids[k] for k in np.flatnonzero(b.known)[[0, 8]]]


def _gross_problem(b, change):
    """The block's problem from two GCPs, with ``change(line, column)`` applied to copies of
    the measurement arrays; its point id, scene id of the changed ray."""
    line, col = b.meas_line.copy(), b.meas_column.copy()
    k = change(line, col)
    prob = problem_of(b, "5", meas=(b.meas_point, b.meas_scene, line, col))
    ctrl = np.isin(b.point_ids, _two_gcps(b))
    from dataclasses import replace
    return replace(prob, control=ctrl), k


def _tie_ray(b, n_rays):
    """The first ray of the first tie point with ``n_rays`` rays."""
    counts = np.bincount(b.meas_point, minlength=len(b.point_ids))
    pi = np.flatnonzero(~b.known & (counts == n_rays))[0]
    return int(np.flatnonzero(b.meas_point == pi)[0])


def _check_rms(b, res):
    chk = b.known & ~np.isin(b.point_ids, _two_gcps(b)) & res.used_points
    return np.sqrt(np.mean(enu_errors(b, res, chk) ** 2, axis=0)), int(chk.sum())


@pytest.fixture(scope="module")
def gross_clean():
    b = simulate.simulate_block(simulate.preset("small", blunder_fraction=0.03), seed=0)
    prob, _ = _gross_problem(b, lambda line, col: None)
    res = adjustment.adjust(prob, GROSS_OPTS)
    assert res.converged
    return b, res


def _assert_gross_handled(b, res, clean, k, mask):
    assert res.converged, res.reason
    assert mask[k], "the bad ray is not named"
    # the clean block's rejections stay what they were, the bad ray aside
    others = np.ones(mask.size, dtype=bool)
    others[k] = False
    assert np.sum(res.rejected[others] != clean.rejected[others]) <= 2
    rms, n = _check_rms(b, res)
    rms_c, n_c = _check_rms(b, clean)
    assert n == n_c >= 15
    # within 20 % of the clean block's check RMS per ENU axis, or 3 cm
    assert np.all(rms <= np.maximum(1.2 * rms_c, rms_c + 0.03)), (rms, rms_c)


@pytest.mark.parametrize("kind", ["far-off", "swapped"])
def test_gross_blunder_inside_the_image_is_rejected_before_it_drags_the_solution(
        gross_clean, kind, caplog):
    """One ray thousands of pixels off (inside the image) or with its line and column
    swapped: least squares started with it did not converge (sigma0 79, check RMS 122 m, no
    rejection at all); now the POS-geometry pre-screen rejects it, named in the log and in
    ``rejected``."""
    b, clean = gross_clean
    k0 = _tie_ray(b, 4)

    def change(line, col):
        if kind == "far-off":
            line[k0], col[k0] = 3000.0, 5000.0
        else:
            line[k0], col[k0] = col[k0], line[k0]
        return k0
    prob, k = _gross_problem(b, change)
    sc = b.scenes[b.meas_scene[k]]
    assert sc.image.contains(prob.meas_line[k], prob.meas_column[k], margin=0.0)
    assert abs(prob.meas_line[k] - b.meas_line[k]) + abs(prob.meas_column[k]
                                                         - b.meas_column[k]) > 1000
    with caplog.at_level("WARNING", logger="sargeo.adjustment"):
        res = adjustment.adjust(prob, GROSS_OPTS)
    _assert_gross_handled(b, res, clean, k, res.rejected)
    assert f"{b.point_ids[b.meas_point[k]]} in {sc.id}" in caplog.text


@pytest.mark.parametrize("where", [(2357.0, None), (1e5, 1e5), (-5000.0, 100.0),
                                   (np.nan, 100.0)], ids=["below", "far", "before", "nan"])
def test_measurement_outside_its_image_is_left_out_and_named(gross_clean, where, caplog):
    """A ray beyond its image (or not finite) is not used: one warning names it and the
    result marks it in ``outside``; the rest of the block adjusts as without it (it was
    accepted without comment, or the initial intersection failed with LinAlgError)."""
    b, clean = gross_clean
    k0 = _tie_ray(b, 6)

    def change(line, col):
        sc = b.scenes[b.meas_scene[k0]]
        dl, c = where
        line[k0] = sc.image.lines - 1 + dl if dl == 2357.0 else dl
        if c is not None:
            col[k0] = c
        return k0
    prob, k = _gross_problem(b, change)
    with caplog.at_level("WARNING", logger="sargeo.adjustment"):
        res = adjustment.adjust(prob, GROSS_OPTS)
    assert res.outside is not None and np.flatnonzero(res.outside).tolist() == [k]
    assert not res.rejected[k]
    _assert_gross_handled(b, res, clean, k, res.outside)
    sc = b.scenes[b.meas_scene[k]]
    assert "outside their image" in caplog.text
    assert f"{b.point_ids[b.meas_point[k]]} in {sc.id}" in caplog.text


def test_numerical_breakdown_is_a_solver_error(block, monkeypatch):
    """A LinAlgError inside the adjuster is a NumericalError (a SolverError: the CLI's
    failed solution, exit 1), not an internal error."""
    from sargeo.adjustment import run
    from sargeo.errors import NumericalError

    def broken(*a, **k):
        raise np.linalg.LinAlgError("Eigenvalues did not converge")
    monkeypatch.setattr(run, "_weak_points", broken)
    with pytest.raises(NumericalError, match="failed numerically.*Eigenvalues"):
        adjustment.adjust(problem_of(block), GROSS_OPTS)
