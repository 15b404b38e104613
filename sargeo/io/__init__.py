"""Readers and writers: the only modules of sargeo that touch files."""

from __future__ import annotations

import json
from pathlib import Path


def _is_scene_json(p: Path) -> bool:
    """A JSON object that means to be a sargeo scene: it names a ``format`` or carries the
    scene's ``image`` and ``trajectory`` (the scene reader then names what is wrong)."""
    try:
        with open(p, "rb") as fh:
            if fh.read(64).lstrip(b"\xef\xbb\xbf \t\r\n")[:1] != b"{":
                return False
        data = json.loads(p.read_text())
    except (OSError, ValueError):
        return p.suffix.lower() == ".json"
    if not isinstance(data, dict):
        return False
    if "format" in data:             # another sargeo format (an orientation) is not a scene
        fmt = str(data["format"])
        return fmt.startswith("sargeo-scene") or not fmt.startswith("sargeo-")
    return {"image", "trajectory"} <= set(data)


def is_scene(path) -> bool:
    """Whether :func:`read_scene` takes ``path`` as a product (by content, as it dispatches):
    False for what a folder of scenes may also hold, such as sargeo's own orientations and
    reports, or a Sentinel-1 calibration annotation."""
    from . import capella, iceye, nisar, rcm, safe, sentinel1, sicd, terrasar
    p = Path(path)
    if safe.is_safe(p) or (p.is_dir() and rcm.is_product(p)):
        return True
    if not p.is_file():
        return False
    return any(test(p) for test in (nisar.is_product, rcm.is_product, sentinel1.is_annotation,
                                    terrasar.is_product, iceye.is_product, capella.is_product,
                                    sicd.is_sicd, _is_scene_json))


def read_scene(path, propagation: bool = True, frequency=None, polarization=None,
               swath=None):
    """A scene from any product sargeo reads, recognised by content: a ``sargeo-scene/1``
    JSON, a Sentinel-1 annotation XML or SAFE (folder, zip or manifest.safe: the image that
    ``polarization`` and ``swath`` select), a TerraSAR-X / TanDEM-X / PAZ product XML, a SICD, an
    RCM product (folder or product.xml), an ICEYE product (XML or SLC HDF5) or a Capella
    product (extended JSON or GeoTIFF), or a NISAR L1 RSLC (HDF5); ``propagation`` applies the
    product's annotated signal-propagation corrections (TerraSAR-X, ICEYE); ``frequency`` and
    ``polarization`` select the image of a NISAR product (default A and its first
    polarization). Anything else is an
    :class:`sargeo.io.detect.UnknownProduct` that says what the file looks like.

    A check of the scene's own value objects (an error whose source is "scene") that a reader
    lets through is raised again naming the product (the field kept)."""
    from ..errors import scene_checks_of
    with scene_checks_of(path):
        return _read_scene(path, propagation, frequency, polarization, swath)


def _read_scene(path, propagation, frequency, polarization, swath):
    from ..errors import InputError
    from . import capella, iceye, nisar, rcm, safe, scene_json, sentinel1, terrasar
    from .detect import UnknownProduct, looks_like
    p = Path(path)
    if safe.is_safe(p):
        return safe.read_scene(p, polarization, swath)
    if p.is_dir():
        if rcm.is_product(p):
            return rcm.read_scene(p)
        raise InputError(path, "(folder)", "a product folder sargeo reads (RCM: "
                         "metadata/product.xml; Sentinel-1: a SAFE with manifest.safe) or a "
                         "scene file")
    if not p.is_file():
        raise InputError(path, "(file)", "an existing scene file")
    if nisar.is_product(p):
        return nisar.read_scene(p, frequency, polarization)
    if frequency is not None or polarization is not None or swath is not None:
        import logging
        logging.getLogger(__name__).warning(
            "%s: --frequency/--polarization/--swath select the image of a NISAR product or a "
            "Sentinel-1 SAFE; ignored for this scene", path)
    if rcm.is_product(p):
        return rcm.read_scene(p)
    if sentinel1.is_annotation(p):
        return sentinel1.read_scene(p)
    if terrasar.is_product(p):
        return terrasar.read_scene(p, propagation)
    if iceye.is_product(p):
        return iceye.read_scene(p, propagation)
    if capella.is_product(p):
        return capella.read_scene(p)
    from . import sicd
    if sicd.is_sicd(p):
        return sicd.read_scene(p)
    if _is_scene_json(p):
        return scene_json.read_scene(p)
    raise UnknownProduct(path, looks_like(p))
