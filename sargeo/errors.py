"""The one exception hierarchy of sargeo.

Every error caused by user input is an :class:`InputError` whose message names the source (a file
or an argument), the field and what was expected, so the CLI can print it as one line.
"""

from __future__ import annotations

import contextlib
import threading


class SargeoError(Exception):
    """Base class of every error sargeo raises on purpose."""


class InputError(SargeoError, ValueError):
    """Bad input: names the source, the field and what was expected.

    >>> str(InputError("scene.json", "image.lines", "a positive integer", got=-3))
    'scene.json: image.lines: expected a positive integer, got -3'
    """

    def __init__(self, source: str, field: str, expected: str, got: object = None):
        self.source = str(source)
        self.field = field
        self.expected = expected
        self.got = got
        msg = f"{self.source}: {field}: expected {expected}"
        if got is not None:
            text = repr(got) if not isinstance(got, (int, float)) else str(got)
            if len(text) > 80:
                text = text[:77] + "..."
            msg += f", got {text}"
        super().__init__(msg)


@contextlib.contextmanager
def scene_checks_of(source):
    """Inside, an InputError of a value object's own check (source "scene": the checks of
    :class:`sargeo.scene.Scene`, ``ImageGrid`` and the like) is raised again naming
    ``source``, the product it was read from, with its field kept; any other passes as it
    is."""
    try:
        yield
    except InputError as exc:
        if exc.source != "scene":
            raise
        raise InputError(source, exc.field, exc.expected, exc.got) from None


class SolverError(SargeoError):
    """A numerical problem that cannot be solved as posed (rank deficiency, divergence)."""


class NumericalError(SolverError):
    """A solution that broke down numerically (a factorisation or eigen decomposition that
    failed): the run failed, as one that does not converge does."""



# -- Ctrl-C that must not be lost -----------------------------------------------------------
_INTERRUPTED = threading.Event()


def note_interrupt() -> None:
    """Record a Ctrl-C (the CLI's SIGINT handler calls this before it raises
    KeyboardInterrupt): a compiled kernel or a finaliser that swallows the KeyboardInterrupt
    cannot swallow the record, and :func:`raise_if_interrupted` raises it again where an output
    would be committed."""
    _INTERRUPTED.set()


def interrupted() -> bool:
    """Whether a Ctrl-C was recorded in this process."""
    return _INTERRUPTED.is_set()


def raise_if_interrupted() -> None:
    """KeyboardInterrupt if a Ctrl-C was recorded: called before an output is renamed into
    place, so that an interrupted run commits nothing even when the KeyboardInterrupt itself
    was lost on the way."""
    if _INTERRUPTED.is_set():
        raise KeyboardInterrupt


def clear_interrupt() -> None:
    """Forget a recorded Ctrl-C (a new command run in the same process, tests)."""
    _INTERRUPTED.clear()
