"""Sweeps: many seeded runs over a grid or random sample of config fields, as a Parquet table.

``run_sweep(load_sweep("sweep.toml"), "out/")`` runs on this machine's cores;
``dask="tcp://..."`` or ``dask="local"`` on a Dask cluster (extra ``circform[sweep]``).
"""

from circform.sweep.runner import SweepResult, run_sweep, summarize_table
from circform.sweep.spec import Point, SweepSpec, load_sweep, sweep_from_dict
from circform.sweep.table import read_table

__all__ = [
    "Point",
    "SweepResult",
    "SweepSpec",
    "load_sweep",
    "read_table",
    "run_sweep",
    "summarize_table",
    "sweep_from_dict",
]
