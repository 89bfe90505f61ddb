"""Exceptions raised by circform.

Every error names the field, the value received and what is allowed, so that a CLI user sees one
clear line and a library user can catch a builtin type (``ValueError``, ``ImportError``).
"""

from __future__ import annotations

from typing import Any


class CircformError(Exception):
    """Base class of circform's own errors."""


class ConfigError(CircformError, ValueError):
    """A parameter or config field has a value that is not allowed."""

    def __init__(self, field: str, value: Any, allowed: str) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field}: got {value!r}; {allowed}")


class StateError(CircformError, ValueError):
    """A state array is malformed or physically impossible (NaN, coincident robots, ...)."""


class TrajectoryFileError(CircformError, ValueError):
    """A saved trajectory file is missing, truncated, corrupt or does not follow its schema.

    The message starts with the file's path and says what is wrong."""


class MissingExtraError(CircformError, ImportError):
    """An optional backend was asked for without its install extra."""

    def __init__(self, feature: str, extra: str) -> None:
        super().__init__(
            f"{feature} needs the optional dependencies of circform[{extra}]: "
            f'pip install "circform[{extra}]"'
        )


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def require_positive(field: str, value: float, *, allow_zero: bool = False) -> float:
    """Return ``value`` as float if it is finite and positive (or zero), else raise ConfigError."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ConfigError(field, value, "expected a number") from None
    ok = number >= 0 if allow_zero else number > 0
    if not (ok and number < float("inf")):
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(field, value, f"must be a finite number {bound}")
    return number


def require_finite(field: str, value: float) -> float:
    """Return ``value`` as float if it is a finite number, else raise ConfigError."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ConfigError(field, value, "expected a number") from None
    if number != number or abs(number) == float("inf"):
        raise ConfigError(field, value, "must be a finite number")
    return number
