"""`circform` entry point: parse, dispatch to a subcommand, turn user errors into exit status 2.

Each module named in :data:`SUBCOMMANDS` (under ``circform.cli``) defines
``register(subparsers)``, which adds its parser and sets ``func`` to a handler
``handler(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from circform import __version__
from circform.errors import CircformError
from circform.viz.backend import headless_backend

SUBCOMMANDS = ["run", "paper", "analyze", "sweep", "robustness", "ros", "animate", "report"]


class CLIError(CircformError):
    """A command-line argument that is not allowed (printed as one line, exit 2)."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="circform",
        description=(
            "Balanced circular formations of ground robots from bearing-only measurements "
            "(Moshtagh et al.). Simulate the paper's laws, reproduce its experiments, and more."
        ),
    )
    parser.add_argument("--version", action="version", version=f"circform {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        importlib.import_module(f"circform.cli.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 ok, 1 run failed, 2 user error)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit:  # --help, --version, a usage error: argparse printed and exits
        try:
            sys.stdout.flush()
        except BrokenPipeError:
            raise SystemExit(closed_stdout()) from None
        raise
    except BrokenPipeError:
        return closed_stdout()
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    headless_backend()  # Agg when no display is set and MPLBACKEND chose none
    try:
        status = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
        return status
    except BrokenPipeError:
        return closed_stdout()
    except (CircformError, ValueError) as exc:
        print(f"circform: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file the command had to read or write
        print(f"circform: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError:
        print(
            "circform: error: out of memory (see the size limits in docs/FILES.md)",
            file=sys.stderr,
        )
        return 1
    except KeyboardInterrupt:
        print("circform: interrupted", file=sys.stderr)
        return 130


SIGPIPE_STATUS = 141
"""Exit status when the reader of stdout went away (``circform ... | head``): 128 + SIGPIPE,
what a shell reports for a Unix tool stopped by that signal."""


def closed_stdout() -> int:
    """The reader of stdout closed it: stop quietly (no traceback, no "Exception ignored")."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):  # pragma: no cover - stdout without a file descriptor
        pass
    return SIGPIPE_STATUS


if __name__ == "__main__":
    sys.exit(main())
