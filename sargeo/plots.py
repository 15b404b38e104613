"""Quick-look plots drawn with OpenCV (no plotting library needed)."""

from __future__ import annotations

import numpy as np

from .geodesy import enu_basis, geodetic
from .models import SensorModel
from .projection import image_to_ground


def residual_plot(path, problem, result, size: int = 1400, arrow_scale: float = 1000.0) -> None:
    """PNG of the block: scene footprints, control (green), check (blue) and tie (grey)
    points, check-point plane errors as arrows (x ``arrow_scale``), rejected measurements
    (red crosses)."""
    import cv2
    from .io.atomic import atomic_path
    p = problem
    pts = np.where(np.isfinite(result.points_ecef), result.points_ecef, np.nan)
    ok = np.isfinite(pts[:, 0])
    centre = np.nanmean(pts[ok], axis=0)
    g = geodetic(centre)[0]
    r = enu_basis(g[0], g[1])
    enu = (pts - centre) @ r.T
    h = float(np.nanmean(geodetic(pts[ok])[:, 2]))
    feet = []
    for sc in p.scenes:
        m = SensorModel(sc, "rd")
        li = [0, 0, sc.image.lines - 1, sc.image.lines - 1]
        co = [0, sc.image.columns - 1, sc.image.columns - 1, 0]
        gnd = image_to_ground(m, li, co, height=h)
        if gnd.converged.all():
            feet.append((gnd.ecef - centre) @ r.T)
    allxy = np.concatenate([enu[ok, :2]] + [f[:, :2] for f in feet])
    lo, hi = allxy.min(0), allxy.max(0)
    span = float((hi - lo).max()) * 1.05
    mid = 0.5 * (lo + hi)

    def px(e):
        x = (e[..., 0] - mid[0]) / span * (size - 40) + size / 2
        y = size / 2 - (e[..., 1] - mid[1]) / span * (size - 40)
        return np.stack([x, y], -1).round().astype(np.int32)

    img = np.full((size, size, 3), 255, np.uint8)
    for f in feet:
        cv2.polylines(img, [px(f)], True, (200, 170, 120), 1, cv2.LINE_AA)
    known = np.isfinite(p.known_ecef[:, 0])
    for k in np.flatnonzero(ok):
        c = tuple(int(v) for v in px(enu[k]))
        colour = (0, 160, 0) if p.control[k] else ((200, 80, 0) if known[k] else (150, 150, 150))
        cv2.circle(img, c, 4 if known[k] else 1, colour, -1, cv2.LINE_AA)
        if known[k] and not p.control[k]:
            d = (pts[k] - p.known_ecef[k]) @ r.T
            tip = tuple(int(v) for v in px(enu[k] + arrow_scale * np.array([d[0], d[1], 0])))
            cv2.arrowedLine(img, c, tip, (200, 80, 0), 1, cv2.LINE_AA, tipLength=0.2)
    for k in np.flatnonzero(result.rejected):
        q = p.meas_point[k]
        if np.isfinite(enu[q, 0]):
            x, y = px(enu[q])
            cv2.drawMarker(img, (int(x), int(y)), (0, 0, 220), cv2.MARKER_CROSS, 10, 2)
    text = (f"{len(p.scenes)} scenes, sigma0 {result.sigma0:.3f}; green control, blue check "
            f"(arrows: plane error x{arrow_scale:g}), red rejected")
    cv2.putText(img, text, (15, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    with atomic_path(path, suffix=".png") as tmp:
        cv2.imwrite(str(tmp), img)
