"""Layer 8: the README's code runs as written. Every ```bash block (but the quick start's
install lines, which CI runs itself) is executed command by command in a scratch folder with
the sample data, in order, and every ```python block after them; each must exit 0."""

import re
import shlex
import subprocess
import sys

import pytest

from .conftest import ROOT

README = (ROOT / "README.md").read_text()


def commands():
    """The sargeo commands of the README's bash blocks, continuation lines joined."""
    out = []
    for block in re.findall(r"```bash\n(.*?)```", README, re.S):
        text = block.replace("\\\n", " ")
        for line in text.splitlines():
            line = line.split("  #")[0].strip()
            if not line or line.startswith("#"):
                continue
            # the quick start: `python3 -m venv ... && pip install ... && sargeo ...`
            part = line.split("&&")[-1].strip()
            if part.startswith("sargeo "):
                out.append(part)
            elif "pytest" not in part:
                raise AssertionError(f"README command that is not sargeo's: {line}")
    return out


def test_the_readme_has_code():
    assert len(commands()) >= 10
    assert len(re.findall(r"```python\n", README)) >= 3


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    d = tmp_path_factory.mktemp("readme")
    (d / "sample_data").symlink_to(ROOT / "sample_data")
    return d


def test_readme_commands_and_snippets_run(scratch):
    for cmd in commands():
        argv = shlex.split(cmd)
        r = subprocess.run([sys.executable, "-m", "sargeo_cli.main", "-q", *argv[1:]],
                           cwd=scratch, capture_output=True, text=True)
        assert r.returncode == 0, f"{cmd}\n{r.stderr[-2000:]}"
    for code in re.findall(r"```python\n(.*?)```", README, re.S):
        r = subprocess.run([sys.executable, "-c", code], cwd=scratch, capture_output=True,
                           text=True)
        assert r.returncode == 0, f"{code}\n{r.stderr[-2000:]}"
