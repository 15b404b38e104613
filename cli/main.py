"""``sargeo`` entry point: argument parsing, logging, exit codes. Commands import lazily so that
``--help`` is instant."""

from __future__ import annotations

import argparse
import logging
import sys

COMMANDS = {
    "project": ("sargeo_cli.project", "ground -> image or image -> ground for a point list"),
    "orient": ("sargeo_cli.orient", "single-image orientation: residuals per model, resection"),
    "simulate": ("sargeo_cli.simulate", "write a synthetic block (preset dengfeng, small or pair)"),
    "adjust": ("sargeo_cli.adjust", "block adjustment with POS, GCPs and self-calibration"),
    "ortho": ("sargeo_cli.ortho", "orthorectified GeoTIFF of a scene against a DEM"),
    "match": ("sargeo_cli.match", "tie-point measurement between overlapping scenes"),
    "targets": ("sargeo_cli.targets", "point-target (corner reflector) analysis: peaks, IRW, "
                "PSLR, ISLR"),
}


class _Formatter(logging.Formatter):
    def format(self, record):
        return f"sargeo: {record.levelname.lower()}: {record.getMessage()}"


class _FileFormatter(logging.Formatter):
    def format(self, record):
        return (f"{self.formatTime(record, '%Y-%m-%dT%H:%M:%S')} {record.levelname.lower()} "
                f"{record.name}: {record.getMessage()}")


class _Handler(logging.StreamHandler):
    """stderr, with any progress bar on screen ended first."""

    def emit(self, record):
        from .common import end_bars
        end_bars()
        super().emit(record)


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line and exit 2 (SPEC section 8)."""

    def error(self, message):
        self.exit(2, f"sargeo: error: {self.prog}: {message} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    import importlib
    parser = _Parser(
        prog="sargeo", description="Rigorous SAR image positioning with the Range-Cocone-"
        "Doppler (RCD) model.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    parser.add_argument("--version", action="version", version=_version())
    add_logging_args(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, (module, help_text) in COMMANDS.items():
        if len(sys.argv) > 1 and name not in sys.argv[1:] and "-h" not in sys.argv[1:2] \
                and "--help" not in sys.argv[1:2]:
            sub.add_parser(name, help=help_text, add_help=False)
            continue
        mod = importlib.import_module(module)
        p = sub.add_parser(name, help=help_text, description=mod.__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        mod.add_arguments(p)
        add_logging_args(p, argparse.SUPPRESS)
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show tracebacks")
        if name != "simulate":
            p.add_argument("--no-propagation-corrections", action="store_true",
                           help="read products without their annotated signal-propagation "
                           "corrections (TerraSAR-X GEOREF rangeDelay, azimuthShift)")
            from .common import add_scene_options
            add_scene_options(p)
        p.set_defaults(_run=mod.run)
    return parser


def add_logging_args(p, default=None):
    """--quiet, --verbose and --log-file, before or after the command."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("-q", "--quiet", action="store_true", default=default or False,
                   help="warnings and errors only (no progress)")
    g.add_argument("-v", "--verbose", action="store_true", default=default or False,
                   help="debug messages too")
    p.add_argument("--log-file", default=default, metavar="FILE",
                   help="also write every message, with time stamps, to FILE")


def setup_logging(args):
    root = logging.getLogger("sargeo")
    handler = _Handler(sys.stderr)
    handler.setFormatter(_Formatter())
    level = (logging.WARNING if getattr(args, "quiet", False) else
             logging.DEBUG if getattr(args, "verbose", False) else logging.INFO)
    handler.setLevel(level)
    root.handlers[:] = [handler]
    root.setLevel(logging.DEBUG if getattr(args, "log_file", None) else level)
    if getattr(args, "log_file", None):
        fh = logging.FileHandler(args.log_file)
        fh.setFormatter(_FileFormatter())
        fh.setLevel(logging.DEBUG)
        root.addHandler(fh)


def _log_warning(message, category, filename, lineno, file=None, line=None):
    logging.getLogger("sargeo.warnings").debug("%s: %s (%s:%d)", category.__name__,
                                               str(message).splitlines()[0] if str(message)
                                               else "", filename, lineno)


#: flags whose value is a file the commands write
_OUTPUT_FLAGS = ("--out", "--json", "--report", "--points-out", "--plot", "--mosaic",
                 "--quicklook", "--orientation-out", "--out-dir")


def _log_file_clash(argv, log_file):
    """The argument (an existing file, or the value of an output flag) that --log-file names
    too, or None."""
    import os
    from .common import _same_file_key
    key = _same_file_key(log_file)
    for k, a in enumerate(argv):
        if a == "--log-file" or (k and argv[k - 1] == "--log-file") or a.startswith("-"):
            continue
        if not (os.path.exists(a) or (k and argv[k - 1] in _OUTPUT_FLAGS)):
            continue
        other = _same_file_key(a)
        if other[0] == key[0] or (key[1] is not None and other[1] == key[1]):
            flag = argv[k - 1] if k and argv[k - 1].startswith("--") else "an input"
            return f"{flag} {a}"
    return None


def _version() -> str:
    from sargeo import __version__
    return f"sargeo {__version__}"


#: exceptions Python could not raise (in callbacks, destructors) during the command
_UNRAISED: list = []


def _log_unraisable(u):
    """Python's hook for exceptions it cannot raise: a debug line instead of a traceback on
    stderr. A Ctrl-C that lands in a callback (numba's compiler calls back into Python) is
    lost there and surfaces as another error later: it is remembered, so that the command
    still ends as interrupted."""
    _UNRAISED.append(u.exc_value)
    logging.getLogger("sargeo.warnings").debug("exception ignored in %r: %s: %s", u.object,
                                               u.exc_type.__name__, u.exc_value)


def _caused_by_interrupt(exc) -> bool:
    """Whether ``exc`` comes from a Ctrl-C: a compiled kernel that was running when it came
    returns with the KeyboardInterrupt set, which Python reports as a SystemError caused by
    it."""
    seen = 0
    while exc is not None and seen < 20:
        if isinstance(exc, KeyboardInterrupt):
            return True
        exc = exc.__cause__ or exc.__context__
        seen += 1
    return False


def _lost_interrupt() -> bool:
    """A Ctrl-C came but its KeyboardInterrupt did not reach here: a compiled kernel or a
    finaliser swallowed it (recorded by the handler, or reported as unraisable)."""
    from sargeo.errors import interrupted
    return interrupted() or any(isinstance(e, KeyboardInterrupt) for e in _UNRAISED)


def _to_log_file(level: int, message: str) -> None:
    """``message`` into the --log-file only (what the command prints itself on its way out:
    the stderr handler would print it twice)."""
    root = logging.getLogger("sargeo")
    for h in root.handlers:
        if isinstance(h, logging.FileHandler):
            try:
                h.handle(root.makeRecord(root.name, level, __file__, 0, message, (), None))
            except Exception:  # noqa: BLE001 - the log is a record, not the command
                pass


def _interrupted(process: bool) -> int:
    """``sargeo: interrupted``, exit 130. As the process's entry point, a further SIGINT (a
    second Ctrl-C while Python shuts down) is blocked, so that the exit status stays 130."""
    if process:
        from .common import block_sigint
        block_sigint()
    print("sargeo: interrupted", file=sys.stderr)
    _to_log_file(logging.ERROR, "interrupted (exit 130)")
    return 130


def _on_sigint(signum, frame):
    """Python's own Ctrl-C (KeyboardInterrupt), recorded first: a kernel or finaliser that
    swallows the exception does not swallow the record (sargeo.errors.note_interrupt)."""
    from sargeo.errors import note_interrupt
    note_interrupt()
    raise KeyboardInterrupt


_on_sigint.sargeo_command = True       # what outputs_committed() looks for


def _install_sigint_handler() -> None:
    import signal
    try:
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            signal.signal(signal.SIGINT, _on_sigint)
    except (ValueError, OSError):    # not the main thread
        pass


def main(argv=None) -> int:
    process = argv is None          # the command itself, not a call from Python
    try:
        if process:
            _install_sigint_handler()
        code = _main(argv)
        if process:
            # the command is done (its outputs written): a Ctrl-C while Python shuts down
            # (joining threads, closing a cluster) no longer kills it without a word
            from .common import block_sigint
            block_sigint()
        return code
    except KeyboardInterrupt:       # before or after the command's own handling
        return _interrupted(process)


def _main(argv=None) -> int:
    process = argv is None
    argv = sys.argv[1:] if argv is None else list(argv)
    sys.argv = [sys.argv[0]] + argv
    root = logging.getLogger("sargeo")
    root.propagate = False
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:      # usage errors (one line, exit 2), --help, --version
        return int(exc.code or 0)
    if "--debug" in argv:
        args.debug = True
    if getattr(args, "log_file", None):
        clash = _log_file_clash(argv, args.log_file)
        if clash:
            print(f"sargeo: error: {args.log_file}: --log-file: expected a path other than "
                  f"{clash} (the log would be appended to it)", file=sys.stderr)
            return 2
    try:
        setup_logging(args)
    except OSError as exc:
        print(f"sargeo: error: {args.log_file}: --log-file: expected a writable file, got "
              f"{exc.strerror}", file=sys.stderr)
        return 2
    from sargeo.errors import SargeoError

    from .common import SCENE_OPTIONS
    SCENE_OPTIONS["propagation"] = not getattr(args, "no_propagation_corrections", False)
    SCENE_OPTIONS["frequency"] = getattr(args, "frequency", None)
    SCENE_OPTIONS["polarization"] = getattr(args, "polarization", None)
    SCENE_OPTIONS["swath"] = getattr(args, "swath", None)
    import warnings
    hook = sys.unraisablehook
    _UNRAISED.clear()
    from sargeo.errors import clear_interrupt
    clear_interrupt()
    try:
        with warnings.catch_warnings():
            # library warnings (rasterio, numpy, dask) are debug lines, not stray output
            # that breaks the one-line contract: -v shows them
            warnings.showwarning = _log_warning
            sys.unraisablehook = _log_unraisable
            code = int(args._run(args) or 0)
        if _lost_interrupt():
            return _interrupted(process)
        return code
    except SargeoError as exc:
        if _lost_interrupt():
            return _interrupted(process)
        if args.debug:
            raise
        print(f"sargeo: error: {exc}", file=sys.stderr)
        _to_log_file(logging.ERROR, f"error: {exc} (exit 2)")
        return 2
    except KeyboardInterrupt:
        return _interrupted(process)
    except Exception as exc:  # noqa: BLE001 - the one place that turns bugs into one line
        if _caused_by_interrupt(exc) or _lost_interrupt():
            return _interrupted(process)
        if args.debug:
            raise
        print(f"sargeo: internal error: {type(exc).__name__}: {exc} (run with --debug for "
              "the traceback)", file=sys.stderr)
        import traceback
        _to_log_file(logging.ERROR, f"internal error (exit 1):\n{traceback.format_exc()}")
        return 1
    finally:
        sys.unraisablehook = hook


if __name__ == "__main__":
    sys.exit(main())
