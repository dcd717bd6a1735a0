"""The ``vsynth`` command: one subcommand per stage of the data flow.

Each subcommand lives in ``vsynth/commands/<name>.py`` and exposes ``register(subparsers)``,
which adds its parser and sets ``func`` to a callable ``func(args) -> int`` that turns the
arguments into a call of :mod:`vsynth.pipelines`. Only the module of the command being
run is imported (``vsynth --help`` imports none, and a command imports its pipeline only
when it runs), so help is instant; the one-line summaries for ``vsynth --help`` are in
:data:`COMMANDS`.

Every failure takes one path (:func:`main`): one line on stderr and an exit code from
:mod:`vsynth.errors` -- 2 usage (with the usage line), 65 bad data, 66 missing input,
73 cannot create an output, 74 I/O error, 78 bad configuration, 70 a bug (``--debug``
shows its traceback), 130 interrupted; a command returns 1 itself when some items failed.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import logging
import os
import re
import sys

from vsynth import __version__
from vsynth.commands.options import check_paths, has_outputs
from vsynth.errors import (
    EXIT_CANTCREAT,
    EXIT_CONFIG,
    EXIT_DATA,
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_IOERR,
    EXIT_NOINPUT,
    EXIT_OK,
    EXIT_PARTIAL,
    EXIT_USAGE,
    VsynthError,
)
from vsynth.logs import setup_logging

__all__ = ["main", "build_parser", "COMMANDS", "EXIT_OK", "EXIT_PARTIAL", "EXIT_USAGE",
           "EXIT_DATA", "EXIT_NOINPUT", "EXIT_INTERNAL", "EXIT_CANTCREAT", "EXIT_IOERR",
           "EXIT_CONFIG"]

#: Subcommands in data-flow order with their one-line help (``vsynth --help``); each must
#: equal the ``help=`` its module registers (tests/vsynth/commands/test_cli.py checks).
#: A module that is not there is not offered.
COMMANDS = {
    "calibrate": "choose and label frames of a speaker, then build the face model",
    "model": "build a face model from labelled images, or describe one",
    "render": "render parameters, a trajectory or a mode sweep to PNG / MP4",
    "track": "track video clips into model parameters (one track file a clip)",
    "align": "force-align the clips of a corpus to phones (pocketsphinx)",
    "speech": "text to phones, lexicon, inventory, durations",
    "codebook": "build, extend or inspect a synthesis codebook",
    "say": "synthesise a talking face saying some text, as an MP4",
    "evaluate": "measure synthesis against tracked sentences (correlation, RMS)",
    "codec": "measure the face-parameter codec",
    "turing": "Turing test: real vs synthetic clips judged by viewers",
    "speaker": "build a speaker folder from recordings, or describe one",
}

# Docstring markup that has no place in --help: ``code``, :class:`~a.b.Name`, :func:`f`.
_MARKUP = [(re.compile(r"``([^`]+)``"), r"\1"),
           (re.compile(r":[a-z]+:`~?(?:[\w.]+\.)?([^`]+)`"), r"\1")]


def plain(text: str) -> str:
    """``text`` with reStructuredText inline markup removed (for help output)."""
    for pattern, repl in _MARKUP:
        text = pattern.sub(repl, text)
    return text


class VsynthParser(argparse.ArgumentParser):
    """An ArgumentParser whose help has no docstring markup and that remembers, in the
    namespace it fills, the innermost (sub)parser that ran: errors after parsing print
    that command's usage line."""

    def format_help(self) -> str:
        return plain(super().format_help())

    def format_usage(self) -> str:
        return plain(super().format_usage())

    def parse_known_args(self, args=None, namespace=None):
        ns, rest = super().parse_known_args(args, namespace)
        if not hasattr(ns, "_parser"):  # the innermost subparser returns first
            ns._parser = self
        return ns, rest


def _global_options(p: argparse.ArgumentParser, again: bool) -> None:
    """-v/-q/--debug: before the command, and ``again`` after it (``vsynth say hi -v``;
    there they default to SUPPRESS so as not to overwrite the values given before)."""
    g = p.add_argument_group("general options") if again else p
    have = p._option_string_actions
    if "-v" not in have:
        g.add_argument("-v", "--verbose", action="count",
                       default=argparse.SUPPRESS if again else 0,
                       help="report progress (INFO); -vv also debug output")
    if "-q" not in have:
        g.add_argument("-q", "--quiet", action="store_true",
                       default=argparse.SUPPRESS if again else False,
                       help="errors only (no warnings, no progress bars)")
    if "--debug" not in have:
        g.add_argument("--debug", action="store_true",
                       default=argparse.SUPPRESS if again else False,
                       help="on an internal error, print the traceback")


def _subparsers(p: argparse.ArgumentParser):
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            yield from a.choices.values()


def _finish(p: argparse.ArgumentParser) -> None:
    """Give a registered command (and its actions) the global options and, where it
    writes files, ``--mkdir``."""
    _global_options(p, again=True)
    if has_outputs(p) and "--mkdir" not in p._option_string_actions:
        p.add_argument("--mkdir", action="store_true",
                       help="create missing folders of the output paths")
    for s in _subparsers(p):
        _finish(s)


def _command_in(argv: list[str]) -> str | None:
    """The subcommand named in ``argv`` (the first word; global options take no value)."""
    for a in argv:
        if a == "--":
            return None
        if not a.startswith("-"):
            return a
    return None


def build_parser(argv: list[str] | None = None) -> VsynthParser:
    """The ``vsynth`` parser, with the command that ``argv`` names fully registered.

    The other commands are stubs carrying their one-line help, so building the parser
    imports one command module at most (``argv=None``: none).
    """
    p = VsynthParser(
        prog="vsynth",
        description="Model-based talking faces: build a speaker's appearance model, track "
                    "video into model parameters, and synthesise visual speech from text.",
        epilog="Run 'vsynth COMMAND --help' for the options of one command. Exit codes: 0 "
               "ok, 1 some items failed, 2 usage, 65 bad input data, 66 missing input, 70 "
               "internal error, 73 cannot create output, 74 I/O error, 78 bad "
               "configuration.")
    p.add_argument("--version", action="version", version=f"vsynth {__version__}")
    _global_options(p, again=False)
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    chosen = _command_in(argv or [])
    for name, help_ in COMMANDS.items():
        module = f"vsynth.commands.{name}"
        if importlib.util.find_spec(module) is None:
            continue
        if name == chosen:
            importlib.import_module(module).register(sub)
            _finish(sub.choices[name])
        else:
            sub.add_parser(name, help=help_)
    return p


def _level(args) -> int:
    if args.quiet:
        return logging.ERROR
    return {0: logging.WARNING, 1: logging.INFO}.get(args.verbose, logging.DEBUG)


def main(argv: list[str] | None = None) -> int:
    """Run ``vsynth ARGV``; returns the exit code (never raises, except SystemExit from a
    command's own ``sys.exit``)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help, --version, or a usage error already printed
        return int(e.code or 0) if not isinstance(e.code, str) else EXIT_USAGE
    setup_logging(_level(args))
    if not getattr(args, "func", None):
        args._parser.print_help(sys.stderr)
        return EXIT_USAGE
    cmd_log = logging.getLogger(f"vsynth.{args.command}")
    try:
        check_paths(args._parser, args)
        return int(args.func(args) or 0)
    except VsynthError as e:
        code = getattr(e, "exit_code", EXIT_DATA)
        if code == EXIT_USAGE:
            args._parser.print_usage(sys.stderr)
            print(f"{args._parser.prog}: error: {e}", file=sys.stderr)
        else:
            cmd_log.error("%s", e)
        return code
    except (FileNotFoundError, NotADirectoryError) as e:
        cmd_log.error("%s", _os_message(e))
        return EXIT_NOINPUT
    except BrokenPipeError:  # `vsynth codebook similarity | head`: the reader had enough
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_OK
    except OSError as e:
        cmd_log.error("%s", _os_message(e))
        return EXIT_IOERR
    except KeyboardInterrupt:
        cmd_log.error("interrupted")
        return EXIT_INTERRUPTED
    except Exception as e:
        if args.debug:
            cmd_log.exception("internal error")
        else:
            cmd_log.error("internal error: %s: %s (a bug; run with --debug for the "
                          "traceback)", type(e).__name__, str(e).splitlines()[0] if str(e)
                          else "")
        return EXIT_INTERNAL


def _os_message(e: OSError) -> str:
    """``PATH: reason`` for an OSError (its own message if it names no file)."""
    if e.filename is not None and e.strerror:
        return f"{e.filename}: {e.strerror[0].lower()}{e.strerror[1:]}"
    return str(e)


if __name__ == "__main__":
    sys.exit(main())
