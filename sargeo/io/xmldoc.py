"""A product's XML annotation with typed look-ups whose failures name the file and the element."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import InputError


def has_root(path, root_tag: bytes, suffix: str = ".xml") -> bool:
    """Whether ``path`` is a ``suffix`` file whose root element (the first start tag after
    the declaration, comments and processing instructions) is ``<root_tag`` (not merely a
    tag that starts with it: a Sentinel-1 calibration annotation holds ``<productType>``)."""
    import re
    p = Path(path)
    if p.suffix.lower() != suffix:
        return False
    try:
        with open(p, "rb") as fh:
            head = fh.read(4096)
    except OSError:
        return False
    text = re.sub(rb"<\?.*?\?>|<!--.*?-->|<!DOCTYPE[^>]*>", b"", head, flags=re.S)
    m = re.search(rb"<([A-Za-z_][\w.:-]*)", text)
    return m is not None and m.group(1).split(b":")[-1] == root_tag


def positive(source, field: str, value, quantity: str, unit: str) -> float:
    """``value`` as a float if it is a finite number > 0, else an InputError naming
    ``source`` and ``field``: "expected a <quantity> > 0 <unit>" (a physical quantity a reader
    divides by or takes as a size: a frequency, a sampling rate, an interval, a spacing)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = float("nan")
    if not (np.isfinite(v) and v > 0):
        raise InputError(source, field, f"a finite {quantity} > 0 {unit}".rstrip(), got=value)
    return v


def count(source, field: str, value, minimum: int = 1) -> int:
    """``value`` as an int if it is a whole number >= ``minimum`` (a line or sample count),
    else an InputError naming ``source`` and ``field``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = float("nan")
    if not (np.isfinite(v) and v == int(v) and v >= minimum):
        raise InputError(source, field, f"a whole number >= {minimum}",
                         got=int(v) if np.isfinite(v) and v == int(v) else value)
    return int(v)


class XmlDoc:
    """An XML file whose root must be ``root_tag``; ``kind`` names the product in errors."""

    def __init__(self, path, root_tag: str, kind: str):
        self.path = str(path)
        try:
            self.root = ET.parse(path).getroot()
        except (OSError, ET.ParseError) as exc:
            raise InputError(path, "(file)", f"a readable {kind} <{root_tag}> XML",
                             got=str(exc)) from None
        if self.root.tag != root_tag:
            raise InputError(path, "(root)", f"a <{root_tag}> {kind} annotation",
                             got=self.root.tag)

    def node(self, xpath, base=None):
        n = (base if base is not None else self.root).find(xpath)
        if n is None or n.text is None:
            raise InputError(self.path, xpath, "this element")
        return n

    def text(self, xpath, base=None) -> str:
        return self.node(xpath, base).text.strip()

    def float(self, xpath, base=None) -> float:
        t = self.text(xpath, base)
        try:
            return float(t)
        except ValueError:
            raise InputError(self.path, xpath, "a number", got=t) from None

    def positive(self, xpath, quantity: str, unit: str, base=None) -> float:
        """:meth:`float` that must be finite and > 0 (:func:`positive`)."""
        return positive(self.path, xpath, self.float(xpath, base), quantity, unit)

    def count(self, xpath, minimum: int = 1, base=None) -> int:
        """A whole number >= ``minimum`` (:func:`count`)."""
        return count(self.path, xpath, self.float(xpath, base), minimum)

    def floats(self, xpath, base=None) -> np.ndarray:
        return np.array([float(v) for v in self.text(xpath, base).split()])

    def time(self, xpath, base=None) -> np.datetime64:
        t = self.text(xpath, base)
        try:
            return np.datetime64(t.rstrip("Z"), "ns")
        except ValueError:
            raise InputError(self.path, xpath, "an ISO 8601 UTC time", got=t) from None


def seconds(t: np.datetime64, epoch: np.datetime64) -> float:
    """``t - epoch`` in seconds (nanosecond resolution)."""
    return float((t - epoch) / np.timedelta64(1, "ns")) * 1e-9
