"""ROS parameters of circform's nodes: declared loosely, validated by circform.

rclpy refuses a parameter whose override has another type than its default with a message that
names neither the node nor what is allowed (``-p kappa:=1`` for a double). The nodes therefore
declare every parameter with dynamic typing and check it here, raising
:class:`~circform.errors.ConfigError` with the field, the value and what is allowed. ``main`` of
each node (:func:`run_node`) turns that into one line on stderr and exit status 2.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
from typing import Any

from circform.errors import ConfigError, MissingExtraError, StateError

REQUIRED = object()
"""Default of a parameter that has none: leaving it unset is an error."""

KINDS = ("str", "str_list", "float", "float_list", "int", "int_list", "bool")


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


def declare(node: Any, spec: dict[str, tuple[str, Any]]) -> dict[str, Any]:
    """Declare the parameters of ``spec`` (``name -> (kind, default)``) on ``node``; return values.

    Raises ConfigError for a missing required parameter or a value of the wrong kind.
    """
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


def run_node(prog: str, make_node: Callable[[], Any], args: list[str] | None = None) -> int:
    """``main`` of a circform node: init, build, spin, shut down; one-line errors, exit 2.

    ``make_node`` is called after ``rclpy.init`` and must build the node (reading and validating
    its parameters); a node with a ``run()`` method runs its own loop instead of ``rclpy.spin``.
    Ctrl-C (SIGINT) or SIGTERM (rclpy's handlers) end the node cleanly with exit status 0.
    """
    try:
        from circform.ros import require_ros

        require_ros(prog)
    except MissingExtraError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=sys.argv if args is None else args)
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
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
