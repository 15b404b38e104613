"""Helpers shared by the commands: loading scenes and orientations, priors options."""

from __future__ import annotations

import logging
import math
from pathlib import Path

log = logging.getLogger("sargeo.cli")


def load_scene(path):
    """A ``sargeo-scene/1`` JSON or a Sentinel-1 annotation XML."""
    from sargeo.errors import InputError
    from sargeo.io import scene_json, sentinel1
    p = Path(path)
    if not p.exists():
        raise InputError(path, "(file)", "an existing scene file")
    if sentinel1.is_annotation(p):
        return sentinel1.read_scene(p)
    return scene_json.read_scene(p)


def scene_files(items):
    """Scene files from arguments that are files or folders (their *.json and *.xml)."""
    out = []
    for it in items:
        path = Path(it)
        if path.is_dir():
            out += sorted(path.glob("*.json")) + sorted(path.glob("*.xml"))
        else:
            out.append(path)
    return out


def finite_or_null(obj):
    """JSON has no NaN: non-finite numbers (numpy's too) become null, tuples lists."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_or_null(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_or_null(v) for v in obj]
    return obj


def load_orientation(path):
    if path is None:
        return None
    from sargeo.io.orientation_json import read_orientation
    return read_orientation(path)


def add_model_args(p, orientation=True):
    p.add_argument("--model", default="rcd", choices=["rd", "leberl", "rcd", "rcp"],
                   help="sensor model (default rcd)")
    if orientation:
        p.add_argument("--orientation", help="sargeo-orientation/1 JSON to apply")


def add_crs_arg(p):
    p.add_argument("--crs", default="EPSG:4979",
                   help="CRS of the ground coordinates (default EPSG:4979: lon, lat, "
                        "ellipsoidal height)")


def add_prior_args(p):
    p.add_argument("--pos-sigma-m", type=float, default=10.0, help="a0, b0, c0 (m)")
    p.add_argument("--pos-drift-sigma-mps", type=float, default=0.1, help="a1, b1, c1 (m/s)")
    p.add_argument("--att-sigma-deg", type=float, default=0.5, help="f0, g0 (deg)")
    p.add_argument("--att-drift-sigma-degps", type=float, default=0.01, help="f1, g1 (deg/s)")
    p.add_argument("--vel-sigma-mps", type=float, default=0.5,
                   help="velocity offset of the rd model (m/s)")
    p.add_argument("--cal-sigma-px", type=float, default=50.0, help="dx0, dy0 (px)")
    p.add_argument("--sigma-px", type=float, default=0.5,
                   help="image measurement sigma where the file gives none (px)")


def priors_from(args):
    from sargeo.errors import InputError
    from sargeo.resection import Priors
    vals = dict(pos_sigma_m=args.pos_sigma_m, pos_drift_sigma_mps=args.pos_drift_sigma_mps,
                att_sigma_deg=args.att_sigma_deg, att_drift_sigma_degps=args.att_drift_sigma_degps,
                vel_sigma_mps=args.vel_sigma_mps, cal_sigma_px=args.cal_sigma_px)
    for k, v in vals.items():
        if not v > 0:
            raise InputError("--" + k.replace("_", "-"), "value", "a positive number", got=v)
    return Priors(**vals)


class Progress:
    """A one-line progress bar on stderr."""

    def __init__(self, command: str, unit: str):
        import sys
        self.out = sys.stderr
        self.shown = False
        self.command, self.unit = command, unit

    def __call__(self, done, total):
        if not self.out.isatty():
            return
        n = int(40 * done / total)
        self.out.write(f"\rsargeo: {self.command} [{'#' * n}{'.' * (40 - n)}] {done}/{total} "
                       f"{self.unit}")
        self.out.flush()
        self.shown = True

    def close(self):
        if self.shown:
            self.out.write("\n")
