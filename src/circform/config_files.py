"""Reading config files safely: run configs, sweep specs and robot profiles.

:func:`read_toml_file` reads a TOML file or raises one :class:`~circform.errors.ConfigError` that
names the file: missing, a folder, not a regular file (a FIFO or ``/dev/zero`` would block or
never end: they are refused before reading), larger than :data:`MAX_CONFIG_BYTES`, not UTF-8
(with the byte offset), or not valid TOML (with TOML's line and column).

:func:`resolve_profile` is the rule for what ``robots.profile`` may name:

- a path *relative to the config file's folder*, ending in ``.toml``; absolute paths and ``~``
  are refused (a config dict given in Python without a folder, such as the round trip
  ``RunConfig.from_dict(cfg.to_dict())`` which records the profile's resolved path, may name an
  absolute path);
- resolved (symlinks followed) it must stay inside the config's folder or the folder above it
  (so ``../robots/scarab.toml`` beside ``paper/`` works; ``../../x.toml`` or a link out does not);
- a profile describes a robot: it may hold the sections :data:`PROFILE_SECTIONS` only, and never
  a ``profile`` of its own (profiles do not nest, so no profile can include itself or another).
"""

from __future__ import annotations

import os
import stat
import tomllib
from pathlib import Path
from typing import Any

from circform.errors import ConfigError

MAX_CONFIG_BYTES = 4 * 1024 * 1024
"""A config, sweep or profile file is at most 4 MiB (the largest example is under 4 KiB; explicit
initial states of 10^4 robots fit)."""

PROFILE_SECTIONS = ("robots", "sensing", "actuation", "plant", "body", "description", "name")
"""What a robot profile may hold: the robot's speed and limits, its sensors, its drive, its
plant (physics model), its body (for a physical plant); plus a name and description."""


def read_toml_file(path: str | os.PathLike[str], *, field: str = "config") -> dict[str, Any]:
    """Parse a TOML file (see the module docstring for what is refused)."""
    if not isinstance(path, str | os.PathLike):
        raise ConfigError(field, path, "expected a file path")
    path = Path(path)
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise ConfigError(field, str(path), "no such file") from None
    except NotADirectoryError:
        raise ConfigError(field, str(path), "no such file (a parent is not a folder)") from None
    except OSError as exc:
        raise ConfigError(field, str(path), f"cannot be read ({exc.strerror or exc})") from None
    if stat.S_ISDIR(mode):
        raise ConfigError(field, str(path), "is a folder; expected a TOML file")
    if not stat.S_ISREG(mode):
        raise ConfigError(field, str(path), "is not a regular file (a pipe or device?)")
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError(field, str(path), f"cannot be read ({exc.strerror or exc})") from None
    if len(data) > MAX_CONFIG_BYTES:
        raise ConfigError(field, str(path), f"is larger than {MAX_CONFIG_BYTES // 2**20} MiB")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        bad = data[exc.start : exc.start + 1].hex()
        raise ConfigError(
            field, str(path), f"is not UTF-8 text (byte 0x{bad} at offset {exc.start})"
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(field, str(path), f"is not valid TOML ({exc})") from None


def resolve_profile(profile: Any, base_dir: Path | None, *, allow_absolute: bool = False) -> Path:
    """The file ``robots.profile`` names, checked against the rule in the module docstring.

    ``allow_absolute``: an absolute path is taken as it is (a config dict built in Python, or the
    round trip of a loaded config, which records its profile's resolved path)."""
    field = "robots.profile"
    if not isinstance(profile, str) or not profile:
        raise ConfigError(field, profile, "expected a relative path to a .toml file")
    if allow_absolute and Path(profile).is_absolute():
        if not profile.endswith(".toml"):
            raise ConfigError(field, profile, "must name a .toml file")
        return Path(profile).resolve()
    if profile.startswith("~") or Path(profile).is_absolute():
        raise ConfigError(field, profile, "must be a path relative to the config file's folder")
    if not profile.endswith(".toml"):
        raise ConfigError(field, profile, "must name a .toml file")
    base = (base_dir if base_dir is not None else Path.cwd()).resolve()
    path = (base / profile).resolve()
    allowed = base.parent
    if allowed != path and allowed not in path.parents:
        where = "the config's folder or the one above"
        raise ConfigError(field, profile, f"resolves to {path}, outside {allowed} ({where})")
    return path


def read_profile(
    profile: Any, base_dir: Path | None, *, allow_absolute: bool = False
) -> tuple[Path, dict[str, Any]]:
    """Resolve, read and check a robot profile; returns its path and sections."""
    path = resolve_profile(profile, base_dir, allow_absolute=allow_absolute)
    data = read_toml_file(path, field="robots.profile")
    for key, value in data.items():
        if key not in PROFILE_SECTIONS:
            raise ConfigError(
                "robots.profile",
                str(path),
                f"a profile describes a robot: it may hold {', '.join(PROFILE_SECTIONS)}; "
                f"it has [{key}]",
            )
        if key in ("name", "description"):
            continue
        if not isinstance(value, dict):
            raise ConfigError(f"robots.profile [{key}]", value, f"{path}: expected a table")
    robots = data.get("robots", {})
    if "profile" in robots:
        raise ConfigError(
            "robots.profile",
            str(path),
            f"names a profile itself ({robots['profile']!r}); profiles do not nest",
        )
    return path, data
