"""The compiled kernels are cached per sargeo source, not per installation: a second copy of
the package at another path loads them instead of compiling (issue 10, first-run cost)."""

import os
import shutil
import subprocess
import sys

from .conftest import ROOT

PROBE = """
import numpy as np
from sargeo import kernels
kernels._geodetic_serial(np.full((2, 3), 6.4e6))
s = kernels._geodetic_serial.stats
print(s.cache_path, sum(s.cache_hits.values()), sum(s.cache_misses.values()))
"""


def _copy(dst):
    shutil.copytree(ROOT / "sargeo", dst / "sargeo",
                    ignore=shutil.ignore_patterns("__pycache__", "*.tif"))
    return dst


def _probe(path, cache, **env_extra):
    env = dict(os.environ, PYTHONPATH=str(path), SARGEO_CACHE_DIR=str(cache), **env_extra)
    env.pop("NUMBA_CACHE_DIR", None)
    r = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True,
                       cwd=path)
    assert r.returncode == 0, r.stderr
    where, hits, misses = r.stdout.split()
    return where, int(hits), int(misses)


def test_a_second_installation_loads_the_kernels_the_first_compiled(tmp_path):
    cache = tmp_path / "cache"
    a = _copy(tmp_path / "a")
    b = _copy(tmp_path / "b")
    where_a, hits_a, misses_a = _probe(a, cache)
    assert where_a.startswith(str(cache)) and (hits_a, misses_a) == (0, 1)
    where_b, hits_b, misses_b = _probe(b, cache)
    assert where_b == where_a and (hits_b, misses_b) == (1, 0)
    # another source is another folder: a changed package never loads stale kernels
    with open(b / "sargeo" / "kernels.py", "a") as fh:
        fh.write("\n# changed\n")
    where_c, hits_c, misses_c = _probe(b, cache)
    assert where_c != where_a and (hits_c, misses_c) == (0, 1)
    # switched off: numba's own cache next to the module
    where_d, _, _ = _probe(a, "off")
    assert where_d.startswith(str(a / "sargeo"))
