"""Exceptions raised by circform.

Every error names the field, the value received and what is allowed, so that a CLI user sees one
clear line and a library user can catch a builtin type (``ValueError``, ``ImportError``).
"""

from __future__ import annotations

from typing import Any

import numpy as np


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


class ConfigTypeError(ConfigError, TypeError):
    """A parameter of the wrong type (``law=None``, a string where a number goes): both a
    :class:`ConfigError` (so the CLI prints one line) and a ``TypeError``."""


INT64_MAX = 2**63 - 1
"""Largest integer a count or index may be (NumPy's int64, what every array index is)."""

MAX_MAGNITUDE = 1e12
"""Largest magnitude of a physical number (SI units: metres, seconds, rad/s, degrees, ...).

A gain, speed or length of ``1e308`` passes "finite" but overflows the first product it enters
(``kappa * sum cos``, a variance ``std**2``), and a subnormal ``5e-324`` divides to ``inf``: every
real parameter circform checks is 0 or has a magnitude in
``[MIN_MAGNITUDE, MAX_MAGNITUDE]`` (``inf`` only where a limit allows it, e.g. ``omega_max``).
Products and squares of two such numbers stay far inside float range."""

MIN_MAGNITUDE = 1e-12
"""Smallest magnitude of a non-zero physical number (see :data:`MAX_MAGNITUDE`)."""

_RANGE = f"a magnitude of at most {MAX_MAGNITUDE:g}"


def check_magnitude(field: str, value: Any, number: float) -> float:
    """``number`` if it is 0, or finite with ``MIN_MAGNITUDE <= |number| <= MAX_MAGNITUDE``.

    The one bound behind every real parameter (:data:`MAX_MAGNITUDE`); ``value`` is what the user
    gave, shown in the message."""
    size = abs(number)
    if size > MAX_MAGNITUDE and size != float("inf"):
        raise ConfigError(field, _Short(value), f"is too large; a physical number has {_RANGE}")
    if 0 < size < MIN_MAGNITUDE:
        raise ConfigError(
            field,
            _Short(value),
            f"is too small; a non-zero physical number has a magnitude of at least "
            f"{MIN_MAGNITUDE:g} (write 0 for none, where 0 is allowed)",
        )
    return number


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def short_repr(value: Any) -> Any:
    """``value`` to show in an error's message: its ``repr``, cut to 60 characters (a huge
    array or string stays readable)."""
    return _Short(value)


def as_number(field: str, value: Any) -> float:
    """``value`` as a Python float if it is a real number, else :class:`ConfigTypeError`.

    Accepts ``int``, ``float``, NumPy integer and floating scalars (``np.float32(1.5)``,
    ``np.int64(3)``) and 0-d numeric arrays; refuses ``bool``, strings, ``None``, complex
    numbers and arrays of other shapes, naming ``field``. Non-finite values are returned (the
    callers decide); :func:`require_finite` refuses them.
    """
    if isinstance(value, np.ndarray) and value.shape == ():
        value = value[()]
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.number):
        raise ConfigTypeError(field, _Short(value), "expected a real number")
    if isinstance(value, complex | np.complexfloating):
        raise ConfigTypeError(field, _Short(value), "expected a real number")
    try:
        return float(value)
    except OverflowError:  # an int beyond float range
        raise ConfigError(field, _Short(value), "is beyond the range of a float") from None


def as_int(field: str, value: Any, *, minimum: int | None = None, maximum: int = INT64_MAX) -> int:
    """``value`` as a Python int (``int`` or a NumPy integer; not bool, not float).

    A float is refused even when whole (``2.0``): counts and indices are never rounded or
    truncated silently."""
    if isinstance(value, np.ndarray) and value.shape == ():
        value = value[()]
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise ConfigTypeError(field, _Short(value), "expected an integer")
    number = int(value)
    if minimum is not None and number < minimum:
        raise ConfigError(field, number, f"must be an integer >= {minimum}")
    if number > maximum:
        raise ConfigError(field, _Short(number), f"must be an integer <= {maximum}")
    return number


class _Short:
    """A value shown shortened in an error message (a huge list or string stays readable)."""

    def __init__(self, value: Any) -> None:
        self.text = _short(value)

    def __repr__(self) -> str:
        return self.text


def require_positive(field: str, value: float, *, allow_zero: bool = False) -> float:
    """Return ``value`` as float if it is finite and positive (or zero), else raise ConfigError.

    NumPy scalars are numbers (:func:`as_number`)."""
    number = as_number(field, value)
    ok = number >= 0 if allow_zero else number > 0
    if not (ok and number < float("inf")):
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(field, value, f"must be a finite number {bound}")
    return check_magnitude(field, value, number)


def require_finite(field: str, value: float) -> float:
    """Return ``value`` as float if it is a finite number, else raise ConfigError."""
    number = as_number(field, value)
    if number != number or abs(number) == float("inf"):
        raise ConfigError(field, value, "must be a finite number")
    return check_magnitude(field, value, number)


def require_limit(field: str, value: Any, *, unit: str = "") -> float:
    """A positive limit where ``inf`` means none (``omega_max``); NumPy scalars accepted."""
    number = as_number(field, value)
    if not number > 0:  # NaN fails too
        raise ConfigError(field, value, f"must be > 0{unit} (inf for no limit)")
    return check_magnitude(field, value, number)


def require_protocol(field: str, value: Any, members: tuple[str, ...], what: str) -> Any:
    """``value`` if it has every attribute in ``members``, else :class:`ConfigTypeError`.

    For objects given by protocol (a law, a sensor, an actuator): ``law=None`` or a string is
    one clear error naming the field and what was expected, never an ``AttributeError`` later."""
    if isinstance(value, type):
        raise ConfigTypeError(
            field,
            _Short(value),
            f"expected {what}, not the class itself (call it: {value.__name__}())",
        )
    missing = [name for name in members if not hasattr(value, name)]
    if value is None or missing:
        got = type(value).__name__
        lacking = f" (it has no {', '.join(missing)})" if value is not None and missing else ""
        raise ConfigTypeError(field, _Short(value), f"expected {what}, not a {got}{lacking}")
    return value
