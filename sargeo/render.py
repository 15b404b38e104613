"""Simulated SAR amplitude images, rendered forward: every radar pixel is intersected with the
DEM (image -> ground, a different path from the backward ortho), and its brightness comes from
a land-cover reflectivity map on the ground, the local incidence angle and speckle."""

from __future__ import annotations

import numpy as np

from .geodesy import enu_basis, geodetic
from .io.raster import Dem
from .models import SensorModel
from .projection import image_to_ground


def reflectivity(east_m, north_m, seed: int = 0) -> np.ndarray:
    """A land-cover pattern in [0.03, 1]: fields of 40-90 m with their own brightness, a few
    straight dark roads and bright field edges; ``east_m``/``north_m`` in a local frame."""
    e = np.asarray(east_m, float)
    n = np.asarray(north_m, float)
    rng = np.random.default_rng(seed)
    rot = rng.uniform(0, np.pi)
    u = e * np.cos(rot) + n * np.sin(rot)
    v = -e * np.sin(rot) + n * np.cos(rot)
    cu, cv = np.floor(u / 70.0), np.floor(v / 45.0)
    h = np.sin(cu * 12.9898 + cv * 78.233 + seed) * 43758.5453
    field = 0.15 + 0.85 * (h - np.floor(h))
    edge = (np.abs(u / 70.0 - np.round(u / 70.0)) < 0.03) | (np.abs(v / 45.0 - np.round(v / 45.0)) < 0.04)
    road = np.abs(np.sin(2 * np.pi * (0.8 * e + 0.6 * n) / 900.0)) < 0.012
    out = np.where(edge, 1.0, field)
    return np.where(road, 0.03, out)


def render_amplitude(model: SensorModel, dem: Dem, origin_ecef, seed: int = 0,
                     looks: int = 1, chunk: int = 200_000, pattern_seed: int = 0):
    """(lines, columns) float32 amplitude of the scene of ``model`` over ``dem``.
    ``origin_ecef`` fixes the local east/north frame of the reflectivity pattern (the same
    ground for every scene of a block: same origin and ``pattern_seed``); ``seed`` draws the
    speckle."""
    im = model.scene.image
    rng = np.random.default_rng(seed)
    g0 = geodetic(np.asarray(origin_ecef, float))[0]
    r0 = enu_basis(g0[0], g0[1])
    amp = np.zeros(im.lines * im.columns, np.float32)
    ll, cc = np.meshgrid(np.arange(im.lines, dtype=float), np.arange(im.columns, dtype=float),
                         indexing="ij")
    ll, cc = ll.ravel(), cc.ravel()
    for k in range(0, ll.size, chunk):
        sl = slice(k, k + chunk)
        g = image_to_ground(model, ll[sl], cc[sl], dem=dem)
        p = g.ecef
        ok = g.converged
        enu = (p - origin_ecef) @ r0.T
        refl = reflectivity(enu[:, 0], enu[:, 1], pattern_seed)
        # local incidence from DEM slopes around the ground point
        gg = geodetic(np.where(ok[:, None], p, origin_ecef))
        lat, lon = np.degrees(gg[:, 0]), np.degrees(gg[:, 1])
        d = 5.0
        dlat = d / 111320.0
        dlon = d / (111320.0 * np.cos(np.radians(lat)))
        hx = (dem.sample_geodetic(lon + dlon, lat) - dem.sample_geodetic(lon - dlon, lat)) / (2 * d)
        hy = (dem.sample_geodetic(lon, lat + dlat) - dem.sample_geodetic(lon, lat - dlat)) / (2 * d)
        normal = np.stack([-hx, -hy, np.ones_like(hx)], -1)
        normal /= np.linalg.norm(normal, axis=1)[:, None]
        t, _, _ = model.image_times(ll[sl], cc[sl])
        s = model.state(t)[:, 0:3]
        rr = enu_basis(gg[:, 0], gg[:, 1])
        look = np.einsum("nij,nj->ni", rr, s - p)
        look /= np.linalg.norm(look, axis=1)[:, None]
        cosi = np.clip(np.einsum("ij,ij->i", look, normal), 0.02, 1.0)
        sigma0 = refl * cosi ** 2
        speckle = rng.gamma(looks, 1.0 / looks, sigma0.size)
        a = np.sqrt(sigma0 * speckle)
        amp[sl] = np.where(ok & np.isfinite(a), a, 0.0)
    return amp.reshape(im.lines, im.columns)
