"""Synthetic scenes with analytic trajectories, for tests, benchmarks and the simulator.

Trajectories are closed-form (positions and velocities exact derivatives of each other), so that
interpolation errors can be told apart from model errors.
"""

from __future__ import annotations

import numpy as np

from .geodesy import enu_basis, geodetic_to_ecef
from .scene import Attitude, Doppler, ImageGrid, Radar, Scene, Trajectory

GM = 3.986004418e14
OMEGA_EARTH = 7.2921159e-5


def airborne_track(lat_deg, lon_deg, height_m, heading_deg, speed_mps, times_s,
                   wobble_m=(0.0, 0.0), wobble_period_s=40.0):
    """Positions and velocities (n, 3) ECEF of a straight level flight through the point
    (lat, lon, height) at t = 0, with an optional sinusoidal cross-track/vertical wobble."""
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    origin = geodetic_to_ecef(lat, lon, height_m)
    enu = enu_basis(lat, lon)
    hd = np.radians(heading_deg)
    fwd = np.array([np.sin(hd), np.cos(hd), 0.0])
    left = np.array([-np.cos(hd), np.sin(hd), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    t = np.asarray(times_s, dtype=float)[:, None]
    w = 2 * np.pi / wobble_period_s
    p = (speed_mps * t * fwd + wobble_m[0] * np.sin(w * t) * left
         + wobble_m[1] * np.sin(w * t) * up)
    v = speed_mps * fwd + (wobble_m[0] * left + wobble_m[1] * up) * w * np.cos(w * t)
    return origin + p @ enu, v @ enu


def orbit_track(times_s, altitude_m=700e3, inclination_deg=98.2, raan_deg=0.0, u0_deg=0.0):
    """Positions and velocities (n, 3) ECEF of a circular orbit on a rotating Earth."""
    r = 6378137.0 + altitude_m
    n = np.sqrt(GM / r ** 3)
    t = np.asarray(times_s, dtype=float)
    inc, raan = np.radians(inclination_deg), np.radians(raan_deg)
    u = np.radians(u0_deg) + n * t
    p_axis = np.array([np.cos(raan), np.sin(raan), 0.0])
    q_axis = np.array([-np.cos(inc) * np.sin(raan), np.cos(inc) * np.cos(raan), np.sin(inc)])
    ri = r * (np.cos(u)[:, None] * p_axis + np.sin(u)[:, None] * q_axis)
    vi = r * n * (-np.sin(u)[:, None] * p_axis + np.cos(u)[:, None] * q_axis)
    th = OMEGA_EARTH * t
    c, s = np.cos(th), np.sin(th)
    pos = np.stack([c * ri[:, 0] + s * ri[:, 1], -s * ri[:, 0] + c * ri[:, 1], ri[:, 2]], axis=1)
    vrot = np.stack([c * vi[:, 0] + s * vi[:, 1], -s * vi[:, 0] + c * vi[:, 1], vi[:, 2]], axis=1)
    omega = np.array([0.0, 0.0, OMEGA_EARTH])
    return pos, vrot - np.cross(omega, pos)


def airborne_scene(scene_id="AIR-01", lat_deg=34.45, lon_deg=113.03, height_m=3000.0,
                   heading_deg=90.0, speed_mps=120.0, look_side="right", doppler_hz=(-322.0,),
                   lines=16000, columns=20000, near_range_m=2600.0, range_pixel_m=0.25,
                   azimuth_pixel_m=0.31, wavelength_m=0.03, margin_s=8.0, pos_rate_hz=10.0,
                   wobble_m=(0.0, 0.0), attitude_deg=None, strip=None, sensor="CASMSAR-X",
                   epoch="2012-05-20T02:00:00Z") -> Scene:
    """An X-band airborne scene like the paper's (Table 1): 120 m/s at 3000 m, 0.31 m x
    0.25 m pixels from 2600 m near range, constant (or polynomial) Doppler."""
    ati = azimuth_pixel_m / speed_mps
    duration = lines * ati
    t = np.arange(-margin_s, duration + margin_s + 1e-9, 1.0 / pos_rate_hz)
    pos, vel = airborne_track(lat_deg, lon_deg, height_m, heading_deg, speed_mps, t,
                              wobble_m=wobble_m)
    att = None
    if attitude_deg is not None:
        att = Attitude.constant(np.radians(attitude_deg[0]), np.radians(attitude_deg[1]))
    return Scene(id=scene_id, sensor=sensor, epoch=epoch,
                 radar=Radar(wavelength_m, look_side),
                 image=ImageGrid(lines, columns, 0.0, ati, near_range_m, range_pixel_m,
                                 azimuth_pixel_m),
                 doppler=Doppler(near_range_m, np.asarray(doppler_hz, dtype=float)),
                 trajectory=Trajectory(t, pos, vel), attitude=att, strip=strip)


def spaceborne_scene(scene_id="SAT-01", doppler_hz=(0.0,), look_side="right", lines=20000,
                     columns=15000, near_range_m=850e3, range_pixel_m=2.33,
                     line_interval_s=5.2e-4, wavelength_m=0.0555, bistatic=False,
                     u0_deg=40.0, attitude_deg=None) -> Scene:
    """A C-band LEO stripmap scene on an Earth-rotating circular orbit, state vectors every
    10 s, like Sentinel-1's annotation."""
    t = np.arange(-60.0, 60.0 + lines * line_interval_s + 1e-9, 10.0)
    pos, vel = orbit_track(t, u0_deg=u0_deg)
    ref = near_range_m + 0.5 * columns * range_pixel_m if bistatic else None
    att = None
    if attitude_deg is not None:
        att = Attitude.constant(np.radians(attitude_deg[0]), np.radians(attitude_deg[1]))
    return Scene(id=scene_id, sensor="SAT", epoch="2021-04-01T15:28:55Z",
                 radar=Radar(wavelength_m, look_side),
                 image=ImageGrid(lines, columns, 0.0, line_interval_s, near_range_m,
                                 range_pixel_m, 5.0, bistatic_reference_range_m=ref),
                 doppler=Doppler(near_range_m, np.asarray(doppler_hz, dtype=float)),
                 trajectory=Trajectory(t, pos, vel), attitude=att)
