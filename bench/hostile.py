"""Hostile-input campaign: hundreds of bad inputs and faults, each outcome classified.

    python bench/hostile.py            # every case (a few minutes on 2 cores)
    python bench/hostile.py --quick    # no subprocess cases (signals, pipes, FIFOs)
    python bench/hostile.py --show all # also list the cases that passed

Every case is an input a careless or hostile user could give (a config value, a ``--set``, a
command line, a Python call, a file, a sweep folder, a signal) and an oracle that classifies what
circform did with it:

- ``clear error``: refused with one line / one circform exception whose message names the field
  (or file) and the value received;
- ``correct``: accepted and the result is right (finite, the run's status ok, outputs written);
- ``unclear error``: refused, but the message names neither the field nor the value (or is not
  one line, or exit status is not 2);
- ``traceback``: an exception that is not circform's (raw ``ValueError``, ``KeyError``, ...) or a
  Python traceback on the terminal;
- ``silent wrong``: accepted, but the result is not finite, the run did not finish ``ok``, or a
  value that should be refused went through;
- ``leaked process``: a process the command started outlived it;
- ``lost output``: an interrupted or failed command left a half-written file or lost earlier
  results.

Config fields are found by asking the code (an unknown key's error lists the allowed ones), so a
new kind or key is fuzzed without editing this file. A value that is accepted must give a run
that finishes ``ok`` with finite states (a 1 s simulation), else it was a value to refuse.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import re
import resource
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
import traceback
import zipfile
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from tests.config_text import long_run_toml  # noqa: E402

CLEAR, CORRECT, UNCLEAR, TRACEBACK, SILENT, LEAK, LOST = (
    "clear error",
    "correct",
    "unclear error",
    "traceback",
    "silent wrong",
    "leaked process",
    "lost output",
)
FAILURES = (UNCLEAR, TRACEBACK, SILENT, LEAK, LOST)


@dataclass
class Result:
    group: str
    name: str
    outcome: str
    detail: str = ""


RESULTS: list[Result] = []
VERBOSE = bool(os.environ.get("HOSTILE_VERBOSE"))


def record(group: str, name: str, outcome: str, detail: str = "") -> None:
    RESULTS.append(Result(group, name, outcome, detail.replace("\n", " | ")[:220]))


# -- oracles ---------------------------------------------------------------------------------


def _names(message: str, tokens: tuple[str, ...]) -> bool:
    return all(tok in message for tok in tokens)


def api_case(
    group: str,
    name: str,
    fn: Callable[[], Any],
    *,
    names: tuple[str, ...] = (),
    ok: Callable[[Any], str | None] | None = None,
) -> None:
    """Call ``fn``. ``ok`` None: it must raise a circform error naming ``names``. ``ok`` given:
    it may raise such an error, or return a result for which ``ok`` returns None (else why)."""
    from circform.errors import CircformError

    try:
        with warnings_quiet():
            value = fn()
    except CircformError as exc:
        msg = str(exc)
        if "\n" in msg.strip() or not _names(msg, names):
            record(group, name, UNCLEAR, f"{type(exc).__name__}: {msg}")
        else:
            record(group, name, CLEAR, msg)
        return
    except (MemoryError, RecursionError) as exc:
        record(group, name, TRACEBACK, f"{type(exc).__name__}: {exc}")
        return
    except TypeError as exc:
        if "unexpected keyword argument" in str(exc) and _names(str(exc), names):
            record(group, name, CLEAR, str(exc))  # Python's own refusal names the argument
            return
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        record(group, name, TRACEBACK, f"TypeError at {Path(tb.filename).name}:{tb.lineno}: {exc}")
        return
    except Exception as exc:  # noqa: BLE001 - every other exception is a finding
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        where = f"{Path(tb.filename).name}:{tb.lineno}"
        record(group, name, TRACEBACK, f"{type(exc).__name__} at {where}: {exc}")
        return
    if ok is None:
        record(group, name, SILENT, f"accepted, returned {_short(value)}")
        return
    why = ok(value)
    record(group, name, CORRECT if why is None else SILENT, why or "")


@contextlib.contextmanager
def warnings_quiet():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with np.errstate(all="ignore"):
            yield


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) < 100 else text[:97] + "..."


def finite(value: Any) -> str | None:
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        return f"returned non-finite {arr.ravel()[~np.isfinite(arr.ravel())][:3]}"
    return None


def traj_ok(traj: Any) -> str | None:
    if traj.status != "ok":
        return f"run status {traj.status!r}"
    if not np.all(np.isfinite(traj.x)) or not np.all(np.isfinite(traj.omega)):
        return "non-finite states or turn rates"
    return None


def cli_case(
    group: str,
    name: str,
    argv: list[str],
    *,
    names: tuple[str, ...] = (),
    ok: Callable[[int, str, str], str | None] | None = None,
    cwd: Path | None = None,
) -> None:
    """``circform ARGV`` in this process. Without ``ok`` it must exit 2 with one error line
    naming ``names``; with ``ok`` it may do that or succeed as ``ok(rc, out, err)`` says."""
    from circform.cli.main import main

    if VERBOSE:
        print(f"... {group}: {name}", file=sys.__stderr__, flush=True)
    out, err = io.StringIO(), io.StringIO()
    old = os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with warnings_quiet(), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = main(argv)
            except SystemExit as exc:  # argparse
                rc = exc.code if isinstance(exc.code, int) else 2
    except BaseException as exc:  # noqa: BLE001 - escaped main(): a traceback for the user
        record(group, name, TRACEBACK, f"{type(exc).__name__}: {exc}")
        return
    finally:
        os.chdir(old)
    classify_cli(group, name, rc, out.getvalue(), err.getvalue(), names, ok)


def bad_values(command: str, base: list[str], rows: list[tuple]) -> list[tuple]:
    """:func:`cli_case` rows ``(name, argv, names)`` for bad values of one command's flags: each
    row ``(flag, value)`` (the error must name both) or ``(flag, value, names)``. The pair goes
    after ``base``, so that it wins over a default given there (argparse keeps the last); a
    value with a leading ``-`` goes as ``flag=value`` (argparse would take it for a flag)."""
    cases = []
    for flag, value, *names in rows:
        pair = [f"{flag}={value}"] if value.startswith("-") else [flag, value]
        cases.append(
            (f"{command} {flag} {value}", [*base, *pair], names[0] if names else (flag, value))
        )
    return cases


def classify_cli(group, name, rc, out, err, names, ok) -> None:
    if "Traceback (most recent call last)" in err:
        record(group, name, TRACEBACK, err.strip().splitlines()[-1])
        return
    errors = [line for line in err.splitlines() if "error:" in line]
    if rc == 2 and errors:
        # argparse prints usage + one error line; circform prints one line
        msg = errors[-1]
        own = [ln for ln in err.splitlines() if ln.startswith("circform: error:")]
        if len(own) > 1 or not _names(msg, names):
            record(group, name, UNCLEAR, msg)
        else:
            record(group, name, CLEAR, msg)
        return
    if ok is None:
        record(group, name, SILENT, f"exit {rc}; {(err or out).strip()[-160:]}")
        return
    why = ok(rc, out, err)
    record(group, name, CORRECT if why is None else SILENT, why or "")


def exit0(rc: int, out: str, err: str) -> str | None:
    return None if rc == 0 else f"exit {rc}: {err.strip()[-160:]}"


# -- a valid base config and one valid section per kind ----------------------------------------

BASE: dict[str, Any] = {
    "robots": {"n": 4, "v": 0.2},
    "graph": {"kind": "ring"},
    "law": {"kind": "bearing_only", "omega0": 0.2, "kappa": 0.1},
    "sim": {"integrator": "sampled", "dt": 0.1, "t_final": 1.0, "backend": "numpy"},
    "init": {"seed": 3, "arena": 3.0, "min_separation": 0.4},
}

KINDS: dict[str, list[dict[str, Any]]] = {
    "graph": [
        {"kind": "complete"},
        {"kind": "ring"},
        {"kind": "directed_ring"},
        {"kind": "edges", "edges": [[0, 1], [1, 2], [2, 3], [3, 0]]},
    ],
    "law": [
        {"kind": "bearing_only", "omega0": 0.2, "kappa": 0.1},
        {"kind": "bearing_avoidance", "omega0": 0.2, "kappa": 0.08, "kappa_s": 0.1, "d0": 1.0},
        {"kind": "bearing_pursuit", "omega0": 0.2, "kappa": 0.5},
    ],
    "sensing": [
        {"kind": "ideal"},
        {"kind": "bearing", "noise_deg": 1.0},
        {"kind": "tracking", "position_std_m": 0.02, "heading_std_deg": 5.0},
        {"kind": "camera", "identity": "marker"},
    ],
    "actuation": [
        {"kind": "unicycle"},
        {
            "kind": "differential_drive",
            "wheel_base_m": 0.21,
            "wheel_radius_m": 0.05,
            "wheel_speed_max_radps": 5.0,
        },
    ],
    "plant": [{"kind": "kinematic"}],
}

HOSTILE: list[tuple[str, Any]] = [
    ("bool", True),
    ("string 'nan'", "nan"),
    ("string", "abc"),
    ("nan", math.nan),
    ("inf", math.inf),
    ("-inf", -math.inf),
    ("negative", -1),
    ("zero", 0),
    ("huge float", 1e308),
    ("tiny float", 5e-324),
    ("huge int", 2**70),
    ("empty list", []),
    ("empty table", {}),
    ("list", [1, 2]),
]


def _value_token(value: Any) -> str:
    if isinstance(value, float) and value != value:
        return "nan"
    if isinstance(value, float) and math.isinf(value):
        return "inf"
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**20:
        return str(value)[:15]
    return repr(value)[:20]


def with_section(section: str, body: dict[str, Any]) -> dict[str, Any]:
    cfg = json.loads(json.dumps(BASE))
    cfg[section] = dict(body)
    if section == "sensing" and body.get("kind") not in ("ideal", None):
        cfg["law"] = {"kind": "bearing_only", "omega0": 0.2, "kappa": 0.1}
    return cfg


def allowed_keys(section: str, body: dict[str, Any] | None) -> list[str]:
    """The keys the code allows, read from the error an unknown key gets."""
    from circform.config import RunConfig
    from circform.errors import ConfigError

    cfg = json.loads(json.dumps(BASE)) if body is None else with_section(section, body)
    cfg.setdefault(section, {})["zz_not_a_key"] = 1
    try:
        RunConfig.from_dict(cfg)
    except ConfigError as exc:
        match = re.search(r"allowed: (.*)$", str(exc))
        if match:
            return [k.strip() for k in match.group(1).split(",") if k.strip() != "none"]
    return []


def run_cfg(cfg: dict[str, Any]) -> Any:
    from circform.config import RunConfig, run_config

    return run_config(RunConfig.from_dict(cfg))


def config_fields(quick: bool) -> None:
    from circform.config import SCHEMA

    group = "config values"
    targets: list[tuple[str, dict | None, str]] = []
    for section in SCHEMA:
        for key in allowed_keys(section, None):
            targets.append((section, None, key))
    for section, bodies in KINDS.items():
        for body in bodies:
            for key in allowed_keys(section, body):
                if key != "kind":
                    targets.append((section, body, key))
    skip = {("robots", "profile"), ("init", "states"), ("sim", "memory_limit_gb")}
    for section, body, key in targets:
        if (section, key) in skip:
            continue
        kind = "" if body is None else f"[{body['kind']}]"
        for label, value in HOSTILE:
            cfg = json.loads(json.dumps(BASE)) if body is None else with_section(section, body)
            cfg.setdefault(section, {})[key] = value
            api_case(
                group,
                f"{section}{kind}.{key} = {label}",
                lambda cfg=cfg: run_cfg(cfg),
                names=(f"{section}.{key}",)
                if isinstance(value, list)
                else (f"{section}.{key}", _value_token(value)),
                ok=traj_ok,
            )
    # sections of the wrong type, kinds of the wrong type, unknown sections
    for section in [*SCHEMA, *KINDS]:
        for label, value in (("int", 3), ("string", "x"), ("list", [1]), ("bool", False)):
            cfg = json.loads(json.dumps(BASE))
            cfg[section] = value
            api_case(
                "config sections",
                f"{section} = {label}",
                lambda cfg=cfg: run_cfg(cfg),
                names=(section,),
            )
    for section in KINDS:
        for label, value in (("list", ["ring"]), ("int", 1), ("empty", ""), ("unknown", "nope")):
            cfg = json.loads(json.dumps(BASE))
            cfg[section] = {"kind": value}
            api_case(
                "config sections",
                f"{section}.kind = {label}",
                lambda cfg=cfg: run_cfg(cfg),
                names=(f"{section}.kind",),
            )
    for label, raw in (
        ("unknown section", {**BASE, "robot": {"n": 3}}),
        ("top-level number", {**BASE, "name": 3}),
        ("module:attr that does not exist", {**BASE, "law": {"kind": "os:nothing_here"}}),
        ("module:attr not a law", {**BASE, "law": {"kind": "os:getcwd"}}),
        (
            "module:attr of a class without the protocol",
            {**BASE, "law": {"kind": "json:JSONDecoder"}},
        ),
    ):
        api_case(
            "config sections",
            label,
            lambda raw=raw: run_cfg(raw),
            names=(":",) if ":" in json.dumps(raw.get("law")) else (),
        )


# -- cross-field and budget ----------------------------------------------------------------------


def config_cross() -> None:
    group = "config cross-field"

    def cfg_with(**changes: dict[str, Any]) -> dict[str, Any]:
        cfg = json.loads(json.dumps(BASE))
        for section, body in changes.items():
            cfg.setdefault(section, {}).update(body)
        return cfg

    cases = [
        (
            "control_dt not a multiple of dt",
            cfg_with(sim={"control_dt": 0.15}),
            ("sim.control_dt", "0.15"),
        ),
        ("control_dt below dt", cfg_with(sim={"control_dt": 0.01}), ("sim.control_dt", "0.01")),
        ("backend unknown", cfg_with(sim={"backend": "cuda"}), ("sim.backend", "cuda")),
        (
            "backend numba with tracking sensor",
            cfg_with(
                sim={"backend": "numba"},
                sensing={"kind": "tracking", "position_std_m": 0.02, "heading_std_deg": 5.0},
            ),
            ("sim.backend", "numba"),
        ),
        (
            "rk4 with noisy sensor",
            cfg_with(sim={"integrator": "rk4"}, sensing={"kind": "bearing", "noise_deg": 1.0}),
            ("sensing", "sampled"),
        ),
        ("t_final below dt", cfg_with(sim={"t_final": 0.01}), None),
        ("record_every beyond steps", cfg_with(sim={"record_every": 1000}), None),
        ("batch 0", cfg_with(init={"batch": 0}), ("init.batch", "0")),
        (
            "arena too small for separation",
            cfg_with(init={"arena": 0.1, "min_separation": 5.0}),
            ("init",),
        ),
        (
            "states wrong robot count",
            cfg_with(init={"states": [[[0, 0, 0], [1, 0, 0]]]}),
            ("init.states",),
        ),
        (
            "states with nan",
            cfg_with(init={"states": [[[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, float("nan")]]]}),
            ("init.states", "nan"),
        ),
        ("states not numbers", cfg_with(init={"states": [["a", "b"]]}), ("init.states",)),
        ("states ragged", cfg_with(init={"states": [[[0, 0, 0], [1, 0]]]}), ("init.states",)),
        (
            "states coincident robots",
            cfg_with(init={"states": [[[0, 0, 0], [0, 0, 0], [0, 1, 0], [1, 1, 0]]]}),
            ("init.states",),
        ),
        ("n = 1", cfg_with(robots={"n": 1}), ("robots.n", "1")),
        (
            "states of 2 trials with init.batch 3",
            cfg_with(
                init={
                    "batch": 3,
                    "states": [[[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]] * 2,
                }
            ),
            ("init",),
        ),
        (
            "states huge coordinates",
            cfg_with(init={"states": [[[0, 0, 0], [1e200, 0, 0], [0, 1, 0], [1, 1, 0]]]}),
            ("init.states", "1e+200"),
        ),
        (
            "states one trial (N, 3) form",
            cfg_with(init={"states": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]}),
            None,
        ),
        ("states an empty list", cfg_with(init={"states": []}), ("init.states",)),
        (
            "edges out of range",
            cfg_with(graph={"kind": "edges", "edges": [[0, 9]]}),
            ("graph.edges", "9"),
        ),
        (
            "edges self loop",
            cfg_with(graph={"kind": "edges", "edges": [[0, 0], [1, 2], [2, 3], [3, 1]]}),
            ("graph.edges",),
        ),
        (
            "edges negative",
            cfg_with(graph={"kind": "edges", "edges": [[-1, 2]]}),
            ("graph.edges", "-1"),
        ),
        (
            "edges flat list",
            cfg_with(graph={"kind": "edges", "edges": [0, 1, 2]}),
            ("graph.edges",),
        ),
        (
            "edges strings",
            cfg_with(graph={"kind": "edges", "edges": [["a", "b"]]}),
            ("graph.edges",),
        ),
        ("edges empty", cfg_with(graph={"kind": "edges", "edges": []}), ("graph.edges",)),
        (
            "edges bool",
            cfg_with(graph={"kind": "edges", "edges": [[True, False]]}),
            ("graph.edges",),
        ),
        (
            "d0 balanced on directed edges w/o neighbours",
            cfg_with(
                graph={"kind": "edges", "edges": [[0, 1], [1, 2]], "directed": True},
                law={
                    "kind": "bearing_avoidance",
                    "omega0": 0.2,
                    "kappa": 0.1,
                    "kappa_s": 0.1,
                    "d0": "balanced",
                },
            ),
            ("d0",),
        ),
        (
            "polygon_d = n",
            cfg_with(
                law={
                    "kind": "bearing_avoidance",
                    "omega0": 0.2,
                    "kappa": 0.1,
                    "kappa_s": 0.1,
                    "d0": "balanced",
                    "polygon_d": 4,
                }
            ),
            ("law.polygon_d", "4"),
        ),
        (
            "polygon_d huge",
            cfg_with(
                law={
                    "kind": "bearing_avoidance",
                    "omega0": 0.2,
                    "kappa": 0.1,
                    "kappa_s": 0.1,
                    "d0": "balanced",
                    "polygon_d": 10**9,
                }
            ),
            ("law.polygon_d",),
        ),
        (
            "d0 other string",
            cfg_with(
                law={
                    "kind": "bearing_avoidance",
                    "omega0": 0.2,
                    "kappa": 0.1,
                    "kappa_s": 0.1,
                    "d0": "auto",
                }
            ),
            ("law.d0", "auto"),
        ),
        (
            "snapshots beyond t_final",
            cfg_with(output={"snapshots": [0.0, 99.0]}),
            None,  # a quick run (--set sim.t_final=1) keeps the file's snapshots
        ),
        ("snapshots not a list", cfg_with(output={"snapshots": 3.0}), ("output.snapshots", "3.0")),
        ("omega_max tiny", cfg_with(robots={"omega_max": 1e-300}), None),
        ("v huge", cfg_with(robots={"v": 1e200}), ("robots.v",)),
        ("omega0 huge", cfg_with(law={"omega0": 1e200}), ("law.omega0",)),
        ("omega0 1e308", cfg_with(law={"omega0": 1e308}), ("law.omega0",)),
        ("kappa 1e308", cfg_with(law={"kappa": 1e308}), ("law.kappa",)),
        ("arena huge", cfg_with(init={"arena": 1e300}), ("init.arena",)),
        ("dt huge", cfg_with(sim={"dt": 1e300, "t_final": 1e301}), ("sim.dt",)),
        ("n 10^6 complete", cfg_with(robots={"n": 10**6}, graph={"kind": "complete"}), ("sim",)),
        ("batch 10^9", cfg_with(init={"batch": 10**9}), ("sim",)),
        (
            "memory limit nan",
            cfg_with(sim={"memory_limit_gb": float("nan")}),
            ("sim.memory_limit_gb", "nan"),
        ),
        ("memory limit 0", cfg_with(sim={"memory_limit_gb": 0}), ("sim.memory_limit_gb", "0")),
        ("time limit tiny", cfg_with(sim={"time_limit_s": 1e-12}), ("sim",)),
        (
            "camera fov 0",
            cfg_with(sensing={"kind": "camera", "fov_deg": 0}),
            ("sensing.fov_deg", "0"),
        ),
        (
            "camera fov 361",
            cfg_with(sensing={"kind": "camera", "fov_deg": 361}),
            ("sensing.fov_deg", "361"),
        ),
        (
            "bearing dropout 1.5",
            cfg_with(sensing={"kind": "bearing", "dropout": 1.5}),
            ("sensing.dropout", "1.5"),
        ),
        (
            "tracking rate above 1/dt",
            cfg_with(
                sensing={
                    "kind": "tracking",
                    "position_std_m": 0.02,
                    "heading_std_deg": 5.0,
                    "tracking_rate_hz": 1e6,
                }
            ),
            None,
        ),
        (
            "diff drive v beyond wheel limit",
            cfg_with(
                actuation={
                    "kind": "differential_drive",
                    "wheel_base_m": 0.21,
                    "wheel_radius_m": 0.05,
                    "wheel_speed_max_radps": 1.0,
                }
            ),
            ("robots.v",),
        ),
    ]
    for name, cfg, names in cases:
        api_case(
            group,
            name,
            lambda cfg=cfg: run_cfg(cfg),
            names=names or (),
            ok=traj_ok if names is None else None,
        )
    # profiles
    tmp = Path(tempfile.mkdtemp(prefix="hostile-profile-"))
    (tmp / "sub").mkdir()
    (tmp / "self.toml").write_text('[robots]\nprofile = "self.toml"\nv = 0.2\n')
    (tmp / "bad.toml").write_bytes(b"[robots]\nv = \xff\n")
    (tmp / "sub" / "run.toml").write_text(
        '[robots]\nn = 4\nv = 0.2\nprofile = "../self.toml"\n'
        '[law]\nkind="bearing_only"\nomega0=0.2\nkappa=0.1\n[sim]\nt_final=1.0\n'
    )
    from circform.config import RunConfig

    prof = "config profiles"
    for name, text, names in (
        ("profile nests itself", 'profile = "../self.toml"', ("profile",)),
        ("profile non-UTF-8", 'profile = "../bad.toml"', ("bad.toml",)),
        ("profile missing", 'profile = "../nope.toml"', ("nope.toml",)),
        ("profile a folder", 'profile = ".."', ("profile",)),
        ("profile absolute", 'profile = "/etc/hostname"', ("profile",)),
        ("profile escapes", 'profile = "../../../../etc/passwd"', ("profile",)),
        ("profile not a string", "profile = 3", ("robots.profile", "3")),
        ("profile empty", 'profile = ""', ("profile",)),
    ):
        path = tmp / "sub" / f"case{abs(hash(name)) % 10**6}.toml"
        path.write_text(
            f"[robots]\nn = 4\nv = 0.2\n{text}\n"
            "[law]\nkind='bearing_only'\nomega0=0.2\nkappa=0.1\n[sim]\nt_final=1.0\n"
        )
        api_case(prof, name, lambda path=path: RunConfig.from_toml(path), names=names)
    shutil.rmtree(tmp, ignore_errors=True)


# -- --set overrides -------------------------------------------------------------------------


def overrides(tmp: Path) -> None:
    group = "--set overrides"
    cfg = tmp / "base.toml"
    out = tmp / "out-set"
    cases = [
        ("no '='", "law.kappa", ("--set", "law.kappa")),
        ("empty key", "=3", ("--set",)),
        ("three parts", "law.kappa.x=1", ("law.kappa.x",)),
        ("one part", "kappa=1", ("kappa",)),
        ("unknown section", "lw.kappa=1", ("lw.kappa",)),
        ("unknown key", "law.kapa=1", ("law.kapa",)),
        ("unknown sim key", "sim.dtt=1", ("sim.dtt",)),
        ("string for number", "law.kappa=abc", ("law.kappa", "abc")),
        ("nan", "law.kappa=nan", ("law.kappa", "nan")),
        ("inf", "sim.dt=inf", ("sim.dt", "inf")),
        ("bool", "robots.n=true", ("robots.n", "True")),
        ("float for int", "robots.n=4.0", ("robots.n", "4.0")),
        ("huge int", "robots.n=99999999999999999999", ("robots.n",)),
        ("negative", "sim.t_final=-1", ("sim.t_final", "-1")),
        ("whole section", "law={kind='x'}", ("law",)),
        ("array for number", "law.kappa=[1,2]", ("law.kappa",)),
        ("table for number", "law.kappa={a=1}", ("law.kappa",)),
        ("kind unknown", "law.kind=nope", ("law.kind", "nope")),
        ("kind bad module", "law.kind=nope.mod:Law", ("law.kind", "nope.mod")),
        ("profile", "robots.profile=x.toml", ("robots.profile",)),
        ("sensing kind switch leaves bad key", "sensing.noise_deg=3", ("sensing.noise_deg",)),
        ("edges on ring", "graph.edges=[[0,1]]", ("graph.edges",)),
        ("t_final 1e9", "sim.t_final=1e9", ("sim",)),
        ("dt tiny", "sim.dt=1e-12", ("sim",)),
        ("omega0 1e308", "law.omega0=1e308", ("law.omega0",)),
        ("omega0 0", "law.omega0=0", ("law.omega0", "0")),
        ("control_dt not multiple", "sim.control_dt=0.15", ("sim.control_dt", "0.15")),
        ("backend unknown", "sim.backend=gpu", ("sim.backend", "gpu")),
        ("non-ascii key", "law.κ=1", ("law.κ",)),
        ("unterminated string", "law.kind='ring", ("law.kind",)),
        ("graph kind edges without edges", "graph.kind=edges", ("graph.edges",)),
        ("sim.integrator unknown", "sim.integrator=euler", ("sim.integrator", "euler")),
    ]
    for name, text, names in cases:
        cli_case(
            group,
            name,
            ["run", str(cfg), "--out", str(out), "--no-plots", "--quiet", "--set", text],
            names=names,
        )
    cli_case(
        group,
        "two overrides same key (last wins)",
        [
            "run",
            str(cfg),
            "--out",
            str(out),
            "--no-plots",
            "--quiet",
            "--set",
            "law.kappa=0.2",
            "--set",
            "law.kappa=0.1",
        ],
        ok=exit0,
    )
    cli_case(
        group,
        "switch sensing kind (fresh section)",
        [
            "run",
            str(cfg),
            "--out",
            str(out),
            "--no-plots",
            "--quiet",
            "--set",
            "sensing.kind=bearing",
            "--set",
            "sensing.noise_deg=1.0",
        ],
        ok=exit0,
    )


# -- CLI arguments -------------------------------------------------------------------------------


def cli_args(tmp: Path) -> None:
    group = "CLI arguments"
    cfg = tmp / "base.toml"
    traj_dir = tmp / "good-run"
    from circform.cli.main import main

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        main(["run", str(cfg), "--out", str(traj_dir), "--no-plots", "--quiet"])
    traj = traj_dir / "trajectory.npz"
    fifo = tmp / "fifo"
    if not fifo.exists():
        os.mkfifo(fifo)
    nonutf = tmp / "nonutf.toml"
    nonutf.write_bytes(b"[robots]\nn = 4 # \xff\xfe\n")
    dirpath = tmp / "adir"
    dirpath.mkdir(exist_ok=True)
    big = tmp / "big.toml"
    with big.open("wb") as fh:
        fh.truncate(5 * 2**20)
    long_path = "/tmp/" + "x" * 5000 + ".toml"
    # a device node of our own (a copy of /dev/null): a writer that replaces a device by a file
    # (as root, os.replace onto /dev/null does) breaks this one, never the machine's
    device = tmp / "device"
    if not device.exists():
        os.mknod(device, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    zero = tmp / "zero"
    if not zero.exists():
        os.mknod(zero, 0o444 | stat.S_IFCHR, os.makedev(1, 5))
    afile = tmp / "afile"
    afile.write_text("x")
    unreadable = tmp / "unreadable.toml"
    unreadable.write_text(cfg.read_text())
    unreadable.chmod(0)
    bad_paths = [
        ("missing", str(tmp / "nope.toml"), ("nope.toml",)),
        ("folder", str(dirpath), ("adir",)),
        ("FIFO", str(fifo), ("fifo",)),
        ("non-UTF-8", str(nonutf), ("nonutf.toml",)),
        ("5 MiB", str(big), ("big.toml",)),
        ("5000-char path", long_path, ()),
        ("a zero device", str(zero), ("zero",)),
        ("empty string", "", ("''",)),
    ]
    if os.geteuid() != 0:
        bad_paths.append(("unreadable", str(unreadable), ("unreadable.toml",)))
    for label, path, names in bad_paths:
        cli_case(
            group,
            f"run CONFIG {label}",
            ["run", path, "--out", str(tmp / "o1"), "--quiet"],
            names=names,
        )
        cli_case(
            group,
            f"robustness CONFIG {label}",
            ["robustness", path, "--out", str(tmp / "o2"), "--seeds", "1"],
            names=names,
        )
        cli_case(
            group,
            f"sweep SPEC {label}",
            ["sweep", path, "--out", str(tmp / "o3"), "--quiet"],
            names=names,
        )
        cli_case(group, f"analyze camera CONFIG {label}", ["analyze", "camera", path], names=names)
    for label, path, names in [
        *bad_paths[:4],
        ("a config, not a trajectory", str(cfg), ("base.toml",)),
        ("zip of garbage", str(_zip_garbage(tmp)), ("garbage.npz",)),
    ]:
        cli_case(
            group,
            f"animate SOURCE {label}",
            ["animate", path, "--out", str(tmp / "a.gif"), "--quiet"],
            names=names,
        )
        cli_case(
            group,
            f"report SOURCE {label}",
            ["report", path, "--out", str(tmp / "rep"), "--no-animation"],
            names=names,
        )
    outs = [
        ("--out is a file", str(afile), ("afile",)),
        ("--out a device", str(device), ("device",)),
        ("--out under a file", str(afile / "sub"), ("afile",)),
        ("--out /proc", "/proc/hostile", ("/proc",)),
        ("--out empty", "", ("--out",)),
        ("--out FIFO", str(fifo), ("fifo",)),
    ]
    for label, path, names in outs:
        cli_case(
            group,
            f"run {label}",
            ["run", str(cfg), "--out", path, "--quiet", "--no-plots"],
            names=names,
        )
        cli_case(
            group,
            f"paper {label}",
            ["paper", "--out", path, "--no-plots", "--configs", str(REPO / "examples/paper")],
            names=names,
        )
        cli_case(
            group,
            f"sweep {label}",
            ["sweep", str(REPO / "examples/sweeps/ring_roa_small.toml"), "--out", path, "--quiet"],
            names=names,
        )
        cli_case(
            group,
            f"analyze roa {label}",
            ["analyze", "roa", "--out", path, "--n", "3", "--trials", "1", "--quiet"],
            names=names,
        )
        if "file" not in label and "FIFO" not in label:  # report --out is a file: replaced
            cli_case(
                group,
                f"report {label}",
                ["report", str(traj_dir), "--out", path, "--no-animation"],
                names=names,
            )
    cli_case(
        group,
        "animate --out a folder",
        ["animate", str(traj), "--out", str(dirpath), "--quiet"],
        names=("adir",),
    )
    cli_case(
        group,
        "animate --out .txt",
        ["animate", str(traj), "--out", str(tmp / "a.txt"), "--quiet"],
        names=("a.txt",),
    )
    ring = ["analyze", "ring"]
    roa = ["analyze", "roa", "--n", "3", "--trials", "1"]
    rob = ["robustness", str(cfg), "--out", str(tmp / "rb")]
    sweep = ["sweep", str(REPO / "examples/sweeps/ring_roa_small.toml"), "--out", str(tmp / "sw")]
    anim = ["animate", str(traj), "--out", str(tmp / "a.gif")]
    rep = ["report", str(traj_dir), "--out", str(tmp / "rep")]
    # fmt: off
    numbers = [
        *bad_values("analyze ring", ring, [
            ("--n", "0"), ("--n", "12..3"), ("--n", "a..b"), ("--n", "3..99999999", ("--n",)),
            ("--n", "-3"), ("--kappa", "nan"), ("--kappa", "inf"), ("--kappa", "-1"),
            ("--kappa", "0"), ("--kappa", "abc"), ("--v", "nan"), ("--v", "0"), ("--omega0", "0"),
            ("--omega0", "inf"), ("--omega0", "1e308", ("--omega0",)),
        ]),
        *bad_values("analyze roa", roa, [
            ("--trials", "0"), ("--trials", "-5"), ("--t-final", "nan"), ("--t-final", "-1"),
            ("--t-final", "1e12", ("t_final",)), ("--batch", "0"), ("--workers", "0"),
            ("--workers", "1000000", ("--workers",)), ("--n", "2"), ("--seed", "-1"),
        ]),
        *bad_values("robustness", rob, [
            ("--seeds", "0"), ("--seeds", "-1"), ("--t-final", "nan"), ("--t-final", "0"),
            ("--order-tol", "nan"), ("--order-tol", "-1"), ("--spread-tol", "inf"),
        ]),
        *bad_values("sweep", sweep, [("--workers", "0"), ("--workers", "-2")]),
        *bad_values("animate", anim, [
            ("--fps", "0"), ("--fps", "nan"), ("--fps", "inf"), ("--fps", "-5"),
            ("--fps", "1e9", ("--fps",)), ("--start", "nan"), ("--end", "1e9", ("--end",)),
            ("--trial", "5"), ("--trial", "-1"),
        ]),
        ("animate --start > --end", [*anim, "--start", "0.8", "--end", "0.2"], ("--end",)),
        *bad_values("report", rep, [
            ("--fps", "0"), ("--fps", "nan"), ("--speed", "0"), ("--speed", "inf"),
            ("--speed", "-1"), ("--size", "0x0"), ("--size", "abc"),
            ("--size", "99999x99999", ("--size",)), ("--size", "-5x10", ("--size",)),
        ]),
        *bad_values("run", ["run", str(cfg), "--live"], [("--port", "70000"), ("--port", "-1")]),
        (
            "run --animate .txt",
            ["run", str(cfg), "--animate", str(tmp / "v.txt"), "--quiet"],
            ("v.txt",),
        ),
        (
            "run --animate a folder",
            ["run", str(cfg), "--animate", str(dirpath), "--quiet"],
            ("adir",),
        ),
        (
            "run --render w/o mujoco",
            ["run", str(cfg), "--out", str(tmp / "r"), "--render", str(tmp / "v.mp4")],
            ("--render",),
        ),
        ("run no --out", ["run", str(cfg)], ("--out",)),
        (
            "paper --only unknown",
            ["paper", "--out", str(tmp / "p"), "--only", "fig99"],
            ("--only",),
        ),
        ("unknown subcommand", ["frobnicate"], ("frobnicate",)),
        ("unknown flag", ["run", str(cfg), "--out", str(tmp / "o"), "--frob"], ("--frob",)),
    ]
    # fmt: on
    for name, argv, names in numbers:
        cli_case(group, name, argv, names=names)


def _zip_garbage(tmp: Path) -> Path:
    path = tmp / "garbage.npz"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("x.npy", b"not an npy")
    return path


# -- Python API ----------------------------------------------------------------------------------


def api(tmp: Path) -> None:
    import circform
    from circform import graphs
    from circform.analysis import metrics
    from circform.dynamics.actuation import DifferentialDrive, OmegaLimit
    from circform.laws import BearingAvoidanceLaw, BearingOnlyLaw
    from circform.laws.bearing_pursuit import BearingPursuitLaw
    from circform.sensing import IdealSensor
    from circform.sensing.bearing import BearingSensor

    if not (tmp / "afile").exists():
        (tmp / "afile").write_text("x")
    group = "API law calls"
    laws = {
        "law17": BearingOnlyLaw(omega0=0.2, kappa=0.1),
        "law21": BearingAvoidanceLaw(omega0=0.2, kappa=0.1, kappa_s=0.1, d0=1.0),
        "pursuit": BearingPursuitLaw(omega0=0.2, kappa=0.5, n=4),
    }
    good_b = np.array([0.3, 1.2, -2.0])
    good_v = np.array([True, True, True])
    good_r = np.array([1.0, 1.5, 2.0])
    for lname, law in laws.items():
        rng_arg = good_r if lname == "law21" else None
        api_case(
            group,
            f"{lname}.omega valid",
            lambda law=law, r=rng_arg: law.omega(good_b, good_v, r),
            ok=finite,
        )
        api_case(
            group,
            f"{lname}.omega invalid slot holds NaN (ignored)",
            lambda law=law, r=rng_arg: law.omega(
                np.array([0.3, np.nan, 1.0]),
                np.array([True, False, True]),
                None if r is None else np.array([1.0, np.nan, 2.0]),
            ),
            ok=finite,
        )
        for label, b, v, r, names in (
            ("NaN bearing in a valid slot", [0.3, np.nan, 1.0], good_v, good_r, ("bearing", "nan")),
            ("inf bearing in a valid slot", [0.3, np.inf, 1.0], good_v, good_r, ("bearing", "inf")),
            ("bearing strings", ["a", "b", "c"], good_v, good_r, ("bearing",)),
            ("bearing None", None, good_v, good_r, ("bearing",)),
            ("bearing complex", np.array([1j, 0, 0]), good_v, good_r, ("bearing",)),
            ("valid wrong shape", good_b, [True, False], good_r, ("valid",)),
            ("valid floats", good_b, [0.5, 0.5, 0.5], good_r, ("valid",)),
            ("valid None", good_b, None, good_r, ("valid",)),
            (
                "bearing object array",
                np.array([0.1, "x", None], dtype=object),
                good_v,
                good_r,
                ("bearing",),
            ),
            ("bearing 0-d", 0.5, True, 1.0, None),
        ):
            api_case(
                group,
                f"{lname}.omega {label}",
                lambda law=law, b=b, v=v, r=r, ranged=lname == "law21": law.omega(
                    b if b is None else np.asarray(b) if not isinstance(b, np.ndarray) else b,
                    v if v is None else np.asarray(v),
                    r if ranged else None,
                ),
                names=names or (),
                ok=finite if names is None else None,
            )
        if lname == "law21":
            for label, r, names in (
                ("NaN range valid slot", [1.0, np.nan, 2.0], ("range", "nan")),
                ("zero range valid slot", [1.0, 0.0, 2.0], ("range", "0")),
                ("negative range", [1.0, -1.0, 2.0], ("range", "-1")),
                ("range wrong shape", [1.0, 2.0], ("range",)),
            ):
                api_case(
                    group,
                    f"{lname}.omega {label}",
                    lambda law=law, r=r: law.omega(good_b, good_v, np.asarray(r)),
                    names=names,
                )
    ctor = "API constructors"
    for label, fn, names in (
        (
            "BearingOnlyLaw omega0 1e308",
            lambda: BearingOnlyLaw(omega0=1e308, kappa=0.1),
            ("law.omega0",),
        ),
        (
            "BearingOnlyLaw kappa 1e308",
            lambda: BearingOnlyLaw(omega0=0.2, kappa=1e308),
            ("law.kappa",),
        ),
        (
            "BearingOnlyLaw omega0 nan",
            lambda: BearingOnlyLaw(omega0=float("nan"), kappa=0.1),
            ("law.omega0", "nan"),
        ),
        (
            "BearingOnlyLaw omega0 '0.2'",
            lambda: BearingOnlyLaw(omega0="0.2", kappa=0.1),
            ("law.omega0", "0.2"),
        ),
        (
            "BearingOnlyLaw omega0 None",
            lambda: BearingOnlyLaw(omega0=None, kappa=0.1),
            ("law.omega0", "None"),
        ),
        (
            "BearingOnlyLaw kappa array",
            lambda: BearingOnlyLaw(omega0=0.2, kappa=np.array([0.1, 0.2])),
            ("law.kappa",),
        ),
        (
            "BearingOnlyLaw omega0 tiny",
            lambda: BearingOnlyLaw(omega0=1e-320, kappa=0.1),
            ("law.omega0",),
        ),
        (
            "BearingAvoidanceLaw d0 1e308",
            lambda: BearingAvoidanceLaw(omega0=0.2, kappa=0.1, kappa_s=0.1, d0=1e308),
            ("law.d0",),
        ),
        (
            "BearingAvoidanceLaw kappa_s inf",
            lambda: BearingAvoidanceLaw(omega0=0.2, kappa=0.1, kappa_s=math.inf, d0=1.0),
            ("law.kappa_s", "inf"),
        ),
        (
            "BearingPursuitLaw n 1",
            lambda: BearingPursuitLaw(omega0=0.2, kappa=0.5, n=1),
            ("law.n", "1"),
        ),
        (
            "BearingPursuitLaw n 2.5",
            lambda: BearingPursuitLaw(omega0=0.2, kappa=0.5, n=2.5),
            ("law.n", "2.5"),
        ),
        (
            "BearingPursuitLaw cut_deg nan",
            lambda: BearingPursuitLaw(omega0=0.2, kappa=0.5, n=4, cut_deg=math.nan),
            ("cut_deg", "nan"),
        ),
        (
            "BearingPursuitLaw omega_search inf",
            lambda: BearingPursuitLaw(omega0=0.2, kappa=0.5, n=4, omega_search=math.inf),
            ("omega_search", "inf"),
        ),
        ("OmegaLimit nan", lambda: OmegaLimit(math.nan), ("omega_max", "nan")),
        ("OmegaLimit -1", lambda: OmegaLimit(-1.0), ("omega_max", "-1")),
        ("OmegaLimit '1'", lambda: OmegaLimit("1"), ("omega_max", "1")),
        (
            "DifferentialDrive wheel_base 0",
            lambda: DifferentialDrive(wheel_base=0.0, wheel_radius=0.05, wheel_speed_max=5.0),
            ("wheel_base_m", "0"),
        ),
        (
            "DifferentialDrive radius nan",
            lambda: DifferentialDrive(wheel_base=0.2, wheel_radius=math.nan, wheel_speed_max=5.0),
            ("wheel_radius_m", "nan"),
        ),
        ("BearingSensor noise -1", lambda: BearingSensor(noise_deg=-1.0), ("noise_deg", "-1")),
        ("BearingSensor fov nan", lambda: BearingSensor(fov_deg=math.nan), ("fov_deg", "nan")),
        ("BearingSensor dropout True", lambda: BearingSensor(dropout=True), ("dropout", "True")),
        ("BearingSensor max_range 0", lambda: BearingSensor(max_range_m=0.0), ("max_range_m", "0")),
        ("ring(1)", lambda: graphs.ring(1), ("n", "1")),
        ("ring(2.0)", lambda: graphs.ring(2.0), ("n", "2.0")),
        ("ring('5')", lambda: graphs.ring("5"), ("n", "5")),
        ("ring(True)", lambda: graphs.ring(True), ("n", "True")),
        ("complete(-3)", lambda: graphs.complete(-3), ("n", "-3")),
        ("from_edges out of range", lambda: graphs.from_edges(3, [[0, 5]]), ("edges", "5")),
        ("from_edges float", lambda: graphs.from_edges(3, [[0, 1.5]]), ("edges", "1.5")),
        ("from_edges nan", lambda: graphs.from_edges(3, [[0, float("nan")]]), ("edges", "nan")),
        ("from_edges ragged", lambda: graphs.from_edges(3, [[0, 1], [2]]), ("edges",)),
        ("from_edges 3-tuples", lambda: graphs.from_edges(3, [[0, 1, 2]]), ("edges",)),
        ("from_edges None", lambda: graphs.from_edges(3, None), ("edges",)),
        (
            "from_adjacency non-square",
            lambda: graphs.from_adjacency(np.ones((3, 4))),
            ("adjacency",),
        ),
        (
            "from_adjacency nan",
            lambda: graphs.from_adjacency(np.full((3, 3), np.nan)),
            ("adjacency",),
        ),
        ("from_adjacency 1-d", lambda: graphs.from_adjacency([1, 0, 1]), ("adjacency",)),
        ("from_adjacency strings", lambda: graphs.from_adjacency([["a"]]), ("adjacency",)),
        (
            "from_adjacency self loops",
            lambda: graphs.from_adjacency(np.ones((3, 3))),
            ("adjacency",),
        ),
        (
            "balanced_d0 nan radius",
            lambda: circform.balanced_d0(graphs.ring(5), math.nan, 1),
            ("radius", "nan"),
        ),
        (
            "balanced_d0 polygon 0",
            lambda: circform.balanced_d0(graphs.ring(5), 1.0, 0),
            ("polygon_d", "0"),
        ),
        ("balanced_d0 graph None", lambda: circform.balanced_d0(None, 1.0, 1), ("graph",)),
    ):
        api_case(ctor, label, fn, names=names)
    sim = "API simulate"
    ring5 = graphs.ring(5)
    law = laws["law17"]
    rng = np.random.default_rng(0)
    x0 = circform.random_initial_states(rng, 1, 5, arena=3.0, min_separation=0.4)
    base = dict(
        graph=ring5, law=law, v=0.2, dt=0.1, t_final=1.0, integrator="sampled", backend="numpy"
    )

    def sim_with(**kw):
        args = {**base, **kw}
        x = args.pop("x0", x0)
        return circform.simulate(x, **args)

    for label, kw, names in (
        (
            "x0 nan",
            {"x0": np.where(np.arange(15).reshape(1, 5, 3) == 4, np.nan, x0)},
            ("x0", "nan"),
        ),
        (
            "x0 inf",
            {"x0": np.where(np.arange(15).reshape(1, 5, 3) == 4, np.inf, x0)},
            ("x0", "inf"),
        ),
        ("x0 wrong N", {"x0": x0[:, :4]}, ("x0",)),
        ("x0 wrong last axis", {"x0": x0[..., :2]}, ("x0",)),
        ("x0 strings", {"x0": np.full((1, 5, 3), "a")}, ("x0",)),
        ("x0 object", {"x0": np.array([[[0, 0, None]] * 5], dtype=object)}, ("x0",)),
        ("x0 empty batch", {"x0": np.zeros((0, 5, 3))}, ("x0",)),
        ("x0 4-d", {"x0": x0[None]}, ("x0",)),
        ("x0 list of lists", {"x0": x0[0].tolist()}, None),
        (
            "x0 int dtype",
            {"x0": np.array([[[0, 0, 0], [1, 0, 1], [0, 1, 2], [1, 1, 3], [2, 2, 0]]])},
            None,
        ),
        ("x0 float32", {"x0": x0.astype(np.float32)}, None),
        ("x0 huge coords", {"x0": x0 * 1e300}, ("x0",)),
        (
            "x0 huge theta",
            {"x0": np.concatenate([x0[..., :2], np.full((1, 5, 1), 1e300)], axis=-1)},
            ("x0",),
        ),
        ("graph n != x0 N", {"graph": graphs.ring(6)}, ("x0",)),
        ("graph None", {"graph": None}, ("graph",)),
        ("law None", {"law": None}, ("law",)),
        ("law a string", {"law": "bearing_only"}, ("law",)),
        ("v nan", {"v": math.nan}, ("v", "nan")),
        ("v np.float32", {"v": np.float32(0.2)}, None),
        ("dt 0", {"dt": 0.0}, ("dt", "0")),
        ("dt > t_final", {"dt": 5.0}, None),
        ("t_final inf", {"t_final": math.inf}, ("t_final", "inf")),
        ("record_every 0", {"record_every": 0}, ("record_every", "0")),
        ("record_every 2.0", {"record_every": 2.0}, ("record_every", "2.0")),
        ("integrator unknown", {"integrator": "euler"}, ("integrator", "euler")),
        ("backend unknown", {"backend": "cuda"}, ("backend", "cuda")),
        ("backend None", {"backend": None}, ("backend", "None")),
        (
            "backend numba + bearing sensor",
            {"backend": "numba", "sensor": BearingSensor(noise_deg=1.0)},
            ("backend", "numba"),
        ),
        ("control_dt 0.15", {"control_dt": 0.15}, ("control_dt", "0.15")),
        ("control_dt nan", {"control_dt": math.nan}, ("control_dt", "nan")),
        ("omega_max 0", {"omega_max": 0.0}, ("omega_max", "0")),
        ("omega_max np.float32", {"omega_max": np.float32(1.5)}, None),
        ("sensor a string", {"sensor": "ideal"}, ("sensor",)),
        ("sensor a class", {"sensor": IdealSensor}, ("sensor",)),
        ("actuator a number", {"actuator": 3}, ("actuator",)),
        ("rng an int", {"rng": 3}, ("rng",)),
        ("config a list", {"config": [1]}, ("config",)),
        ("progress a string", {"progress": "yes"}, None),
        ("unknown kwarg", {"frob": 1}, ("frob",)),
        ("omega0 1e308 law", {"law": _law_bypass(BearingOnlyLaw, 1e308)}, ("omega0",)),
        ("law a law class", {"law": BearingOnlyLaw}, ("law",)),
        ("graph a list", {"graph": [[0, 1]]}, ("graph",)),
        ("t_final 1e9 (budget)", {"t_final": 1e9}, ("sim",)),
        (
            "rk4 + bearing sensor",
            {"integrator": "rk4", "sensor": BearingSensor(noise_deg=1.0)},
            ("sensor",),
        ),
        ("x0 coincident", {"x0": np.zeros((1, 5, 3))}, ("x0",)),
    ):
        for backend in ("numpy", "numba"):  # the compiled path is fed the same hostile input
            if backend == "numba" and "backend" in kw:
                continue
            api_case(
                sim,
                f"{label} [{backend}]",
                lambda kw=kw, backend=backend: sim_with(**{"backend": backend, **kw}),
                names=names or (),
                ok=traj_ok if names is None else None,
            )
    met = "API metrics"
    good = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 1.0], [0.0, 1.0, 2.0]])
    bad = good.copy()
    bad[1, 1] = np.nan
    for label, fn, names in (
        (
            "order_parameter nan",
            lambda: metrics.order_parameter(np.array([0.0, np.nan])),
            ("theta", "nan"),
        ),
        ("center_spread nan", lambda: metrics.center_spread(bad, 0.2, 0.2), ("nan",)),
        ("center_spread omega0 0", lambda: metrics.center_spread(good, 0.2, 0.0), ("omega0", "0")),
        ("center_spread v nan", lambda: metrics.center_spread(good, math.nan, 0.2), ("v", "nan")),
        (
            "circle_centers omega0 inf",
            lambda: metrics.circle_centers(good, 0.2, math.inf),
            ("omega0", "inf"),
        ),
        (
            "potential_energy nan",
            lambda: metrics.potential_energy(bad, graphs.complete(3), 1.0),
            ("nan",),
        ),
        (
            "potential_energy d0 nan",
            lambda: metrics.potential_energy(good, graphs.complete(3), math.nan),
            ("d0", "nan"),
        ),
        (
            "potential_energy coincident",
            lambda: metrics.potential_energy(np.zeros((3, 3)), graphs.complete(3), 1.0),
            ("x",),
        ),
        (
            "potential_energy graph n mismatch",
            lambda: metrics.potential_energy(good, graphs.complete(4), 1.0),
            ("graph",),
        ),
        ("min_pairwise_distance 1 robot", lambda: metrics.min_pairwise_distance(good[:1]), ("x",)),
        (
            "min_pairwise_distance wrong shape",
            lambda: metrics.min_pairwise_distance(np.zeros(3)),
            ("x",),
        ),
        (
            "ring_polygon nan",
            lambda: metrics.ring_polygon(np.array([0.0, np.nan, 1.0])),
            ("theta", "nan"),
        ),
        (
            "ring_polygon tol nan",
            lambda: metrics.ring_polygon(np.array([0.0, 2.0, 4.0]), tol=math.nan),
            ("tol", "nan"),
        ),
        ("order_parameter strings", lambda: metrics.order_parameter(np.array(["a"])), ("theta",)),
        ("order_parameter empty", lambda: metrics.order_parameter(np.array([])), ("theta",)),
    ):
        api_case(met, label, fn, names=names)
    traj = circform.simulate(x0, **base)
    for label, kw, names in (
        (
            "summary order tol nan",
            {"order_parameter_tol": math.nan},
            ("order_parameter_tol", "nan"),
        ),
        ("summary dwell -1", {"dwell_s": -1.0}, ("dwell_s", "-1")),
        ("summary unknown option", {"frob": 1.0}, ("frob",)),
    ):
        api_case(met, label, lambda kw=kw: traj.summary(**kw), names=names)
    for label, fn, names in (
        ("trial(5) of 1", lambda: traj.trial(5), ("trial", "5")),
        ("trial(-1)", lambda: traj.trial(-1), ("trial", "-1")),
        ("trial(1.0)", lambda: traj.trial(1.0), ("trial", "1.0")),
        ("plot_paths trial 9", lambda: traj.plot_paths(trial=9), ("trial", "9")),
        ("visibility trial 9", lambda: traj.visibility(9), ("trial", "9")),
        ("to_pandas trial 9", lambda: traj.to_pandas(trial=9), ("trial", "9")),
        ("save to a folder", lambda: traj.save(tmp), (str(tmp),)),
        ("save under a file", lambda: traj.save(tmp / "afile" / "t.npz"), ("afile",)),
    ):
        api_case("API trajectory", label, fn, names=names)
    from circform.rebuild import rebuild_models

    for label, desc, names in (
        ("rebuild empty", {}, ("graph",)),
        (
            "rebuild law kind unknown",
            {**traj.config, "law": {"kind": "nope"}},
            ("law.kind", "nope"),
        ),
        (
            "rebuild law omega0 string",
            {**traj.config, "law": {**traj.config["law"], "omega0": "x"}},
            ("law.omega0", "x"),
        ),
        (
            "rebuild graph table garbage",
            {**traj.config, "graph": {"kind": "edges", "n": 5, "edges": "zzz"}},
            ("graph",),
        ),
        ("rebuild not a dict", [1, 2], ("description",)),
    ):
        api_case("API rebuild", label, lambda desc=desc: rebuild_models(desc), names=names)


def _law_bypass(cls: type, omega0: float) -> Any:
    """A law whose omega0 is set after construction (as a user's frozen-dataclass hack would)."""
    law = cls(omega0=0.2, kappa=0.1)
    object.__setattr__(law, "omega0", omega0)
    return law


# -- files ---------------------------------------------------------------------------------------


def files(tmp: Path) -> None:
    import circform
    from circform import graphs
    from circform.trajectory import Trajectory

    group = "trajectory files"
    rng = np.random.default_rng(1)
    x0 = circform.random_initial_states(rng, 2, 4, arena=3.0, min_separation=0.4)
    traj = circform.simulate(
        x0,
        graph=graphs.ring(4),
        law=circform.BearingOnlyLaw(omega0=0.2, kappa=0.1),
        v=0.2,
        dt=0.1,
        t_final=1.0,
        integrator="sampled",
        backend="numpy",
    )
    good = traj.save(tmp / "good.npz")
    raw = good.read_bytes()
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}

    def variant(name: str, **changes: Any) -> Path:
        data = dict(arrays)
        for key, value in changes.items():
            if value is None:
                data.pop(key, None)
            else:
                data[key] = value
        path = tmp / f"{name}.npz"
        np.savez(path, **data)
        return path

    cases: list[tuple[str, Path, tuple[str, ...]]] = []
    for frac in (0.0, 0.1, 0.5, 0.9, 0.999):
        p = tmp / f"trunc{frac}.npz"
        p.write_bytes(raw[: int(len(raw) * frac)])
        cases.append((f"truncated at {frac:.1%}", p, (p.name,)))
    for offset in (10, len(raw) // 3, len(raw) // 2, len(raw) - 30):
        flipped = bytearray(raw)
        flipped[offset] ^= 0xFF
        p = tmp / f"flip{offset}.npz"
        p.write_bytes(bytes(flipped))
        cases.append((f"flipped byte at {offset}", p, (p.name,)))
    obj = np.empty(3, dtype=object)
    obj[:] = [1, "a", None]
    p = tmp / "pickle.npz"
    np.savez(p, **{**arrays, "x": obj})
    cases.append(("x an object array (pickle)", p, ("pickle",)))
    p = tmp / "pickled_config.npz"
    np.savez(p, **{**arrays, "config": np.array([{"a": 1}], dtype=object)})
    cases.append(("config an object array (pickle)", p, ("pickle",)))
    B, T, N = arrays["x"].shape[:3]
    for name, changes, names in (
        ("x float32", {"x": arrays["x"].astype(np.float32)}, None),
        ("x int", {"x": arrays["x"].astype(np.int64)}, ("x",)),
        ("x complex", {"x": arrays["x"].astype(complex)}, ("x",)),
        ("x strings", {"x": arrays["x"].astype(str)}, ("x",)),
        ("x wrong last axis", {"x": arrays["x"][..., :2]}, ("x",)),
        (
            "x inf",
            {"x": np.where(arrays["x"] > 1e9, 0, arrays["x"]) * np.array([1, 1, np.inf])},
            ("x", "inf"),
        ),
        ("t reversed", {"t": arrays["t"][::-1].copy()}, ("t",)),
        ("t NaN", {"t": np.where(np.arange(T) == 3, np.nan, arrays["t"])}, ("t", "nan")),
        ("t 2-d", {"t": arrays["t"][None]}, ("t",)),
        ("omega inf", {"omega": np.full_like(arrays["omega"], np.inf)}, ("omega",)),
        ("omega wrong N", {"omega": arrays["omega"][..., :2]}, ("omega",)),
        ("n_visible negative", {"n_visible": -np.ones_like(arrays["n_visible"])}, ("n_visible",)),
        (
            "n_visible float nan",
            {"n_visible": np.full(arrays["n_visible"].shape, np.nan)},
            ("n_visible",),
        ),
        (
            "coincident_events wrong B",
            {"coincident_events": np.zeros(B + 3, dtype=np.int64)},
            ("coincident_events",),
        ),
        (
            "coincident_events negative",
            {"coincident_events": -np.ones(B, dtype=np.int64)},
            ("coincident_events",),
        ),
        ("speed negative nan", {"speed": np.full((B, T, N), np.nan)}, ("speed",)),
        ("speed wrong shape", {"speed": np.zeros((B, T))}, ("speed",)),
        ("seen wrong dtype", {"seen": np.zeros((B, T, N, 1), dtype=float)}, ("seen",)),
        ("contacts garbage", {"contacts": np.zeros(3)}, ("contacts",)),
        ("schema other", {"schema": np.array("circform.trajectory/9")}, ("schema",)),
        ("schema int", {"schema": np.array(1)}, ("schema",)),
        ("config invalid JSON", {"config": np.array("{not json")}, ("config",)),
        ("config a JSON list", {"config": np.array("[1,2]")}, ("config",)),
        ("config JSON NaN", {"config": np.array('{"a": NaN}')}, None),
        ("status empty", {"status": np.array("")}, ("status",)),
        ("status int", {"status": np.array(3)}, ("status",)),
        ("status 2-d", {"status": np.array([["ok"]])}, ("status",)),
        ("wall_time string", {"wall_time_s": np.array("x")}, ("wall_time_s",)),
        ("wall_time negative", {"wall_time_s": np.array(-5.0)}, ("wall_time_s", "-5")),
        ("missing x", {"x": None}, ("x",)),
        ("extra key", {"zzz": np.zeros(3)}, None),
        (
            "empty batch",
            {
                "x": arrays["x"][:0],
                "omega": arrays["omega"][:0],
                "n_visible": arrays["n_visible"][:0],
                "coincident_events": arrays["coincident_events"][:0],
            },
            ("x",),
        ),
        (
            "zero samples",
            {
                "x": arrays["x"][:, :0],
                "t": arrays["t"][:0],
                "omega": arrays["omega"][:, :0],
                "n_visible": arrays["n_visible"][:, :0],
            },
            ("t",),
        ),
    ):
        p = variant(name.replace(" ", "_"), **changes)
        cases.append((name, p, names or ()))
        if names is None:
            api_case(
                group,
                f"load {name}",
                lambda p=p: Trajectory.load(p),
                ok=lambda tr: None if np.all(np.isfinite(tr.x)) else "non-finite",
            )
    for name, p, names in cases:
        if names == () and name in ("x float32", "config JSON NaN", "extra key"):
            continue
        api_case(
            group,
            f"load {name}",
            lambda p=p: Trajectory.load(p),
            names=names,
            ok=lambda tr: None if tr.equals(traj) else "loaded, with other data than saved",
        )
    link = tmp / "link.npz"
    link.unlink(missing_ok=True)
    link.symlink_to(good)
    api_case(
        group,
        "load a symlink to a good file",
        lambda: Trajectory.load(link),
        ok=lambda tr: None if tr.equals(traj) else "differs",
    )
    dangling = tmp / "dangling.npz"
    dangling.unlink(missing_ok=True)
    dangling.symlink_to(tmp / "nowhere.npz")
    api_case(
        group, "load a dangling symlink", lambda: Trajectory.load(dangling), names=("dangling.npz",)
    )
    loop = tmp / "loop.npz"
    loop.unlink(missing_ok=True)
    loop.symlink_to(loop)
    api_case(group, "load a symlink loop", lambda: Trajectory.load(loop), names=("loop.npz",))
    zero = tmp / "zero-device"
    if not zero.exists():
        os.mknod(zero, 0o444 | stat.S_IFCHR, os.makedev(1, 5))
    api_case(group, "load a zero device", lambda: Trajectory.load(zero), names=("zero-device",))
    api_case(group, "load a path of None", lambda: Trajectory.load(None), names=("path",))
    api_case(group, "load a path of 3", lambda: Trajectory.load(3), names=("path",))
    p = tmp / "header-lies.npz"
    with zipfile.ZipFile(p, "w") as zf:
        for key, value in arrays.items():
            buf = io.BytesIO()
            np.save(buf, value, allow_pickle=False)
            data = buf.getvalue()
            if key == "x":  # the header claims 10^12 samples; the data holds a few
                data = data.replace(str(arrays["x"].shape).encode(), b"(2, 1000000000000, 4, 3)", 1)
            zf.writestr(f"{key}.npy", data)
    api_case(
        group,
        "load an .npy whose header claims 10^12 samples",
        lambda: Trajectory.load(p),
        names=(p.name,),
    )
    p = tmp / "huge-header.npz"
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr("x.npy", b"\x93NUMPY\x01\x00" + b"\xff\xff" + b"{" * 100)
    api_case(group, "load a .npy with a bogus header", lambda: Trajectory.load(p), names=(p.name,))
    p = tmp / "bomb.npz"
    with zipfile.ZipFile(p, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("schema.npy", b"\x93NUMPY" + b"\x00" * (200 * 2**20))
    api_case(
        group, "load a zip bomb (200 MiB of zeros)", lambda: Trajectory.load(p), names=(p.name,)
    )
    # read-only output folder (as root a chmod does not stop writes: a read-only bind would)
    ro = tmp / "ro"
    ro.mkdir(exist_ok=True)
    ro.chmod(0o555)
    if os.geteuid() != 0:
        api_case(
            group, "save into read-only folder", lambda: traj.save(ro / "t.npz"), names=("ro",)
        )
    ro.chmod(0o755)


# -- sweeps --------------------------------------------------------------------------------------

SWEEP_BASE = """
[base]
robots = {{ n = 3, v = 0.2 }}
graph = {{ kind = "ring" }}
law = {{ kind = "bearing_only", omega0 = 0.2, kappa = 0.1 }}
sim = {{ integrator = "sampled", dt = 0.2, t_final = 4.0, backend = "numpy" }}
init = {{ arena = 3.0, min_separation = 0.4 }}
[sweep]
{sweep}
"""


def sweeps(tmp: Path) -> None:
    group = "sweep specs"
    good_sweep = (
        'name = "s"\nseed = 1\ntrials = 4\nchunk = 2\n[sweep.grid]\n"law.kappa" = [0.1, 0.2]\n'
    )
    cases = [
        ("trials 0", "trials = 0", ("sweep.trials", "0")),
        ("trials -1", "trials = -1", ("sweep.trials", "-1")),
        ("trials float", "trials = 2.5", ("sweep.trials", "2.5")),
        ("trials bool", "trials = true", ("sweep.trials", "True")),
        ("chunk 0", "trials = 2\nchunk = 0", ("sweep.chunk", "0")),
        ("seed string", 'seed = "a"', ("sweep.seed", "a")),
        ("seed negative", "seed = -1", ("sweep.seed", "-1")),
        ("name with slash", 'name = "../x"', ("sweep.name",)),
        ("name not string", "name = 3", ("sweep.name", "3")),
        ("unknown key", "trails = 3", ("sweep.trails",)),
        ("collision distance nan", "collision_distance_m = nan", ("collision_distance_m", "nan")),
        ("collision distance -1", "collision_distance_m = -1.0", ("collision_distance_m", "-1")),
        ("grid not a table", "grid = 3", ("sweep.grid",)),
        ("grid axis not a list", '[sweep.grid]\n"law.kappa" = 0.1', ("law.kappa",)),
        ("grid axis empty", '[sweep.grid]\n"law.kappa" = []', ("law.kappa",)),
        ("grid axis unknown field", '[sweep.grid]\n"law.kapa" = [0.1]', ("law.kapa",)),
        ("grid axis bad value", '[sweep.grid]\n"law.kappa" = [0.1, -1.0]', ("law.kappa", "-1")),
        ("grid axis nan value", '[sweep.grid]\n"law.kappa" = [nan]', ("law.kappa", "nan")),
        ("grid axis duplicate values", '[sweep.grid]\n"law.kappa" = [0.1, 0.1]', ("law.kappa",)),
        ("grid one part field", '[sweep.grid]\n"kappa" = [0.1]', ("kappa",)),
        (
            "grid joint axis ragged",
            '[sweep.grid]\n"robots.n,law.kappa" = [[3, 0.1], [4]]',
            ("robots.n,law.kappa",),
        ),
        (
            "grid joint axis not pairs",
            '[sweep.grid]\n"robots.n,law.kappa" = [3, 4]',
            ("robots.n,law.kappa",),
        ),
        ("grid robots.profile", '[sweep.grid]\n"robots.profile" = ["a.toml"]', ("robots.profile",)),
        (
            "random samples 0",
            '[sweep.random]\nsamples = 0\n"law.kappa" = { uniform = [0.1, 0.2] }',
            ("samples", "0"),
        ),
        (
            "random uniform reversed",
            '[sweep.random]\nsamples = 2\n"law.kappa" = { uniform = [0.2, 0.1] }',
            ("law.kappa",),
        ),
        (
            "random uniform nan",
            '[sweep.random]\nsamples = 2\n"law.kappa" = { uniform = [nan, 0.1] }',
            ("law.kappa", "nan"),
        ),
        (
            "random uniform inf",
            '[sweep.random]\nsamples = 2\n"law.kappa" = { uniform = [0.1, inf] }',
            ("law.kappa", "inf"),
        ),
        (
            "random unknown distribution",
            '[sweep.random]\nsamples = 2\n"law.kappa" = { normal = [0.1, 0.2] }',
            ("law.kappa", "normal"),
        ),
        (
            "random choice empty",
            '[sweep.random]\nsamples = 2\n"graph.kind" = { choice = [] }',
            ("graph.kind",),
        ),
        ("random not a table", "random = [1]", ("sweep.random",)),
        (
            "random samples missing",
            '[sweep.random]\n"law.kappa" = { uniform = [0.1, 0.2] }',
            ("samples",),
        ),
        (
            "random uniform draws a bad value",
            '[sweep.random]\nsamples = 2\n"law.kappa" = { uniform = [-1.0, -0.5] }',
            ("law.kappa",),
        ),
        ("10^8 trials", "trials = 100000000", ("trials",)),
        (
            "field on both axes",
            '[sweep.grid]\n"law.kappa" = [0.1]\n[sweep.random]\nsamples = 1\n'
            '"law.kappa" = { uniform = [0.1, 0.2] }',
            ("law.kappa",),
        ),
    ]
    from circform.sweep.spec import load_sweep

    for name, body, names in cases:
        path = tmp / f"spec-{abs(hash(name)) % 10**8}.toml"
        path.write_text(SWEEP_BASE.format(sweep=body))
        api_case(group, name, lambda path=path: _spec_points(load_sweep, path), names=names)
    for name, text, names in (
        ("no [base]", "[sweep]\ntrials = 2\n", ("base",)),
        ("base a number", "base = 3\n[sweep]\ntrials = 2\n", ("base", "3")),
        ("base a missing file", 'base = "nope.toml"\n[sweep]\ntrials = 2\n', ("nope.toml",)),
        ("base an absolute file", 'base = "/etc/passwd"\n[sweep]\ntrials = 2\n', ("/etc/passwd",)),
        ("unknown top key", SWEEP_BASE.format(sweep="trials = 2") + "\nfrob = 1\n", ("frob",)),
        (
            "base invalid",
            SWEEP_BASE.format(sweep="trials = 2").replace("kappa = 0.1", "kappa = -0.1"),
            ("law.kappa", "-0.1"),
        ),
    ):
        path = tmp / f"spec-{abs(hash(name)) % 10**8}.toml"
        path.write_text(text)
        api_case(group, name, lambda path=path: _spec_points(load_sweep, path), names=names)
    # part files
    spec = tmp / "good-sweep.toml"
    spec.write_text(SWEEP_BASE.format(sweep=good_sweep))
    out = tmp / "sweep-out"
    parts_group = "sweep parts"
    rc, _o, err = _cli_capture(
        ["sweep", str(spec), "--out", str(out), "--quiet", "--no-plots", "--workers", "1"]
    )
    if rc != 0:
        record(
            parts_group, "baseline sweep", TRACEBACK if "Traceback" in err else SILENT, err[-200:]
        )
        return
    import pandas as pd

    reference = (
        pd.read_parquet(out / "trials.parquet")
        .sort_values(["point", "trial"])
        .reset_index(drop=True)
    )
    parts = sorted((out / "parts").glob("*.parquet"))

    def damaged(
        name: str, damage: Callable[[list[Path]], None], *, expect_line: bool = True
    ) -> None:
        work = tmp / f"sw-{abs(hash(name)) % 10**8}"
        shutil.rmtree(work, ignore_errors=True)
        shutil.copytree(out, work)
        damage(sorted((work / "parts").glob("*.parquet")))
        rc, _o, err = _cli_capture(
            ["sweep", str(spec), "--out", str(work), "--quiet", "--no-plots", "--workers", "1"]
        )
        if "Traceback" in err:
            record(parts_group, name, TRACEBACK, err.strip().splitlines()[-1])
            return
        if rc != 0:
            record(parts_group, name, LOST, f"rerun exit {rc}: {err.strip()[-160:]}")
            return
        table = (
            pd.read_parquet(work / "trials.parquet")
            .sort_values(["point", "trial"])
            .reset_index(drop=True)
        )
        dup = table.duplicated(["point", "trial"]).any()
        same = (
            len(table) == len(reference)
            and np.allclose(
                table["final_order_parameter"].to_numpy(float),
                reference["final_order_parameter"].to_numpy(float),
                equal_nan=True,
            )
            if "final_order_parameter" in table
            else len(table) == len(reference)
        )
        if dup or not same:
            record(
                parts_group,
                name,
                SILENT,
                f"rows {len(table)} vs {len(reference)}, duplicated={dup}",
            )
        elif expect_line and "sweep:" not in err:
            record(parts_group, name, SILENT, "recomputed without saying so")
        else:
            record(parts_group, name, CORRECT, err.strip().splitlines()[0] if err.strip() else "")

    def truncate(ps):
        ps[0].write_bytes(ps[0].read_bytes()[:50])

    def garbage(ps):
        ps[1].write_bytes(os.urandom(500))

    def zero(ps):
        ps[0].write_bytes(b"")

    def dup_part(ps):
        shutil.copy(ps[0], ps[0].with_name(ps[0].name.replace("part-", "part-0")))

    def swap(ps):
        a, b = ps[0].read_bytes(), ps[1].read_bytes()
        ps[0].write_bytes(b)
        ps[1].write_bytes(a)

    def folder(ps):
        ps[0].unlink()
        ps[0].mkdir()

    def dangling(ps):
        ps[0].unlink()
        ps[0].symlink_to(ps[0].with_name("nowhere"))

    def stray(ps):
        (ps[0].parent / "notes.txt").write_text("mine")

    def rename_bad(ps):
        ps[0].rename(ps[0].with_name("part-xyz.parquet"))

    def table_gone(ps):
        (ps[0].parent.parent / "trials.parquet").unlink()

    def table_corrupt(ps):
        (ps[0].parent.parent / "trials.parquet").write_bytes(b"garbage")

    def summary_corrupt(ps):
        (ps[0].parent.parent / "summary.json").write_text("{")

    def nan_column(ps):
        t = pd.read_parquet(ps[0])
        t[t.columns[-1]] = np.nan
        t.to_parquet(ps[0])

    def extra_row(ps):
        t = pd.read_parquet(ps[0])
        pd.concat([t, t.iloc[:1]]).to_parquet(ps[0])

    for name, fn, line in (
        ("part truncated", truncate, True),
        ("part random bytes", garbage, True),
        ("part empty", zero, True),
        ("part copied under another name", dup_part, False),
        ("two parts swapped", swap, True),
        ("part is a folder", folder, True),
        ("part a dangling symlink", dangling, True),
        ("stray file in parts/", stray, False),
        ("part with a bad name", rename_bad, False),
        ("trials.parquet deleted", table_gone, False),
        ("trials.parquet corrupt", table_corrupt, False),
        ("summary.json corrupt", summary_corrupt, False),
        ("part column set to NaN", nan_column, True),
        ("part with a duplicated row", extra_row, True),
    ):
        damaged(name, fn, expect_line=line)
    del parts


def _spec_points(load: Any, path: Path) -> Any:
    spec = load(path)
    points = spec.points()
    for point in points:
        spec.point_config(point)
    return points


def _cli_capture(argv: list[str]) -> tuple[int, str, str]:
    from circform.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with warnings_quiet(), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(argv)
        except SystemExit as exc:
            rc = exc.code if isinstance(exc.code, int) else 2
        except BaseException:  # noqa: BLE001
            traceback.print_exc(file=err)
            rc = -1
    return rc, out.getvalue(), err.getvalue()


# -- processes: signals, pipes -------------------------------------------------------------------


def _children_of(pid: int) -> set[int]:
    found = set()
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            stat = (proc / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == pid:
            found.add(int(proc.name))
    return found


def _descendants(pid: int) -> set[int]:
    out, todo = set(), [pid]
    while todo:
        kids = _children_of(todo.pop())
        out |= kids
        todo.extend(kids)
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _default_stop_signals() -> None:
    """``preexec_fn`` of the signal cases: the stop signals' default dispositions, as a command
    typed at an interactive shell gets them. A campaign started under ``nohup`` or in the
    background of a script inherits SIGHUP / SIGINT ignored, and circform rightly keeps an
    inherited ignore (:func:`circform.stop.handling`): those cases would then report a run
    that did not stop (seen: both cases failed their 60 s wait under ``nohup ... &``)."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)


def processes(tmp: Path) -> None:
    group = "signals and pipes"
    py = sys.executable
    cli = [py, "-m", "circform.cli.main"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cfg = tmp / "long.toml"
    cfg.write_text(
        long_run_toml(n=6, t_final=20000.0, extra="[sensing]\nkind = 'bearing'\nnoise_deg = 1.0\n")
    )
    # pipes
    for name, argv in (
        ("analyze ring --json | head -c 10", [*cli, "analyze", "ring", "--json"]),
        ("analyze ring | head -c 10", [*cli, "analyze", "ring"]),
        ("--help | head -c 10", [*cli, "--help"]),
        ("run --help | head -c 10", [*cli, "run", "--help"]),
    ):
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
        proc.stdout.read(10)
        proc.stdout.close()
        err = proc.stderr.read().decode(errors="replace")
        rc = proc.wait(timeout=120)
        if "Traceback" in err or "Exception ignored" in err:
            record(group, name, TRACEBACK, err.strip().splitlines()[-1])
        else:
            record(group, name, CORRECT, f"exit {rc}")
    # stdout closed before start
    proc = subprocess.run(
        [*cli, "analyze", "ring", "--json"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=env,
        stdin=subprocess.DEVNULL,
        timeout=120,
        preexec_fn=lambda: os.close(1),
    )
    err = proc.stderr.decode(errors="replace")
    record(
        group,
        "analyze ring with stdout closed",
        TRACEBACK if "Traceback" in err else CORRECT,
        f"exit {proc.returncode} {err.strip()[-120:]}",
    )
    # signals mid-run
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        out = tmp / f"sig-{sig.name}"
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir()
        (out / "summary.json").write_text('{"earlier": true}')
        proc = subprocess.Popen(
            [*cli, "run", str(cfg), "--out", str(out), "--no-plots"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=env,
            preexec_fn=_default_stop_signals,
        )
        _wait_for_staging(out, proc)
        proc.send_signal(sig)
        try:
            rc = proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            rc = proc.wait()
            record(group, f"run {sig.name} mid-run", LEAK, "did not stop within 60 s")
            continue
        err = proc.stderr.read().decode(errors="replace")
        leftovers = [p.name for p in out.iterdir()]
        earlier = (out / "summary.json").read_text() == '{"earlier": true}'
        if "Traceback" in err:
            record(group, f"run {sig.name} mid-run", TRACEBACK, err.strip().splitlines()[-1])
        elif not earlier or leftovers != ["summary.json"]:
            record(
                group,
                f"run {sig.name} mid-run",
                LOST,
                f"folder now {leftovers}, earlier summary kept={earlier}",
            )
        else:
            record(group, f"run {sig.name} mid-run", CORRECT, f"exit {rc}; {err.strip()[-80:]}")
    # sweep: signals mid-sweep, workers must die
    spec = tmp / "sig-sweep.toml"
    spec.write_text(
        SWEEP_BASE.format(
            sweep='name = "s"\nseed = 1\ntrials = 8\nchunk = 1\n'
            '[sweep.grid]\n"law.kappa" = [0.1, 0.2]\n'
        )
        .replace("t_final = 4.0", "t_final = 3000.0")
        .replace("dt = 0.2", "dt = 0.05")
    )
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        out = tmp / f"sweep-sig-{sig.name}"
        shutil.rmtree(out, ignore_errors=True)
        proc = subprocess.Popen(
            [
                *cli,
                "sweep",
                str(spec),
                "--out",
                str(out),
                "--quiet",
                "--workers",
                "2",
                "--no-plots",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=env,
            start_new_session=True,
            preexec_fn=_default_stop_signals,
        )
        kids: set[int] = set()
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and len(kids) < 2 and proc.poll() is None:
            kids |= _descendants(proc.pid)
            time.sleep(0.2)
        proc.send_signal(sig)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(_alive(k) for k in kids):
            time.sleep(0.2)
        alive = [k for k in kids if _alive(k)]
        for k in alive:
            with contextlib.suppress(ProcessLookupError):
                os.kill(k, signal.SIGKILL)
        err = proc.stderr.read().decode(errors="replace")
        if alive:
            record(
                group,
                f"sweep {sig.name} mid-sweep",
                LEAK,
                f"{len(alive)} of {len(kids)} workers alive 10 s later",
            )
        elif "Traceback" in err and sig != signal.SIGKILL:
            record(group, f"sweep {sig.name} mid-sweep", TRACEBACK, err.strip().splitlines()[-1])
        else:
            record(group, f"sweep {sig.name} mid-sweep", CORRECT, f"{len(kids)} workers gone")
    # FIFO as config (must not block)
    fifo = tmp / "fifo2"
    if not fifo.exists():
        os.mkfifo(fifo)
    try:
        proc = subprocess.run(
            [*cli, "run", str(fifo), "--out", str(tmp / "f")],
            capture_output=True,
            timeout=60,
            env=env,
        )
        classify_cli(
            group,
            "run FIFO config (subprocess)",
            proc.returncode,
            proc.stdout.decode(),
            proc.stderr.decode(),
            ("fifo2",),
            None,
        )
    except subprocess.TimeoutExpired:
        record(group, "run FIFO config (subprocess)", LEAK, "blocked 60 s")
    # non-UTF-8 argument bytes
    proc = subprocess.run(
        [*cli.__iter__(), "run", os.fsdecode(b"/tmp/\xff\xfe.toml"), "--out", str(tmp / "f")],
        capture_output=True,
        timeout=60,
        env=env,
    )
    classify_cli(
        group,
        "run non-UTF-8 path bytes",
        proc.returncode,
        proc.stdout.decode(),
        proc.stderr.decode(errors="replace"),
        ("toml",),
        None,
    )
    # LANG=C with a non-ASCII path
    path = tmp / "ünï.toml"
    path.write_text(cfg.read_text().replace("20000.0", "1.0"))
    proc = subprocess.run(
        [*cli, "run", str(path), "--out", str(tmp / "ünï-out"), "--no-plots", "--quiet"],
        capture_output=True,
        timeout=120,
        env={**env, "LANG": "C", "LC_ALL": "C"},
    )
    err = proc.stderr.decode(errors="replace")
    record(
        group,
        "run non-ASCII path under LANG=C",
        TRACEBACK if "Traceback" in err else (CORRECT if proc.returncode == 0 else SILENT),
        f"exit {proc.returncode} {err.strip()[-100:]}",
    )


def _wait_for_staging(out: Path, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if any(p.name.startswith(".circform-staging") for p in out.iterdir()):
            time.sleep(1.0)  # inside the simulation
            return
        time.sleep(0.1)


# -- sweep plots (atomic) ------------------------------------------------------------------------


def sweep_outputs(tmp: Path) -> None:
    """A sweep's figures: written atomically (no half-written PNG if the plot step fails)."""
    group = "sweep outputs"
    from circform.sweep import plots as sweep_plots

    spec = tmp / "plot-sweep.toml"
    spec.write_text(
        SWEEP_BASE.format(
            sweep='name = "s"\nseed = 1\ntrials = 2\nchunk = 2\n[sweep.grid]\n"robots.n" = [3, 4]\n'
        )
    )
    out = tmp / "plot-out"
    rc, _o, err = _cli_capture(["sweep", str(spec), "--out", str(out), "--quiet", "--workers", "1"])
    pngs = sorted(out.rglob("*.png"))
    if rc != 0 or not pngs:
        record(group, "sweep writes plots", SILENT, f"exit {rc}, pngs {pngs} {err[-120:]}")
        return
    before = {p.name: p.read_bytes() for p in pngs}
    import matplotlib.figure

    real = matplotlib.figure.Figure.savefig

    def failing(self, fname, *a, **k):
        if hasattr(fname, "write"):
            fname.write(b"\x89PNG half")
        else:
            Path(fname).write_bytes(b"\x89PNG half")
        raise OSError(28, "No space left on device (simulated)")

    matplotlib.figure.Figure.savefig = failing
    try:
        rc, _o, err = _cli_capture(
            ["sweep", str(spec), "--out", str(out), "--quiet", "--workers", "1"]
        )
    finally:
        matplotlib.figure.Figure.savefig = real
    after = {p.name: p.read_bytes() for p in out.rglob("*.png")}
    half = [n for n, b in after.items() if b == b"\x89PNG half"]
    stray = [p.name for p in out.rglob("*") if p.name.startswith(".") and "tmp" in p.name]
    if "Traceback" in err:
        record(group, "disk full while plotting a sweep", TRACEBACK, err.strip().splitlines()[-1])
    elif half or stray or after != before:
        record(
            group, "disk full while plotting a sweep", LOST, f"half-written {half}, stray {stray}"
        )
    else:
        record(
            group,
            "disk full while plotting a sweep",
            CLEAR if rc == 2 else CORRECT,
            err.strip()[-120:],
        )
    del sweep_plots


# -- report ------------------------------------------------------------------------------------


def report(show: str) -> int:
    by_group: dict[str, Counter] = {}
    for r in RESULTS:
        by_group.setdefault(r.group, Counter())[r.outcome] += 1
    cols = [CLEAR, CORRECT, *FAILURES]
    head = f"{'class':<22} {'tried':>6} " + " ".join(f"{c:>14}" for c in cols)
    print(head)
    print("-" * len(head))
    total = Counter()
    for group, counts in by_group.items():
        total.update(counts)
        n = sum(counts.values())
        print(f"{group:<22} {n:>6} " + " ".join(f"{counts[c]:>14}" for c in cols))
    print("-" * len(head))
    n = sum(total.values())
    print(f"{'all':<22} {n:>6} " + " ".join(f"{total[c]:>14}" for c in cols))
    failing = [r for r in RESULTS if r.outcome in FAILURES]
    print(f"\n{len(failing)} failing of {n} ({100 * len(failing) / max(n, 1):.1f}%)")
    for r in RESULTS:
        if r.outcome in FAILURES or show == "all":
            print(f"  [{r.outcome}] {r.group}: {r.name} -- {r.detail}")
    return 1 if failing else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="skip the subprocess cases")
    parser.add_argument("--show", choices=("failing", "all"), default="failing")
    parser.add_argument("--only", default=None, help="run only groups whose function name has this")
    args = parser.parse_args()
    os.environ.setdefault("MPLBACKEND", "Agg")
    # a case that allocates without bound must fail here (MemoryError), not wake the OOM killer
    soft = int(os.environ.get("HOSTILE_MEMORY_GB", "6")) * 2**30
    resource.setrlimit(resource.RLIMIT_AS, (soft, resource.getrlimit(resource.RLIMIT_AS)[1]))
    tmp = Path(tempfile.mkdtemp(prefix="circform-hostile-"))
    home = tmp / "cwd"  # `--out ''` and relative paths land here, never in the caller's folder
    home.mkdir()
    os.chdir(home)
    steps: list[tuple[str, Callable[[], None]]] = [
        ("config_fields", lambda: config_fields(args.quick)),
        ("config_cross", config_cross),
        ("overrides", lambda: overrides(tmp)),
        ("cli_args", lambda: cli_args(tmp)),
        ("api", lambda: api(tmp)),
        ("files", lambda: files(tmp)),
        ("sweeps", lambda: sweeps(tmp)),
        ("sweep_outputs", lambda: sweep_outputs(tmp)),
    ]
    if not args.quick:
        steps.append(("processes", lambda: processes(tmp)))
    try:
        (tmp / "base.toml").write_text(
            "[robots]\nn = 4\nv = 0.2\n[law]\nkind = 'bearing_only'\nomega0 = 0.2\n"
            "kappa = 0.1\n[sim]\nintegrator = 'sampled'\ndt = 0.1\nt_final = 1.0\n"
            "backend = 'numpy'\n"
        )
        for name, step in steps:
            if args.only and args.only not in name:
                continue
            start = time.monotonic()
            step()
            print(f"# {name}: {time.monotonic() - start:.1f} s", file=sys.stderr)
    finally:
        for p in tmp.rglob("*"):
            with contextlib.suppress(OSError):
                if p.is_dir() and not p.is_symlink():
                    p.chmod(0o755)
        shutil.rmtree(tmp, ignore_errors=True)
    return report(args.show)


if __name__ == "__main__":
    sys.exit(main())
