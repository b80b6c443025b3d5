"""The `fjr` entry point: the parser of every command, and how errors end a command.

Each command is a module of this package (`COMMANDS`) with an `add_parser` (its
parser) and a `command` (what it runs and prints); `common` holds what they share.
Errors are turned into one line and an exit status in `main`, in
one place; the functions below raise. The rule: an error of the input or of
the environment (`ERRORS`: a ValueError, an OSError, a YAML error, or one of
the package's own, `fjr_drake.errors`; and a MemoryError) prints `fjr COMMAND: error: ONE LINE`
and exits 2; any other exception is a bug, printed on one line too, exit 1;
`fjr --debug ...` (or `fjr COMMAND ... --debug`) shows the traceback instead. Ctrl-C
(or SIGTERM) exits 130. A bare `fjr` prints the help; `fjr --version` the versions.
"""

from __future__ import annotations

import argparse
import sys

from fjr_drake.cli import bench, export, l2gain, lmi, paper, rates, run, sweep
from fjr_drake.cli.common import ERRORS, CommandParser, HelpFormatter
from fjr_drake.errors import one_line

__all__ = ["build_parser", "main"]

#: The commands, in the order of `fjr --help`; each module has `add_parser(subparsers)`.
COMMANDS = (run, paper, rates, l2gain, lmi, sweep, bench, export)


def _version() -> str:
    """`fjr_drake X (drake Y, Python Z)`, from the installed distributions' metadata (no
    import of pydrake: `fjr --version` stays fast)."""
    import platform
    from importlib.metadata import PackageNotFoundError, version

    from fjr_drake import __version__

    try:
        drake = version("drake")
    except PackageNotFoundError:  # a source build of Drake has no distribution metadata
        drake = "unknown"
    return f"fjr_drake {__version__} (drake {drake}, Python {platform.python_version()})"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fjr",
        description="Robust backstepping H-infinity control of a flexible-joint arm: design, "
        "simulate and verify the paper's controller against a baseline.",
        epilog="`fjr COMMAND --help` describes a command. Start with `fjr paper --out out`.",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=_version())
    parser.add_argument(
        "--debug",
        action="store_true",
        help="show the traceback of an error (also accepted after COMMAND)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=CommandParser)
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def _command(args) -> str:
    verb = getattr(args, "sweep_command", None)
    return f"{args.command} {verb}" if verb else args.command


def _sigterm_is_interrupt() -> None:
    """SIGTERM (`kill`, a preempted node) stops a command as Ctrl-C does: cleanly."""
    import signal
    import threading

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, interrupt)


def main(argv: list[str] | None = None) -> int:
    """The `fjr` command; returns its exit status (see the module docstring for the rule)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:  # a bare `fjr`: what it can do, not a usage error
        parser.print_help()
        return 0
    if argv is None:  # the real command line, not a test calling main([...])
        _sigterm_is_interrupt()
    name = _command(args)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        if args.debug:
            raise
        hint = getattr(args, "interrupted", None)
        print(f"fjr {name}: interrupted{f': {hint}' if hint else ''}", file=sys.stderr)
        return 130
    except ERRORS as exc:
        if args.debug:
            raise
        print(f"fjr {name}: error: {_message(exc)}", file=sys.stderr)
        return 2
    except MemoryError:
        if args.debug:
            raise
        print(
            f"fjr {name}: error: out of memory; free memory, or run less at once "
            "(fewer --workers, a smaller --block)",
            file=sys.stderr,
        )
        return 2
    except Exception as exc:
        if args.debug:
            raise
        print(
            f"fjr {name}: internal error: {type(exc).__name__}: {one_line(exc)} "
            "(re-run with `fjr --debug ...` for the traceback)",
            file=sys.stderr,
        )
        return 1


def _message(exc: BaseException) -> str:
    """One line for an expected error: an OSError made by Python names its file."""
    if isinstance(exc, OSError) and exc.strerror and exc.filename:
        return f"{exc.filename}: {exc.strerror}"
    import yaml

    if isinstance(exc, yaml.MarkedYAMLError) and exc.problem_mark is not None:
        mark = exc.problem_mark
        return (
            f"{mark.name}:{mark.line + 1}:{mark.column + 1}: YAML syntax error: "
            f"{one_line(exc.problem)}"
        )
    return one_line(exc)
