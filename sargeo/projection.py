"""Image -> ground: intersection of the range sphere and the model's cocone with a surface of
given ellipsoidal height or a DEM, on the scene's look side (SPEC section 5).

The look vector is parametrised on the cocone by its angle theta from the downward direction::

    P(theta) = S + R [sin(b) e + cos(b) (cos(theta) n1 + sin(theta) n2)],  sin(b) = lambda f_D / 2|V|

with ``n1`` the downward unit vector normal to the axis ``e`` and ``n2`` the look-side unit
vector; theta solves h(P(theta)) = H by Newton, dh/dtheta = u(P) . dP/dtheta (u the ellipsoid
normal, the gradient of the geodetic height).
"""

from __future__ import annotations

import numpy as np

from .geodesy import ellipsoid_up, geodetic
from .sensors.base import GroundSolution
from .sensors.rcd import SensorModel
from .solvers import newton, newton_bracketed


def cocone_frame(model: SensorModel, line, column):
    """The look vector's frame on the cocone of image positions (module docstring):
    (sensor S, axis e, downward normal n1, look-side normal n2 (N, 3); measured range R,
    sin(b), cos(b) (N,); the sensor's geodetic (lat, lon, h) (N, 3))."""
    t, _, rng = model.image_times(line, column)
    st = model.state(t)
    s = st[:, 0:3]
    e = st[:, 6:9]
    speed = st[:, 12]
    sinb = model.scene.radar.wavelength_m * model.doppler_hz(rng) / (2.0 * speed)
    cosb = np.sqrt(np.clip(1.0 - sinb ** 2, 0.0, 1.0))
    gs = geodetic(s)
    up = ellipsoid_up(gs[:, 0], gs[:, 1])
    n1 = -up + np.einsum("ij,ij->i", up, e)[:, None] * e
    n1 /= np.linalg.norm(n1, axis=1)[:, None]
    n2 = model.scene.radar.look_sign * np.cross(e, n1)
    return s, e, n1, n2, rng, sinb, cosb, gs


def dem_look_bracket(theta_at_height, dem) -> tuple:
    """(lo, hi, start) look angles of the DEM intersection, from ``theta_at_height`` (an
    ellipsoidal height -> each point's look angle, NaN where its range does not reach it):
    the angles of the DEM's lowest and highest heights (its geoid offset added), 1 m wider so
    that the ends are strictly below and above even a flat DEM, 0 and pi/2 where the range
    does not reach them; the start at the mean of the two heights."""
    off = float(dem.geoid_offset_m)
    hmin = float(np.nanmin(dem.heights_m)) + off
    hmax = float(np.nanmax(dem.heights_m)) + off
    lo = theta_at_height(hmin - 1.0)
    hi = theta_at_height(hmax + 1.0)
    return (np.where(np.isfinite(lo), lo, 0.0), np.where(np.isfinite(hi), hi, np.pi / 2),
            theta_at_height(0.5 * (hmin + hmax)))


def image_to_ground(model: SensorModel, line, column, height=None, dem=None,
                    tol_m: float = 1e-6, maxiter: int = 60) -> GroundSolution:
    """Ground points of image coordinates on the ellipsoidal ``height`` (m, scalar or per
    point) or on ``dem`` (:class:`sargeo.io.raster.Dem`)."""
    line = np.atleast_1d(np.asarray(line, dtype=float))
    column = np.atleast_1d(np.asarray(column, dtype=float))
    n = line.size
    if (height is None) == (dem is None):
        raise ValueError("give exactly one of height and dem")
    own = getattr(model, "image_to_ground", None)
    if own is not None:      # a model with its own standard's projection (SICD)
        return own(line, column, height=height, dem=dem)
    s, e, n1, n2, rng, sinb, cosb, gs = cocone_frame(model, line, column)

    def point(theta, idx):
        c, sn = np.cos(theta)[:, None], np.sin(theta)[:, None]
        r = rng[idx, None]
        p = s[idx] + r * (sinb[idx, None] * e[idx] + cosb[idx, None] * (c * n1[idx] + sn * n2[idx]))
        dp = r * cosb[idx, None] * (-sn * n1[idx] + c * n2[idx])
        return p, dp

    rho_s = np.linalg.norm(s, axis=1)

    def theta_at_height(hgt):
        """Look angle that reaches ellipsoidal height ``hgt`` (spherical start, Newton)."""
        hgt = np.broadcast_to(np.asarray(hgt, dtype=float), (n,))
        rho_p = rho_s - gs[:, 2] + hgt
        cosg = (rho_s ** 2 + rng ** 2 - rho_p ** 2) / (2.0 * rho_s * rng)
        th0 = np.arccos(np.clip(cosg / np.maximum(cosb, 1e-12), -1.0, 1.0))
        th0 = np.where(np.isfinite(th0), np.clip(th0, 1e-3, np.pi / 2 - 1e-3), np.nan)

        def fun(theta, idx):
            p, dp = point(theta, idx)
            g = geodetic(p)
            return g[:, 2] - hgt[idx], np.einsum("ij,ij->i", ellipsoid_up(g[:, 0], g[:, 1]), dp)
        return newton(fun, th0, tol, maxiter=maxiter, lower=0.0, upper=np.pi / 2)

    tol = tol_m / np.maximum(rng, 1.0)
    if dem is None:
        res = theta_at_height(height)
    else:
        # the point on the range circle rises monotonically from nadir (theta = 0, below any
        # terrain unless the range is too short) to the horizon (above it), so every
        # intersection lies between the look angles of the DEM's lowest and highest heights:
        # Newton kept by bisection in that bracket (1 m wider, so that its ends are strictly
        # below and above the DEM even where it is flat; [0, pi/2] where the range does not
        # reach those heights), started at the mean terrain height. The narrow bracket keeps
        # bisections on the terrain: those of [0, pi/2] land far off the DEM, where the
        # residual is unknown and the point was given up (next to a spike, where the slope
        # of the bilinear DEM spoils the Newton step).
        lo, hi, mid = dem_look_bracket(lambda h: theta_at_height(h).x, dem)

        def fun(theta, idx):
            p, dp = point(theta, idx)
            g = geodetic(p)
            dh = np.einsum("ij,ij->i", ellipsoid_up(g[:, 0], g[:, 1]), dp)
            href = dem.sample_geodetic(np.degrees(g[:, 1]), np.degrees(g[:, 0]))
            delta = 1e-6
            p2, _ = point(theta + delta, idx)
            g2 = geodetic(p2)
            href2 = dem.sample_geodetic(np.degrees(g2[:, 1]), np.degrees(g2[:, 0]))
            slope = np.where(np.isfinite(href2), (href2 - href) / delta, 0.0)
            return g[:, 2] - href, dh - slope

        res = newton_bracketed(fun, np.where(np.isfinite(mid), mid, 0.5 * (lo + hi)), lo, hi,
                               tol, maxiter=maxiter)
    ok = res.converged
    out = np.full((n, 3), np.nan)
    if np.any(ok):
        idx = np.flatnonzero(ok)
        out[idx] = point(res.x[idx], idx)[0]
    return GroundSolution(out, ok, res.iterations)
