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
}


class _Formatter(logging.Formatter):
    def format(self, record):
        return f"sargeo: {record.levelname.lower()}: {record.getMessage()}"


def build_parser() -> argparse.ArgumentParser:
    import importlib
    parser = argparse.ArgumentParser(
        prog="sargeo", description="Rigorous SAR image positioning with the Range-Cocone-"
        "Doppler (RCD) model.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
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
        p.set_defaults(_run=mod.run)
    return parser


def _version() -> str:
    from sargeo import __version__
    return f"sargeo {__version__}"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    sys.argv = [sys.argv[0]] + argv
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Formatter())
    root = logging.getLogger("sargeo")
    root.handlers[:] = [handler]
    root.setLevel(logging.INFO)
    root.propagate = False
    parser = build_parser()
    args = parser.parse_args(argv)
    if "--debug" in argv:
        args.debug = True
    from sargeo.errors import SargeoError
    try:
        return int(args._run(args) or 0)
    except SargeoError as exc:
        if args.debug:
            raise
        print(f"sargeo: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("sargeo: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - the one place that turns bugs into one line
        if args.debug:
            raise
        print(f"sargeo: internal error: {type(exc).__name__}: {exc} (run with --debug for "
              "the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
