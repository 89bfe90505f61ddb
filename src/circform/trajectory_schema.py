"""Reading a ``circform.trajectory/1`` file and checking it against its schema.

:func:`read_trajectory_arrays` is what :meth:`circform.trajectory.Trajectory.load` calls. Whatever
is wrong with the file (missing, a folder, not a zip, truncated, a corrupt member, pickled data, a
missing key, a wrong shape or dtype, ``t`` and ``x`` of different lengths, NaN states, bad JSON in
``config``) it raises one :class:`~circform.errors.TrajectoryFileError` (a ``ValueError``) whose
message starts with the file name and says what is wrong; never ``BadZipFile``, ``EOFError``,
``KeyError`` or ``JSONDecodeError``.
"""

from __future__ import annotations

import json
import math
import os
import stat
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from circform.errors import ConfigTypeError, TrajectoryFileError

SCHEMA = "circform.trajectory/1"

REQUIRED_KEYS = (
    "schema",
    "t",
    "x",
    "omega",
    "n_visible",
    "coincident_events",
    "config",
    "status",
    "wall_time_s",
)


def _fail(path: Path, what: str) -> TrajectoryFileError:
    return TrajectoryFileError(f"{path}: {what}")


def _open(path: Path) -> dict[str, np.ndarray]:
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise _fail(path, "no such file") from None
    except OSError as exc:
        raise _fail(path, f"cannot be read ({exc.strerror or exc})") from None
    if stat.S_ISDIR(mode):
        raise _fail(path, "is a folder, not a trajectory file (.npz)")
    if not stat.S_ISREG(mode):
        raise _fail(path, "is not a regular file (a pipe or device?); expected a .npz file")
    try:
        with open(path, "rb") as fh:
            magic = fh.read(6)
        is_zip = zipfile.is_zipfile(path)
    except OSError as exc:
        raise _fail(path, f"cannot be read ({exc.strerror or exc})") from None
    if magic == b"\x93NUMPY":
        raise _fail(path, "holds a single array (.npy), not a trajectory (.npz)")
    if not is_zip:
        what = "is empty (0 bytes)" if not magic else "is not a .npz (zip) archive"
        raise _fail(path, f"{what}: truncated or corrupt")
    arrays: dict[str, np.ndarray] = {}
    try:
        with np.load(path, allow_pickle=False) as data:
            if not hasattr(data, "files"):
                raise _fail(path, "holds a single array (.npy), not a trajectory (.npz)")
            for key in data.files:
                arrays[key] = data[key]
    except TrajectoryFileError:
        raise
    except AttributeError:  # np.load of a .npy returns an array without a context manager
        raise _fail(path, "holds a single array (.npy), not a trajectory (.npz)") from None
    except ValueError as exc:
        if "pickle" in str(exc):
            raise _fail(path, "holds pickled objects, which circform never writes") from None
        raise _fail(path, f"is not a readable .npz file ({exc})") from None
    except Exception as exc:  # BadZipFile, EOFError, zlib.error, OSError, CRC errors ...
        kind = type(exc).__name__
        raise _fail(path, f"is truncated or corrupt ({kind}: {exc})") from None
    return arrays


def _scalar_text(path: Path, arrays: dict, key: str) -> str:
    value = arrays[key]
    if value.shape != () or value.dtype.kind != "U":
        got = f"dtype {value.dtype}, shape {value.shape}"
        raise _fail(path, f"'{key}' must be a text scalar; got {got}")
    return str(value)


def _array(path: Path, arrays: dict, key: str, ndim: int, kinds: str) -> np.ndarray:
    value = arrays[key]
    if value.ndim != ndim:
        raise _fail(path, f"'{key}' has {value.ndim} axes (shape {value.shape}); expected {ndim}")
    if value.dtype.kind not in kinds:
        raise _fail(path, f"'{key}' has dtype {value.dtype}; expected {_kind_names(kinds)}")
    return value


def _kind_names(kinds: str) -> str:
    names = {"f": "floats", "i": "integers", "u": "integers", "b": "booleans"}
    return " or ".join(dict.fromkeys(names[k] for k in kinds))


def _first_bad(value: np.ndarray) -> str:
    index = tuple(int(i) for i in np.argwhere(~np.isfinite(value))[0])
    return f"{value[index]} at index {list(index)}"


def read_trajectory_arrays(path: str | Path) -> dict[str, Any]:
    """The validated contents of a trajectory file, as ``Trajectory`` keyword arguments.

    Raises:
        TrajectoryFileError: naming the file and what is wrong with it.
    """
    if not isinstance(path, str | os.PathLike):
        raise ConfigTypeError("path", path, "expected a trajectory file path (.npz)")
    path = Path(path)
    arrays = _open(path)
    if "schema" not in arrays:
        raise _fail(path, f"has no 'schema' entry; not a circform trajectory ({SCHEMA})")
    schema = _scalar_text(path, arrays, "schema")
    if schema != SCHEMA:
        raise _fail(path, f"schema is {schema!r}; this circform reads {SCHEMA!r}")
    missing = [key for key in REQUIRED_KEYS if key not in arrays]
    if missing:
        raise _fail(path, f"is missing {', '.join(missing)} (schema {SCHEMA})")

    t = _array(path, arrays, "t", 1, "f")
    x = _array(path, arrays, "x", 4, "f")
    omega = _array(path, arrays, "omega", 3, "f")
    n_visible = _array(path, arrays, "n_visible", 3, "iu")
    coincident = _array(path, arrays, "coincident_events", 1, "iu")
    batch, t_count, n, comps = x.shape
    if t_count == 0 or len(t) == 0:
        raise _fail(path, "holds no samples (t is empty)")
    if len(t) != t_count:
        raise _fail(path, f"t has {len(t)} samples but x has {t_count} (x shape {x.shape})")
    if comps != 3:
        raise _fail(path, f"x has {comps} components per robot (shape {x.shape}); expected 3")
    if batch < 1 or n < 1:
        raise _fail(path, f"x has shape {x.shape}; expected at least one trial and one robot")
    for key, value in (("omega", omega), ("n_visible", n_visible)):
        if value.shape != (batch, t_count, n):
            raise _fail(path, f"'{key}' has shape {value.shape}; x says {(batch, t_count, n)}")
    if coincident.shape != (batch,):
        raise _fail(path, f"'coincident_events' has shape {coincident.shape}; x says ({batch},)")
    if not np.isfinite(t).all():
        raise _fail(path, f"t holds a non-finite time {_first_bad(t)}")
    if t_count > 1 and not (np.diff(t) > 0).all():
        k = int(np.argmax(~(np.diff(t) > 0)))
        raise _fail(path, f"t is not increasing (t[{k}] = {t[k]}, t[{k + 1}] = {t[k + 1]})")
    if not np.isfinite(x).all():
        raise _fail(path, f"x holds a non-finite state {_first_bad(x)}")
    if (n_visible < 0).any() or (coincident < 0).any():
        raise _fail(path, "n_visible or coincident_events holds a negative count")

    status = _scalar_text(path, arrays, "status")
    if not status.strip():
        raise _fail(path, "'status' is empty; expected 'ok' or why the run stopped")
    if status == "ok" and not np.isfinite(omega).all():
        raise _fail(path, f"omega holds a non-finite turn rate {_first_bad(omega)}")
    text = _scalar_text(path, arrays, "config")
    try:
        config = json.loads(text)
    except json.JSONDecodeError as exc:
        raise _fail(path, f"'config' is not valid JSON ({exc})") from None
    if not isinstance(config, dict):
        raise _fail(path, f"'config' must be a JSON object; got {type(config).__name__}")
    optional = _optional_arrays(path, arrays, (batch, t_count, n), status)
    wall = arrays["wall_time_s"]
    if wall.shape != () or wall.dtype.kind not in "fiu" or not math.isfinite(float(wall)):
        raise _fail(path, f"'wall_time_s' must be a finite number; got {wall!r}")
    if float(wall) < 0:
        raise _fail(path, f"'wall_time_s' must be >= 0 seconds; got {float(wall)!r}")
    return {
        "t": t,
        "x": x,
        "omega": omega,
        "n_visible": n_visible,
        "coincident_events": coincident,
        "config": config,
        "status": status,
        "wall_time_s": float(wall),
        **optional,
    }


CONTACT_FIELDS = ("t", "trial", "i", "j", "impulse")


def _optional_arrays(path: Path, arrays: dict, shape: tuple, status: str) -> dict[str, Any]:
    """``speed`` (B, T, N), ``contacts`` (rows t, trial, i, j, impulse), ``seen`` and
    ``mislabeled`` (packed bits (B, T, N, ceil(K/8)), the second a subset of the first), when
    present."""
    out: dict[str, Any] = {"speed": None, "contacts": None, "seen": None, "mislabeled": None}
    for key in ("seen", "mislabeled"):
        if key in arrays:
            bits = arrays[key]
            if bits.ndim != 4 or bits.dtype != np.uint8 or bits.shape[:3] != shape:
                raise _fail(
                    path,
                    f"'{key}' must be packed bits (uint8) of shape {(*shape, 'ceil(K/8)')}; got "
                    f"dtype {bits.dtype}, shape {bits.shape}",
                )
            out[key] = bits
    wrong = out["mislabeled"]
    if wrong is not None:
        seen = out["seen"]
        if seen is None:
            raise _fail(path, "'mislabeled' needs 'seen' (the slots it marks must have been seen)")
        if wrong.shape != seen.shape:
            raise _fail(path, f"'mislabeled' has shape {wrong.shape}; 'seen' has {seen.shape}")
        if (wrong & ~seen).any():
            b, k, i, _ = (int(v) for v in np.argwhere(wrong & ~seen)[0])
            raise _fail(
                path,
                f"'mislabeled' marks a slot that was not seen (trial {b}, sample {k}, robot {i})",
            )
    if "speed" in arrays:
        speed = _array(path, arrays, "speed", 3, "f")
        if speed.shape != shape:
            raise _fail(path, f"'speed' has shape {speed.shape}; x says {shape}")
        if status == "ok" and not np.isfinite(speed).all():
            raise _fail(path, f"speed holds a non-finite value {_first_bad(speed)}")
        out["speed"] = speed
    if "contacts" in arrays:
        contacts = arrays["contacts"]
        names = contacts.dtype.names or ()
        if contacts.ndim != 1 or tuple(names) != CONTACT_FIELDS:
            raise _fail(
                path,
                f"'contacts' must be rows with fields {', '.join(CONTACT_FIELDS)}; got dtype "
                f"{contacts.dtype}, shape {contacts.shape}",
            )
        batch, _, n = shape
        if len(contacts) and (
            (contacts["trial"] < 0).any()
            or (contacts["trial"] >= batch).any()
            or (np.minimum(contacts["i"], contacts["j"]) < 0).any()
            or (np.maximum(contacts["i"], contacts["j"]) >= n).any()
        ):
            raise _fail(path, "'contacts' names a trial or robot the trajectory does not have")
        out["contacts"] = contacts
    return out
