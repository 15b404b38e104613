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


def run_cli(capsys, *argv):
    """(exit code, stdout, stderr) of ``sargeo ARGV`` run in this process."""
    from sargeo_cli.main import main
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def one_error(code, err, expect, want=2):
    """The one error line of a refused command: exit ``want``, exactly one ': error:' line,
    containing ``expect``, no traceback and no internal error."""
    assert code == want, err
    errs = [ln for ln in err.strip().splitlines() if ": error:" in ln]
    assert len(errs) == 1 and expect in errs[0], err
    assert "Traceback" not in err and "internal error" not in err
    return errs[0]
