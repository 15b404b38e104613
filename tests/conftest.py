import glob
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = Path(os.environ.get("SARGEO_FIXTURES", ROOT.parent / "shared" / "fixtures" / "sentinel1"))


def s1_annotations():
    return sorted(glob.glob(str(FIXTURES / "*.SAFE" / "annotation" / "*.xml")))


@pytest.fixture
def rng():
    import numpy as np
    return np.random.default_rng(12345)
