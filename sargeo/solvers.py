"""Generic vectorized Newton iteration over arrays of independent scalar problems."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True, eq=False)
class RootResult:
    """Roots ``x`` (NaN where not converged), the ``converged`` mask and ``iterations``."""

    x: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray

    def __bool__(self) -> bool:
        return bool(np.all(self.converged))


def newton(fun: Callable, x0, tol: np.ndarray, maxiter: int = 30, lower=None,
           upper=None) -> RootResult:
    """Solve ``fun(x, idx) -> (g, dg)`` = 0 for every element, iterating only unconverged ones.

    ``fun`` receives the current values and the indices they belong to and returns the
    residuals and derivatives there. Steps are clipped to ``[lower, upper]``; an element
    converges when its step is below ``tol`` (broadcast to x's shape).
    """
    x = np.array(x0, dtype=float, copy=True)
    n = x.size
    tol = np.broadcast_to(np.asarray(tol, dtype=float), x.shape)
    lo = None if lower is None else np.broadcast_to(lower, x.shape)
    hi = None if upper is None else np.broadcast_to(upper, x.shape)
    conv = np.zeros(n, dtype=bool)
    iters = np.zeros(n, dtype=np.int64)
    active = np.flatnonzero(np.isfinite(x))
    for _ in range(maxiter):
        if active.size == 0:
            break
        g, dg = fun(x[active], active)
        step = np.where(dg != 0, g / np.where(dg != 0, dg, 1.0), np.nan)
        xn = x[active] - step
        if lo is not None:
            xn = np.maximum(xn, lo[active])
        if hi is not None:
            xn = np.minimum(xn, hi[active])
        iters[active] += 1
        bad = ~np.isfinite(xn)
        done = (np.abs(step) < tol[active]) & ~bad
        x[active] = xn
        conv[active[done]] = True
        active = active[~done & ~bad]
    x[~conv] = np.nan
    return RootResult(x, conv, iters)


def newton_bracketed(fun: Callable, x0, lo, hi, tol, maxiter: int = 60) -> RootResult:
    """Newton on an increasing function kept inside a bracket [lo, hi] with g(lo) <= 0 <=
    g(hi): a step that leaves the bracket is replaced by bisection, so every element converges
    (or is reported) even where the derivative is poor (e.g. a piecewise-bilinear DEM).
    ``fun`` may be NaN off its domain (off the DEM), which must be an interval: a NaN trial
    point with one end of the bracket on the domain shrinks the bracket to that side, and
    while an end is still unknown only a Newton step below tol converges."""
    x = np.array(x0, dtype=float, copy=True)
    a = np.array(lo, dtype=float, copy=True)
    b = np.array(hi, dtype=float, copy=True)
    n = x.size
    tol = np.broadcast_to(np.asarray(tol, dtype=float), x.shape)
    conv = np.zeros(n, dtype=bool)
    iters = np.zeros(n, dtype=np.int64)
    x = np.where((x > a) & (x < b), x, 0.5 * (a + b))
    active = np.flatnonzero(np.isfinite(x) & np.isfinite(a) & np.isfinite(b))
    # whether g is known (finite) at each end: NaN means x is off the function's domain (off
    # the DEM), which is taken to be an interval
    ka = np.zeros(n, dtype=bool)
    kb = np.zeros(n, dtype=bool)
    # an element whose bracket holds no sign change has no root: it is not solved
    if active.size:
        ga, _ = fun(a[active], active)
        gb, _ = fun(b[active], active)
        ka[active], kb[active] = np.isfinite(ga), np.isfinite(gb)
        active = active[~(ga > 0) & ~(gb < 0)]  # NaN (off the DEM): sign unknown, kept
    for _ in range(maxiter):
        if active.size == 0:
            break
        g, dg = fun(x[active], active)
        xa = x[active]
        fin = np.isfinite(g)
        neg = g < 0
        # a trial point off the domain (NaN) with one end on it: the domain being an
        # interval, everything beyond x, away from that end, is off it too; the bracket
        # shrinks to the known side (and that end stays unknown). A NaN with both or neither
        # end known cannot be placed: the element is given up
        ka_, kb_ = ka[active], kb[active]
        nan_a = ~fin & kb_ & ~ka_   # the unknown low end: off the domain up to x
        nan_b = ~fin & ka_ & ~kb_   # the unknown high end: off the domain from x
        a[active] = np.where(neg | nan_a, xa, a[active])
        b[active] = np.where((fin & ~neg) | nan_b, xa, b[active])
        ka[active] = ka_ | neg
        kb[active] = kb_ | (fin & ~neg)
        step = np.where(dg > 0, g / np.where(dg > 0, dg, 1.0), np.nan)
        step = np.where(g == 0, 0.0, step)
        xn = xa - step
        inside = (xn > a[active]) & (xn < b[active])
        # a Newton step below tol is converged even where it reaches (or, by rounding, goes
        # past) the end of the bracket that x has just become: at a root (g = 0, as on a
        # flat DEM started at its height) x is both the new end and the Newton point, and a
        # bisection there would throw the converged element to the bracket's middle
        small = np.abs(step) < tol[active]
        xn = np.where(inside, xn, np.where(small, np.clip(xn, a[active], b[active]),
                                           0.5 * (a[active] + b[active])))
        iters[active] += 1
        bad = ~fin & ~(nan_a | nan_b)
        # a bracket with an unknown end holds no proven sign change: only a small Newton
        # step (a finite residual within tol of 0) converges there
        done = (((np.abs(xn - xa) < tol[active]) | (b[active] - a[active] < tol[active]))
                & fin & ((ka[active] & kb[active]) | small))
        x[active] = xn
        conv[active[done]] = True
        active = active[~done & ~bad]
    x[~conv] = np.nan
    return RootResult(x, conv, iters)
