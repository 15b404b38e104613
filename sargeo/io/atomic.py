"""Atomic output: write to a temporary file in the target folder, then rename over the target,
so an interrupted run never leaves a half-written file that looks complete."""

from __future__ import annotations

import contextlib
import os
import socket
import tempfile
from pathlib import Path

from ..errors import raise_if_interrupted


def temp_prefix(name: str) -> str:
    """The prefix of the temporaries this process makes for the output ``name``: it names
    the host and the process, so that a later run can tell a killed run's leftovers
    (:func:`remove_stale`) from those of a run still going."""
    return f".{name}.sargeo-{socket.gethostname()}-{os.getpid()}-"


def remove_stale(folder, name: str) -> int:
    """Remove the temporaries (files or folders) that runs on this host, now dead, left for
    the output ``name`` in ``folder`` (a SIGKILL leaves them); returns how many."""
    import re
    import shutil
    pat = re.compile(re.escape(f".{name}.sargeo-{socket.gethostname()}-") + r"(\d+)-")
    n = 0
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return 0
    for p in entries:
        m = pat.match(p.name)
        if m is None or _alive(int(m.group(1))):
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                p.unlink()
        n += 1
    return n


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:          # another user's process
        return True
    return True


@contextlib.contextmanager
def atomic_path(path, suffix: str = "", clean: bool = True):
    """Yield a temporary path beside ``path``; on success it is renamed to ``path``. The
    leftovers of killed runs for the same output are removed first, unless ``clean`` is
    False: for the files of a work folder whose owner removes them once at its start (a
    listing of a folder of thousands of tiles per tile costs more than the tile's write)."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    folder.mkdir(parents=True, exist_ok=True)
    if clean:
        remove_stale(folder, path.name)
    fd, tmp = tempfile.mkstemp(prefix=temp_prefix(path.name), suffix=suffix or ".part",
                               dir=folder)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        yield Path(tmp)
        raise_if_interrupted()
        try:
            os.replace(tmp, path)
        except OSError as exc:     # an immutable or otherwise unreplaceable existing file
            from ..errors import InputError
            raise InputError(path, "(file)", "an output that can be written or replaced",
                             got=exc.strerror or type(exc).__name__) from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_text(path, text: str) -> None:
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text)
