"""Initial ground points: unadjusted intersection of each point's rays under the POS orientation."""

from __future__ import annotations

import logging
from typing import Optional

import numpy as np

from ..geodesy import geodetic
from ..projection import image_to_ground
from ..sensors import corrected_model
from . import kernels as adjustment_kernels
from .normal import _Solver
from .problem import AdjustmentOptions, BlockProblem, _Layout

log = logging.getLogger(__name__)


def pos_intersection(problem: BlockProblem, opts: AdjustmentOptions = AdjustmentOptions()
                     ) -> np.ndarray:
    """Every point intersected from all its rays with the POS orientation, no coordinate
    known: the unadjusted stereo positioning an adjustment is compared with."""
    from dataclasses import replace
    bare = replace(problem, known_ecef=np.full_like(problem.known_ecef, np.nan),
                   control=np.zeros_like(problem.control))
    return initial_points(bare, opts)


def initial_points(problem: BlockProblem, opts: AdjustmentOptions, x=None, height=None,
                   iterations: int = 4, solver: Optional["_Solver"] = None,
                   usable: Optional[np.ndarray] = None) -> np.ndarray:
    """Initial coordinates: published ones for known points; for the others one ray to a
    height (mean of the known heights) refined by multi-image intersection with the POS
    orientation (``solver``: the problem's solver, to reuse its models; ``usable``: mask of
    the measurements to intersect from, all when None)."""
    lay = _Layout(problem, opts)
    x = np.zeros(lay.n) if x is None else x
    pts = problem.known_ecef.copy()
    unknown = ~np.isfinite(pts[:, 0])
    if height is None:
        kh = geodetic(problem.known_ecef[~unknown])[:, 2] if (~unknown).any() else np.array([0.0])
        height = float(np.mean(kh))
    # each unknown point's first measurement: one ray to the height
    rays = (np.arange(problem.meas_point.size) if usable is None
            else np.flatnonzero(usable))
    pis, first = np.unique(problem.meas_point[rays], return_index=True)
    first = rays[first]
    keep = unknown[pis]
    pis, first = pis[keep], first[keep]
    scene_of = problem.meas_scene[first]
    for s in np.unique(scene_of):
        sel = scene_of == s
        model = (solver.model(x, s) if solver is not None
                 else corrected_model(problem.scenes[s], lay.kind, lay.correction(x, s)))
        ks = first[sel]
        g = image_to_ground(model, problem.meas_line[ks], problem.meas_column[ks], height=height)
        pts[pis[sel]] = g.ecef
    # refine unknown points with all their measurements, orientation fixed; a step that
    # raises a point's weighted residual sum (a weak intersection: nearly parallel rays) is
    # taken back and the point left where it was
    solver = solver or _Solver(problem, opts)
    active = unknown[problem.meas_point] & np.isfinite(pts[problem.meas_point, 0])
    if usable is not None:
        active &= usable
    prev, prev_cost = None, None
    n_p = len(pts)
    for it in range(iterations + 1):
        last = it == iterations
        vx, vy, _, jp, _ = solver.linearise(x, pts, active, np.ones(active.size),
                                            False if last else "point")
        a = np.flatnonzero(active)
        w = 1.0 / problem.meas_sigma[a]
        r = np.stack([vx[a], vy[a]], 1) * w[:, None]
        # (float also when no measurement is active: numpy's bincount of nothing is int)
        cost = np.bincount(problem.meas_point[a], weights=np.sum(r * r, axis=1),
                           minlength=n_p).astype(float)
        cost[~np.isfinite(cost)] = np.inf
        if prev is not None:
            worse = cost > prev_cost * (1 + 1e-9) + 1e-12
            pts[worse] = prev[worse]
            frozen = worse[problem.meas_point]
            active &= ~frozen
            cost[worse] = prev_cost[worse]
        if last:
            break
        a = np.flatnonzero(active)
        r = np.stack([vx[a], vy[a]], 1) / problem.meas_sigma[a, None]
        j = jp[a] / problem.meas_sigma[a, None, None]
        v, g = adjustment_kernels.point_normals(np.ascontiguousarray(j), np.ascontiguousarray(r),
                                     np.ascontiguousarray(problem.meas_point[a]), n_p)
        ok = unknown & (np.linalg.det(v) > 0) & np.isfinite(g).all(1)
        prev, prev_cost = pts.copy(), cost
        pts[ok] -= np.linalg.solve(v[ok], g[ok][..., None])[..., 0]
    return pts
