"""The ``vsynth`` command: one subcommand per stage of the data flow.

Each subcommand lives in ``vsynth/commands/<name>.py`` and exposes ``register(subparsers)``,
which adds its parser and sets ``func`` to a callable ``func(args) -> int``.

Exit codes: 0 success; 1 finished but some items failed (reported); 2 usage error;
65 bad input data (a :class:`~vsynth.errors.VsynthError`); 66 a missing input file;
130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from vsynth import __version__
from vsynth.errors import VsynthError

__all__ = ["main", "EXIT_OK", "EXIT_PARTIAL", "EXIT_DATA", "EXIT_NOINPUT"]

EXIT_OK, EXIT_PARTIAL, EXIT_USAGE, EXIT_DATA, EXIT_NOINPUT = 0, 1, 2, 65, 66

# In data-flow order; a module that is not there yet is simply not offered.
COMMANDS = ["calibrate", "model", "render", "track", "align", "speech", "codebook", "say",
            "evaluate", "codec", "turing"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="vsynth",
        description="Model-based talking faces: build a speaker's appearance model, track "
                    "video into model parameters, and synthesise visual speech from text.",
        epilog="Run 'vsynth COMMAND --help' for the options of one command.")
    p.add_argument("--version", action="version", version=f"vsynth {__version__}")
    p.add_argument("-v", "--verbose", action="count", default=0,
                   help="more log output on stderr (-vv for debug)")
    p.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"vsynth.commands.{name}")
        except ModuleNotFoundError as e:
            if e.name == f"vsynth.commands.{name}":
                continue
            raise
        mod.register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING if args.quiet else (logging.DEBUG if args.verbose > 1 else logging.INFO)
    logging.basicConfig(level=level, stream=sys.stderr,
                        format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    log = logging.getLogger("vsynth")
    try:
        return int(args.func(args) or 0)
    except VsynthError as e:
        log.error("%s", e)
        return EXIT_DATA
    except FileNotFoundError as e:
        log.error("%s", e)
        return EXIT_NOINPUT
    except KeyboardInterrupt:
        log.error("interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
