import glob
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = Path(os.environ.get("SARGEO_FIXTURES", ROOT.parent / "shared" / "fixtures" / "sentinel1"))


SHARED_FIXTURES = FIXTURES.parent


def tsx_products():
    """TerraSAR-X / TanDEM-X / PAZ product XMLs of the fixtures (those with a GEOREF)."""
    return sorted(p for p in glob.glob(str(SHARED_FIXTURES / "terrasar-x" / "*" / "*.xml"))
                  if (Path(p).parent / "ANNOTATION" / "GEOREF.xml").is_file())


def s1_annotations():
    return sorted(glob.glob(str(FIXTURES / "*.SAFE" / "annotation" / "*.xml")))


@pytest.fixture
def rng():
    import numpy as np
    return np.random.default_rng(12345)
