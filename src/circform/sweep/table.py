"""The sweep's Parquet table: part files written as chunks finish, one consolidated table.

Layout of a results folder::

    DIR/sweep.json                  the spec and its fingerprint (a folder holds one sweep)
    DIR/parts/part-P-S-E.parquet    rows of point P, trials S..E-1 (written atomically)
    DIR/trials.parquet              every row, sorted by (point, trial)

A part file appears only complete (written to a temporary name, then renamed), so a killed sweep
leaves either the whole part or none; rerunning resumes from the parts that exist.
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


def done_chunks(out_dir: Path) -> set[tuple[int, int, int]]:
    """``(point, start, stop)`` of every complete part file (leftover temporaries removed)."""
    parts = out_dir / "parts"
    done = set()
    if not parts.is_dir():
        return done
    for path in parts.iterdir():
        if path.name.endswith(".tmp"):
            path.unlink()
            continue
        match = PART.match(path.name)
        if match:
            done.add(tuple(int(g) for g in match.groups()))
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


def consolidate(out_dir: Path, types: dict[str, str]) -> Path:
    """Concatenate every part into ``trials.parquet``, rows sorted by ``(point, trial)``."""
    pa, pq = _pyarrow()
    schema = arrow_schema(types)
    files = sorted((out_dir / "parts").glob("part-*.parquet"))
    tables = [pq.read_table(f, schema=schema) for f in files]
    table = pa.concat_tables(tables) if tables else schema.empty_table()
    table = table.sort_by([("point", "ascending"), ("trial", "ascending")])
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


def claim_folder(out_dir: Path, spec_dict: dict[str, Any], fingerprint: str) -> bool:
    """Create or check ``DIR/sweep.json``; True when the folder already held this sweep."""
    meta = out_dir / "sweep.json"
    if meta.is_file():
        held = json.loads(meta.read_text()).get("fingerprint")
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
