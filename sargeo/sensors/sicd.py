"""SICD (NGA.STND.0024, Sensor Independent Complex Data): the image projection the standard
defines, image <-> R/Rdot contour <-> ground (Volume 3, "Image Projections Description"),
vectorized over points, on the grid of :class:`sargeo.sicd_grid.SicdGeometry` (image ->
centre-of-aperture time, ARP, R and Rdot):

* R/Rdot contour -> ground: intersection with a plane tangent to the constant-HAE surface,
  repeated until the point's height is the wanted one (closed form per plane);
* ground -> image: the scene point is moved into the image plane along the slant-plane normal,
  projected back to the plane through the point, and corrected until it lands on itself.

:class:`SicdModel` puts it behind the sensor-model protocol.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..geodesy import ellipsoid_up, from_ecef, geodetic_to_ecef
from ..sicd_grid import SicdGeometry
from .base import GroundSolution, ImageProjection, Residuals
from .rcd import SensorModel

_P = np.polynomial.polynomial


# -- R/Rdot -> ground ------------------------------------------------------------------------
def contour_on_plane(geo: SicdGeometry, arp, varp, r, rdot, gref, u_z):
    """The point of the R/Rdot contour on the plane through ``gref`` with upward unit
    normal ``u_z`` (per point), on the look side; NaN where the contour misses it, and for
    inputs out of any physical range (the R/Rdot of a point far off the image overflow):
    no floating-point warnings."""
    with np.errstate(all="ignore"):
        arpz = np.einsum("ij,ij->i", arp - gref, u_z)
        agpn = arp - arpz[:, None] * u_z
        g = np.sqrt(r * r - arpz * arpz)
        vz = np.einsum("ij,ij->i", varp, u_z)
        vx_vec = varp - vz[:, None] * u_z
        vx = np.linalg.norm(vx_vec, axis=-1)
        u_x = vx_vec / vx[:, None]
        u_y = np.cross(u_z, u_x)
        cos_a = (arpz * vz - r * rdot) / (g * vx)
        sin_a = geo.look * np.sqrt(1.0 - cos_a * cos_a)
        p = agpn + g[:, None] * (cos_a[:, None] * u_x + sin_a[:, None] * u_y)
    p[~np.isfinite(p).all(axis=-1)] = np.nan
    return p


def rrdot_to_hae(geo, arp, varp, r, rdot, hae, tol_m: float = 1e-6, maxiter: int = 12):
    """(N, 3) ground points of R/Rdot contours at ellipsoidal height ``hae``."""
    n = r.size
    hae = np.broadcast_to(np.asarray(hae, float), (n,))
    lon0, lat0, _ = from_ecef(geo.scp[None])
    lat = np.full(n, np.radians(lat0[0]))
    lon = np.full(n, np.radians(lon0[0]))
    p = np.full((n, 3), np.nan)
    for _ in range(maxiter):
        gref = geodetic_to_ecef(lat, lon, hae)
        u_z = ellipsoid_up(lat, lon)
        p = contour_on_plane(geo, arp, varp, r, rdot, gref, u_z)
        lo, la, h = from_ecef(p)
        lat, lon = np.radians(la), np.radians(lo)
        if not np.any(np.abs(h - hae) > tol_m):
            break
    return p


def image_to_ground(geo, row, col, hae):
    """(N, 3) ECF of file pixels (row, col) at ellipsoidal height ``hae`` (scalar or per
    point)."""
    with np.errstate(all="ignore"):     # pixels far off the image: NaN, no warnings
        xr, yc = geo.image_coordinates(np.atleast_1d(row), np.atleast_1d(col))
        _, arp, varp, r, rdot = geo.rrdot(xr, yc)
    return rrdot_to_hae(geo, arp, varp, r, rdot, hae)


def image_to_dem(geo, row, col, dem, tol_m: float = 1e-4, maxiter: int = 40):
    """(N, 3) ECF of file pixels on a :class:`sargeo.io.raster.Dem`: the height is taken
    from the DEM at the current point until it stops changing; NaN off the DEM."""
    with np.errstate(all="ignore"):     # pixels far off the image: NaN, no warnings
        xr, yc = geo.image_coordinates(np.atleast_1d(row), np.atleast_1d(col))
        _, arp, varp, r, rdot = geo.rrdot(xr, yc)
    return rrdot_to_dem(geo, arp, varp, r, rdot, dem, tol_m, maxiter)


def rrdot_to_dem(geo, arp, varp, r, rdot, dem, tol_m: float = 1e-4, maxiter: int = 40):
    """(N, 3) ECF of R/Rdot contours on a DEM (see :func:`image_to_dem`)."""
    h = np.full(r.size, float(np.nanmean(dem.heights_m)) + dem.geoid_offset_m)
    p = np.full((r.size, 3), np.nan)
    for _ in range(maxiter):
        p = rrdot_to_hae(geo, arp, varp, r, rdot, h)
        lo, la, _ = from_ecef(p)
        h_new = dem.sample_geodetic(lo, la)
        moved = np.abs(h_new - h)
        h = np.where(np.isfinite(h_new), h_new, h)
        if not np.any(moved > tol_m):
            break
    lo, la, _ = from_ecef(p)
    off = ~np.isfinite(dem.sample_geodetic(lo, la)) | (moved > tol_m)
    p[off] = np.nan
    return p


# -- ground -> image --------------------------------------------------------------------------
def ground_to_image(geo, ecef, tol_m: float = 1e-7, maxiter: int = 30):
    """(row, col, converged) file pixels of (N, 3) ECF points."""
    s = np.atleast_2d(np.asarray(ecef, float))
    n = s.shape[0]
    u_ipn = np.cross(geo.u_row, geo.u_col)
    u_ipn /= np.linalg.norm(u_ipn)
    arp, varp = geo.arp_at(np.array([_P.polyval2d(0.0, 0.0, geo.time_coa)]))
    u_spn = geo.look * np.cross(varp[0], geo.scp - arp[0])
    u_spn /= np.linalg.norm(u_spn)
    scale = 1.0 / float(u_spn @ u_ipn)
    m = np.array([[geo.u_row @ geo.u_row, geo.u_row @ geo.u_col],
                  [geo.u_col @ geo.u_row, geo.u_col @ geo.u_col]])
    m_inv = np.linalg.inv(m)
    lo, la, _ = from_ecef(s)
    u_z = ellipsoid_up(np.radians(la), np.radians(lo))
    ip = s - (((s - geo.scp) @ u_ipn) * scale)[:, None] * u_spn
    done = np.zeros(n, bool)
    xr = yc = None
    # a point far off the image walks the image plane out of any physical range (its
    # polynomials overflow): it ends as NaN, without floating-point warnings
    with np.errstate(all="ignore"):
        for _ in range(maxiter):
            d = ip - geo.scp
            xr, yc = (np.stack([d @ geo.u_row, d @ geo.u_col], axis=-1) @ m_inv.T).T
            _, arp_p, varp_p, r, rdot = geo.rrdot(xr, yc)
            back = contour_on_plane(geo, arp_p, varp_p, r, rdot, s, u_z)
            ds = s - back
            err = np.linalg.norm(ds, axis=-1)
            done = err < tol_m
            if done.all() or not np.isfinite(err).any():
                break
            step = ds - ((ds @ u_ipn) * scale)[:, None] * u_spn
            ip = np.where(done[:, None], ip, ip + step)
        row, col = geo.pixels(xr, yc)
    ok = done & np.isfinite(row) & np.isfinite(col)
    return np.where(ok, row, np.nan), np.where(ok, col, np.nan), ok


# -- the corrected projection, row by row over many scenes ------------------------------------
#
# A pixel's R/Rdot contour is the one the metadata define; the Eq. 16 correction moves its apex
# to ``ARP(t) + Eq. 16`` at ``t = t_COA - dx0 time_per_px_s``, its range to
# ``R - dy0 range_per_px_m`` (as a time/range grid's line and column move by dx0, dy0: SPEC 5's
# ``line = ... + dx0`` is the pixel's time earlier by dx0 line intervals), its cone to the
# velocity plus ``(vE, vN, vU)`` (``rd``), the velocity turned by the RCD angles in the flight
# frame of the ARP (``rcd``), or zero Doppler (``leberl``). The projection conditions of a
# ground point P at a pixel are ``c = (|S - P| - R, V . (S - P) / |S - P| - Rdot) = 0``.
# Every function takes ``si``, each row's scene in the stacks, so that one call evaluates a
# block's SICD measurements together.

#: complex step (dimensionless: steps in m and s are this small against any value)
_H = 1e-20


@dataclass(frozen=True, eq=False)
class CorrectionStack:
    """The corrections of S SICD models as (S, ...) arrays: the ENU frame, t_ref, the position
    polynomial (S, 3, 2) (east/north/up x offset/drift), the RCD angles f, g (S, 2), the ECEF
    velocity offset (S, 3), the time and range biases (s, m)."""

    enu: np.ndarray
    t_ref: np.ndarray
    pos: np.ndarray
    f: np.ndarray
    g: np.ndarray
    vel: np.ndarray
    dt_s: np.ndarray
    dr_m: np.ndarray
    time_px: np.ndarray
    range_px: np.ndarray

    def take(self, si) -> "CorrectionStack":
        """The stack of rows ``si`` (see :meth:`sargeo.sicd_grid.GridStack.take`)."""
        return CorrectionStack(**{f.name: getattr(self, f.name)[si] for f in fields(self)})

    @classmethod
    def of(cls, models) -> "CorrectionStack":
        cs = [m.correction for m in models]
        return cls(enu=np.array([m.enu for m in models]),
                   t_ref=np.array([c.t_ref_s for c in cs]),
                   pos=np.array([[c.a, c.b, c.c] for c in cs], float),
                   f=np.array([c.f for c in cs], float), g=np.array([c.g for c in cs], float),
                   vel=np.array([np.asarray(c.v_mps, float) @ m.enu
                                 for c, m in zip(cs, models)]),
                   dt_s=np.array([c.dx0_px * m.time_per_px_s for c, m in zip(cs, models)]),
                   dr_m=np.array([c.dy0_px * m.range_per_px_m for c, m in zip(cs, models)]),
                   time_px=np.array([m.time_per_px_s for m in models]),
                   range_px=np.array([m.range_per_px_m for m in models]))


def _sensor_rows(cs, kind, si, ts, arp, varp):
    """Corrected apex S, cone vector V and (|V|, di/dphi, di/dkappa, tau) of rows at apex
    times ``ts`` with the ARP there."""
    from .correction import cone_axis, flight_frame
    tau = ts - cs.t_ref[si]
    coef = cs.pos[si]                                        # (N, 3 axes, 2)
    enu = cs.enu[si]                                         # (N, 3 axes, 3)
    s = arp + np.einsum("na,nai->ni", coef[:, :, 0] + coef[:, :, 1] * tau[:, None], enu)
    if not kind.attitude_params:
        return s, varp + cs.vel[si], (None, None, None, tau)
    f, g = cs.f[si], cs.g[si]
    axis, d_phi, d_kap = cone_axis(flight_frame(arp, varp), f[:, 0] + f[:, 1] * tau,
                                   g[:, 0] + g[:, 1] * tau, derivatives=True)
    speed = np.sqrt(np.einsum("ij,ij->i", varp, varp))
    return s, speed[:, None] * axis, (speed, d_phi, d_kap, tau)


def _conditions_rows(gs, cs, kind, si, p, xr, yc, dt=0.0):
    """(N, 2) projection conditions of points ``p`` at image-plane coordinates, and the
    geometry (V, u, rho, extra)."""
    t, arp, varp, r, rdot = gs.rrdot(si, xr, yc)
    shift = cs.dt_s[si]
    if np.any(shift) or np.iscomplexobj(dt) or np.any(dt):
        ts = t - shift + dt
        arp, varp = gs.arp_at(si, ts)
    else:
        ts = t
    s, v, extra = _sensor_rows(cs, kind, si, ts, arp, varp)
    r = r - cs.dr_m[si]
    if not kind.doppler:
        rdot = np.zeros_like(rdot)
    d = s - p
    rho = np.sqrt(np.einsum("ij,ij->i", d, d))
    u = d / rho[:, None]
    return np.stack([rho - r, np.einsum("ij,ij->i", v, u) - rdot], -1), (v, u, rho, extra)


def _linearise_rows(gs, cs, kind, si, p, row, col):
    """Conditions (N, 2), their pixel Jacobian (N, 2, 2) per file (line, column), and the
    geometry, from two complex evaluations."""
    xr, yc = gs.image_coordinates(si, row, col)
    cr, aux = _conditions_rows(gs, cs, kind, si, p, xr + 1j * _H, yc)
    cc, _ = _conditions_rows(gs, cs, kind, si, p, xr, yc + 1j * _H)
    ss = gs.ss[si]
    d_row, d_col = cr.imag * (ss[:, 0] / _H)[:, None], cc.imag * (ss[:, 1] / _H)[:, None]
    swap = gs.swap[si][:, None]               # the file's line is the grid's column
    jac = np.stack([np.where(swap, d_col, d_row), np.where(swap, d_row, d_col)], axis=-1)
    v, u, rho, extra = aux
    return cr.real, jac, (v.real, u.real, rho.real,
                          tuple(None if a is None else a.real for a in extra))


def solve_rows(gs, cs, kind, si, p, row, col, tol_px: float = 1e-4, maxiter: int = 10):
    """Newton on the projection conditions from (row, col): the pixels of points ``p``, a
    converged mask, and the pixel Jacobian and geometry of the last linearisation
    (``tol_px``: the last step; the conditions bend by less than 1e-4 of a pixel's worth per
    pixel, so what is left after a step below 1e-4 px is below 1e-10 px, and the last
    Jacobian, taken within a tenth of a pixel of the solution, is its Jacobian to 1e-5)."""
    row = np.array(row, float)
    col = np.array(col, float)
    n = row.size
    todo = np.flatnonzero(np.isfinite(row) & np.isfinite(col) & np.isfinite(p[:, 0]))
    done = np.zeros(n, bool)
    jac_all = np.full((n, 2, 2), np.nan)
    geo = [np.full((n, 3), np.nan), np.full((n, 3), np.nan), np.full(n, np.nan),
           [None, None, None, np.full(n, np.nan)]]
    chord = np.zeros(n, bool)       # rows whose Jacobian is kept (their last step was small)
    for _ in range(maxiter):
        if todo.size == 0:
            break
        # a step below a tenth of a pixel leaves the pixel Jacobian as it was to 1e-7: the
        # next steps reuse it (one real evaluation instead of two complex ones)
        lin = todo[~chord[todo]]
        keep = todo[chord[todo]]
        step = np.zeros((todo.size, 2))
        pos = np.searchsorted(todo, lin)
        if lin.size:
            c, jac, (v, u, rho, extra) = _linearise_rows(
                gs, cs, kind, _rows(si, lin, n), p[lin], row[lin], col[lin])
            jac_all[lin] = jac
            geo[0][lin], geo[1][lin], geo[2][lin] = v, u, rho
            for k, a in enumerate(extra):
                if a is not None:
                    if geo[3][k] is None:
                        geo[3][k] = np.full((n,) + a.shape[1:], np.nan)
                    geo[3][k][lin] = a
            step[pos] = _solve2(jac, c)
        if keep.size:
            xr, yc = gs.image_coordinates(_rows(si, keep, n), row[keep], col[keep])
            c, _ = _conditions_rows(gs, cs, kind, _rows(si, keep, n), p[keep], xr, yc)
            step[np.searchsorted(todo, keep)] = _solve2(jac_all[keep], c)
        row[todo] -= step[:, 0]
        col[todo] -= step[:, 1]
        size = np.abs(step).max(axis=1)
        chord[todo[size < 0.1]] = True
        fine = size < tol_px
        done[todo[fine]] = True
        todo = todo[~fine & np.isfinite(step).all(axis=1)]
    return (np.where(done, row, np.nan), np.where(done, col, np.nan), done,
            (jac_all, (geo[0], geo[1], geo[2], tuple(geo[3]))))


def _solve2(jac, c):
    """(N, 2) solutions of the 2 x 2 systems ``jac x = c``; NaN where a system is singular
    (no pixel moves the conditions: e.g. zero Doppler on a spotlight's constant COA time)."""
    a, b, cc, d = jac[:, 0, 0], jac[:, 0, 1], jac[:, 1, 0], jac[:, 1, 1]
    det = a * d - b * cc
    scale = np.abs(a * d) + np.abs(b * cc)
    with np.errstate(invalid="ignore", divide="ignore"):
        det = np.where(np.abs(det) > 1e-12 * scale, det, np.nan)
        return np.stack([(d * c[:, 0] - b * c[:, 1]) / det,
                         (a * c[:, 1] - cc * c[:, 0]) / det], axis=1)


def _rows(si, idx, n):
    """The scene index of rows ``idx`` of ``n`` (``si`` an index array, or ``slice(None)``
    over a stack taken row by row, kept as it is when ``idx`` is every row)."""
    if isinstance(si, slice):
        return si if idx.size == n else idx
    return si[idx]


def residual_rows(gs, cs, kind, si, p, line, column, partials=False) -> Residuals:
    """SPEC 5 residuals of SICD measurements (rows of scenes ``si``): (row, column) of the
    points under the corrected projection minus the measured ones (px), Newton started at the
    measured pixel; with ``partials`` their exact derivatives by implicit differentiation,
    ``d pixel / d q = -(dc/d pixel)^-1 dc/dq`` (``"point"``: the point block only)."""
    p = np.atleast_2d(np.asarray(p, float))
    row0 = np.atleast_1d(np.asarray(line, float))
    col0 = np.atleast_1d(np.asarray(column, float))
    gs, cs, si = gs.take(si), cs.take(si), slice(None)     # gathered once for every pass
    row, col, _, (jac, geo) = solve_rows(gs, cs, kind, si, p, row0, col0)
    v_x, v_y = row - row0, col - col0
    if not partials:
        return Residuals(v_x, v_y)
    n = p.shape[0]
    ok = np.flatnonzero(np.isfinite(v_x))
    nc = len(kind.orientation_names)
    d_point = np.full((n, 2, 3), np.nan)
    d_orient = np.full((n, 2, nc), np.nan)
    d_cal = np.full((n, 2, 2), np.nan)
    if ok.size:
        lin = (jac[ok], (geo[0][ok], geo[1][ok], geo[2][ok],
                         tuple(None if a is None else a[ok] for a in geo[3])))
        dp, do, dc = _partials_rows(gs.take(ok), cs.take(ok), kind, si, p[ok], row[ok],
                                    col[ok], partials != "point", lin)
        d_point[ok] = dp
        if do is not None:
            d_orient[ok], d_cal[ok] = do, dc
    if partials == "point":
        return Residuals(v_x, v_y, d_point)
    return Residuals(v_x, v_y, d_point, d_orient, d_cal)


def _partials_rows(gs, cs, kind, si, p, row, col, orientation: bool, lin):
    """d pixel / d (point, orientation, calibration) at solved pixels, from the pixel
    Jacobian and geometry ``lin`` of Newton's last linearisation there."""
    jac, (v, u, rho, (speed, d_phi, d_kap, tau)) = lin
    with np.errstate(invalid="ignore", divide="ignore"):
        jinv = np.linalg.inv(jac)
    # dc/dS: the range and the cone condition against the apex
    w = (v - np.einsum("ij,ij->i", v, u)[:, None] * u) / rho[:, None]
    dc_ds = np.stack([u, w], axis=1)                               # (N, 2, 3)
    d_point = jinv @ dc_ds                   # dc/dP = -dc/dS, and d pixel = -J^-1 dc
    if not orientation:
        return d_point, None, None
    n = p.shape[0]
    nc = len(kind.orientation_names)
    enu = cs.enu[si]
    dc = np.zeros((n, 2, nc))
    for q in range(3):
        g = np.einsum("nci,ni->nc", dc_ds, enu[:, q])
        dc[:, :, 2 * q], dc[:, :, 2 * q + 1] = g, g * tau[:, None]
    if kind.attitude_params:
        gf = speed * np.einsum("ij,ij->i", u, d_phi)
        gk = speed * np.einsum("ij,ij->i", u, d_kap)
        dc[:, 1, 6], dc[:, 1, 7] = gf, gf * tau
        dc[:, 1, 8], dc[:, 1, 9] = gk, gk * tau
    else:
        dc[:, 1, 6:9] = np.einsum("ni,nqi->nq", u, enu)
    # the time bias by complex step on the apex time, the range bias in closed form
    xr, yc = gs.image_coordinates(si, row, col)
    ct, _ = _conditions_rows(gs, cs, kind, si, p, xr, yc, dt=1j * _H)
    dcal = np.zeros((n, 2, 2))
    dcal[:, :, 0] = -ct.imag * (cs.time_px[si] / _H)[:, None]
    dcal[:, 0, 1] = cs.range_px[si]
    return d_point, -jinv @ dc, -jinv @ dcal


# -- the scene model: a SICD behind sargeo's SensorModel -----------------------------------------


def make_sicd_model(scene, model="rcd", correction=None) -> "SicdModel":
    """The model of a SICD scene (what :func:`sargeo.sensors.make_model` returns for it)."""
    return SicdModel(scene, model, correction)


class SicdModel(SensorModel):
    """The SICD projection behind the SensorModel protocol, with the Eq. 16 correction
    (:mod:`sargeo.sensors.correction`) applied the way the standard applies its adjustable
    parameters (see the row functions above): ground -> image solves the projection
    conditions by Newton in the pixel, their pixel Jacobian by complex-step differentiation of
    the standard's image -> R/Rdot equations, exact to rounding. The residuals are
    ``(row, column)`` of a point minus the measured ones, with exact partials by implicit
    differentiation."""

    #: the residuals are the pixel differences themselves (see :func:`image_partials`)
    pixel_residuals = True

    def __init__(self, scene, model="rcd", correction=None):
        super().__init__(scene, model, correction)
        g = self.sicd = scene.sicd
        if not self.kind.doppler and not np.any(np.asarray(g.time_coa).ravel()[1:]):
            from ..errors import InputError
            raise InputError(scene.source or scene.id, "Grid.TimeCOAPoly",
                             f"a COA time that varies over the image for the {self.kind.id} "
                             "model (zero Doppler cannot place a spotlight's azimuth: all its "
                             "pixels share one COA time)", got="a constant")
        #: the SCP's COA time (s) and the self-calibration's units
        self.t_scp_s = float(_P.polyval2d(0.0, 0.0, g.time_coa))
        _, v = g.arp_at(np.array([self.t_scp_s]))
        self.time_per_px_s = g.col_ss / float(np.linalg.norm(v[0]))
        self.range_per_px_m = g.row_ss

    @property
    def _standard(self) -> bool:
        """True when the model is the standard's own projection (no correction, Doppler)."""
        return self.correction.is_identity and self.kind.doppler

    def _stacks(self, n: int):
        return self.sicd._stack, CorrectionStack.of([self]), np.zeros(n, np.int64)

    def _projection_set(self, xr, yc):
        """(S, V, R, Rdot) of image-plane coordinates under the correction."""
        gs, cs, si = self._stacks(np.size(xr))
        t, arp, varp, r, rdot = gs.rrdot(si, xr, yc)
        ts = t - cs.dt_s[si]
        if self.correction.dx0_px:
            arp, varp = gs.arp_at(si, ts)
        s, v, _ = _sensor_rows(cs, self.kind, si, ts, arp, varp)
        return s, v, r - cs.dr_m[si], rdot if self.kind.doppler else np.zeros_like(rdot)

    # -- the SensorModel protocol ------------------------------------------------------------
    def ground_to_image(self, ecef, burst=None, **solver):
        pts = np.atleast_2d(np.asarray(ecef, float))
        row, col, ok = ground_to_image(self.sicd, pts)
        if not self._standard and ok.any():
            # the standard's solution (which picks the look side) starts Newton under the
            # correction
            row, col, ok2, _ = solve_rows(*self._stacks(len(pts))[:2], self.kind,
                                          np.zeros(len(pts), np.int64), pts, row, col)
            ok = ok & ok2
        t, r = self.image_times(row, col)[::2]
        return ImageProjection(row, col, np.where(ok, t, np.nan), np.where(ok, r, np.nan),
                               np.full(row.shape, -1), np.where(ok, 0, 2),
                               np.ones(row.shape, int))

    def image_to_ground(self, line, column, height=None, dem=None) -> GroundSolution:
        """The standard's image -> ground, with the corrected projection set, on ``height``
        or ``dem`` (what :func:`sargeo.projection.image_to_ground` answers for this model)."""
        g = self.sicd
        xr, yc = g.image_coordinates(np.atleast_1d(np.asarray(line, float)),
                                     np.atleast_1d(np.asarray(column, float)))
        s, v, r, rdot = self._projection_set(xr, yc)
        p = rrdot_to_hae(g, s, v, r, rdot, height) if dem is None else \
            rrdot_to_dem(g, s, v, r, rdot, dem)
        return GroundSolution(p, np.isfinite(p[:, 0]), np.ones(p.shape[0], dtype=np.int64))

    def image_times(self, line, column):
        """(apex time, apex time, range) of image positions under the time and range bias
        (any shape; NaN stays NaN)."""
        line, column = np.broadcast_arrays(np.atleast_1d(np.asarray(line, float)),
                                           np.atleast_1d(np.asarray(column, float)))
        t, _, _, r, _ = self.sicd.rrdot(*self.sicd.image_coordinates(line.ravel(),
                                                                     column.ravel()))
        t = t - self.correction.dx0_px * self.time_per_px_s
        r = r - self.correction.dy0_px * self.range_per_px_m
        return t.reshape(line.shape), t.reshape(line.shape), r.reshape(line.shape)

    def image_coordinates(self, t, r, ok=None, burst=None):
        raise NotImplementedError("a SICD grid has no time/range image coordinates")

    def residuals(self, ecef, line, column, partials=False) -> Residuals:
        """(row, column) of the points under the model minus the measured ones (px), and with
        ``partials`` their exact derivatives (``"point"``: the point block only): SPEC 5's
        residuals for a SICD, whose image is not a time/range grid
        (:func:`residual_rows`)."""
        n = np.atleast_2d(np.asarray(ecef, float)).shape[0]
        gs, cs, si = self._stacks(n)
        return residual_rows(gs, cs, self.kind, si, ecef, line, column, partials)


class SicdBlock:
    """The SICD scenes of a block evaluated together: their grids stacked once, their
    corrections at every call (:func:`residual_rows` over all their measurements)."""

    def __init__(self, models):
        from ..sicd_grid import GridStack
        self.grids = GridStack.of([m.sicd for m in models])
        self.kind = models[0].kind

    def residuals(self, models, si, ecef, line, column, partials=False) -> Residuals:
        """Residuals of measurements of scenes ``si`` (indices into ``models``, the current
        models of the stacked scenes, in the order given at construction)."""
        return residual_rows(self.grids, CorrectionStack.of(models), self.kind, si, ecef, line,
                             column, partials)
