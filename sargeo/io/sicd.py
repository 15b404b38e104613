"""SICD (NGA.STND.0024) metadata reader: a SICD NITF or XML, read with ``sarpy``, into the plain
arrays of :class:`sargeo.sensors.sicd.SicdGeometry` and a :class:`sargeo.scene.Scene` that
carries them. The projection itself is :mod:`sargeo.sensors.sicd`'s."""

from __future__ import annotations

import logging
import warnings
from pathlib import Path

import numpy as np

from ..calibration import Calibration
from ..errors import InputError, scene_checks_of
from ..scene import Doppler, ImageGrid, Radar, Scene, Trajectory
from ..sicd_grid import SicdGeometry
from .xmldoc import count, positive

log = logging.getLogger(__name__)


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
        f0 = 0.5 * (positive(src, "RadarCollection.TxFrequency.Min", rc.TxFrequency.Min,
                             "frequency", "Hz")
                    + positive(src, "RadarCollection.TxFrequency.Max", rc.TxFrequency.Max,
                               "frequency", "Hz"))
        wavelength = 299792458.0 / f0
    raster = src if not src.lower().endswith(".xml") else None
    radiometric = None
    if m.Radiometric is not None:
        radiometric = {q: np.asarray(getattr(m.Radiometric, k).get_array(), float)
                       for q, k in (("beta0", "BetaZeroSFPoly"), ("sigma0", "SigmaZeroSFPoly"),
                                    ("gamma0", "GammaZeroSFPoly"))
                       if getattr(m.Radiometric, k, None) is not None} or None
    ci = m.CollectionInfo
    collector = (str(ci.CollectorName).strip() if ci is not None and ci.CollectorName else "")
    return SicdGeometry(
        wavelength_m=wavelength, raster=raster, radiometric=radiometric,
        collector=f"{collector}-SICD" if collector else "SICD",
        pos_accuracy=_pos_accuracy(m, src),
        source=src, rows=count(src, "ImageData.NumRows", im.NumRows),
        cols=count(src, "ImageData.NumCols", im.NumCols),
        image_plane=str(grid.ImagePlane or "").upper(),
        first_row=int(im.FirstRow or 0), first_col=int(im.FirstCol or 0),
        scp_pixel=np.asarray(_need(src, im.SCPPixel, "ImageData.SCPPixel").get_array(), float),
        scp=np.asarray(scp, float),
        u_row=np.asarray(_need(src, row.UVectECF, "Grid.Row.UVectECF").get_array(), float),
        u_col=np.asarray(_need(src, col.UVectECF, "Grid.Col.UVectECF").get_array(), float),
        row_ss=positive(src, "Grid.Row.SS", _need(src, row.SS, "Grid.Row.SS"), "spacing", "m"),
        col_ss=positive(src, "Grid.Col.SS", _need(src, col.SS, "Grid.Col.SS"), "spacing", "m"),
        grid_type=gtype, ifa=ifa,
        time_coa=_poly2(src, grid.TimeCOAPoly, "Grid.TimeCOAPoly"),
        arp=_stack_padded([_poly1(src, getattr(arp, a), f"Position.ARPPoly.{a}")
                           for a in "XYZ"]),
        look=1.0 if side == "L" else -1.0,
        collect_start=str(np.datetime64(_need(src, m.Timeline.CollectStart if m.Timeline else
                                              None, "Timeline.CollectStart"), "ns")) + "Z",
        **kw)


#: Earth's rotation rate (rad/s) for the RIC_ECI frame of ``PosVelErr``
_OMEGA_EARTH = 7.2921151467e-5


def _pos_accuracy(m, src):
    """The accuracy a SICD states (``ErrorStatistics.Components``): ``PosVelErr`` (the ARP's
    position and velocity errors P1..V3 in its ``Frame`` with ``CorrCoefs``) as a 6 x 6 ECF
    covariance at the SCP's COA time, ``RadarSensor.RangeBias`` as the range-bias sigma;
    None when the product has no ``Components``."""
    from ..scene import PosAccuracy
    es = m.ErrorStatistics
    comp = es.Components if es is not None else None
    pv = comp.PosVelErr if comp is not None else None
    if pv is None:
        return None
    names = ("P1", "P2", "P3", "V1", "V2", "V3")
    sd = np.array([float(_need(src, getattr(pv, n), f"ErrorStatistics.Components.PosVelErr.{n}"))
                   for n in names])
    corr = np.eye(6)
    cc = pv.CorrCoefs
    if cc is not None:
        for i in range(6):
            for j in range(i + 1, 6):
                v = getattr(cc, names[i] + names[j], None)
                corr[i, j] = corr[j, i] = float(v) if v is not None else 0.0
    cov = corr * np.outer(sd, sd)
    frame = str(pv.Frame or "ECF").upper()
    t_scp = float(_need(src, m.SCPCOA.SCPTime, "SCPCOA.SCPTime"))
    if frame.startswith("RIC"):
        arp = np.asarray(_need(src, m.SCPCOA.ARPPos, "SCPCOA.ARPPos").get_array(), float)
        vel = np.asarray(_need(src, m.SCPCOA.ARPVel, "SCPCOA.ARPVel").get_array(), float)
        if frame.endswith("ECI"):
            vel = vel + np.cross([0.0, 0.0, _OMEGA_EARTH], arp)
        r = arp / np.linalg.norm(arp)
        c = np.cross(r, vel)
        c /= np.linalg.norm(c)
        rot = np.stack([r, np.cross(c, r), c], axis=-1)      # columns: radial, in-track, cross
        t = np.zeros((6, 6))
        t[:3, :3] = t[3:, 3:] = rot
        cov = t @ cov @ t.T
    elif frame != "ECF":
        raise InputError(src, "ErrorStatistics.Components.PosVelErr.Frame",
                         "ECF, RIC_ECF or RIC_ECI", got=frame)
    rs = comp.RadarSensor
    rb = float(rs.RangeBias) if rs is not None and rs.RangeBias is not None else None
    source = (f"SICD ErrorStatistics.Components.PosVelErr (Frame {frame}, P1..V3"
              + (", CorrCoefs" if cc is not None else "") + ")"
              + ("; RadarSensor.RangeBias" if rb is not None else ""))
    return PosAccuracy(position_m=float(np.sqrt(np.mean(sd[:3] ** 2))),
                       velocity_mps=float(np.sqrt(np.mean(sd[3:] ** 2))),
                       drift_mps=float(np.sqrt(np.mean(sd[3:] ** 2))), range_bias_m=rb,
                       pos_vel_cov=cov, pos_vel_time_s=t_scp, source=source)


def to_scene(g: SicdGeometry):
    """A :class:`sargeo.scene.Scene` carrying ``g``: the trajectory is the ARP polynomial
    sampled every 0.25 s (for the sensor position of incidence, layover and shadow), the grid
    has the file's rows as lines and columns as columns; the projection itself is
    :class:`SicdModel`'s. The grid's time and range axes are representative only (the mid
    time and the SCP range), as the SICD grid is not a time-per-line grid."""
    lines, cols = g.file_shape
    rr = np.array([0.0, 0.0, lines - 1.0, lines - 1.0, 0.5 * (lines - 1)])
    cc = np.array([0.0, cols - 1.0, 0.0, cols - 1.0, 0.5 * (cols - 1)])
    t, _, _, r, _ = g.rrdot(*g.image_coordinates(rr, cc))
    t0, t1 = float(t.min()), float(t.max())
    ts = np.arange(t0 - 2.0, t1 + 2.25, 0.25)
    pos, vel = g.arp_at(ts)
    dt = max((t1 - t0) / max(lines - 1, 1), 1e-9)
    image = ImageGrid(lines=lines, columns=cols, first_line_time_s=t0, line_interval_s=dt,
                      near_range_m=float(r[4]) - 0.5 * (cols - 1) * g.row_ss,
                      range_pixel_m=g.row_ss, azimuth_pixel_m=g.col_ss)
    return Scene(id=Path(g.source).stem, sensor=g.collector, epoch=g.collect_start,
                 radar=Radar(g.wavelength_m, "left" if g.look > 0 else "right"), image=image,
                 doppler=Doppler.zero(), trajectory=Trajectory(ts, pos, vel),
                 raster=None if g.raster is None else Path(g.raster).name,
                 source=g.source, sicd=g, pos_accuracy=g.pos_accuracy,
                 calibration=None if g.radiometric is None else Calibration(
                     "polynomials", polynomials=g.radiometric, to_xy=g.image_coordinates,
                     source=g.source))


def read_scene(path):
    """The :class:`sargeo.scene.Scene` of a SICD NITF or XML (see :func:`to_scene`)."""
    g = read_sicd(path)
    with scene_checks_of(path):
        return to_scene(g)
