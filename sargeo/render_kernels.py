"""Compiled kernels (numba) of the simulator's renderer (:mod:`sargeo.render`): the
reflectivity pattern and the radiometry of a block of radar pixels whose ground points are
known, one pass per pixel.

The arithmetic is that of the array code it replaces, operation for operation (same
formulas, same order), so that the images it renders agree with it to float rounding. The
lattice hashes of the pattern are kept between neighbouring pixels of a row that fall in
the same lattice cell (the same values, computed once)."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from . import _kernel_cache  # noqa: F401 - the kernel cache, before any kernel
from .kernels import _sized
from .kernels import geodetic as _geodetic   # the compiled scalar function


@nb.njit(cache=True, nogil=True, inline="always")
def _hash01(i, j, salt):
    """Deterministic pseudo-random value in [0, 1) of integer lattice coordinates."""
    h = math.sin(i * 12.9898 + j * 78.233 + salt * 37.719) * 43758.5453
    return h - math.floor(h)


@nb.njit(cache=True, nogil=True, inline="always")
def _smooth(f):
    return f * f * (3 - 2 * f)


@nb.njit(cache=True, nogil=True)
def _reflectivity_row(e, n, cosr, sinr, seed, out):
    """The land-cover pattern of :func:`sargeo.render.reflectivity` at local east/north
    ``e``, ``n`` (1-D, neighbours along the array sharing lattice cells); ``cosr``, ``sinr``
    the pattern's rotation, ``seed`` its seed."""
    s = float(seed)
    s1, s2, s3, s4, s5 = s + 1.0, s + 2.0, s + 3.0, s + 4.0, s + 5.0
    # cached lattice cells and their hashes (NaN: nothing cached)
    fcu = fcv = math.nan
    field = 0.0
    ai = aj = math.nan
    a6 = b6 = c6 = d6 = 0.0
    bi = bj = math.nan
    a2 = b2 = c2 = d2 = 0.0
    pu0 = pv0 = math.nan
    keep = False
    su = sv = 0.0
    for k in range(e.size):
        u = e[k] * cosr + n[k] * sinr
        v = -e[k] * sinr + n[k] * cosr
        cu, cv = math.floor(u / 70.0), math.floor(v / 45.0)
        if not (cu == fcu and cv == fcv):
            h = math.sin(cu * 12.9898 + cv * 78.233 + s) * 43758.5453
            field = 0.15 + 0.85 * (h - math.floor(h))
            fcu, fcv = cu, cv
        # value noise, 6 m cells
        x, y = u / 6.0, v / 6.0
        i, j = math.floor(x), math.floor(y)
        if not (i == ai and j == aj):
            a6, b6 = _hash01(i, j, s1), _hash01(i + 1, j, s1)
            c6, d6 = _hash01(i, j + 1, s1), _hash01(i + 1, j + 1, s1)
            ai, aj = i, j
        fx, fy = _smooth(x - i), _smooth(y - j)
        t6 = (a6 * (1 - fx) + b6 * fx) * (1 - fy) + (c6 * (1 - fx) + d6 * fx) * fy
        # value noise, 2 m cells
        x, y = u / 2.0, v / 2.0
        i, j = math.floor(x), math.floor(y)
        if not (i == bi and j == bj):
            a2, b2 = _hash01(i, j, s2), _hash01(i + 1, j, s2)
            c2, d2 = _hash01(i, j + 1, s2), _hash01(i + 1, j + 1, s2)
            bi, bj = i, j
        fx, fy = _smooth(x - i), _smooth(y - j)
        t2 = (a2 * (1 - fx) + b2 * fx) * (1 - fy) + (c2 * (1 - fx) + d2 * fx) * fy
        tex = 0.6 * t6 + 0.4 * t2
        val = field * (0.35 + 1.3 * tex)
        # point scatterers on the 11 m lattice
        pu, pv = math.floor(u / 11.0), math.floor(v / 11.0)
        if not (pu == pu0 and pv == pv0):
            keep = _hash01(pu, pv, s3) < 0.2
            su = (pu + 0.15 + 0.7 * _hash01(pu, pv, s4)) * 11.0
            sv = (pv + 0.15 + 0.7 * _hash01(pu, pv, s5)) * 11.0
            pu0, pv0 = pu, pv
        if keep:
            r2 = (u - su) ** 2 + (v - sv) ** 2
            val = val + 3.0 * math.exp(-r2 / (2 * 0.7 ** 2))
        else:
            val = val + 0.0
        edge = (abs(u / 70.0 - _round_half_even(u / 70.0)) < 0.03
                or abs(v / 45.0 - _round_half_even(v / 45.0)) < 0.04)
        if edge:
            val = max(val, 1.0)
        # roads: |sin(x)| < 0.012, only evaluated near a multiple of pi (x / pi within
        # 0.0040 of an integer; |sin(x)| < 0.012 needs 0.00382)
        w = (0.8 * e[k] + 0.6 * n[k]) / 450.0
        if abs(w - math.floor(w + 0.5)) < 0.0040:
            if abs(math.sin(2 * np.pi * (0.8 * e[k] + 0.6 * n[k]) / 900.0)) < 0.012:
                val = 0.03
        out[k] = val


@nb.njit(cache=True, nogil=True, inline="always")
def _round_half_even(x):
    """np.round of a scalar (halves to even)."""
    r = math.floor(x + 0.5)
    if r - x == 0.5 and r % 2.0 != 0.0:
        r -= 1.0
    return r


@_sized(lambda e, n, cosr, sinr, seed, out: out.size)
def reflectivity_flat(e, n, cosr, sinr, seed, out):
    """:func:`_reflectivity_row` of 1-D ``e``, ``n`` into ``out``, in chunks."""
    chunk = 4096
    for c in nb.prange((e.size + chunk - 1) // chunk):
        a, b = c * chunk, min((c + 1) * chunk, e.size)
        _reflectivity_row(e[a:b], n[a:b], cosr, sinr, seed, out[a:b])


@_sized(lambda p, ok, origin, r0, cosr, sinr, seed, out: out.size)
def reflectivity_block(p, ok, origin, r0, cosr, sinr, seed, out):
    """:func:`_reflectivity_row` of every row of a block ``out`` (rows, cols) whose ground
    points are ``p`` (rows * cols, 3) ECEF (those not ``ok`` taken at ``origin``), in the
    local east/north frame of ``r0`` (3, 3; rows east, north, up) at ``origin``."""
    rows, cols = out.shape
    for r in nb.prange(rows):
        e = np.empty(cols)
        n = np.empty(cols)
        for k in range(cols):
            i = r * cols + k
            if ok[i]:
                d0, d1, d2 = p[i, 0] - origin[0], p[i, 1] - origin[1], p[i, 2] - origin[2]
            else:
                d0 = d1 = d2 = 0.0
            e[k] = d0 * r0[0, 0] + d1 * r0[0, 1] + d2 * r0[0, 2]
            n[k] = d0 * r0[1, 0] + d1 * r0[1, 1] + d2 * r0[1, 2]
        _reflectivity_row(e, n, cosr, sinr, seed, out[r])


@nb.njit(cache=True, nogil=True, inline="always")
def _pt(p, ok, a, b, c, cols):
    """Component c of the ground point of pixel (a, b) of a block (NaN without one)."""
    i = a * cols + b
    return p[i, c] if ok[i] else math.nan


@nb.njit(cache=True, nogil=True, inline="always")
def _diff(p, ok, a, b, c, da, db, rows, cols, axis):
    """np.gradient of the block's ground points along ``axis`` at (a, b), component c (unit
    spacing: central inside, one-sided at the ends; NaN with fewer than 2 samples)."""
    n = rows if axis == 0 else cols
    k = a if axis == 0 else b
    if n < 2:
        return math.nan
    if k == 0:
        return _pt(p, ok, a + da, b + db, c, cols) - _pt(p, ok, a, b, c, cols)
    if k == n - 1:
        return _pt(p, ok, a, b, c, cols) - _pt(p, ok, a - da, b - db, c, cols)
    return (_pt(p, ok, a + da, b + db, c, cols) - _pt(p, ok, a - da, b - db, c, cols)) / 2.0


@_sized(lambda p, ok, t, track, t0, dt, beta, out: out.size)
def area_ratio(p, ok, t, track, t0, dt, beta, out):
    """A_gamma / A_beta (:func:`sargeo.render.area_ratio_of_pixels`) of every pixel of a
    block whose ground points are ``p`` (rows * cols, 3) where ``ok``: the normal
    (dP/dline x dP/dcolumn, np.gradient) projected on the unit vector to the sensor, the
    sensor at the pixel's time ``t`` (rows, cols) linear between the ``track`` samples at
    t0 + k dt (as :func:`sargeo.radiometry.sensor_at`), over ``beta`` (rows, cols) A_beta.
    Returns the number of pixels with a ground point and no finite ratio."""
    rows, cols = out.shape
    m = track.shape[0]
    missing = np.zeros(rows, np.int64)
    for a in nb.prange(rows):
        for b in range(cols):
            dl0 = _diff(p, ok, a, b, 0, 1, 0, rows, cols, 0)
            dl1 = _diff(p, ok, a, b, 1, 1, 0, rows, cols, 0)
            dl2 = _diff(p, ok, a, b, 2, 1, 0, rows, cols, 0)
            dc0 = _diff(p, ok, a, b, 0, 0, 1, rows, cols, 1)
            dc1 = _diff(p, ok, a, b, 1, 0, 1, rows, cols, 1)
            dc2 = _diff(p, ok, a, b, 2, 0, 1, rows, cols, 1)
            n0 = dl1 * dc2 - dl2 * dc1
            n1 = dl2 * dc0 - dl0 * dc2
            n2 = dl0 * dc1 - dl1 * dc0
            tt = t[a, b]
            if tt == tt:
                uu = (tt - t0) / dt
                k = min(max(int(math.floor(uu)), 0), m - 2)
                f = min(max(uu - k, 0.0), 1.0)
                i = a * cols + b
                l0 = track[k, 0] + f * (track[k + 1, 0] - track[k, 0]) - p[i, 0]
                l1 = track[k, 1] + f * (track[k + 1, 1] - track[k, 1]) - p[i, 1]
                l2 = track[k, 2] + f * (track[k + 1, 2] - track[k, 2]) - p[i, 2]
            else:
                l0 = l1 = l2 = math.nan
            norm = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
            l0, l1, l2 = l0 / norm, l1 / norm, l2 / norm
            r = abs(n0 * l0 + n1 * l1 + n2 * l2) / beta[a, b]
            out[a, b] = r
            if ok[a * cols + b] and not math.isfinite(r):
                missing[a] += 1
    return missing.sum()


@_sized(lambda refl, ratio, fill, speckle, ok, out: refl.size)
def amplitude(refl, ratio, fill, speckle, ok, out):
    """sqrt(reflectivity x A_gamma/A_beta x speckle) where ``ok`` and finite (the ratio
    ``fill`` where it is not finite), 0 elsewhere, into float32 ``out`` (all 1-D)."""
    for k in nb.prange(refl.size):
        r = ratio[k]
        s0 = refl[k] * (r if math.isfinite(r) else fill)
        v = math.sqrt(s0 * speckle[k])
        out[k] = v if (ok[k] and math.isfinite(v)) else 0.0


# --- image -> ground on a DEM (the compiled counterpart of sargeo.projection.image_to_ground)
#
# ``geo`` (n, 14) holds per point the sensor position s (0-2), the cocone axis e (3-5), the
# downward and look-side unit vectors n1 (6-8) and n2 (9-11), the range (12) and cos(b) (13);
# ``sinb`` is kept apart. The arithmetic follows projection.image_to_ground term for term.

@nb.njit(cache=True, nogil=True, inline="always")
def _point(geo, sinb, i, theta):
    """P(theta) and dP/dtheta of point i (see :mod:`sargeo.projection`)."""
    c, sn = math.cos(theta), math.sin(theta)
    r = geo[i, 12]
    cb = geo[i, 13]
    sb = sinb[i]
    p0 = geo[i, 0] + r * (sb * geo[i, 3] + cb * (c * geo[i, 6] + sn * geo[i, 9]))
    p1 = geo[i, 1] + r * (sb * geo[i, 4] + cb * (c * geo[i, 7] + sn * geo[i, 10]))
    p2 = geo[i, 2] + r * (sb * geo[i, 5] + cb * (c * geo[i, 8] + sn * geo[i, 11]))
    rc = r * cb
    d0 = rc * (-sn * geo[i, 6] + c * geo[i, 9])
    d1 = rc * (-sn * geo[i, 7] + c * geo[i, 10])
    d2 = rc * (-sn * geo[i, 8] + c * geo[i, 11])
    return p0, p1, p2, d0, d1, d2


@nb.njit(cache=True, nogil=True, inline="always")
def _height_slope(geo, sinb, i, theta):
    """(geodetic lat, lon, height of P(theta), u(P) . dP/dtheta), u the ellipsoid normal."""
    p0, p1, p2, d0, d1, d2 = _point(geo, sinb, i, theta)
    lat, lon, h = _geodetic(p0, p1, p2)
    cl = math.cos(lat)
    dh = cl * math.cos(lon) * d0 + cl * math.sin(lon) * d1 + math.sin(lat) * d2
    return lat, lon, h, dh


@nb.njit(cache=True, nogil=True)
def theta_at_height(geo, sinb, rho_s, hs, hgt, tol, maxiter, out):
    """Look angles ``out`` (NaN: not converged) reaching ellipsoidal height ``hgt``: the
    spherical start and Newton of projection.image_to_ground, per point (``rho_s`` the
    sensor's geocentric distance, ``hs`` its height)."""
    for i in range(sinb.size):
        r = geo[i, 12]
        rho_p = rho_s[i] - hs[i] + hgt
        cosg = (rho_s[i] ** 2 + r ** 2 - rho_p ** 2) / (2.0 * rho_s[i] * r)
        th = math.acos(min(max(cosg / max(geo[i, 13], 1e-12), -1.0), 1.0))
        x = min(max(th, 1e-3), np.pi / 2 - 1e-3) if math.isfinite(th) else math.nan
        conv = False
        if x == x:
            for _ in range(maxiter):
                _, _, h, dh = _height_slope(geo, sinb, i, x)
                g = h - hgt
                step = g / dh if dh != 0 else math.nan
                xn = x - step
                if xn == xn:
                    xn = min(max(xn, 0.0), np.pi / 2)
                done = abs(step) < tol[i] and math.isfinite(xn)
                x = xn
                if done:
                    conv = True
                    break
                if not math.isfinite(xn):
                    break
        out[i] = x if conv else math.nan


@nb.njit(cache=True, nogil=True)
def dem_lonlat(geo, sinb, theta, idx, delta, lon, lat, h, dh):
    """For every active point idx[j] at look angle theta[j]: the geodetic lon/lat (deg) of
    P(theta) (at j) and, if ``lon`` has room for them, of P(theta + delta) (at m + j,
    m = idx.size), the height and u . dP/dtheta of P(theta)."""
    m = idx.size
    slope = lon.size >= 2 * m
    for j in range(m):
        i = idx[j]
        la, lo, hh, d = _height_slope(geo, sinb, i, theta[j])
        lon[j] = lo * (180.0 / np.pi)
        lat[j] = la * (180.0 / np.pi)
        h[j] = hh
        dh[j] = d
        if not slope:
            continue
        p0, p1, p2, _, _, _ = _point(geo, sinb, i, theta[j] + delta)
        la, lo, _ = _geodetic(p0, p1, p2)
        lon[m + j] = lo * (180.0 / np.pi)
        lat[m + j] = la * (180.0 / np.pi)


@nb.njit(cache=True, nogil=True)
def dem_residuals(h, dh, href, delta, g, dg):
    """Residual height over the DEM and its derivative (the DEM slope by the forward
    difference over ``delta``; 0 where P(theta + delta) has no height)."""
    m = h.size
    for j in range(m):
        href2 = href[m + j]
        slope = (href2 - href[j]) / delta if math.isfinite(href2) else 0.0
        g[j] = h[j] - href[j]
        dg[j] = dh[j] - slope


@nb.njit(cache=True, nogil=True)
def bracketed_step(idx, g, dg, x, a, b, ka, kb, tol, iters, conv, keep):
    """One step of solvers.newton_bracketed for the active elements idx (g, dg their
    residuals at x[idx]; ka, kb whether the residual is known (finite) at the bracket's
    ends); ``keep[j]`` tells whether idx[j] stays active."""
    for j in range(idx.size):
        i = idx[j]
        xa = x[i]
        fin = math.isfinite(g[j])
        # off the DEM (NaN) with one end on it: shrink to that end's side (solvers)
        nan_a = (not fin) and kb[i] and not ka[i]
        nan_b = (not fin) and ka[i] and not kb[i]
        if fin and g[j] < 0:
            a[i] = xa
            ka[i] = True
        elif fin:
            b[i] = xa
            kb[i] = True
        elif nan_a:
            a[i] = xa
        elif nan_b:
            b[i] = xa
        step = 0.0 if g[j] == 0 else (g[j] / dg[j] if dg[j] > 0 else math.nan)
        xn = xa - step
        small = abs(step) < tol[i]
        if not (xn > a[i] and xn < b[i]):
            # a Newton step below tol is converged at the bracket's end (solvers)
            xn = min(max(xn, a[i]), b[i]) if small else 0.5 * (a[i] + b[i])
        iters[i] += 1
        bad = not (fin or nan_a or nan_b)
        done = ((abs(xn - xa) < tol[i] or b[i] - a[i] < tol[i]) and fin
                and ((ka[i] and kb[i]) or small))
        x[i] = xn
        if done:
            conv[i] = True
        keep[j] = not (done or bad)


@nb.njit(cache=True, nogil=True)
def points_at(geo, sinb, x, conv, out):
    """ECEF P(x) of the converged points into ``out`` (n, 3) (NaN elsewhere)."""
    for i in range(x.size):
        if conv[i]:
            p0, p1, p2, _, _, _ = _point(geo, sinb, i, x[i])
            out[i, 0], out[i, 1], out[i, 2] = p0, p1, p2
        else:
            out[i, 0] = out[i, 1] = out[i, 2] = math.nan
