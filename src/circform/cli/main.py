"""`circform` entry point: parse, dispatch to a subcommand, turn user errors into exit status 2.

Each module named in :data:`SUBCOMMANDS` (under ``circform.cli``) defines
``register(subparsers)``, which adds its parser and sets ``func`` to a handler
``handler(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from circform import __version__, stop
from circform.errors import INT64_MAX, CircformError, ConfigError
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
    checked_types(parser)
    return parser


def _finite_float(flag: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise CLIError(f"{flag}: got {text!r}; expected a number") from None
        if math.isnan(value):  # inf may mean "no limit" (--speed inf): the flag's user decides
            raise CLIError(f"{flag}: got {text}; expected a number, not NaN")
        return value

    return parse


def _int64(flag: str):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise CLIError(f"{flag}: got {text!r}; expected an integer") from None
        if abs(value) > INT64_MAX:
            raise CLIError(f"{flag}: got {text}; expected an integer within int64")
        return value

    return parse


def _path(flag: str):
    def parse(text: str) -> Path:
        if not text.strip():  # Path("") is ".": an empty --out would write into the current folder
            raise CLIError(f"{flag}: got {text!r}; expected a file or folder name")
        if "\0" in text:
            raise CLIError(f"{flag}: got {text!r}; a path holds no NUL byte")
        return Path(text)

    return parse


_CHECKED = {float: _finite_float, int: _int64, Path: _path}
"""What every ``type=float`` / ``int`` / ``Path`` argument of every subcommand is parsed by: no
NaN for a number (``--fps nan``; ``inf`` passes, for flags where it means "no limit" such as
``--speed inf``), an integer within int64, no empty path (``--out ''`` would be the current
folder); a refusal is one line naming the flag and the value (``circform: error: --kappa: got
nan; expected a number, not NaN``), exit 2. Bounds of a particular flag (``> 0``, finite) are
checked where it is used, and named by its flag (:func:`flag_error`)."""


def checked_types(parser: argparse.ArgumentParser) -> None:
    """Replace the plain types of ``parser``'s arguments (and its subparsers') by
    :data:`_CHECKED`."""
    for action in parser._actions:
        make = _CHECKED.get(action.type)  # type: ignore[arg-type]
        if make is not None:
            flag = action.option_strings[-1] if action.option_strings else action.metavar
            checked = make(flag or action.dest)
            checked.plain = action.type  # what it stands for (tests, introspection)
            action.type = checked
        for sub in getattr(action, "choices", None) or ():
            if isinstance(action.choices, dict) and isinstance(
                action.choices[sub], argparse.ArgumentParser
            ):
                checked_types(action.choices[sub])


def flag_error(exc: ConfigError, argv: Sequence[str]) -> ConfigError:
    """``exc`` renamed after the command-line flag that gave its value, when one did.

    A value given as ``--fps 0`` is refused by the code that uses it as ``fps`` (or a config
    field ``sim.t_final`` for ``--t-final``): the user should read the flag they typed."""
    field = str(exc.field)
    name = field.rsplit(".", 1)[-1].replace("_", "-")
    for flag in (f"--{name}", f"--{name.removesuffix('-size')}"):
        if any(arg == flag or arg.startswith(f"{flag}=") for arg in argv):
            shown = flag if field.replace("_", "-") == flag[2:] else f"{flag} ({field})"
            return type(exc)(shown, exc.value, exc.allowed)
    return exc


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 ok, 1 run failed, 2 user error)."""
    parser = build_parser()
    argv_list = list(sys.argv[1:] if argv is None else argv)
    try:
        args = parser.parse_args(argv_list)
    except SystemExit:  # --help, --version, a usage error: argparse printed and exits
        try:
            _flush_stdout()
        except BrokenPipeError:
            raise SystemExit(closed_stdout()) from None
        raise
    except BrokenPipeError:
        return closed_stdout()
    except CircformError as exc:  # a checked argument type (checked_types): one line
        print(f"circform: error: {exc}", file=sys.stderr)
        return 2
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    headless_backend()  # Agg when no display is set and MPLBACKEND chose none
    with stop.handling():  # SIGINT/SIGTERM/SIGHUP: recorded and raised (circform.stop)
        try:
            status = int(args.func(args) or 0)
            stop.check()  # a stop whose exception was swallowed on the way is not lost here
            _flush_stdout()  # a closed pipe shows here, not in the interpreter's exit
            return status
        except BrokenPipeError:
            return closed_stdout()
        except (KeyboardInterrupt, CircformError, ValueError, OSError, MemoryError) as exc:
            with stop.deferred():  # a second signal does not cut the message
                return _failed(exc, argv_list)


def _failed(exc: BaseException, argv: Sequence[str]) -> int:
    """Print one line for what stopped a command; its exit status. A stop signal received
    wins over the error it caused on its way out (an I/O call cut by it)."""
    signum = stop.requested()
    if signum is None and isinstance(exc, KeyboardInterrupt):
        signum = getattr(exc, "signum", signal.SIGINT)
    if signum is not None:
        print(f"circform: interrupted ({signal.Signals(signum).name})", file=sys.stderr)
        return 128 + signum
    if isinstance(exc, ConfigError):
        print(f"circform: error: {flag_error(exc, argv)}", file=sys.stderr)
        return 2
    if isinstance(exc, MemoryError):
        print(
            "circform: error: out of memory (see the size limits in docs/FILES.md)",
            file=sys.stderr,
        )
        return 1
    print(f"circform: error: {exc}", file=sys.stderr)  # a user error or a file's OSError
    return 2


Terminated = stop.Terminated
"""SIGTERM, SIGHUP or SIGINT arrived (:class:`circform.stop.Terminated`; kept here for code
that imported it from the CLI)."""


def _flush_stdout() -> None:
    if sys.stdout is not None:  # None when the command was started with stdout closed
        sys.stdout.flush()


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
