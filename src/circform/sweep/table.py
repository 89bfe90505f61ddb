"""The sweep's Parquet table: part files written as chunks finish, one consolidated table.

Layout of a results folder::

    DIR/sweep.json                  the spec and its fingerprint (a folder holds one sweep)
    DIR/parts/part-P-S-E.parquet    rows of point P, trials S..E-1 (written atomically)
    DIR/trials.parquet              every row, sorted by (point, trial)

    DIR/quarantine/                 part files that failed their check (never merged)

A part file appears only complete (written to a temporary name, then renamed), so a killed sweep
leaves either the whole part or none; rerunning resumes from the parts that exist. A part that is
empty, unreadable, not a chunk of this sweep, or whose rows are not the trials its name says
(other points, trials or seeds) is moved to ``quarantine/`` with a notice and recomputed, and the
consolidated table holds every ``(point, trial)`` exactly once.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

from circform.errors import ConfigError, MissingExtraError


def _pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise MissingExtraError("Parquet sweep tables", "sweep") from None
    return pa, pq


PART = re.compile(r"^part-(\d+)-(\d+)-(\d+)\.parquet$")


def arrow_schema(types: dict[str, str]):
    """The pyarrow schema of a sweep's columns (``int`` -> int64, ``str`` -> string, ...)."""
    pa, _ = _pyarrow()
    kinds = {"int": pa.int64(), "float": pa.float64(), "bool": pa.bool_(), "str": pa.string()}
    return pa.schema([(name, kinds[kind]) for name, kind in types.items()])


def part_name(point: int, start: int, stop: int) -> str:
    return f"part-{point:06d}-{start:07d}-{stop:07d}.parquet"


QUARANTINE = "quarantine"
"""Sub-folder of a results folder where part files that fail their check are moved."""


def _check_part(path: Path, chunk: tuple[int, int, int], schema, seeds: list[int] | None) -> str:
    """Why the part file of ``chunk`` cannot be used ('' when it is sound)."""
    _, pq = _pyarrow()
    point, start, stop = chunk
    if path.stat().st_size == 0:
        return "is empty (0 bytes)"
    try:
        table = pq.read_table(path)
    except Exception as exc:  # ArrowInvalid, OSError: truncated or not Parquet
        return f"is not a readable Parquet file ({type(exc).__name__}: {exc})"
    if table.schema.names != schema.names or not table.schema.equals(schema):
        return "has other columns than this sweep's table"
    if table.num_rows != stop - start:
        return f"holds {table.num_rows} rows; its name says trials {start}..{stop - 1}"
    points = table.column("point").to_pylist()
    trials = table.column("trial").to_pylist()
    if points != [point] * (stop - start) or trials != list(range(start, stop)):
        return f"holds rows of other trials than point {point}, trials {start}..{stop - 1}"
    if seeds is not None and table.column("seed").to_pylist() != seeds:
        return "holds trials with other seeds than this sweep's"
    return ""


def quarantine(out_dir: Path, path: Path) -> Path:
    """Move a bad part file to ``DIR/quarantine/`` (kept for inspection, never merged)."""
    folder = out_dir / QUARANTINE
    folder.mkdir(exist_ok=True)
    target = folder / path.name
    k = 1
    while target.exists():
        target = folder / f"{path.name}.{k}"
        k += 1
    os.replace(path, target)  # a file, a folder or a link: whatever sits where a part goes
    return target


def done_chunks(
    out_dir: Path,
    chunks: list[tuple[int, int, int]] | None = None,
    types: dict[str, str] | None = None,
    *,
    seeds_of: Any = None,
    notify: Any = None,
) -> set[tuple[int, int, int]]:
    """``(point, start, stop)`` of every sound part file; leftover temporaries removed.

    With ``chunks`` and ``types`` every part is checked (:func:`_check_part`: readable, this
    sweep's columns, exactly the rows its name says, ``seeds_of(chunk)`` when given); a part
    that fails, or that is no chunk of this sweep, is moved to ``DIR/quarantine/`` and
    ``notify(message)`` is called, so that the sweep recomputes it and never merges a row twice.
    """
    parts = out_dir / "parts"
    done: set[tuple[int, int, int]] = set()
    if not parts.is_dir():
        return done
    expected = None if chunks is None else set(chunks)
    schema = None if types is None else arrow_schema(types)
    for path in sorted(parts.iterdir()):
        if path.name.endswith(".tmp"):
            path.unlink()
            continue
        match = PART.match(path.name)
        if not match:
            continue
        chunk = tuple(int(g) for g in match.groups())
        reason = ""
        if not path.is_file():
            reason = "is not a file"
        elif expected is not None and chunk not in expected:
            reason = "is no chunk of this sweep"
        elif schema is not None:
            reason = _check_part(path, chunk, schema, seeds_of(chunk) if seeds_of else None)
        if reason:
            moved = quarantine(out_dir, path)
            if notify is not None:
                notify(f"part {path.name} {reason}: moved to {moved}; its trials are run again")
            continue
        done.add(chunk)
    return done


def write_part(out_dir: Path, chunk: tuple[int, int, int], rows: list[dict], types: dict) -> Path:
    """Write one chunk's rows atomically."""
    pa, pq = _pyarrow()
    parts = out_dir / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    path = parts / part_name(*chunk)
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(pa.Table.from_pylist(rows, schema=arrow_schema(types)), tmp)
    os.replace(tmp, path)
    return path


def consolidate(
    out_dir: Path, types: dict[str, str], chunks: list[tuple[int, int, int]] | None = None
) -> Path:
    """Concatenate the parts into ``trials.parquet``, rows sorted by ``(point, trial)``.

    With ``chunks`` exactly those parts are read (each once) and the table must hold each
    ``(point, trial)`` exactly once."""
    pa, pq = _pyarrow()
    schema = arrow_schema(types)
    if chunks is None:
        files = sorted((out_dir / "parts").glob("part-*.parquet"))
    else:
        files = [out_dir / "parts" / part_name(*chunk) for chunk in chunks]
    tables = [pq.read_table(f, schema=schema) for f in files]
    table = pa.concat_tables(tables) if tables else schema.empty_table()
    table = table.sort_by([("point", "ascending"), ("trial", "ascending")])
    if chunks is not None:
        points, trials = table.column("point").to_pylist(), table.column("trial").to_pylist()
        keys = set(zip(points, trials, strict=True))
        wanted = sum(stop - start for _, start, stop in chunks)
        if len(keys) != len(points) or len(keys) != wanted:
            raise RuntimeError(  # the checks of done_chunks make this unreachable
                f"{out_dir}: parts hold {len(points)} rows, {len(keys)} distinct; expected {wanted}"
            )
    path = out_dir / "trials.parquet"
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path


def read_table(path: str | Path):
    """A sweep table (``trials.parquet`` or a results folder) as a pandas DataFrame."""
    _, pq = _pyarrow()
    path = Path(path)
    if path.is_dir():
        path = path / "trials.parquet"
    if not path.is_file():
        raise ConfigError("table", str(path), "no such sweep table")
    return pq.read_table(path).to_pandas()


def lock_folder(out_dir: Path):
    """Hold ``DIR/.sweep.lock`` (an exclusive ``flock``) while a sweep writes into ``DIR``.

    Returns the open lock file (the lock ends when it is closed or the process dies); a second
    sweep into the same folder is refused instead of deleting the first one's files."""
    import fcntl

    out_dir.mkdir(parents=True, exist_ok=True)
    fh = open(out_dir / ".sweep.lock", "a+")  # noqa: SIM115 - held for the sweep's lifetime
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.close()
        raise ConfigError(
            "--out", str(out_dir), "another circform sweep is writing into this folder"
        ) from None
    return fh


def claim_folder(out_dir: Path, spec_dict: dict[str, Any], fingerprint: str) -> bool:
    """Create or check ``DIR/sweep.json``; True when the folder already held this sweep."""
    meta = out_dir / "sweep.json"
    if meta.exists() and not meta.is_file():
        raise ConfigError("--out", str(out_dir), f"{meta} is not a file")
    if meta.is_file():
        try:
            held = json.loads(meta.read_text(encoding="utf-8")).get("fingerprint")
        except (ValueError, AttributeError, OSError):
            raise ConfigError(
                "--out", str(out_dir), f"{meta} is unreadable; not a circform sweep folder?"
            ) from None
        if held != fingerprint:
            raise ConfigError(
                "--out",
                str(out_dir),
                f"holds results of another sweep (fingerprint {held}, this one {fingerprint}); "
                "choose another folder",
            )
        return True
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = meta.with_name("sweep.json.tmp")
    tmp.write_text(json.dumps({"fingerprint": fingerprint, "spec": spec_dict}, indent=2))
    os.replace(tmp, meta)
    return False
