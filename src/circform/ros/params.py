"""ROS parameters of circform's nodes: declared loosely, validated by circform.

rclpy refuses a parameter whose override has another type than its default with a message that
names neither the node nor what is allowed (``-p kappa:=1`` for a double). The nodes therefore
declare every parameter with dynamic typing and check it here, raising
:class:`~circform.errors.ConfigError` with the field, the value and what is allowed. ``main`` of
each node (:func:`run_node`) turns that into one line on stderr and exit status 2.
"""

from __future__ import annotations

import difflib
import math
import os
import re
import signal
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from circform.errors import ConfigError, MissingExtraError, StateError

REQUIRED = object()
"""Default of a parameter that has none: leaving it unset is an error."""

_node_args: list[str] = []
"""The command line of this node process (set by :func:`run_node`), for the params-file check."""

KINDS = ("str", "str_or_empty", "str_list", "float", "float_list", "int", "int_list", "bool")


def _as_float(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(name, value, "expected a number")
    return float(value)


def coerce(name: str, kind: str, value: Any) -> Any:
    """Check a parameter value of the given ``kind`` (one of :data:`KINDS`) and return it."""
    if kind == "str":
        if not isinstance(value, str) or not value:
            raise ConfigError(name, value, "expected a non-empty string")
        return value
    if kind == "str_or_empty":
        if not isinstance(value, str):
            raise ConfigError(name, value, "expected a string")
        return value
    if kind == "str_list":
        if isinstance(value, str) or not isinstance(value, Sequence):
            raise ConfigError(name, value, "expected a list of strings")
        if not all(isinstance(v, str) and v for v in value):
            raise ConfigError(name, list(value), "expected a list of non-empty strings")
        return list(value)
    if kind == "float":
        return _as_float(name, value)
    if kind == "float_list":
        if isinstance(value, str) or not isinstance(value, Sequence):
            raise ConfigError(name, value, "expected a list of numbers")
        return [_as_float(name, v) for v in value]
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(name, value, "expected an integer")
        return int(value)
    if kind == "int_list":
        if isinstance(value, str) or not isinstance(value, Sequence):
            raise ConfigError(name, value, "expected a list of integers")
        return [coerce(name, "int", v) for v in value]
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(name, value, "expected true or false")
        return value
    raise ValueError(f"unknown parameter kind {kind!r}")


ROS_PARAMETERS = ("use_sim_time", "start_type_description_service")
"""Parameters rclpy declares on every node: allowed besides a node's own."""


def check_known(node: Any, spec: dict[str, tuple[str, Any]]) -> None:
    """Refuse a parameter given to ``node`` (``-p``, ``--params-file``) that it does not have.

    rclpy keeps an override of an undeclared parameter without a word (``-p kapa:=0.5`` or
    ``-p law.kappa:=0.5`` would leave kappa at its default), so every override must name a
    parameter of ``spec`` or of rclpy itself (:data:`ROS_PARAMETERS`, ``qos_overrides.*``).
    """
    # rclpy has no public accessor of the overrides (params files and -p) a node received
    given = getattr(node, "_parameter_overrides", {}) or {}
    known = set(spec) | set(ROS_PARAMETERS)
    for name in sorted(given):
        if name in known or name.startswith("qos_overrides."):
            continue
        close = difflib.get_close_matches(name.rsplit(".", 1)[-1], sorted(spec), n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise ConfigError(
            name,
            given[name].value,
            f"unknown parameter of node {node.get_name()}; {hint}allowed: {', '.join(spec)}",
        )


def declare(node: Any, spec: dict[str, tuple[str, Any]]) -> dict[str, Any]:
    """Declare the parameters of ``spec`` (``name -> (kind, default)``) on ``node``; return values.

    Raises ConfigError for an unknown parameter (:func:`check_known`), a missing required one or
    a value of the wrong kind.
    """
    check_known(node, spec)
    check_params_sections(_node_args, node)
    from rcl_interfaces.msg import ParameterDescriptor

    out = {}
    for name, (kind, default) in spec.items():
        loose = ParameterDescriptor(dynamic_typing=True)
        initial = None if default is REQUIRED else default
        value = node.declare_parameter(name, initial, loose).value
        if value is None:
            if default is REQUIRED:
                raise ConfigError(name, None, f"required parameter of node {node.get_name()}")
            value = default
        out[name] = coerce(name, kind, value)
    return out


def require_limit(name: str, value: float) -> float:
    """A limit: positive, ``inf`` allowed (no limit)."""
    if not value > 0 or math.isnan(value):
        raise ConfigError(name, value, "must be > 0 (or .inf for no limit)")
    return value


def _params_files(args: Sequence[str]) -> list[str | None]:
    """The value after each ``--params-file`` of ``args`` (None when it is the last word)."""
    args = list(args)
    return [
        args[k + 1] if k + 1 < len(args) else None
        for k, a in enumerate(args)
        if a == "--params-file"
    ]


def check_params_files(args: Sequence[str]) -> None:
    """Every ``--params-file FILE`` of ``args`` names a readable regular file, else ConfigError."""
    for value in _params_files(args):
        if value is None:
            raise ConfigError("--params-file", None, "expected a YAML file after --params-file")
        path = Path(value)
        if not path.exists():
            raise ConfigError("--params-file", value, "no such file")
        if not path.is_file():
            raise ConfigError("--params-file", value, "not a regular file")
        try:
            with open(path, "rb"):
                pass
        except OSError as exc:
            raise ConfigError("--params-file", value, f"cannot be read ({exc.strerror})") from None


def _node_pattern(key: str) -> re.Pattern:
    """A params-file section name (``/**``, ``/*``, ``/ns/node``, ``node``) as a regex."""
    parts = [
        ".*" if p == "**" else "[^/]*" if p == "*" else re.escape(p)
        for p in key.strip("/").split("/")
    ]
    return re.compile("/".join(parts).replace(".*/", "(.*/)?"))


def check_params_sections(args: Sequence[str], node: Any) -> None:
    """Every ``--params-file`` of ``args`` has a section for ``node``, else ConfigError.

    rcl applies the sections whose name matches the node (``/**:``, ``/<node>:``) and ignores the
    rest without a word: a file whose sections all miss the node (a misspelt node name, a file
    of another node) would leave every parameter at its default.
    """
    try:
        import yaml
    except ImportError:  # the parse itself was checked by rcl
        return
    name = node.get_fully_qualified_name().strip("/")
    for value in _params_files(args):
        if value is None:
            continue
        try:
            content = yaml.safe_load(Path(value).read_text())
        except (OSError, yaml.YAMLError, UnicodeDecodeError):
            continue  # rcl accepted it; leave the verdict to rcl
        sections = list(content) if isinstance(content, dict) else []
        if not any(_node_pattern(str(k)).fullmatch(name) for k in sections):
            listed = ", ".join(map(str, sections)) or "none"
            raise ConfigError(
                "--params-file",
                value,
                f"no section for node /{name} (sections: {listed}); "
                f"expected '/{name}:' or '/**:' with 'ros__parameters:'",
            )


def rcl_error_line(exc: BaseException) -> str:
    """rcl's message of a failed ``rclpy.init`` as one line, without its C source locations."""
    text = " ".join(str(exc).split())
    text = re.sub(r"(, at /\S+:\d+)+", "", text)
    return text.removeprefix("failed to initialize rcl: ")


STACKS_SIGNAL = signal.SIGUSR1
"""``kill -USR1 <pid>`` makes a circform node write every thread's Python stack to its stderr
(its log under ``logs/``) and go on: how to see where a node that stopped answering hangs."""


def dump_stacks_on(signum: int) -> None:
    """Write every thread's stack to stderr on ``signum`` (:func:`faulthandler.register`: it
    works while the node is blocked in C code, holding the GIL or not)."""
    import faulthandler

    faulthandler.register(signum, file=sys.stderr, all_threads=True, chain=False)


def run_node(prog: str, make_node: Callable[[], Any], args: list[str] | None = None) -> int:
    """``main`` of a circform node: init, build, spin, shut down; one-line errors, exit 2.

    ``make_node`` is called after ``rclpy.init`` and must build the node (reading and validating
    its parameters); a node with a ``run()`` method runs its own loop instead of ``rclpy.spin``.
    Ctrl-C (SIGINT) or SIGTERM (rclpy's handlers) end the node cleanly with exit status 0. A node
    started by the launcher dies with it (:func:`circform.ros.lifeline.die_with_parent`). The
    ROS teardown at the end is bounded (:data:`NODE_TEARDOWN_S`): a hung one leaves every
    thread's stack on stderr and ends with :data:`TEARDOWN_HUNG_STATUS`.
    """
    from circform.ros.lifeline import die_with_parent
    from circform.ros.teardown import bounded_teardown, hang_if_asked

    die_with_parent()
    dump_stacks_on(STACKS_SIGNAL)
    args = sys.argv if args is None else args
    _node_args[:] = args
    try:
        from circform.ros import require_ros

        require_ros(prog)
        check_params_files(args)
    except (MissingExtraError, ConfigError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    import rclpy
    from rclpy.executors import ExternalShutdownException

    # rcl also logs a failed parse on stderr itself: hold its stderr until init has succeeded
    with tempfile.TemporaryFile() as held:
        sys.stderr.flush()
        saved = os.dup(2)
        os.dup2(held.fileno(), 2)
        try:
            rclpy.init(args=args)
            failure = None
        except Exception as exc:  # rclpy's RCLError: bad --ros-args (a -p rule, a params file)
            failure = rcl_error_line(exc)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        if failure is not None:
            print(f"{prog}: error: {failure}", file=sys.stderr)
            return 2
        held.seek(0)
        sys.stderr.write(held.read().decode(errors="replace"))
    node = None
    try:
        node = make_node()
        spin = getattr(node, "run", None)
        if spin is not None:
            spin()
        else:
            rclpy.spin(node)
    except (ConfigError, StateError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise
        # shut down by a signal while publishing: a clean stop
    finally:
        # bounded: Fast DDS can deadlock here once the node's work is done (circform.ros.teardown)
        with bounded_teardown(NODE_TEARDOWN_S, TEARDOWN_HUNG_STATUS, sys.stderr):
            if node is not None:
                hang_if_asked(node.get_name())
                node.destroy_node()
            rclpy.try_shutdown()
            # the DDS participant goes with the context: here, within the bound, not at exit
            rclpy.get_default_context().destroy()
    return 0


NODE_TEARDOWN_S = 3.0
"""Wall seconds a node's ROS teardown (``destroy_node``, ``try_shutdown``, destroying the context
and with it the DDS participant) may take once its work
is done and its last messages are published; past that every thread's stack goes to the node's
log (stderr) and the process ends with :data:`TEARDOWN_HUNG_STATUS`. Within the launcher's
``STOP_GRACE_S`` (5 s from its SIGINT), so that a hung teardown is reported, not SIGKILLed."""

TEARDOWN_HUNG_STATUS = 3
"""Exit status of a node whose ROS teardown did not finish within :data:`NODE_TEARDOWN_S` (a
middleware hang after the node's work was done: not the robot's failure; the launcher lists
the node under ``ros.shutdown`` of ``summary.json`` and in ``processes.json``)."""
