"""Helpers shared by the commands: loading scenes and orientations, priors options."""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from pathlib import Path

log = logging.getLogger("sargeo.cli")


#: how the command reads products (set from --no-propagation-corrections, --frequency,
#: --polarization and --swath)
SCENE_OPTIONS = {"propagation": True, "frequency": None, "polarization": None, "swath": None}

#: what a SCENE argument may be (every command reads the same products)
SCENE_FORMATS = ("sargeo-scene/1 JSON, a Sentinel-1 annotation XML or SAFE folder/zip, "
                 "TerraSAR-X product XML, a SICD (NITF or XML), a NISAR RSLC HDF5, an RCM "
                 "product folder or product.xml, an ICEYE product XML or SLC HDF5, or a "
                 "Capella extended JSON or GeoTIFF")


def add_scene_options(p):
    """--frequency, --polarization and --swath: which image of a NISAR product or of a
    Sentinel-1 SAFE a SCENE is."""
    p.add_argument("--frequency", type=str.upper, choices=["A", "B"], default=None,
                   help="NISAR RSLC: the frequency (sub-band) whose image a SCENE is "
                        "(default A, else the first the product lists)")
    p.add_argument("--polarization", type=str.upper, default=None, metavar="POL",
                   help="NISAR RSLC: the polarization (HH, HV, VH, VV, ...; default the first "
                        "the product lists for the frequency); Sentinel-1 SAFE (folder, zip "
                        "or manifest.safe): the polarization of the image to read")
    p.add_argument("--swath", type=str.upper, default=None, metavar="SWATH",
                   help="Sentinel-1 SAFE: the swath of the image to read (IW1, IW2, IW3, "
                        "EW1..EW5, S1..S6; GRD: IW or EW)")


def load_scene(path):
    """A scene file of any format sargeo reads (:func:`sargeo.io.read_scene`)."""
    from sargeo.io import read_scene
    return read_scene(path, **SCENE_OPTIONS)


def check_block(scenes, model: str):
    """The scenes of a block command (``adjust``, ``orient``, ``match``), of any product
    sargeo reads, mixed: InputError naming the scene whose model cannot take the Eq. 16
    orientation under ``model`` (``rcp`` without a POS attitude, a SICD under ``rcp``), or a
    scene id given twice."""
    from sargeo.errors import InputError
    from sargeo.sensors import corrected_model
    seen = {}
    for sc in scenes:
        if sc.id in seen:
            raise InputError(sc.source or sc.id, "id", "scene ids unique in the block",
                             got=f"{sc.id!r}, also the id of {seen[sc.id]}")
        seen[sc.id] = sc.source or sc.id
        corrected_model(sc, model)          # InputError naming the scene if it cannot


def check_orientation_names(orientation, scenes, source):
    """InputError naming a scene that a group of ``orientation`` names but the command was not
    given (a group's polynomial was estimated with it: a mistyped or a missing scene)."""
    from sargeo.errors import InputError
    if orientation is None:
        return
    ids = {s.id for s in scenes}
    for name, g in orientation.groups.items():
        unknown = [i for i in g.scenes if i not in ids]
        if unknown:
            raise InputError(source, f"groups.{name}.scenes",
                             "ids of the scenes given (SCENES)", got=unknown[0])


def scene_files(items):
    """Scene files from arguments that are files or folders (the products among their *.json
    and *.xml, and the Sentinel-1 SAFE folders and zips in them); a product folder (RCM:
    ``metadata/``, a Sentinel-1 SAFE) is one scene. A folder's other files (sargeo's
    orientations and reports beside the scenes, ...) are skipped with a log line; a folder
    with no scene at all is an InputError naming what it holds."""
    from sargeo.io import is_scene, rcm
    out = []
    for it in items:
        path = Path(it)
        if path.is_dir() and (rcm.is_product(path) or (path / "manifest.safe").is_file()):
            out.append(path)
        elif path.is_dir():
            listed = sorted(path.glob("*.json")) + sorted(path.glob("*.xml"))
            found = [p for p in listed if is_scene(p)]
            found += sorted(p for p in path.iterdir() if p.is_dir() and
                            (p / "manifest.safe").is_file())
            found += sorted(p for p in path.glob("*.zip") if _is_safe(p))
            skipped = sorted(p for p in listed if p not in found)
            if skipped and found:
                log.info("%s: %s that %s not scenes skipped: %s", path,
                         plural(len(skipped), "file"), "is" if len(skipped) == 1 else "are",
                         _listing(skipped))
            if not found:
                from sargeo.errors import InputError
                raise InputError(path, "(folder)", "a folder of scene files (products "
                                 "sargeo reads)", got="none" + (
                                     f" (it holds {_listing(skipped, 3)})" if skipped else ""))
            out += found
        else:
            out.append(path)
    return out


def _listing(paths, n: int = 4) -> str:
    names = [p.name for p in paths]
    return ", ".join(names[:n]) + (f" and {len(names) - n} more" if len(names) > n else "")


def _is_safe(path) -> bool:
    from sargeo.io.safe import is_safe
    return is_safe(path)


def raster_exists(path) -> bool:
    """An image file, or a GDAL virtual path (/vsizip/..., /vsicurl/...) GDAL can open."""
    if str(path).startswith("/vsi"):
        import rasterio
        try:
            with rasterio.open(str(path)):
                return True
        except rasterio.errors.RasterioIOError:
            return False
    return Path(path).is_file()


def likely_cause(xyz, crs, model) -> str:
    """A hint for a file whose every point misses the image: swapped longitude/latitude, or
    points far from the scene."""
    import numpy as np
    from sargeo.geocode import footprint
    lon, lat = footprint(model, None)
    if lon.size == 0:
        return ""
    x, y = xyz[:, 0], xyz[:, 1]
    c_lon, c_lat = float(np.mean(lon)), float(np.mean(lat))
    if not crs.is_geographic:
        # degrees read as metres of a projected (or geocentric) CRS
        near = np.hypot(x - c_lon, y - c_lat).min() < 0.5
        if near:
            return (f": the x and y columns look like longitude and latitude in degrees, but "
                    f"--crs is {crs.to_string()} ({crs.name}, not degrees; give --crs EPSG:4979 "
                    "or leave it out)")
        return ""
    d = np.hypot(x - c_lon, y - c_lat).min()
    d_sw = np.hypot(y - c_lon, x - c_lat).min()
    if d_sw < 0.5 < d:
        return (": the x and y columns look swapped (x is longitude, y latitude in "
                f"{crs.name}; the scene is near lon {c_lon:.3f}, lat {c_lat:.3f})")
    return (f": the points are far from the scene (near lon {c_lon:.3f}, lat {c_lat:.3f}); "
            "check --crs and the x/y columns")


def finite_or_null(obj):
    """JSON has no NaN: non-finite numbers (numpy's too) become null, tuples lists."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_or_null(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_or_null(v) for v in obj]
    return obj


def coordinate_decimals(crs) -> dict:
    """CSV decimals of ground coordinates in ``crs`` (and their sigmas): degrees to about
    0.01 mm, metres to 0.1 mm."""
    from sargeo.io.points_csv import DECIMALS
    xy = DECIMALS["deg"] if crs.is_geographic else DECIMALS["m"]
    return {"x": xy, "y": xy, "z": DECIMALS["m"], "sx": DECIMALS["m"], "sy": DECIMALS["m"],
            "sz": DECIMALS["m"]}


IMAGE_DECIMALS = {"line": 6, "column": 6, "sigma_px": 4}


def check_orientation_covers(orientation, scenes, source, allow: bool):
    """InputError naming the scenes that ``orientation`` holds no group for, unless
    ``allow`` (then they get only their sensor's calibration, with a warning)."""
    from sargeo.errors import InputError
    if orientation is None:
        return
    missing = [s.id for s in scenes if orientation.group_of(s.id) is None]
    if not missing:
        return
    names = ", ".join(missing[:5]) + (f" and {len(missing) - 5} more" if len(missing) > 5
                                      else "")
    if not allow:
        raise InputError(source, "groups", "a group for every scene (--allow-uncorrected "
                         "applies only the calibration to the others)", got="none for " + names)
    log.warning("%s holds no correction for %s: calibration only", source, names)


def load_orientation(path, args=None):
    """The orientation at ``path`` (None without one). With ``args``, ``--model`` is settled
    against it: left out, it is the orientation's own model (rcd without an orientation);
    given and different, exit 2 (an orientation applied under another model is a wrong
    geometry: an rd resection under rcd put a point 2 lines off)."""
    if path is None:
        if args is not None and getattr(args, "model", None) is None:
            args.model = "rcd"
        return None
    from sargeo.io.orientation_json import read_orientation
    o = read_orientation(path)
    if args is not None:
        if getattr(args, "model", None) is None:
            args.model = o.model
        elif args.model != o.model:
            from sargeo.errors import InputError
            raise InputError(path, "model", f"{args.model}, as --model says (this orientation "
                             f"was estimated with {o.model}: leave --model out or give --model "
                             f"{o.model})", got=o.model)
    return o


def add_model_args(p, orientation=True):
    p.add_argument("--model", default=None, choices=["rd", "leberl", "rcd", "rcp"],
                   help="sensor model (default: the --orientation's model, else rcd)")
    if orientation:
        p.add_argument("--orientation", help="sargeo-orientation/1 JSON to apply (from "
                       "'sargeo adjust' or 'sargeo orient --resect')")
        p.add_argument("--allow-uncorrected", action="store_true",
                       help="accept an --orientation that holds no group for a scene (that "
                            "scene then gets only its sensor's calibration)")


def add_crs_arg(p):
    p.add_argument("--crs", default="EPSG:4979",
                   help="CRS of the ground coordinates (default EPSG:4979: lon, lat, "
                        "ellipsoidal height)")


#: POS and calibration prior flags (SPEC 6): flag, default, what it weights
PRIOR_FLAGS = (("--pos-sigma-m", 10.0, "a0, b0, c0 (m)"),
               ("--pos-drift-sigma-mps", 0.1, "a1, b1, c1 (m/s)"),
               ("--att-sigma-deg", 0.5, "f0, g0 (deg)"),
               ("--att-drift-sigma-degps", 0.01, "f1, g1 (deg/s)"),
               ("--vel-sigma-mps", 0.5, "velocity offset of the rd model (m/s)"),
               ("--cal-sigma-px", 50.0, "dx0, dy0 (px)"),
               ("--sigma-px", 0.5, "image measurement sigma where the file gives none (px)"))


#: the largest sigma each prior flag takes: beyond any POS, orbit or measurement a sigma
#: describes (a weight of 1/sigma^2 that vanishes makes the prior a no-op)
PRIOR_MAX = {"--pos-sigma-m": 1e5, "--pos-drift-sigma-mps": 1e3, "--att-sigma-deg": 180.0,
             "--att-drift-sigma-degps": 10.0, "--vel-sigma-mps": 1e3, "--cal-sigma-px": 1e5,
             "--sigma-px": 1e3}


def sigma(upper: float, unit: str, zero: bool = False):
    """An argparse type for a standard deviation: positive (``zero``: or 0) and at most
    ``upper`` (in ``unit``), finite."""
    low = ">= 0" if zero else "> 0"
    return _number(float, (lambda v: 0 <= v <= upper) if zero else (lambda v: 0 < v <= upper),
                   f"a sigma {low} and at most {upper:g} {unit}")


def add_prior_args(p):
    for flag, default, what in PRIOR_FLAGS:
        unit = what.rsplit("(", 1)[1].rstrip(")")
        kind = sigma(PRIOR_MAX[flag], unit)
        if flag == "--sigma-px":
            p.add_argument(flag, type=kind, default=default,
                           help=f"{what}; default {default:g}, at most {PRIOR_MAX[flag]:g}")
            continue
        scenes = "" if flag == "--cal-sigma-px" else " unless the scenes state a pos_accuracy"
        p.add_argument(flag, type=kind, default=None,
                       help=f"{what}; default {default:g}{scenes}; at most "
                            f"{PRIOR_MAX[flag]:g}")


def priors_from(args, scenes=()):
    """The priors of SPEC 6: the scenes' stated POS accuracy (``pos_accuracy``) where they
    carry one, else the flags' defaults; a flag given overrides its field (and drops the
    strip-common part of what it weights: a flag's sigma is independent per group). The
    priors used are logged, each with where it comes from."""
    priors, sources = priors_and_sources(args, scenes)
    log.info("POS priors (1 sigma): %s", describe_priors(priors, sources))
    return priors


def priors_and_sources(args, scenes=()):
    """(:class:`sargeo.resection.Priors`, {field: "--flag" | "scenes' pos_accuracy" |
    "default"}) of :func:`priors_from`."""
    from dataclasses import fields

    from sargeo.resection import STRIP_PARTS, Priors
    stated = Priors.from_scenes(scenes)
    priors = stated if stated is not None else Priors()
    default = Priors()
    sources = {f.name: ("scenes' pos_accuracy" if stated is not None and
                        getattr(stated, f.name) != getattr(default, f.name) else "default")
               for f in fields(Priors)}
    over = {}
    for flag, _, _ in PRIOR_FLAGS:
        k = flag[2:].replace("-", "_")
        v = getattr(args, k, None)
        if v is not None and k != "sigma_px":
            over[k] = v
            sources[k] = flag
            if k in STRIP_PARTS:
                over[STRIP_PARTS[k]] = 0.0
                sources[STRIP_PARTS[k]] = flag
    return replace(priors, **over), sources


#: how the priors read in logs: field, label, unit
_PRIOR_TEXT = (("pos_sigma_m", "position", "m"), ("pos_drift_sigma_mps", "drift", "m/s"),
               ("att_sigma_deg", "attitude", "deg"),
               ("att_drift_sigma_degps", "attitude drift", "deg/s"),
               ("vel_sigma_mps", "velocity (rd)", "m/s"), ("cal_sigma_px", "dx0/dy0", "px"),
               ("strip_pos_sigma_m", "strip position", "m"),
               ("strip_pos_drift_sigma_mps", "strip drift", "m/s"),
               ("strip_att_sigma_deg", "strip attitude", "deg"),
               ("strip_vel_sigma_mps", "strip velocity (rd)", "m/s"))


def describe_priors(priors, sources=None) -> str:
    """"position 5 m (--pos-sigma-m), drift 0.01 m/s (scenes' pos_accuracy), ...": the
    strip-common parts only where they are used."""
    parts = []
    for name, label, unit in _PRIOR_TEXT:
        v = getattr(priors, name)
        if name.startswith("strip_") and not v:
            continue
        src = f" ({sources[name]})" if sources else ""
        parts.append(f"{label} {v:.4g} {unit}{src}")
    return ", ".join(parts)


def priors_dict(priors, sources=None) -> dict:
    """The priors for a report: every field (file units) and where it comes from."""
    from dataclasses import asdict
    out = {k: float(v) for k, v in asdict(priors).items()}
    if sources:
        out["from"] = dict(sources)
    return out


def product_priors(args, scenes, model: str):
    """Per-scene priors from the products' stated accuracy (:mod:`sargeo.sensors.priors`), or
    None when the scenes call for the block-wide ones (:func:`priors_from`); a prior flag
    given replaces what it weights for every scene. Logs where each prior comes from."""
    from sargeo.resection import Priors
    from sargeo.sensors.priors import product_priors_apply, scene_priors
    if not product_priors_apply(scenes):
        return None
    over = {}
    for flag, _, _ in PRIOR_FLAGS:
        k = flag[2:].replace("-", "_")
        v = getattr(args, k, None)
        if v is not None and k != "sigma_px":
            over[k] = v
    base = replace(Priors(), **over)
    out = scene_priors(scenes, model, base, frozenset(over))
    for sc, pr in zip(scenes, out):
        d = pr.to_dict()
        log.info("priors of %s: position %.3g m, drift %.3g m/s; %s", sc.id, d["sd"]["a0"],
                 d["sd"]["a1"], "; ".join(f"{k}: {v}" for k, v in d["sources"].items()))
    return out


def _number(kind, test, what):
    """An argparse type: ``kind`` parsed, then ``test`` (finite always), else exit 2 naming
    ``what`` was expected."""
    import argparse

    def parse(text):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not (math.isfinite(v) and test(v)):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return v
    parse.__name__ = what
    return parse


positive_float = _number(float, lambda v: v > 0, "a positive number")
non_negative_float = _number(float, lambda v: v >= 0, "a number >= 0")
finite_float = _number(float, lambda v: True, "a finite number")
positive_int = _number(int, lambda v: v > 0, "a positive integer")
non_negative_int = _number(int, lambda v: v >= 0, "an integer >= 0")

#: the heights a point on the Earth's surface can have (m, ellipsoidal or orthometric): below
#: the deepest ocean trench (-11 km) to above the highest summit (8.8 km)
SURFACE_HEIGHT_M = (-12000.0, 10000.0)
surface_height = _number(float, lambda v: SURFACE_HEIGHT_M[0] <= v <= SURFACE_HEIGHT_M[1],
                         f"a height on the Earth's surface, {SURFACE_HEIGHT_M[0]:.0f} to "
                         f"{SURFACE_HEIGHT_M[1]:.0f} m")
#: a constant DEM offset (m): geoid undulations reach -106..+85 m; a local datum a few
#: hundred metres more
geoid_offset = _number(float, lambda v: abs(v) <= 1000.0, "an offset from -1000 to 1000 m")


def check_output_file(path, what="--out"):
    """Fail fast (before any work) if ``path`` cannot be written: a folder, under a regular
    file, or in a folder that does not accept new files."""
    from sargeo.errors import InputError
    p = Path(path)
    if p.is_dir():
        raise InputError(path, what, "a file path, not a folder")
    parent = p.parent if str(p.parent) else Path(".")
    for q in [parent, *parent.parents]:
        if q.exists():
            if not q.is_dir():
                raise InputError(path, what, f"a path under a folder ({q} is a file)")
            break
    check_writable_folder(parent, what, path)


#: what each kind of output is written as: extensions, and the format named in the refusal
OUTPUT_FORMATS = {"json": ((".json",), "a JSON file"), "csv": ((".csv",), "a CSV table"),
                  "png": ((".png",), "a PNG image"),
                  "tif": ((".tif", ".tiff"), "a GeoTIFF (COG)")}


def check_output_names(outputs):
    """InputError, before any work, for an output whose name ends with another format's
    extension than the one written (PNG bytes under dem.tif, JSON under r.csv).

    ``outputs`` are (flag, path, kind) triples, ``kind`` a key of :data:`OUTPUT_FORMATS`;
    ``path`` None is skipped, and so is an existing folder (the output checks name it)."""
    from sargeo.errors import InputError
    for flag, path, kind in outputs:
        if path is None or Path(path).is_dir():
            continue
        exts, what = OUTPUT_FORMATS[kind]
        if Path(path).suffix.lower() not in exts:
            raise InputError(path, flag, f"a name ending {' or '.join(exts)} ({what} is "
                             "written)", got=Path(path).suffix or "no extension")


#: file extensions that make a name a file, not a folder (--out-dir, simulate --out)
FILE_EXTENSIONS = (".tif", ".tiff", ".vrt", ".png", ".jpg", ".jpeg", ".json", ".csv",
                   ".xml", ".txt", ".h5", ".hdf5", ".nc", ".nitf", ".ntf", ".zip")


def check_output_folder_name(path, flag):
    """InputError for a new output folder named like a file (``--out-dir x.tif``): a name
    with a file extension of :data:`FILE_EXTENSIONS` that is not an existing folder, or an
    existing file."""
    from sargeo.errors import InputError
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(path, flag, "a folder (it is a file)")
    if not p.is_dir() and p.suffix.lower() in FILE_EXTENSIONS:
        raise InputError(path, flag, "a folder name (files are written into it), not a file "
                         "name", got=f"a name ending {p.suffix}")


def _same_file_key(path):
    """What identifies a path on disk: its resolved location (symlinks followed, also when
    the file does not exist yet) and, for an existing file, its device and inode (hard
    links)."""
    import os
    real = os.path.normcase(os.path.realpath(os.fspath(path)))
    try:
        st = os.stat(real)
        inode = (st.st_dev, st.st_ino)
    except OSError:
        inode = None
    return real, inode


def check_distinct_paths(inputs, outputs):
    """InputError, before any work, when an output path is one of the inputs or another
    output: compared as resolved paths (through symlinks) and, for existing files, by inode.

    ``inputs`` and ``outputs`` are (what, path) pairs (``what``: the flag or argument,
    ``path``: None to skip); an input that is a folder only clashes with an output of the
    same path."""
    from sargeo.errors import InputError
    seen_in = []
    for what, path in inputs:
        if path is None:
            continue
        seen_in.append((what, path, _same_file_key(path)))
    seen_out = []
    for what, path in outputs:
        if path is None:
            continue
        real, inode = _same_file_key(path)
        for other, opath, (oreal, oinode) in seen_in:
            if real == oreal or (inode is not None and inode == oinode):
                raise InputError(path, what, f"a path other than the input {other} "
                                 "(writing it would destroy that input)",
                                 got=str(opath) if str(opath) != str(path) else None)
        for other, opath, (oreal, oinode) in seen_out:
            if real == oreal or (inode is not None and inode == oinode):
                raise InputError(path, what, f"a path other than the output {other} "
                                 "(one would overwrite the other)",
                                 got=str(opath) if str(opath) != str(path) else None)
        seen_out.append((what, path, (real, inode)))


def existing_folder(folder) -> Path:
    """``folder`` or its nearest ancestor that exists."""
    folder = Path(folder).absolute()
    for q in [folder, *folder.parents]:
        if q.exists():
            return q
    return Path(".")


def check_writable_folder(folder, what, shown=None):
    """Prove that ``folder`` (or, when it does not exist yet, its nearest existing ancestor,
    where it would be created) accepts a new file (InputError otherwise). Nothing is
    created: a command that fails later leaves no empty folder behind."""
    import os
    import tempfile

    from sargeo.errors import InputError
    folder = Path(folder)
    shown = shown if shown is not None else folder
    if folder.exists() and not folder.is_dir():
        raise InputError(shown, what, "a folder (it is a file)")
    base = existing_folder(folder)
    if not base.is_dir():
        raise InputError(shown, what, f"a path under a folder ({base} is a file)")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".sargeo-write-test.", dir=base)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise InputError(shown, what, "a location where files can be written",
                         got=exc.strerror or type(exc).__name__) from None


def check_free_space(folder, needed_bytes: int, what: str):
    """InputError when the disk of ``folder`` has less free space than ``needed_bytes``."""
    import shutil

    from sargeo.errors import InputError
    free = shutil.disk_usage(existing_folder(folder)).free
    if needed_bytes > free:
        raise InputError(what, "size", f"an output that fits the {size_text(free)} free on "
                         f"the disk of {folder}", got=f"about {size_text(needed_bytes)}")


class Progress:
    """Progress of long work on stderr: a one-line bar on a terminal; otherwise (piped,
    logged) an INFO log line every ``every_s`` seconds and at the end. Silent when logging is
    above INFO (``--quiet``)."""

    def __init__(self, command: str, unit: str, every_s: float = 5.0):
        import sys
        import time
        self.out = sys.stderr
        self.shown = False
        self.command, self.unit = command, unit
        self.every_s = every_s
        self.t0 = time.monotonic()
        self.last = -1e9
        self.tty = self.out.isatty()
        self._start = None          # (time, done, total) when this count began
        self._base = None           # (time, done) when its first unit was seen done
        _BARS.append(self)

    def eta(self, now: float, done: int, total: int):
        """Seconds left, from the rate of the units finished after the first one (the
        start-up, planning, a cluster's start and the first unit's kernel compilation are
        not in it); None until that rate is known. A new count (another stage, fewer done,
        another total) starts over."""
        if self._start is None or done < self._start[1] or total != self._start[2]:
            self._start, self._base = (now, done, total), None
            return None
        if self._base is None:
            if done > self._start[1]:
                self._base = (now, done)
            return None
        t_b, d_b = self._base
        if done <= d_b or now <= t_b:
            return None
        return (now - t_b) / (done - d_b) * (total - done)

    def __call__(self, done, total, extra: str = ""):
        import time
        if not log.isEnabledFor(logging.INFO):
            return
        now = time.monotonic()
        eta = self.eta(now, done, total)
        if self.tty:
            n = int(40 * done / max(total, 1))
            self.out.write(f"\rsargeo: {self.command} [{'#' * n}{'.' * (40 - n)}] {done}/{total} "
                           f"{self.unit}{extra}")
            self.out.flush()
            self.shown = True
            return
        if now - self.last >= self.every_s or done == total:
            self.last = now
            el = now - self.t0
            log.info("%s: %d/%d %s%s, %s elapsed%s", self.command, done, total, self.unit,
                     extra, _hms(el), f", ETA {_hms(eta)}" if eta is not None and done < total
                     else "")

    def close(self):
        if self.shown:
            self.out.write("\n")
            self.out.flush()
            self.shown = False


_BARS: list = []


def end_bars():
    """Finish any bar on screen with a newline (before a log message is printed)."""
    for b in _BARS:
        b.close()


def _hms(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m{s % 60:02d}s" if s >= 3600 else \
        f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"


def add_dem_args(p, required: bool = True, group=None, what: str = "the scenes need"):
    """--dem (repeatable: files, VRTs, folders of tiles, quoted glob patterns), --geoid and
    --geoid-offset-m."""
    (group or p).add_argument(
        "--dem", action="append", required=required, metavar="DEM",
        help="DEM: a GeoTIFF or VRT in any CRS, or tiles (repeat --dem, or give a folder or a "
             f"quoted glob pattern); only the window {what} is read. Heights are "
             "ellipsoidal unless its CRS declares a vertical datum, or --geoid")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--geoid", metavar="GEOID",
                   help="the DEM heights are orthometric: 'egm96' (PROJ's EGM96 grid, else "
                        "the copy of NGA's 15' grid inside sargeo) or a geoid grid file PROJ "
                        "reads (GTX or GeoTIFF, e.g. EGM2008), applied per DEM pixel; 'none': "
                        "they are ellipsoidal. Default: the vertical datum the DEM's CRS "
                        "declares (EPSG:9707: EGM96), else ellipsoidal, with a warning")
    g.add_argument("--geoid-offset-m", type=geoid_offset, default=0.0,
                   help="a constant added to the DEM heights to make them ellipsoidal "
                        "(m, -1000 to 1000; default 0)")


def dem_spec(args, bounds=None):
    """The :class:`sargeo.io.raster.DemSpec` of --dem/--geoid/--geoid-offset-m, reading the
    geodetic window ``bounds``."""
    from sargeo.io.raster import DemSpec, dem_vertical
    paths = dem_files(args)
    given = getattr(args, "geoid", None)
    offset = float(args.geoid_offset_m)
    if given is not None and given.lower() == "none":
        return DemSpec(tuple(paths), None, offset, bounds, vertical="ellipsoidal")
    kind, declared = dem_vertical(paths)      # InputError for a datum it cannot transform
    geoid = None
    if given:
        from sargeo.geoid import resolve
        geoid = resolve(given)
        if declared is not None:
            log.warning("%s declares %s heights; --geoid %s is applied instead", paths[0],
                        declared.name, given)
    elif declared is not None:
        log.info("DEM heights: %s", declared.describe())
    elif kind == "undeclared" and offset == 0.0:
        log.warning("%s has no vertical CRS: its heights are taken as ellipsoidal (WGS84). "
                    "Most public DEMs are not (SRTM: EGM96, Copernicus DEM: EGM2008): give "
                    "--geoid egm96 (or a geoid grid), or --geoid none if they are "
                    "ellipsoidal", paths[0])
    return DemSpec(tuple(paths), geoid, offset, bounds)


def dem_files(args, strict: bool = True) -> list:
    """The DEM files of --dem (files, folders of tiles, glob patterns); [] without --dem.
    ``strict``: InputError for an item that names no DEM (else it is left out)."""
    import glob

    from sargeo.errors import InputError
    paths = []
    for item in args.dem:
        p = Path(item)
        if not strict:
            paths += ([str(f) for f in p.iterdir()] if p.is_dir() else
                      [str(p)] if p.exists() else sorted(glob.glob(item)))
            continue
        if p.is_dir():
            found = sorted(str(f) for f in p.iterdir()
                           if f.suffix.lower() in (".tif", ".tiff", ".vrt"))
            if not found:
                raise InputError(item, "--dem", "a folder with DEM tiles (*.tif, *.vrt)")
            paths += found
        elif p.is_file():
            paths.append(str(p))
        elif glob.has_magic(item):
            found = sorted(glob.glob(item))
            if not found:
                raise InputError(item, "--dem", "a pattern that matches DEM files")
            paths += found
        else:
            raise InputError(item, "--dem", "an existing DEM file, folder or glob pattern")
    return paths


def raster_inputs(scenes) -> list:
    """(what, path) of the images the scenes name (their ``raster``)."""
    out = []
    for sc in scenes:
        if sc.raster is not None:
            path = Path(sc.source).parent / sc.raster if sc.source else Path(sc.raster)
            out.append((f"image of scene {sc.id}", path))
    return out


def input_paths(args, scenes=()) -> list:
    """(what, path) of the files every command may read: SCENEs, --points, --measurements,
    --orientation, --dem files, a --geoid grid file, --raster, --control-file,
    --reference-measurements (for :func:`check_distinct_paths`)."""
    out = [("SCENE", s) for s in scenes]
    for flag in ("points", "measurements", "orientation", "raster", "control_file",
                 "reference_measurements"):
        v = getattr(args, flag, None)
        if v is not None:
            out.append(("--" + flag.replace("_", "-"), v))
    if getattr(args, "dem", None):        # the DEM is checked when it is read
        out += [("--dem", p) for p in dem_files(args, strict=False)]
    g = getattr(args, "geoid", None)
    if g and str(g).lower() not in ("egm96", "none"):  # a grid file
        out.append(("--geoid", g))
    return out


def size_text(nbytes: float) -> str:
    """A size in bytes as people read it: "3.2 GB", "0.4 GB", "41 MB", "12 kB", "875 TB"."""
    for unit, scale, least in (("PB", 1e15, 1e15), ("TB", 1e12, 1e12), ("GB", 1e9, 1e8),
                               ("MB", 1e6, 1e6), ("kB", 1e3, 1e3)):
        if nbytes >= least:
            v = nbytes / scale
            return f"{v:.1f} {unit}" if v < 10 else f"{v:.0f} {unit}"
    return f"{nbytes:.0f} bytes"


def plural(n: int, word: str) -> str:
    """ "1 scene", "2 scenes"."""
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def outputs_committed() -> None:
    """The command's outputs are written: from here on a Ctrl-C is ignored (when sargeo runs
    as the process: a call of ``main`` from Python keeps its caller's SIGINT), so that the
    command ends as it finished, exit 0, not "interrupted" with its outputs in place."""
    import signal
    import threading

    # the handler main() installs (of the module run as __main__, or imported: compared by
    # its mark, not its identity)
    if threading.current_thread() is threading.main_thread() and \
            getattr(signal.getsignal(signal.SIGINT), "sargeo_command", False):
        block_sigint()


def block_sigint() -> None:
    """Ctrl-C ignored from here on (the process is about to exit with its status)."""
    import signal
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    except (ValueError, OSError, AttributeError):   # not the main thread, no pthreads
        pass
