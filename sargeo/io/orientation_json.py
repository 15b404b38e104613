"""``sargeo-orientation/1`` JSON <-> :class:`sargeo.orientation.Orientation` (SPEC 7).

Angles are degrees in the file (``f_deg``, ``g_deg``; rates in deg/s) and radians in code.
``sd`` and ``statistics`` are written by the adjuster and ignored on input.
"""

from __future__ import annotations

import json
import math

from ..errors import InputError
from ..orientation import Calibration, GroupCorrection, Orientation, check_model_id
from .atomic import write_text
from .scene_json import _check_keys, _reject_nan, load_json

FORMAT = "sargeo-orientation/1"
_GROUP = {"scenes", "t_ref_s", "a_m", "b_m", "c_m", "f_deg", "g_deg", "v_mps", "sd"}
_CAL = {"dx0_px", "dy0_px", "sd_dx0_px", "sd_dy0_px"}


def _pair(src, where, v, n=2):
    if not isinstance(v, list) or len(v) != n or not all(isinstance(x, (int, float)) for x in v):
        raise InputError(src, where, f"a list of {n} numbers", got=v)
    return tuple(float(x) for x in v)


def orientation_from_dict(d, source="orientation") -> Orientation:
    # the format first: another sargeo file (a scene given as the orientation) is named for
    # what it is, not for the first key an orientation does not have
    if isinstance(d, dict) and "format" in d and d["format"] != FORMAT:
        raise InputError(source, "format", f"'{FORMAT}' (an orientation file)",
                         got=d["format"])
    _check_keys(source, d, "", {"format", "model", "groups", "calibration", "statistics"},
                {"format", "model"})
    _reject_nan(source, {k: v for k, v in d.items() if k != "statistics"})
    check_model_id(d["model"], source, "model")
    groups = {}
    for name, g in (d.get("groups") or {}).items():
        where = f"groups.{name}"
        _check_keys(source, g, where, _GROUP, {"scenes", "t_ref_s"})
        if not isinstance(g["scenes"], list) or not all(isinstance(s, str) for s in g["scenes"]):
            raise InputError(source, where + ".scenes", "a list of scene ids")
        zero = [0.0, 0.0]
        groups[name] = GroupCorrection(
            scenes=tuple(g["scenes"]), t_ref_s=float(g["t_ref_s"]),
            a_m=_pair(source, where + ".a_m", g.get("a_m", zero)),
            b_m=_pair(source, where + ".b_m", g.get("b_m", zero)),
            c_m=_pair(source, where + ".c_m", g.get("c_m", zero)),
            f_rad=tuple(math.radians(x) for x in _pair(source, where + ".f_deg",
                                                       g.get("f_deg", zero))),
            g_rad=tuple(math.radians(x) for x in _pair(source, where + ".g_deg",
                                                       g.get("g_deg", zero))),
            v_mps=_pair(source, where + ".v_mps", g["v_mps"], 3) if g.get("v_mps") else None)
    cal = {}
    for name, c in (d.get("calibration") or {}).items():
        _check_keys(source, c, f"calibration.{name}", _CAL, {"dx0_px", "dy0_px"})
        cal[name] = Calibration(float(c["dx0_px"]), float(c["dy0_px"]))
    seen = {}
    for name, g in groups.items():
        for s in g.scenes:
            if s in seen:
                raise InputError(source, f"groups.{name}.scenes",
                                 f"each scene in one group only ('{s}' is also in '{seen[s]}')")
            seen[s] = name
    return Orientation(d["model"], groups, cal, d.get("statistics"))


def read_orientation(path) -> Orientation:
    return orientation_from_dict(load_json(path), source=str(path))


def orientation_to_dict(o: Orientation) -> dict:
    groups = {}
    for name, g in o.groups.items():
        gd = {"scenes": list(g.scenes), "t_ref_s": g.t_ref_s, "a_m": list(g.a_m),
              "b_m": list(g.b_m), "c_m": list(g.c_m),
              "f_deg": [math.degrees(x) for x in g.f_rad],
              "g_deg": [math.degrees(x) for x in g.g_rad]}
        if g.v_mps is not None:
            gd["v_mps"] = list(g.v_mps)
        if g.sd is not None:
            gd["sd"] = dict(g.sd)
        groups[name] = gd
    cal = {}
    for name, c in o.calibration.items():
        cd = {"dx0_px": c.dx0_px, "dy0_px": c.dy0_px}
        if c.sd_dx0_px is not None:
            cd.update(sd_dx0_px=c.sd_dx0_px, sd_dy0_px=c.sd_dy0_px)
        cal[name] = cd
    d = {"format": FORMAT, "model": o.model, "groups": groups, "calibration": cal}
    if o.statistics is not None:
        d["statistics"] = dict(o.statistics)
    return d


def write_orientation(path, o: Orientation) -> None:
    write_text(path, json.dumps(orientation_to_dict(o), indent=1) + "\n")
