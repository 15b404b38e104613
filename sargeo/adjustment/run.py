"""One block adjustment, phase by phase: initial points, Gauss-Newton with and without Huber
weights, the robust rounds, statistics and precisions (:func:`adjust`)."""

from __future__ import annotations

import logging
import math
import time
from typing import Callable, Optional

import numpy as np
import scipy.linalg

from ..errors import InputError, NumericalError, SolverError
from . import kernels as adjustment_kernels
from .intersection import initial_points
from .normal import _Solver
from .problem import PHASES, AdjustmentOptions, AdjustmentResult, BlockProblem, _Layout
from .report import (
    _enu_sd,
    _model_error_message,
    _one_line,
    _orientation,
    _residuals_at,
    _weak_points,
)
from .robust import _RobustRounds, _ray_names

log = logging.getLogger(__name__)


def adjust(problem: BlockProblem, opts: AdjustmentOptions = AdjustmentOptions(),
           progress: Optional[Callable] = None) -> AdjustmentResult:
    """Adjust the block; ``progress(iteration, cost, phase)`` is called after every
    iteration, ``phase`` naming the stage it belongs to (see :data:`PHASES`)."""
    # the compiled kernels use every core; BLAS threads spinning after each factorisation
    # would take the cores from them (measured: 30 % slower), so BLAS runs on one thread
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1, user_api="blas"):
        try:
            return _adjust(problem, opts, progress)
        except (np.linalg.LinAlgError, FloatingPointError, ZeroDivisionError) as exc:
            # a numerical breakdown is a failed solution, not a bug to report as one
            raise NumericalError(f"the adjustment failed numerically ({type(exc).__name__}: "
                                 f"{exc}); check the measurements for gross errors and the "
                                 "control for a datum") from exc


#: how far (px) beyond the outermost pixel centres a measurement may lie
OUTSIDE_MARGIN_PX = 5.0


def _outside_image(p: BlockProblem) -> np.ndarray:
    """Mask of the measurements outside their scene's image (beyond ``OUTSIDE_MARGIN_PX``) or
    not finite: no model is valid there, and one such ray can wreck the solution. They are
    left out, with one warning naming them."""
    out = ~(np.isfinite(p.meas_line) & np.isfinite(p.meas_column))
    for s, sc in enumerate(p.scenes):
        sel = np.flatnonzero(p.meas_scene == s)
        if sel.size:
            out[sel] |= ~sc.image.contains(p.meas_line[sel], p.meas_column[sel],
                                           margin=OUTSIDE_MARGIN_PX)
    if out.any():
        log.warning("%d measurements lie outside their image (by more than %g px) or are not "
                    "finite and are not used: %s", int(out.sum()), OUTSIDE_MARGIN_PX,
                    _ray_names(p, np.flatnonzero(out)))
    return out


def _adjust(problem: BlockProblem, opts: AdjustmentOptions,
            progress: Optional[Callable]) -> AdjustmentResult:
    run = _Run(problem, opts, progress)
    converged = run.solve()
    return run.result(converged)


class _Run(_RobustRounds):
    """One adjustment, phase by phase: the initial points (:meth:`__init__`), Gauss-Newton
    (:meth:`gauss_newton`, with Huber weights or without), the robust rounds
    (:meth:`reject` and :meth:`readmit`) and the statistics and precisions
    (:meth:`result`)."""

    HUBER_ITERATIONS = 6

    def __init__(self, problem: BlockProblem, opts: AdjustmentOptions,
                 progress: Optional[Callable]):
        p = self.p = problem
        self.opts = opts
        self.progress = progress
        n_meas = p.meas_point.size
        if n_meas == 0:
            raise InputError("measurements", "(rows)", "at least one image measurement")
        self.lay = _Layout(p, opts)
        if not p.control.any() and not np.isfinite(opts.priors.pos_sigma_m):
            raise SolverError("no ground control and no POS position prior: the block has no "
                              "datum (give --control or a finite --pos-sigma-m)")
        self.outside = outside = _outside_image(p)
        counts = np.bincount(p.meas_point[~outside], minlength=len(p.point_ids))
        used = (counts >= 2) | (p.control & (counts >= 1))
        unknown = ~np.isfinite(p.known_ecef[:, 0])
        self.solver = _Solver(p, opts)
        self.clock = [time.perf_counter()]
        pts = initial_points(p, opts, solver=self.solver,
                             usable=~outside if outside.any() else None)
        used &= np.isfinite(pts[:, 0]) | ~unknown
        active = used[p.meas_point] & ~outside
        self.used, self.active = used, active
        self.rejected = np.zeros(n_meas, dtype=bool)
        if opts.robust:
            # gross errors go before the iterations can be dragged by them
            pts = self.prescreen(pts, lambda usable: initial_points(
                p, opts, solver=self.solver, usable=usable))
            used &= np.isfinite(pts[:, 0]) | ~unknown
            active &= used[p.meas_point]
        # points whose rays do not intersect (e.g. seen only from one straight strip: the
        # range circles coincide) have no height: leave them out rather than poison the
        # solution
        weak = (_weak_points(self.solver, np.zeros(self.lay.n), pts, active, used)
                | _one_line(p, used, active if (outside | self.rejected).any() else None))
        if weak.any():
            log.warning("%d points are seen from one line of flight only and cannot be "
                        "intersected; left out", int(weak.sum()))
            used &= ~weak
            active &= used[p.meas_point]
        self.clock.append(time.perf_counter())
        self.used0 = used.copy()
        self.model_error = []
        self.state = {"x": np.zeros(self.lay.n), "pts": pts, "weights": np.ones(n_meas),
                      "it": 0, "factors": None, "lin": None, "reason": "", "phase": ""}

    def solve(self) -> bool:
        """Huber rounds (robust), Gauss-Newton, rejection and re-admission rounds."""
        converged = True
        if self.opts.robust:
            self.state["phase"] = PHASES["huber"]
            converged = self.gauss_newton(huber=True)
            self.state["weights"] = np.ones(self.p.meas_point.size)
        self.state["phase"] = PHASES["gauss-newton"]
        converged = converged and self.gauss_newton(huber=False)
        if self.opts.robust:
            converged = self.reject(converged)
            converged = self.readmit(converged)
        return converged

    # -- Gauss-Newton ---------------------------------------------------------------------------
    def gauss_newton(self, huber: bool) -> bool:
        p, opts, lay, solver, state = self.p, self.opts, self.lay, self.solver, self.state
        active, used = self.active, self.used
        x, pts, weights = state["x"], state["pts"], state["weights"]
        state["factors_at_solution"] = False
        lam = 0.0
        lin = solver.linearise(x, pts, active, weights)
        cost = solver.cost(lin[0], lin[1], x, pts, active, weights)
        for _ in range(opts.max_iterations):
            state["it"] += 1
            dx, dp, _, factors = solver.solve_step(x, pts, active, weights, used, lam, lin)
            x_new, pts_new = x + dx, pts + np.where(used[:, None], dp, 0.0)
            lin_new = solver.linearise(x_new, pts_new, active, weights)
            cost_new = solver.cost(lin_new[0], lin_new[1], x_new, pts_new, active, weights)
            if not np.isfinite(cost_new) or cost_new > cost * (1 + 1e-8):
                lam = max(lam * 10.0, 1e-4)  # Levenberg-Marquardt damping
                if lam > 1e8:
                    state["reason"] = "the cost does not decrease (diverging)"
                    return False
                continue
            undamped = lam == 0.0
            lam = lam / 10.0 if lam > 1e-6 else 0.0
            tiny = (np.all(np.abs(dx) <= 1e-5 * lay.prior_sd)
                    and np.max(np.abs(dp[used]), initial=0.0) < 1e-4)
            small = tiny or abs(cost - cost_new) <= 1e-8 * cost
            x, pts, lin, cost = x_new, pts_new, lin_new, cost_new
            # the factors of an undamped, unweighted step that ends the iteration are those
            # at the solution to within that step: the precisions can reuse them
            state.update(x=x, pts=pts, lin=lin, factors=factors,
                         factors_at_solution=undamped and small and not huber)
            if self.progress is not None:
                self.progress(state["it"], cost, state["phase"])
            if huber:
                u = np.hypot(lin[0], lin[1]) / p.meas_sigma / math.sqrt(2.0)
                s0 = 1.4826 * np.median(u[active]) if active.any() else 1.0
                lim = opts.huber_k * max(s0, 1e-9)
                weights = np.where(active & (u > lim), lim / np.maximum(u, 1e-300), 1.0)
                state["weights"] = weights
                # the residuals and their partials do not depend on the weights: only the
                # cost changes with them
                cost = solver.cost(lin[0], lin[1], x, pts, active, weights)
            if small or (huber and state["it"] >= self.HUBER_ITERATIONS):
                return True
        state["reason"] = f"no convergence in {opts.max_iterations} iterations"
        return False


    # -- statistics and precisions --------------------------------------------------------------
    def result(self, converged: bool) -> AdjustmentResult:
        p, opts, lay, solver = self.p, self.opts, self.lay, self.solver
        active, used, clock = self.active, self.used, self.clock
        n_meas = p.meas_point.size
        x, pts, lin = self.state["x"], self.state["pts"], self.state["lin"]
        it_total, reason = self.state["it"], self.state["reason"]
        vx_all, vy_all = lin[0].copy(), lin[1].copy()
        off = np.flatnonzero(~active & np.isfinite(pts[p.meas_point, 0]))
        if off.size:
            vx_all[off], vy_all[off], _ = _residuals_at(solver, x, off, pts[p.meas_point[off]])
        clock.append(time.perf_counter())
        # the precision comes from the undamped normal equations at the solution
        factors = self.state["factors"] if self.state.get("factors_at_solution") else None
        if factors is None and opts.precision:
            factors = solver.solve_step(x, pts, active, np.ones(n_meas), used, 0.0, lin)[3]
        if not opts.precision:
            factors = None
        vx, vy = lin[0], lin[1]
        n_obs_img = 2 * int(active.sum())
        n_ctrl = 3 * len(solver.ctrl_idx)
        n_unk = lay.n + 3 * int(used.sum())
        redundancy = n_obs_img + n_ctrl + lay.n - n_unk
        vtpv = float(np.nansum(((vx ** 2 + vy ** 2) / p.meas_sigma ** 2)[active]))
        vtpv += lay.prior_quad(x)
        if solver.ctrl_idx.size:
            d = pts[solver.ctrl_idx] - p.known_ecef[solver.ctrl_idx]
            vtpv += float(np.einsum("ni,nij,nj->", d, solver.wg, d))
        sigma0 = math.sqrt(vtpv / max(redundancy, 1))
        sd_x, point_sd = self._precisions(factors, pts, sigma0)
        pts_out = np.where(used[:, None], pts, np.nan)
        orientation = _orientation(lay, x, sd_x, opts, sigma0)
        stats = {"observations": {"image": n_obs_img, "ground": n_ctrl, "pos": lay.n_orient,
                                  "calibration": lay.n - lay.n_orient},
                 "unknowns": n_unk, "redundancy": redundancy,
                 # wall time: initial intersection (and the weak-point check), the
                 # Gauss-Newton solution with the robust rounds, statistics and precisions
                 "seconds": {"intersection": clock[1] - clock[0], "solve": clock[2] - clock[1],
                             "precision": time.perf_counter() - clock[2]}}
        if self.model_error:
            stats["model_error"] = {"message": _model_error_message(self.model_error, sigma0,
                                                                    opts.self_calibration),
                                    "patterns": self.model_error}
        return AdjustmentResult(orientation, pts_out, point_sd, vx_all, vy_all, self.rejected,
                                used, sigma0, it_total, converged, reason, stats,
                                outside=self.outside.copy())

    def _precisions(self, factors, pts, sigma0):
        """Standard deviations of the unknowns and (optionally) ENU ones of the points, from
        the factors of the normal equations at the solution."""
        lay = self.lay
        sd_x = np.full(lay.n, np.nan)
        if factors is None:
            return sd_x, None
        kind, fac, c, ca, order, starts, vinv = factors
        if kind == "dense":
            sinv = scipy.linalg.cho_solve(fac, np.eye(lay.n), check_finite=False)
            diag = np.diag(sinv)
            band_args = (0, np.zeros(0, np.int64), np.zeros((1, 1)), 0, np.zeros((1, 0)),
                         np.zeros((0, 0)))
        else:
            # the band of S^-1 (Takahashi) and the low-rank calibration border
            sinv = np.zeros((0, 0))
            zb = adjustment_kernels.banded_inverse(fac["cb"], fac["band"])
            g, scinv, pos = fac["g"], fac["scinv"], fac["pos"]
            diag = np.concatenate([zb[pos, fac["band"]] + np.einsum(
                "ia,ab,ib->i", g[pos], scinv, g[pos]), np.diag(scinv)])
            band_args = (fac["n_orient"], pos, zb, fac["band"], g, scinv)
        sd_x = sigma0 * np.sqrt(np.clip(diag, 0, None))
        point_sd = None
        if self.opts.point_precision:
            cov = adjustment_kernels.point_covariance(c, ca, order, starts, vinv, sinv, *band_args)
            point_sd = _enu_sd(cov, pts, self.used, sigma0)
        return sd_x, point_sd


