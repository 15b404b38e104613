"""Single-image orientation: per-model residuals at ground control (paper Table 1) and the
least-squares estimation of one scene's Eq. 16 corrections and (dx0, dy0) from its GCPs
(space resection with POS pseudo-observations, paper Eq. 17-18 for one scene)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import SolverError
from .models import SensorModel, model_kind
from .orientation import SceneCorrection


@dataclass(frozen=True)
class Priors:
    """Standard deviations of the pseudo-observations (SPEC 6), file units."""

    pos_sigma_m: float = 10.0
    pos_drift_sigma_mps: float = 0.1
    att_sigma_deg: float = 0.5
    att_drift_sigma_degps: float = 0.01
    vel_sigma_mps: float = 0.5
    cal_sigma_px: float = 50.0

    def orientation_sigmas(self, attitude_params: bool) -> np.ndarray:
        """Sigmas in SI units (m, m/s, rad, rad/s) in ModelKind.orientation_names order."""
        pos = [self.pos_sigma_m, self.pos_drift_sigma_mps] * 3
        if attitude_params:
            a, ad = math.radians(self.att_sigma_deg), math.radians(self.att_drift_sigma_degps)
            return np.array(pos + [a, ad, a, ad])
        return np.array(pos + [self.vel_sigma_mps] * 3)


@dataclass(frozen=True, eq=False)
class PointResiduals:
    """Residuals v_x, v_y (px) of measured points under one model, with their RMS."""

    ids: tuple
    line: np.ndarray
    column: np.ndarray
    v_x: np.ndarray
    v_y: np.ndarray

    @property
    def rms_x(self) -> float:
        return float(np.sqrt(np.nanmean(self.v_x ** 2))) if self.v_x.size else float("nan")

    @property
    def rms_y(self) -> float:
        return float(np.sqrt(np.nanmean(self.v_y ** 2))) if self.v_y.size else float("nan")

    def to_dict(self) -> dict:
        def num(v):
            return float(v) if np.isfinite(v) else None
        return {"points": [{"id": i, "line": float(li), "column": float(c), "v_x": num(x),
                            "v_y": num(y)}
                           for i, li, c, x, y in zip(self.ids, self.line, self.column,
                                                     self.v_x, self.v_y)],
                "rms_x": num(self.rms_x), "rms_y": num(self.rms_y)}


def point_residuals(model: SensorModel, ids, ecef, line, column) -> PointResiduals:
    r = model.residuals(ecef, line, column)
    return PointResiduals(tuple(ids), np.asarray(line, float), np.asarray(column, float),
                          r.v_x, r.v_y)


@dataclass(frozen=True, eq=False)
class ResectionResult:
    """Estimated correction, standard deviations (SI units, orientation names order then
    dx0, dy0), a-posteriori sigma0, iterations; falsy when it did not converge."""

    correction: SceneCorrection
    names: tuple
    sd: np.ndarray
    sigma0: float
    iterations: int
    converged: bool
    before: PointResiduals = field(default=None)
    after: PointResiduals = field(default=None)

    def __bool__(self) -> bool:
        return self.converged


def _correction(base: SceneCorrection, names, x) -> SceneCorrection:
    v = dict(zip(names, x))
    kw = dict(a=(v["a0"], v["a1"]), b=(v["b0"], v["b1"]), c=(v["c0"], v["c1"]))
    if "f0" in v:
        kw.update(f=(v["f0"], v["f1"]), g=(v["g0"], v["g1"]))
    else:
        kw.update(v_mps=(v["vE"], v["vN"], v["vU"]))
    if "dx0" in v:
        kw.update(dx0_px=v["dx0"], dy0_px=v["dy0"])
    return base.replace(**kw)


def resect(scene, model: str, ids, ecef, line, column, sigma_px=0.5, priors=Priors(),
           self_calibration: bool = False, maxiter: int = 15) -> ResectionResult:
    """Estimate one scene's Eq. 16 coefficients (and dx0, dy0) from GCPs by Gauss-Newton.

    The coefficients are observed as 0 with the ``priors`` (POS pseudo-observations); image
    measurements are weighted by ``sigma_px``.
    """
    kind = model_kind(model)
    ecef = np.atleast_2d(np.asarray(ecef, float))
    line = np.asarray(line, float)
    column = np.asarray(column, float)
    sig = np.broadcast_to(np.asarray(sigma_px, float), line.shape)
    names = kind.orientation_names + (("dx0", "dy0") if self_calibration else ())
    prior_sd = np.concatenate([priors.orientation_sigmas(kind.attitude_params),
                               [priors.cal_sigma_px] * 2 if self_calibration else []])
    base = SensorModel(scene, kind)
    before = point_residuals(base, ids, ecef, line, column)
    x = np.zeros(len(names))
    corr = base.correction
    converged = False
    it = 0
    ok = np.isfinite(before.v_x) & np.isfinite(before.v_y)
    if not np.any(ok):
        raise SolverError("no measurement of this scene can be evaluated")
    for it in range(1, maxiter + 1):
        corr = _correction(base.correction, names, x)
        m = SensorModel(scene, kind, corr)
        r = m.residuals(ecef[ok], line[ok], column[ok], partials=True)
        jac = r.d_orient if not self_calibration else np.concatenate([r.d_orient, r.d_cal], 2)
        w = 1.0 / sig[ok]
        a = np.concatenate([jac[:, 0] * w[:, None], jac[:, 1] * w[:, None]])
        b = np.concatenate([r.v_x * w, r.v_y * w])
        p = 1.0 / prior_sd ** 2
        nmat = a.T @ a + np.diag(p)
        rhs = a.T @ b + p * x
        try:
            dx = -np.linalg.solve(nmat, rhs)
        except np.linalg.LinAlgError:
            raise SolverError("the resection normal equations are singular") from None
        x = x + dx
        if np.all(np.abs(dx) <= 1e-6 * prior_sd):
            converged = True
            break
    corr = _correction(base.correction, names, x)
    final = SensorModel(scene, kind, corr)
    after = point_residuals(final, ids, ecef, line, column)
    vv = np.concatenate([after.v_x[ok] / sig[ok], after.v_y[ok] / sig[ok], x / prior_sd])
    redundancy = max(vv.size - len(names), 1)
    sigma0 = float(np.sqrt(np.sum(vv ** 2) / redundancy))
    cov = np.linalg.inv(nmat)
    sd = np.sqrt(np.diag(cov))
    return ResectionResult(corr, names, sd, sigma0, it, converged, before, after)
