"""A block problem (scenes, points, measurements, control) as the adjuster takes it, its options
and its result, and the layout of the unknowns in one parameter vector."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..errors import InputError
from ..orientation import Orientation, SceneCorrection, group_reference_time
from ..resection import Priors
from ..sensors import model_kind
from .priors import prior_information, scene_prior_information

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class BlockProblem:
    """Scenes, points and measurements of a block, as index arrays.

    ``known_ecef`` (n_p, 3) holds the published coordinates (NaN for tie points) and
    ``known_sigma_enu`` (n_p, 3) their east/north/up sigmas (m); ``control`` marks the points
    whose coordinates enter as observations. ``meas_*`` are per measurement.
    """

    scenes: tuple
    point_ids: tuple
    known_ecef: np.ndarray
    known_sigma_enu: np.ndarray
    control: np.ndarray
    meas_point: np.ndarray
    meas_scene: np.ndarray
    meas_line: np.ndarray
    meas_column: np.ndarray
    meas_sigma: np.ndarray


@dataclass(frozen=True)
class AdjustmentOptions:
    model: str = "rcd"
    self_calibration: bool = False
    group_by: str = "scene"
    priors: Priors = Priors()
    max_iterations: int = 30
    robust: bool = True
    reject_threshold: float = 5.0
    huber_k: float = 2.0
    precision: bool = True        # standard deviations of the coefficients and calibration
    point_precision: bool = True  # and of the points (needs precision)
    #: per-scene priors from the products (:func:`sargeo.sensors.priors.scene_priors`, one
    #: per scene of the problem, in order); None: ``priors`` for every group
    scene_priors: Optional[tuple] = None


@dataclass(frozen=True, eq=False)
class AdjustmentResult:
    """Adjusted orientation, points (ECEF), their ENU standard deviations, residuals (px),
    rejection mask, statistics; falsy when the adjustment did not converge."""

    orientation: Orientation
    points_ecef: np.ndarray
    point_sd_enu: Optional[np.ndarray]
    v_x: np.ndarray
    v_y: np.ndarray
    rejected: np.ndarray
    used_points: np.ndarray
    sigma0: float
    iterations: int
    converged: bool
    reason: str
    statistics: dict = field(default_factory=dict)
    #: measurements left out because they lie outside their image or are not finite
    outside: Optional[np.ndarray] = None

    def __bool__(self) -> bool:
        return self.converged


class _Layout:
    """Parameter layout: groups, calibration groups and their column offsets."""

    def __init__(self, problem: BlockProblem, opts: AdjustmentOptions):
        self.kind = model_kind(opts.model)
        self.nc = len(self.kind.orientation_names)
        scenes = problem.scenes
        names: dict = {}
        for k, s in enumerate(scenes):
            key = s.id if opts.group_by == "scene" else (s.strip or s.id)
            names.setdefault(key, []).append(k)
        self.group_names = list(names)
        self.group_scenes = [names[g] for g in self.group_names]
        self.scene_group = np.empty(len(scenes), dtype=int)
        self.t_ref = np.empty(len(self.group_names))
        for gi, members in enumerate(self.group_scenes):
            self.scene_group[members] = gi
            epochs = {scenes[k].epoch for k in members}
            if len(epochs) > 1:
                raise InputError(scenes[members[0]].source or scenes[members[0]].id, "epoch",
                                 f"one epoch for all scenes of group '{self.group_names[gi]}'",
                                 got=", ".join(sorted(epochs)))
            self.t_ref[gi] = group_reference_time([scenes[k] for k in members])
        self.scene_ids = [s.id for s in scenes]
        self.sensors = sorted({s.sensor for s in scenes})
        self.scene_cal = np.array([self.sensors.index(s.sensor) for s in scenes])
        self.self_cal = opts.self_calibration
        self.n_orient = self.nc * len(self.group_names)
        self.n = self.n_orient + (2 * len(self.sensors) if self.self_cal else 0)
        priors = opts.priors
        if priors.correlated and opts.group_by != "scene":
            priors = priors.merged()
        sd = priors.orientation_sigmas(self.kind.attitude_params)
        prior = np.tile(sd, len(self.group_names))
        if self.self_cal:
            prior = np.concatenate([prior, np.full(2 * len(self.sensors),
                                                   priors.cal_sigma_px)])
        #: the prior weight: ``prior_pw`` its diagonal, ``prior_off`` (sparse, or None) the
        #: rest, ``prior_blocks`` that rest as (group row, group col, nc x nc blocks);
        #: ``prior_sd`` the marginal sigma of each unknown
        self.prior_pw = 1.0 / prior ** 2
        self.prior_sd = prior
        self.prior_off, self.prior_blocks = None, None
        if opts.scene_priors is not None:
            if len(opts.scene_priors) != len(scenes):
                raise ValueError("scene_priors: one per scene of the problem")
            scene_prior_information(self, scenes, opts.scene_priors, priors.cal_sigma_px)
        elif priors.correlated:
            prior_information(self, scenes, priors)

    def prior_quad(self, x) -> float:
        """x' P x of the prior weight P."""
        q = float(np.sum(self.prior_pw * x * x))
        if self.prior_off is not None:
            q += float(x @ (self.prior_off @ x))
        return q

    def prior_grad(self, x) -> np.ndarray:
        """P x."""
        g = self.prior_pw * x
        if self.prior_off is not None:
            g = g + self.prior_off @ x
        return g

    def columns(self, scene: int) -> np.ndarray:
        g = self.scene_group[scene]
        cols = list(range(g * self.nc, (g + 1) * self.nc))
        if self.self_cal:
            c = self.n_orient + 2 * self.scene_cal[scene]
            cols += [c, c + 1]
        return np.array(cols)

    def correction(self, x, scene: int) -> SceneCorrection:
        g = self.scene_group[scene]
        v = x[g * self.nc:(g + 1) * self.nc]
        kw = dict(t_ref_s=float(self.t_ref[g]), a=(v[0], v[1]), b=(v[2], v[3]), c=(v[4], v[5]))
        if self.kind.attitude_params:
            kw.update(f=(v[6], v[7]), g=(v[8], v[9]))
        else:
            kw.update(v_mps=(v[6], v[7], v[8]))
        if self.self_cal:
            c = self.n_orient + 2 * self.scene_cal[scene]
            kw.update(dx0_px=x[c], dy0_px=x[c + 1])
        return SceneCorrection(**kw)


def lay_scene_ids(lay: _Layout, gi: int):
    return [lay.scene_ids[k] for k in lay.group_scenes[gi]]


#: the stages of an adjustment, as ``progress`` names them. The cost is the weighted sum of
#: squares of the current stage: Huber weights and a changed set of rays change it, so it
#: is comparable only within one stage.
PHASES = {"huber": "Huber reweighting", "gauss-newton": "Gauss-Newton",
          "rejection": "rejection round", "readmission": "re-admission"}


#: what "converged" means: the last Gauss-Newton step of the final stage changed the cost by
#: at most 1e-8 relative, or every unknown by at most 1e-5 of its prior sigma and every point
#: by less than 0.1 mm
CONVERGED = ("the last Gauss-Newton step changed the weighted sum of squares by at most 1e-8 "
             "relative, or every unknown by at most 1e-5 of its prior sigma and every point "
             "by less than 0.1 mm")
