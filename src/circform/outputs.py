"""Output folders that are checked before computing and filled all at once.

Every command that writes results into ``--out DIR`` goes through :class:`OutputDir`:

1. :meth:`OutputDir.prepare` runs *before* anything is computed. It refuses (``ConfigError``
   naming ``--out``) a path that is a file, lies under a file, cannot be created or written, or
   where one of the files the command will write is a folder. It creates ``DIR``.
2. The command writes every file into a private staging folder ``DIR/.circform-staging-<pid>/``
   (:meth:`OutputDir.path` gives the staged path of a name such as ``"fig6/summary.json"``).
3. :meth:`OutputDir.commit` moves the staged files into place (one ``os.replace`` each, atomic on
   a POSIX file system), removes the *stale* files of the previous run in ``DIR`` and records what
   this run wrote in ``DIR/.circform-outputs.json``.

A run that fails or is killed while computing or plotting leaves the earlier results of ``DIR``
as they were and no half-written file (the staging folder is removed, or, after a SIGKILL,
cleared by the next run). Stale outputs: a file the previous run in ``DIR`` wrote (it is listed
in ``.circform-outputs.json``) that this run does not write again (figures of an earlier run
beside a new ``--no-plots`` summary) is removed at commit, with one warning line on stderr naming
it. Files circform did not write are never touched.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import sys
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from circform import stop
from circform.errors import ConfigError
from circform.jsonsafe import dumps_strict

MANIFEST = ".circform-outputs.json"
"""The list of files the last run wrote into a folder (relative paths)."""
STAGING_PREFIX = ".circform-staging-"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - someone else's live process
        return True
    return True


def check_out_path(out: str | Path, *, field: str = "--out", names: Iterable[str] = ()) -> Path:
    """Refuse an output folder that cannot hold results, before anything is computed.

    Args:
        out: the folder (need not exist).
        field: the name of the argument in error messages.
        names: files the command will write inside it (relative paths); each must not be a folder.

    Returns:
        ``out`` as a Path (not created).
    """
    if not isinstance(out, str | os.PathLike):
        raise ConfigError(field, out, "expected a folder path")
    out = Path(out)
    if str(out) == "":
        raise ConfigError(field, str(out), "expected a folder path")
    if out.exists() and not out.is_dir():
        raise ConfigError(field, str(out), "is a file, not a folder; choose a folder")
    ancestor = out
    while not ancestor.exists():
        parent = ancestor.parent
        if parent == ancestor:
            break
        ancestor = parent
    if ancestor.exists() and not ancestor.is_dir():
        raise ConfigError(field, str(out), f"{ancestor} is a file; no folder can go under it")
    if ancestor.exists() and not os.access(ancestor, os.W_OK | os.X_OK):
        raise ConfigError(field, str(out), f"{ancestor} is not writable")
    for name in names:
        target = out / name
        if target.is_dir():
            raise ConfigError(field, str(out), f"{target} is a folder where a result file goes")
        if target.exists() and not target.is_file():
            raise ConfigError(
                field,
                str(out),
                f"{target} is not a regular file (a device, FIFO or socket) where a result file "
                "goes; circform replaces only regular files",
            )
        for parent in Path(name).parents:
            if str(parent) != "." and (out / parent).exists() and not (out / parent).is_dir():
                raise ConfigError(field, str(out), f"{out / parent} is a file, expected a folder")
    return out


class OutputDir:
    """A results folder being written (see the module docstring)."""

    def __init__(self, root: Path, staging: Path, previous: list[str]) -> None:
        self.root = root
        self.staging = staging
        self.previous = previous
        self.written: list[str] = []
        self.removed: list[str] = []

    @classmethod
    def prepare(
        cls, out: str | Path, *, field: str = "--out", names: Iterable[str] = ()
    ) -> OutputDir:
        """Check ``out`` (:func:`check_out_path`), create it and a fresh staging folder."""
        root = check_out_path(out, field=field, names=names)
        try:
            root.mkdir(parents=True, exist_ok=True)
            cls._clear_dead_staging(root)
            staging = root / f"{STAGING_PREFIX}{os.getpid()}"
            if staging.exists():
                shutil.rmtree(staging)
            staging.mkdir()
        except OSError as exc:
            raise ConfigError(field, str(root), f"cannot create the folder ({exc})") from None
        return cls(root, staging, cls._read_manifest(root))

    @staticmethod
    def _clear_dead_staging(root: Path) -> None:
        for entry in root.glob(f"{STAGING_PREFIX}*"):
            pid = entry.name[len(STAGING_PREFIX) :]
            if pid.isdigit() and not _pid_alive(int(pid)):
                shutil.rmtree(entry, ignore_errors=True)

    @staticmethod
    def _read_manifest(root: Path) -> list[str]:
        try:
            listed = json.loads((root / MANIFEST).read_text(encoding="utf-8")).get("files", [])
        except (OSError, ValueError, AttributeError):
            return []
        return [name for name in listed if isinstance(name, str) and _is_relative(name)]

    # -- writing -----------------------------------------------------------------------------

    def path(self, name: str) -> Path:
        """The staged path to write result ``name`` (a relative path such as ``"paths.png"``)."""
        if not _is_relative(name):
            raise ValueError(f"output name {name!r} must be a relative path inside the folder")
        if name not in self.written:
            self.written.append(name)
        target = self.staging / name
        target.parent.mkdir(parents=True, exist_ok=True)
        return target

    def write_json(self, name: str, data: Any) -> Path:
        """Stage ``data`` as strict JSON (see :func:`circform.jsonsafe.dumps_strict`)."""
        target = self.path(name)
        target.write_text(dumps_strict(data) + "\n", encoding="utf-8")
        return target

    def final(self, name: str) -> Path:
        """Where result ``name`` will be after :meth:`commit`."""
        return self.root / name

    # -- finishing ---------------------------------------------------------------------------

    def commit(self, *, warn: bool = True) -> list[str]:
        """Move every staged file into place, remove stale outputs; returns the removed names.

        A stop signal (:mod:`circform.stop`) does not cut it in half: it lands after the last
        file is in place."""
        with stop.deferred():
            return self._commit(warn)

    def _commit(self, warn: bool) -> list[str]:
        for name in self.written:
            staged = self.staging / name
            if not staged.is_file():
                continue
            final = self.root / name
            final.parent.mkdir(parents=True, exist_ok=True)
            os.replace(staged, final)
        written = sorted(name for name in self.written if (self.root / name).is_file())
        for name in self.previous:
            if name not in written and (self.root / name).is_file():
                (self.root / name).unlink()
                self.removed.append(name)
        manifest = self.root / MANIFEST
        tmp = self.staging / MANIFEST
        tmp.write_text(dumps_strict({"files": written}) + "\n", encoding="utf-8")
        os.replace(tmp, manifest)
        shutil.rmtree(self.staging, ignore_errors=True)
        if warn and self.removed:
            print(
                f"circform: removed stale {', '.join(self.removed)} of an earlier run in "
                f"{self.root} (this run does not write them)",
                file=sys.stderr,
            )
        return self.removed

    def abandon(self) -> None:
        """Drop everything staged (the folder keeps its earlier results), whole even when a
        second stop signal arrives meanwhile (:func:`circform.stop.deferred`)."""
        with stop.deferred():
            shutil.rmtree(self.staging, ignore_errors=True)


def _is_relative(name: str) -> bool:
    path = Path(name)
    return bool(name) and not path.is_absolute() and ".." not in path.parts


@contextlib.contextmanager
def output_dir(
    out: str | Path, *, field: str = "--out", names: Iterable[str] = ()
) -> Iterator[OutputDir]:
    """``with output_dir(out) as d: ...``: prepared before the block, committed after it;
    an exception in the block (or Ctrl-C) leaves ``out`` as it was."""
    target = None
    try:
        # a stop signal between creating the staging folder and this block's clean-up being
        # in place is held back, then raised here: the staging folder goes too
        with stop.deferred(raise_after=False):
            target = OutputDir.prepare(out, field=field, names=names)
        stop.check()
        yield target
    except BaseException:
        if target is not None:
            target.abandon()
        raise
    target.commit()


def check_file_target(path: str | os.PathLike, field: str = "out") -> Path:
    """``path`` as a place to write a file by replacing it whole, else :class:`ConfigError`.

    Refused: a folder, a path under a file, and an existing entry that is not a regular file (a
    device such as ``/dev/null``, a FIFO, a socket): an atomic ``os.replace`` would put a
    regular file in its place (as root, ``/dev/null`` itself)."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(field, str(path), "is a folder; expected a file name")
    if path.exists() and not path.is_file():
        raise ConfigError(
            field,
            str(path),
            "is not a regular file (a device, FIFO or socket); circform writes files whole "
            "and replaces only regular files: choose another path",
        )
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(field, str(path), f"{parent} is a file, not a folder")
            break
    return path


def atomic_path(path: Path) -> Path:
    """A temporary sibling of ``path`` to write and then :func:`os.replace` onto it (``path``
    checked by :func:`check_file_target`)."""
    path = check_file_target(path, str(path))
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")
