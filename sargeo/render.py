"""Simulated SAR amplitude images, rendered forward: every radar pixel is intersected with the
DEM (image -> ground, a different path from the backward ortho), and its brightness comes from
a land-cover reflectivity map on the ground, the local incidence angle and speckle.

The intersection is exact on a node grid every ``step`` pixels and bilinear in between; each
block of rows is checked against the exact intersection at random pixels and recomputed exactly
where the interpolated ground point is off by more than ``tol_px`` pixels. The per-pixel work
(the exact intersection, the reflectivity, the radiometry) is compiled
(:mod:`sargeo.render_kernels`), and a block's scenes render in parallel processes
(:func:`render_all`)."""

from __future__ import annotations

import numpy as np

from . import render_kernels
from .geodesy import enu_basis, geodetic
from .io.raster import Dem
from .projection import GroundSolution, cocone_frame, dem_look_bracket, image_to_ground
from .sensors import SensorModel


def reflectivity(east_m, north_m, seed: int = 0) -> np.ndarray:
    """A land-cover pattern (sigma0 scale, 0.03 to about 4): fields of 45 x 70 m with their own
    brightness and a within-field texture at 2-6 m (crops, soil moisture), bright field
    edges, a few straight dark roads, and sparse bright point scatterers (trees, poles,
    buildings) on a jittered 11 m lattice; ``east_m``/``north_m`` in a local frame (any
    shape; the formulas are in :func:`sargeo.render_kernels._reflectivity_row`)."""
    e, n = np.broadcast_arrays(np.asarray(east_m, float), np.asarray(north_m, float))
    rot = np.random.default_rng(seed).uniform(0, np.pi)
    out = np.empty(e.shape)
    render_kernels.reflectivity_flat(np.ascontiguousarray(e).ravel(),
                                     np.ascontiguousarray(n).ravel(), np.cos(rot), np.sin(rot),
                                     seed, out.reshape(-1))
    return out


def image_to_dem(model, line, column, dem: Dem, tol_m: float = 1e-6,
                 maxiter: int = 60) -> GroundSolution:
    """:func:`sargeo.projection.image_to_ground` on ``dem``, with its per-point arithmetic
    compiled (:mod:`sargeo.render_kernels`): the same cocone, spherical start at the mean
    terrain height and bracketed Newton, one DEM lookup (both heights of the slope) per
    iteration of all points still active. Models with their own projection go to
    image_to_ground."""
    if getattr(model, "image_to_ground", None) is not None:
        return image_to_ground(model, line, column, dem=dem, tol_m=tol_m, maxiter=maxiter)
    line = np.atleast_1d(np.asarray(line, dtype=float))
    column = np.atleast_1d(np.asarray(column, dtype=float))
    n = line.size
    s, e, n1, n2, rng, sinb, cosb, gs = cocone_frame(model, line, column)
    geo = np.ascontiguousarray(np.concatenate([s, e, n1, n2, np.asarray(rng, float)[:, None],
                                               cosb[:, None]], axis=1))
    sinb = np.ascontiguousarray(sinb, dtype=float)
    tol = np.ascontiguousarray(tol_m / np.maximum(rng, 1.0), dtype=float)
    rho_s = np.ascontiguousarray(np.linalg.norm(s, axis=1))
    hs = np.ascontiguousarray(gs[:, 2])

    def theta_at(hgt):
        out = np.empty(n)
        render_kernels.theta_at_height(geo, sinb, rho_s, hs, hgt, tol, maxiter, out)
        return out
    a, b, mid = dem_look_bracket(theta_at, dem)
    delta = 1e-6

    def residuals(theta, idx, slope=True):
        """(height over the DEM, its derivative by theta); without ``slope`` the
        derivative is not computed (garbage)."""
        m = idx.size
        lon, lat = np.empty((1 + slope) * m), np.empty((1 + slope) * m)
        h, dh = np.empty(m), np.empty(m)
        render_kernels.dem_lonlat(geo, sinb, theta, idx, delta, lon, lat, h, dh)
        href = np.ascontiguousarray(dem.sample_geodetic(lon, lat), dtype=float)
        if not slope:
            return h - href, dh
        g, dg = np.empty(m), np.empty(m)
        render_kernels.dem_residuals(h, dh, href, delta, g, dg)
        return g, dg

    # solvers.newton_bracketed in the bracket [a, b] of dem_look_bracket, started at ``mid``
    x = np.where(np.isfinite(mid), mid, 0.5 * (a + b))
    x = np.where((x > a) & (x < b), x, 0.5 * (a + b))
    conv = np.zeros(n, dtype=bool)
    iters = np.zeros(n, dtype=np.int64)
    active = np.flatnonzero(np.isfinite(x))
    ka = np.zeros(n, dtype=bool)   # the residual known (on the DEM) at a, b
    kb = np.zeros(n, dtype=bool)
    if active.size:
        ends = np.concatenate([a[active], b[active]])
        g, _ = residuals(ends, np.concatenate([active, active]), slope=False)
        ga, gb = g[:active.size], g[active.size:]
        ka[active], kb[active] = np.isfinite(ga), np.isfinite(gb)
        active = active[~(ga > 0) & ~(gb < 0)]
    for _ in range(maxiter):
        if active.size == 0:
            break
        g, dg = residuals(np.ascontiguousarray(x[active]), active)
        keep = np.empty(active.size, dtype=bool)
        render_kernels.bracketed_step(active, g, dg, x, a, b, ka, kb, tol, iters, conv, keep)
        active = active[keep]
    out = np.empty((n, 3))
    render_kernels.points_at(geo, sinb, x, conv, out)
    return GroundSolution(out, conv, iters)


def _ground_block(model, dem, origin, l0, rows, c0, cols, step, tol_px, rng):
    """Ground points (rows*cols, 3) and converged mask of a pixel block, by node
    interpolation checked against the exact intersection (to ``tol_px`` pixels)."""
    from . import raster_kernels

    def exact(k):  # the exact intersection at pixels k (flat indices of the block)
        return image_to_dem(model, (l0 + k // cols).astype(float),
                            (c0 + k % cols).astype(float), dem)
    if step > 1 and rows > step and cols > step:
        nr, nc = raster_kernels.node_indices(rows, step), raster_kernels.node_indices(cols, step)
        nl, ncc = np.meshgrid(l0 + nr.astype(float), c0 + nc.astype(float), indexing="ij")
        g = image_to_dem(model, nl.ravel(), ncc.ravel(), dem)
        vals = (g.ecef - origin).T.reshape(3, nr.size, nc.size)
        out = raster_kernels.bilinear_nodes(nr, nc, vals, rows, cols).reshape(3, -1)
        p = np.empty((rows * cols, 3))
        np.add(out.T, origin, out=p)
        del out
        ok = np.isfinite(p[:, 0])
        # check pixels (not on the last row or column: their neighbours give the local
        # ground size of a pixel, so that the error is judged in pixels)
        inner = ok.reshape(rows, cols).copy()
        inner[-1, :] = inner[:, -1] = False
        good = np.flatnonzero(inner)
        good = good[ok[good + 1] & ok[good + cols]]
        if good.size:
            k = good[rng.integers(0, good.size, 48)]
            ex = exact(k)
            jac = np.stack([p[k + cols] - p[k], p[k + 1] - p[k]], -1)  # (n, 3, 2)
            # the error in pixels: least squares on the local (line, column) ground steps
            jtj = np.einsum("nki,nkj->nij", jac, jac)
            jte = np.einsum("nki,nk->ni", jac, ex.ecef - p[k])
            err_px = np.linalg.solve(jtj, jte[..., None])[..., 0]
            if not (ex.converged.all() and np.abs(err_px).max() <= tol_px):
                if step > 2:  # denser nodes before falling back to the exact solution
                    return _ground_block(model, dem, origin, l0, rows, c0, cols, step // 2,
                                         tol_px, rng)
                ok[:] = False
        # exact where a surrounding node failed or the interpolation is not good enough
        bad = np.flatnonzero(~ok)
        if bad.size:
            g = exact(bad)
            p[bad] = g.ecef
            ok[bad] = g.converged
        return p, ok
    g = exact(np.arange(rows * cols))
    return g.ecef, g.converged


def render_amplitude(model: SensorModel, dem: Dem, origin_ecef, seed: int = 0,
                     looks: int = 1, pattern_seed: int = 0, window=None, step: int = 8,
                     tol_px: float = 0.02, block_rows: int = 256):
    """float32 amplitude of the scene of ``model`` over ``dem``: the whole image, or the pixels
    ``window`` = (line0, line1, column0, column1) of it (zero outside the window).
    ``origin_ecef`` fixes the local east/north frame of the reflectivity pattern (the same
    ground for every scene of a block: same origin and ``pattern_seed``); ``seed`` draws the
    speckle (``looks``-look gamma intensity).

    Radiometry: the reflectivity is terrain-flattened gamma0, and a pixel's intensity is
    beta0 = gamma0 A_gamma / A_beta (:func:`area_ratio_of_pixels`) times speckle, so that the
    image squared is calibrated beta0 (``beta0_scale`` 1) and gamma0-rtc gives the
    reflectivity back."""
    im = model.scene.image
    origin = np.asarray(origin_ecef, float)
    rng = np.random.default_rng(seed)
    check_rng = np.random.default_rng(seed + 1)
    g0 = geodetic(origin)[0]
    r0 = enu_basis(g0[0], g0[1])
    l0, l1, c0, c1 = window if window is not None else (0, im.lines, 0, im.columns)
    l0, c0 = max(int(l0), 0), max(int(c0), 0)
    l1, c1 = min(int(l1), im.lines), min(int(c1), im.columns)
    amp = np.zeros((im.lines, im.columns), np.float32)
    cols = c1 - c0
    rot = np.random.default_rng(pattern_seed).uniform(0, np.pi)  # as in reflectivity()
    for a in range(l0, l1, block_rows):
        rows = min(block_rows, l1 - a)
        p, ok = _ground_block(model, dem, origin, a, rows, c0, cols, step, tol_px,
                                    check_rng)
        ratio, missing = area_ratio_of_pixels(model, p, ok, rows, cols, a, c0)
        fill = 1.0
        if missing:  # pixels whose neighbours are missing take the block's median ratio
            fill = np.nanmedian(ratio) if np.isfinite(ratio).any() else 1.0
        refl = np.empty((rows, cols))
        render_kernels.reflectivity_block(p, ok, origin, r0, np.cos(rot),
                                          np.sin(rot), pattern_seed, refl)
        speckle = rng.gamma(looks, 1.0 / looks, rows * cols)
        out = np.empty(rows * cols, np.float32)
        render_kernels.amplitude(refl.ravel(), ratio.ravel(), float(fill), speckle, ok, out)
        amp[a:a + rows, c0:c1] = out.reshape(rows, cols)
    return amp


def area_ratio_of_pixels(model, p, ok, rows, cols, line0, col0):
    """A_gamma / A_beta (rows, cols) of every radar pixel of a block whose ground points ``p``
    (rows*cols, 3) are known (where ``ok``): the surface patch a pixel covers,
    (dP/dline x dP/dcolumn), projected on the direction to the sensor, over the pixel's
    slant-plane area (the radiometric model of :mod:`sargeo.radiometry`; NaN where a
    neighbour is missing), and the number of pixels with a ground point but no ratio."""
    from .geocode.track import track_samples
    from .radiometry.area import beta_area
    lines = line0 + np.arange(rows, dtype=float)
    columns = col0 + np.arange(cols, dtype=float)
    t, _, _ = model.image_times(np.repeat(lines, cols), np.tile(columns, rows))
    t = np.ascontiguousarray(np.asarray(t, float).reshape(rows, cols))
    track = track_samples(model, t)
    if track is None:
        track = (np.full((2, 3), np.nan), 0.0, 1.0)
    beta = np.broadcast_to(np.asarray(beta_area(model, lines, columns), float), (rows, cols))
    ratio = np.empty((rows, cols))
    missing = render_kernels.area_ratio(p, ok, t, track[0],
                                        float(track[1]), float(track[2]), beta, ratio)
    return ratio, int(missing)


def _one_thread():
    """Worker initializer: one numba thread per process (the processes share the cores)."""
    import numba
    numba.set_num_threads(1)


def _render_job(job):
    return None if job is None else render_amplitude(**job)


def render_all(jobs, workers=None, min_pixels: float = 20e6):
    """``render_amplitude(**job)`` of every job (a dict of its arguments; None yields None),
    in order, as a generator. With more than ``min_pixels`` pixels in all and ``workers``
    (default: the usable CPUs) above 1, the images are rendered ``workers`` at a time in
    worker processes, at most ``workers`` + 1 finished or in flight at once; otherwise one
    after the other here. The images do not depend on the number of workers."""
    import os
    jobs = list(jobs)
    if workers is None:
        workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
            os.cpu_count() or 1)

    def size(job):
        im = job["model"].scene.image
        w = job.get("window") or (0, im.lines, 0, im.columns)
        return (min(w[1], im.lines) - max(w[0], 0)) * (min(w[3], im.columns) - max(w[2], 0))
    pixels = sum(size(j) for j in jobs if j is not None)
    workers = min(workers, sum(j is not None for j in jobs))
    if workers <= 1 or pixels < min_pixels:
        for job in jobs:
            yield _render_job(job)
        return
    import multiprocessing
    pool = multiprocessing.get_context("spawn").Pool(workers, initializer=_one_thread)
    try:
        pending = [pool.apply_async(_render_job, (job,)) for job in jobs[:workers + 1]]
        for k in range(len(jobs)):
            img = pending.pop(0).get()
            if k + workers + 1 < len(jobs):
                pending.append(pool.apply_async(_render_job, (jobs[k + workers + 1],)))
            yield img
            del img
        pool.close()
    finally:
        # an error, Ctrl-C or a consumer that stops early: the workers stop now
        pool.terminate()
        pool.join()
