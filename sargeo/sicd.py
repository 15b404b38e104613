"""SICD (NGA.STND.0024, Sensor Independent Complex Data): the image projection the standard
defines, image <-> R/Rdot contour <-> ground (Volume 3, "Image Projections Description").

The metadata are read with ``sarpy`` (a SICD NITF, or a SICD XML); the projection is
computed here, vectorized over points:

* image (row, column) -> image-plane coordinates ``xrow = (row - SCPPixel.Row) Row.SS``,
  ``ycol = (col - SCPPixel.Col) Col.SS`` (rows and columns counted in the full image; sargeo's
  pixel (0, 0) is ``ImageData.FirstRow/FirstCol``, the first pixel of the file);
* the centre-of-aperture time ``t = TimeCOAPoly(xrow, ycol)``, the aperture reference point
  ``ARP(t)`` and its velocity from ``ARPPoly``;
* the range and range rate of the pixel by the grid and image-formation type:
  ``RGAZIM`` + ``PFA`` (polar format: polar angle and spatial-frequency scale factor
  polynomials), ``RGZERO`` + ``RMA/INCA`` (closest-approach time and range, Doppler-rate
  scale factor), and the general case for ``PLANE``/``XRGYCR``/``XCTYAT`` grids (R and Rdot of
  the image-plane point itself);
* R/Rdot contour -> ground: intersection with a plane tangent to the constant-HAE surface,
  repeated until the point's height is the wanted one (closed form per plane);
* ground -> image: the scene point is moved into the image plane along the slant-plane normal,
  projected back to the plane through the point, and corrected until it lands on itself.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from .errors import InputError
from .geodesy import from_ecef, geodetic_to_ecef
from .models import ImageProjection, SensorModel
from .projection import GroundSolution, _normal

log = logging.getLogger(__name__)

_P = np.polynomial.polynomial


def is_sicd(path) -> bool:
    """A SICD NITF (by its NITF header and a SICD XML in a DES) or a SICD XML."""
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            head = fh.read(4096)
    except OSError:
        return False
    if head.startswith(b"NITF") or head.startswith(b"NSIF"):
        return True
    return p.suffix.lower() == ".xml" and b"<SICD" in head


@dataclass(frozen=True, eq=False)
class SicdGeometry:
    """What the SICD projection needs, as plain arrays (metres, seconds, ECF)."""

    source: str
    rows: int
    cols: int
    first_row: int
    first_col: int
    scp_pixel: np.ndarray          # (row, col) in the full image
    scp: np.ndarray                # (3,) ECF
    u_row: np.ndarray
    u_col: np.ndarray
    row_ss: float
    col_ss: float
    grid_type: str
    ifa: str
    time_coa: np.ndarray           # 2-D coefficients in (xrow, ycol)
    arp: np.ndarray                # (3, k) coefficients in t
    look: float                    # +1 left, -1 right
    collect_start: str = ""        # ISO 8601 UTC of t = 0 (Timeline.CollectStart)
    wavelength_m: float = 0.03     # centre wavelength (RadarCollection)
    raster: Optional[str] = None   # the NITF itself (its I/Q image), None for an XML
    radiometric: Optional[dict] = None   # {beta0|sigma0|gamma0: 2-D SF polynomial}
    image_plane: str = ""          # Grid.ImagePlane: SLANT, GROUND or OTHER
    polar_ang: Optional[np.ndarray] = None
    ksf: Optional[np.ndarray] = None
    time_ca: Optional[np.ndarray] = None
    r_ca_scp: Optional[float] = None
    drate_sf: Optional[np.ndarray] = None

    # -- image -> R/Rdot ------------------------------------------------------------------------
    def image_coordinates(self, row, col):
        """(xrow, ycol) metres of file pixels (row, col)."""
        xr = (np.asarray(row, float) + self.first_row - self.scp_pixel[0]) * self.row_ss
        yc = (np.asarray(col, float) + self.first_col - self.scp_pixel[1]) * self.col_ss
        return xr, yc

    def arp_at(self, t):
        """(N, 3) ARP positions and velocities at times ``t``."""
        t = np.asarray(t, float)
        pos = np.stack([_P.polyval(t, self.arp[k]) for k in range(3)], axis=-1)
        vel = np.stack([_P.polyval(t, _P.polyder(self.arp[k])) for k in range(3)], axis=-1)
        return pos, vel

    def rrdot(self, xr, yc):
        """(t_coa, ARP, VARP, R, Rdot) of image-plane coordinates (SICD Vol. 3)."""
        t = _P.polyval2d(xr, yc, self.time_coa)
        arp, varp = self.arp_at(t)
        if self.grid_type == "RGAZIM" and self.ifa == "PFA":
            d = arp - self.scp
            r_scp = np.linalg.norm(d, axis=-1)
            rdot_scp = np.einsum("ij,ij->i", varp, d) / r_scp
            theta = _P.polyval(t, self.polar_ang)
            dtheta = _P.polyval(t, _P.polyder(self.polar_ang))
            k = _P.polyval(theta, self.ksf)
            dk = _P.polyval(theta, _P.polyder(self.ksf))
            c, s = np.cos(theta), np.sin(theta)
            r = r_scp + k * (c * xr + s * yc)
            rdot = rdot_scp + dtheta * ((dk * c - k * s) * xr + (dk * s + k * c) * yc)
            return t, arp, varp, r, rdot
        if self.grid_type == "RGZERO":
            t_ca = _P.polyval(yc, self.time_ca)
            _, v_ca = self.arp_at(t_ca)
            v2 = np.einsum("ij,ij->i", v_ca, v_ca)
            r_ca = self.r_ca_scp + xr
            drsf = _P.polyval2d(xr, yc, self.drate_sf)
            dt = t - t_ca
            r = np.sqrt(r_ca * r_ca + drsf * v2 * dt * dt)
            return t, arp, varp, r, drsf * v2 * dt / r
        # PLANE / XRGYCR / XCTYAT: the image-plane point itself
        p = self.scp + xr[:, None] * self.u_row + yc[:, None] * self.u_col
        d = arp - p
        r = np.linalg.norm(d, axis=-1)
        return t, arp, varp, r, np.einsum("ij,ij->i", varp, d) / r

    # -- R/Rdot -> ground ------------------------------------------------------------------------
    def contour_on_plane(self, arp, varp, r, rdot, gref, u_z):
        """The point of the R/Rdot contour on the plane through ``gref`` with upward unit
        normal ``u_z`` (per point), on the look side; NaN where the contour misses it."""
        arpz = np.einsum("ij,ij->i", arp - gref, u_z)
        agpn = arp - arpz[:, None] * u_z
        with np.errstate(invalid="ignore"):
            g = np.sqrt(r * r - arpz * arpz)
            vz = np.einsum("ij,ij->i", varp, u_z)
            vx_vec = varp - vz[:, None] * u_z
            vx = np.linalg.norm(vx_vec, axis=-1)
            u_x = vx_vec / vx[:, None]
            u_y = np.cross(u_z, u_x)
            cos_a = (arpz * vz - r * rdot) / (g * vx)
            sin_a = self.look * np.sqrt(1.0 - cos_a * cos_a)
        return agpn + g[:, None] * (cos_a[:, None] * u_x + sin_a[:, None] * u_y)

    def rrdot_to_hae(self, arp, varp, r, rdot, hae, tol_m: float = 1e-6, maxiter: int = 12):
        """(N, 3) ground points of R/Rdot contours at ellipsoidal height ``hae``."""
        n = r.size
        hae = np.broadcast_to(np.asarray(hae, float), (n,))
        lon0, lat0, _ = from_ecef(self.scp[None])
        lat = np.full(n, np.radians(lat0[0]))
        lon = np.full(n, np.radians(lon0[0]))
        p = np.full((n, 3), np.nan)
        for _ in range(maxiter):
            gref = geodetic_to_ecef(lat, lon, hae)
            u_z = _normal(lat, lon)
            p = self.contour_on_plane(arp, varp, r, rdot, gref, u_z)
            lo, la, h = from_ecef(p)
            lat, lon = np.radians(la), np.radians(lo)
            if not np.any(np.abs(h - hae) > tol_m):
                break
        return p

    def image_to_ground(self, row, col, hae):
        """(N, 3) ECF of file pixels (row, col) at ellipsoidal height ``hae`` (scalar or per
        point)."""
        xr, yc = self.image_coordinates(np.atleast_1d(row), np.atleast_1d(col))
        _, arp, varp, r, rdot = self.rrdot(xr, yc)
        return self.rrdot_to_hae(arp, varp, r, rdot, hae)

    def image_to_dem(self, row, col, dem, tol_m: float = 1e-4, maxiter: int = 40):
        """(N, 3) ECF of file pixels on a :class:`sargeo.io.raster.Dem`: the height is taken
        from the DEM at the current point until it stops changing; NaN off the DEM."""
        xr, yc = self.image_coordinates(np.atleast_1d(row), np.atleast_1d(col))
        _, arp, varp, r, rdot = self.rrdot(xr, yc)
        h = np.full(r.size, float(np.nanmean(dem.heights_m)) + dem.geoid_offset_m)
        p = np.full((r.size, 3), np.nan)
        for _ in range(maxiter):
            p = self.rrdot_to_hae(arp, varp, r, rdot, h)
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
    def ground_to_image(self, ecef, tol_m: float = 1e-7, maxiter: int = 30):
        """(row, col, converged) file pixels of (N, 3) ECF points."""
        s = np.atleast_2d(np.asarray(ecef, float))
        n = s.shape[0]
        u_ipn = np.cross(self.u_row, self.u_col)
        u_ipn /= np.linalg.norm(u_ipn)
        arp, varp = self.arp_at(np.array([_P.polyval2d(0.0, 0.0, self.time_coa)]))
        u_spn = self.look * np.cross(varp[0], self.scp - arp[0])
        u_spn /= np.linalg.norm(u_spn)
        scale = 1.0 / float(u_spn @ u_ipn)
        m = np.array([[self.u_row @ self.u_row, self.u_row @ self.u_col],
                      [self.u_col @ self.u_row, self.u_col @ self.u_col]])
        m_inv = np.linalg.inv(m)
        lo, la, _ = from_ecef(s)
        u_z = _normal(np.radians(la), np.radians(lo))
        ip = s - (((s - self.scp) @ u_ipn) * scale)[:, None] * u_spn
        done = np.zeros(n, bool)
        xr = yc = None
        for _ in range(maxiter):
            d = ip - self.scp
            xr, yc = (np.stack([d @ self.u_row, d @ self.u_col], axis=-1) @ m_inv.T).T
            _, arp_p, varp_p, r, rdot = self.rrdot(xr, yc)
            back = self.contour_on_plane(arp_p, varp_p, r, rdot, s, u_z)
            ds = s - back
            err = np.linalg.norm(ds, axis=-1)
            done = err < tol_m
            if done.all() or not np.isfinite(err).any():
                break
            step = ds - ((ds @ u_ipn) * scale)[:, None] * u_spn
            ip = np.where(done[:, None], ip, ip + step)
        row = xr / self.row_ss + self.scp_pixel[0] - self.first_row
        col = yc / self.col_ss + self.scp_pixel[1] - self.first_col
        ok = done & np.isfinite(row) & np.isfinite(col)
        return np.where(ok, row, np.nan), np.where(ok, col, np.nan), ok


# -- reading ---------------------------------------------------------------------------------

def _meta(path):
    quiet = logging.getLogger("sarpy")     # its notes on odd fields are not for our users
    if not quiet.handlers:
        quiet.addHandler(logging.NullHandler())
    quiet.propagate = False
    try:
        if Path(path).suffix.lower() == ".xml":
            from sarpy.io.complex.sicd_elements.SICD import SICDType
            return SICDType.from_xml_file(str(path))
        from sarpy.io.complex.sicd import SICDReader
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return SICDReader(str(path)).sicd_meta
    except ImportError:
        raise InputError(path, "(file)", "sarpy installed to read SICD (pip install sarpy)") \
            from None
    except Exception as exc:    # noqa: BLE001 - sarpy raises many kinds for a bad file
        raise InputError(path, "(file)", "a SICD NITF or XML that sarpy reads",
                         got=f"{type(exc).__name__}: {str(exc).splitlines()[0][:160]}") from None


def _stack_padded(polys):
    out = np.zeros((len(polys), max(p.size for p in polys)))
    for k, p in enumerate(polys):
        out[k, :p.size] = p
    return out


def _need(path, value, field: str, what: str = "this element"):
    if value is None:
        raise InputError(path, field, what)
    return value


def _poly2(path, poly, field):
    return np.asarray(_need(path, poly, field, "a 2-D polynomial (the projection cannot be "
                            "formed without it)").get_array(), float)


def _poly1(path, poly, field):
    return np.asarray(_need(path, poly, field, "a polynomial").get_array(), float)


def read_sicd(path) -> SicdGeometry:
    """The projection geometry of a SICD NITF or XML; InputError naming the first field that
    is missing or of a kind the projection does not cover."""
    m = _meta(path)
    src = str(path)
    grid = _need(src, m.Grid, "Grid")
    gtype = _need(src, grid.Type, "Grid.Type")
    ifa = (m.ImageFormation.ImageFormAlgo if m.ImageFormation is not None else None) or "OTHER"
    im = _need(src, m.ImageData, "ImageData")
    scp = _need(src, m.GeoData.SCP.ECF if m.GeoData and m.GeoData.SCP else None,
                "GeoData.SCP.ECF").get_array()
    arp = _need(src, m.Position.ARPPoly if m.Position else None, "Position.ARPPoly")
    side = _need(src, m.SCPCOA.SideOfTrack if m.SCPCOA else None, "SCPCOA.SideOfTrack")
    kw = {}
    if gtype == "RGAZIM":
        if ifa != "PFA":
            raise InputError(src, "ImageFormation.ImageFormAlgo",
                             "PFA for an RGAZIM grid (RGAZCOMP is not supported)", got=ifa)
        pfa = _need(src, m.PFA, "PFA")
        kw["polar_ang"] = _poly1(src, pfa.PolarAngPoly, "PFA.PolarAngPoly")
        kw["ksf"] = _poly1(src, pfa.SpatialFreqSFPoly, "PFA.SpatialFreqSFPoly")
    elif gtype == "RGZERO":
        inca = _need(src, m.RMA.INCA if m.RMA is not None else None, "RMA.INCA")
        kw["time_ca"] = _poly1(src, inca.TimeCAPoly, "RMA.INCA.TimeCAPoly")
        kw["r_ca_scp"] = float(_need(src, inca.R_CA_SCP, "RMA.INCA.R_CA_SCP"))
        kw["drate_sf"] = _poly2(src, inca.DRateSFPoly, "RMA.INCA.DRateSFPoly")
    elif gtype not in ("PLANE", "XRGYCR", "XCTYAT"):
        raise InputError(src, "Grid.Type", "RGAZIM, RGZERO, PLANE, XRGYCR or XCTYAT", got=gtype)
    row = _need(src, grid.Row, "Grid.Row")
    col = _need(src, grid.Col, "Grid.Col")
    wavelength = 0.03
    rc = m.RadarCollection
    if rc is not None and rc.TxFrequency is not None and rc.TxFrequency.Min:
        f0 = 0.5 * (float(rc.TxFrequency.Min) + float(rc.TxFrequency.Max))
        wavelength = 299792458.0 / f0
    raster = src if not src.lower().endswith(".xml") else None
    radiometric = None
    if m.Radiometric is not None:
        radiometric = {q: np.asarray(getattr(m.Radiometric, k).get_array(), float)
                       for q, k in (("beta0", "BetaZeroSFPoly"), ("sigma0", "SigmaZeroSFPoly"),
                                    ("gamma0", "GammaZeroSFPoly"))
                       if getattr(m.Radiometric, k, None) is not None} or None
    return SicdGeometry(
        wavelength_m=wavelength, raster=raster, radiometric=radiometric,
        source=src, rows=int(im.NumRows), cols=int(im.NumCols),
        image_plane=str(grid.ImagePlane or "").upper(),
        first_row=int(im.FirstRow or 0), first_col=int(im.FirstCol or 0),
        scp_pixel=np.asarray(_need(src, im.SCPPixel, "ImageData.SCPPixel").get_array(), float),
        scp=np.asarray(scp, float),
        u_row=np.asarray(_need(src, row.UVectECF, "Grid.Row.UVectECF").get_array(), float),
        u_col=np.asarray(_need(src, col.UVectECF, "Grid.Col.UVectECF").get_array(), float),
        row_ss=float(_need(src, row.SS, "Grid.Row.SS")),
        col_ss=float(_need(src, col.SS, "Grid.Col.SS")),
        grid_type=gtype, ifa=ifa,
        time_coa=_poly2(src, grid.TimeCOAPoly, "Grid.TimeCOAPoly"),
        arp=_stack_padded([_poly1(src, getattr(arp, a), f"Position.ARPPoly.{a}")
                           for a in "XYZ"]),
        look=1.0 if side == "L" else -1.0,
        collect_start=str(np.datetime64(_need(src, m.Timeline.CollectStart if m.Timeline else
                                              None, "Timeline.CollectStart"), "ns")) + "Z",
        **kw)


# -- the scene model: a SICD behind sargeo's SensorModel -----------------------------------------

def to_scene(g: SicdGeometry):
    """A :class:`sargeo.scene.Scene` carrying ``g``: the trajectory is the ARP polynomial
    sampled every 0.25 s (for the sensor position of incidence, layover and shadow), the grid
    has the file's rows as lines and columns as columns; the projection itself is
    :class:`SicdModel`'s. The grid's time and range axes are representative only (the mid
    time and the SCP range), as the SICD grid is not a time-per-line grid."""
    from .radiometry import Calibration
    from .scene import Doppler, ImageGrid, Radar, Scene, Trajectory
    rr = np.array([0.0, 0.0, g.rows - 1.0, g.rows - 1.0, 0.5 * (g.rows - 1)])
    cc = np.array([0.0, g.cols - 1.0, 0.0, g.cols - 1.0, 0.5 * (g.cols - 1)])
    t, _, _, r, _ = g.rrdot(*g.image_coordinates(rr, cc))
    t0, t1 = float(t.min()), float(t.max())
    ts = np.arange(t0 - 2.0, t1 + 2.25, 0.25)
    pos, vel = g.arp_at(ts)
    dt = max((t1 - t0) / max(g.rows - 1, 1), 1e-9)
    image = ImageGrid(lines=g.rows, columns=g.cols, first_line_time_s=t0, line_interval_s=dt,
                      near_range_m=float(r[4]) - 0.5 * (g.cols - 1) * g.row_ss,
                      range_pixel_m=g.row_ss, azimuth_pixel_m=g.col_ss)
    return Scene(id=Path(g.source).stem, sensor="SICD", epoch=g.collect_start,
                 radar=Radar(g.wavelength_m, "left" if g.look > 0 else "right"), image=image,
                 doppler=Doppler.zero(), trajectory=Trajectory(ts, pos, vel), raster=g.raster,
                 source=g.source, sicd=g,
                 calibration=None if g.radiometric is None else Calibration(
                     "polynomials", polynomials=g.radiometric, to_xy=g.image_coordinates,
                     source=g.source))


def read_scene(path):
    """The :class:`sargeo.scene.Scene` of a SICD NITF or XML (see :func:`to_scene`)."""
    return to_scene(read_sicd(path))


def make_sicd_model(scene) -> "SicdModel":
    """The model of a SICD scene (what :func:`sargeo.models.make_model` returns for it)."""
    return SicdModel(scene)


class SicdModel(SensorModel):
    """The SICD projection behind the SensorModel protocol: ground -> image and the image's
    times and ranges come from the standard's projection; the sampled ARP trajectory gives
    sensor states."""

    def __init__(self, scene):
        super().__init__(scene, "rd")
        self.sicd = scene.sicd

    def ground_to_image(self, ecef, burst=None, **solver):
        pts = np.atleast_2d(np.asarray(ecef, float))
        row, col, ok = self.sicd.ground_to_image(pts)
        t, _, _, r, _ = self.sicd.rrdot(*self.sicd.image_coordinates(row, col))
        return ImageProjection(row, col, np.where(ok, t, np.nan), np.where(ok, r, np.nan),
                               np.full(row.shape, -1), np.where(ok, 0, 2),
                               np.ones(row.shape, int))

    def image_to_ground(self, line, column, height=None, dem=None) -> GroundSolution:
        """The standard's image -> ground on ``height`` or ``dem`` (what
        :func:`sargeo.projection.image_to_ground` answers for this model)."""
        g = self.sicd
        p = g.image_to_ground(line, column, height) if dem is None else \
            g.image_to_dem(line, column, dem)
        return GroundSolution(p, np.isfinite(p[:, 0]), np.ones(p.shape[0], dtype=np.int64))

    def image_times(self, line, column):
        """(COA time, COA time, range) of image positions (any shape; NaN stays NaN)."""
        line, column = np.broadcast_arrays(np.atleast_1d(np.asarray(line, float)),
                                           np.atleast_1d(np.asarray(column, float)))
        t, _, _, r, _ = self.sicd.rrdot(*self.sicd.image_coordinates(line.ravel(),
                                                                     column.ravel()))
        return t.reshape(line.shape), t.reshape(line.shape), r.reshape(line.shape)

    def image_coordinates(self, t, r, ok=None, burst=None):
        raise NotImplementedError("a SICD grid has no time/range image coordinates")

    def residuals(self, *a, **k):
        raise NotImplementedError("the adjuster does not take SICD scenes yet")
