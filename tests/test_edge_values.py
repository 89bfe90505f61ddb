"""Config and API values at the edges (issue 10): NumPy scalars are numbers, wrong types are one
clear error, config files are read safely, and runs too large to finish are refused up front."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from circform import budget
from circform.config_files import MAX_CONFIG_BYTES, read_profile, read_toml_file
from circform.errors import (
    ConfigError,
    ConfigTypeError,
    as_int,
    as_number,
    require_finite,
    require_limit,
    require_positive,
    require_protocol,
)

from .test_config_cli import MINIMAL

NUMBERS = [1.5, 2, np.float32(1.5), np.float64(1.5), np.int64(3), np.int32(3), np.uint8(4),
           np.float16(0.5), np.array(1.5), np.array(3)]  # fmt: skip
NOT_NUMBERS = [None, "1.5", True, np.bool_(True), [1.0], (1.0,), {"a": 1}, 1j, np.complex128(1),
               np.array([1.0, 2.0]), object()]  # fmt: skip


@pytest.mark.parametrize("value", NUMBERS)
def test_numpy_scalars_are_numbers(value):
    assert as_number("f", value) == float(value)
    assert require_positive("f", value) == float(value)
    assert require_finite("f", value) == float(value)
    assert require_limit("omega_max", value) == float(value)


@pytest.mark.parametrize("value", NOT_NUMBERS)
def test_non_numbers_are_type_errors_naming_the_field(value):
    for check in (as_number, require_positive, require_finite, require_limit):
        with pytest.raises(ConfigTypeError, match=r"^omega_max: got .*expected a real number"):
            check("omega_max", value)
    assert issubclass(ConfigTypeError, TypeError) and issubclass(ConfigTypeError, ValueError)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, np.float32("nan"), -1.0, 0.0])
def test_bad_values_say_what_is_allowed(value):
    with pytest.raises(ConfigError, match="finite number > 0"):
        require_positive("dt", value)
    if value == 0.0:
        assert require_positive("dt", value, allow_zero=True) == 0.0


def test_limits_take_inf_but_not_nan():
    assert require_limit("omega_max", np.float32("inf")) == math.inf
    for bad in (math.nan, 0, -2.0):
        with pytest.raises(ConfigError, match="inf for no limit"):
            require_limit("omega_max", bad)


def test_integers():
    assert as_int("n", np.int64(5), minimum=2) == 5
    assert type(as_int("n", np.uint16(7))) is int
    for bad in (2.0, np.float64(2.0), "3", True, None, 2.5):
        with pytest.raises(ConfigTypeError, match="expected an integer"):
            as_int("robots.n", bad)
    with pytest.raises(ConfigError, match=">= 2"):
        as_int("robots.n", 1, minimum=2)
    with pytest.raises(ConfigError, match="<= 9223372036854775807"):
        as_int("robots.n", 2**80)
    with pytest.raises(ConfigError, match="beyond the range of a float"):
        as_number("sim.t_final", 10**400)


def test_protocols():
    class Law:
        needs_range = False

        def __call__(self, meas):
            return meas

    assert isinstance(require_protocol("law", Law(), ("needs_range", "__call__"), "a law"), Law)
    for bad, words in ((None, "not a NoneType"), ("bearing_only", r"not a str \(it has no")):
        with pytest.raises(ConfigTypeError, match=words):
            require_protocol("law", bad, ("needs_range", "__call__"), "a law")


def test_long_values_are_shortened_in_messages():
    with pytest.raises(ConfigTypeError) as info:
        as_number("init.states", list(range(10_000)))
    assert len(str(info.value)) < 200


# -- config files --------------------------------------------------------------------------------


def test_config_files_that_cannot_be_read(tmp_path):
    (tmp_path / "folder.toml").mkdir()
    os.mkfifo(tmp_path / "fifo.toml")
    (tmp_path / "latin1.toml").write_bytes(b'name = "caf\xe9"\n')
    (tmp_path / "bad.toml").write_text("[robots\nn = 3\n")
    (tmp_path / "big.toml").write_bytes(b"#" * (MAX_CONFIG_BYTES + 1))
    (tmp_path / "file").write_text("")
    cases = [
        (tmp_path / "nope.toml", "no such file"),
        (tmp_path / "file" / "c.toml", "no such file"),
        (tmp_path / "folder.toml", "is a folder"),
        (tmp_path / "fifo.toml", "not a regular file"),
        (Path("/dev/zero"), "not a regular file"),
        (tmp_path / "latin1.toml", "not UTF-8 text (byte 0xe9 at offset 11)"),
        (tmp_path / "bad.toml", "not valid TOML"),
        (tmp_path / "big.toml", "larger than 4 MiB"),
    ]
    for path, words in cases:
        with pytest.raises(ConfigError) as info:
            read_toml_file(path)
        message = str(info.value)
        assert message.startswith(f"config: got '{path}'") and words in message, message
    with pytest.raises(ConfigError, match="expected a file path"):
        read_toml_file(3)


def test_what_a_profile_may_name(tmp_path):
    paper, robots = tmp_path / "proj" / "paper", tmp_path / "proj" / "robots"
    paper.mkdir(parents=True)
    robots.mkdir()
    (robots / "r.toml").write_text('[robots]\nv = 0.2\n[sensing]\nkind = "ideal"\n')
    (robots / "self.toml").write_text('[robots]\nprofile = "self.toml"\n')
    (robots / "law.toml").write_text('[law]\nkind = "bearing_only"\n')
    (robots / "notable.toml").write_text("sensing = 3\n")
    (tmp_path / "outside.toml").write_text("[robots]\nv = 0.2\n")
    (robots / "link.toml").symlink_to(tmp_path / "outside.toml")
    path, data = read_profile("../robots/r.toml", paper)
    assert path == (robots / "r.toml").resolve() and data["robots"]["v"] == 0.2
    for profile, words in (
        ("/etc/passwd.toml", "relative"),
        ("~/x.toml", "relative"),
        ("../robots/r.txt", ".toml"),
        ("../../outside.toml", "outside"),
        ("../robots/link.toml", "outside"),
        ("../robots/self.toml", "profiles do not nest"),
        ("../robots/law.toml", "it has [law]"),
        ("../robots/notable.toml", "expected a table"),
        ("../robots/missing.toml", "no such file"),
        ("", "relative path"),
        (3, "relative path"),
    ):
        with pytest.raises(ConfigError, match=words.replace("[", r"\[")):
            read_profile(profile, paper)


# -- size guards ----------------------------------------------------------------------------------


def test_estimates_grow_with_the_run():
    small = budget.estimate_run(batch=1, n=5, degree=4, dt=0.1, t_final=200.0)
    assert small.steps == 2000 and small.samples == 2002
    assert small.memory_bytes < 2e6 and small.time_s < 1.0
    long = budget.estimate_run(batch=1, n=5, degree=4, dt=0.1, t_final=1e9)
    assert long.steps == 10**10
    assert long.memory_bytes > 1e12  # the records alone: 1e10 samples x 5 robots x 44 B
    rk4 = budget.estimate_run(batch=1, n=5, degree=4, dt=0.1, t_final=200.0, integrator="rk4")
    assert rk4.evaluations == 4 * small.evaluations
    compiled = budget.estimate_run(batch=1, n=10**6, degree=10**6 - 1, dt=0.1, t_final=1.0,
                                   compiled=True, record_every=10)  # fmt: skip
    assert compiled.memory_bytes < 1e9 and compiled.time_s > 4000


def test_runs_beyond_the_limits_are_refused_with_the_estimate_and_the_override(monkeypatch):
    limits = budget.Limits(memory_bytes=8 * budget.GIB, time_s=3600.0)
    huge = budget.estimate_run(batch=1, n=10**6, degree=10**6 - 1, dt=0.1, t_final=200.0)
    with pytest.raises(ConfigError) as info:
        budget.check_estimate(huge, limits)
    message = str(info.value)
    assert message.startswith("sim: got '2,000 steps of 999,999,000,000 neighbour slots'")
    for words in ("TiB", "memory limit 8 GiB", "time limit 1 h", "sim.memory_limit_gb",
                  "CIRCFORM_TIME_LIMIT_S"):  # fmt: skip
        assert words in message
    ok = budget.estimate_run(batch=1, n=5, degree=4, dt=0.1, t_final=200.0)
    assert budget.check_estimate(ok, limits) is ok
    monkeypatch.setenv("CIRCFORM_TIME_LIMIT_S", "inf")
    monkeypatch.setenv("CIRCFORM_MEMORY_LIMIT_GB", "inf")
    budget.check_estimate(huge, budget.Limits.default())
    monkeypatch.setenv("CIRCFORM_TIME_LIMIT_S", "soon")
    with pytest.raises(ConfigError, match="CIRCFORM_TIME_LIMIT_S: got 'soon'"):
        budget.Limits.default()
    monkeypatch.delenv("CIRCFORM_TIME_LIMIT_S")
    with pytest.raises(ConfigError, match="sim.memory_limit_gb"):
        budget.Limits.default(memory_gb=-1)


PAPER = Path(__file__).resolve().parents[1] / "examples" / "paper"


@pytest.mark.parametrize(
    ("override", "words"),
    [
        ("sim.t_final=1e9", "TiB"),  # the 74 GiB record schedule of issue 10 and far more
        ("robots.n=1000000", "time limit"),
        ("sim.dt=1e-12", "days"),
        ("sim.record_every=1", None),  # fine: runs
    ],
)
def test_cli_refuses_runs_that_cannot_finish(tmp_path, capsys, monkeypatch, override, words):
    from circform.cli import run as run_cli
    from circform.cli.main import main

    ran = []
    monkeypatch.setattr(run_cli, "run_config", lambda *a, **k: ran.append(1) or _Stop())
    argv = ["run", str(PAPER / "fig8.toml"), "--out", str(tmp_path / "o"), "--no-plots",
            "--quiet", "--set", override]  # fmt: skip
    if words is None:
        with pytest.raises(_StopError):
            main(argv)
        assert ran == [1]
        return
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("circform: error: sim: got ")
    assert words in err and "raise it" in err
    assert ran == [] and not (tmp_path / "o").exists()


class _StopError(Exception):
    pass


def _Stop():
    raise _StopError


# -- configs: one clear error per bad value ----------------------------------------------------


def _config_error(tmp_path: Path, text: str | bytes, name: str = "c.toml") -> str:
    from circform.config import RunConfig

    path = tmp_path / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(ConfigError) as info:
        RunConfig.from_toml(path)
    return str(info.value)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("sensing = 3\n" + MINIMAL, "sensing: got 3; expected a table"),
        ('sensing = "bearing"\n' + MINIMAL, "sensing: got 'bearing'; expected a table"),
        ("plant = []\n" + MINIMAL, "plant: got []; expected a table"),
        ("graph = 1.5\n" + MINIMAL, "graph: got 1.5; expected a table"),
        ("output = 1\n" + MINIMAL, "output: got 1; expected a table"),
        (MINIMAL + '[sensing]\nkind = ["bearing"]\n', "sensing.kind: got ['bearing']; allowed"),
        (MINIMAL + "[actuation]\nkind = {a = 1}\n", "actuation.kind: got {'a': 1}; allowed"),
        (MINIMAL + '[sensing]\nkind = "bearing"\nnoise_deg = "x"\n', "sensing.noise_deg"),
        (MINIMAL.replace("n = 4", "n = 100000000000000000000"), "robots.n: got 1000000"),
        (MINIMAL.replace("n = 4", "n = 4.0"), "robots.n: got 4.0; expected an integer"),
        (MINIMAL.replace("t_final = 5.0", "t_final = 1e400"), "sim.t_final: got inf"),
        (MINIMAL + '[graph]\nkind = "complete"\nedges = [[0, 1]]\n', "graph.edges"),
        (MINIMAL + '[graph]\nkind = "edges"\nedges = [[0, 1], [1, 2.0]]\n', "graph.edges[1]"),
        (MINIMAL + '[graph]\nkind = "edges"\nedges = [[0, 1.5]]\n', "must be integers"),
        (MINIMAL + '[graph]\nkind = "edges"\nedges = [[true, 1]]\n', "must be integers"),
        (MINIMAL + "[output]\nsnapshots = ['a']\n", "output.snapshots[0]: got 'a'"),
        (MINIMAL + "[output]\nsnapshots = [-1.0]\n", "output.snapshots[0]: got -1.0"),
        (MINIMAL + "[sim]\n", "Cannot declare"),  # TOML's own error, with the file name
        (MINIMAL.replace("t_final = 5.0", "t_final = 1e9"), "TiB"),
        (MINIMAL.replace("t_final = 5.0", "t_final = 5.0\ndt = 1e-12"), "days"),
        (MINIMAL.replace("n = 4", "n = 1000000").replace("5.0", "200.0"), "time limit"),
    ],
)
def test_bad_configs_are_one_clear_error(tmp_path, text, words):
    message = _config_error(tmp_path, text)
    assert words in message, message
    assert "\n" not in message


AVOID = """[robots]
n = 4
v = 0.2
[law]
kind = "bearing_avoidance"
omega0 = 0.2
kappa = 0.08
kappa_s = 0.1
d0 = "balanced"
[sim]
t_final = 2.0
"""


def test_polygon_index_and_balanced_d0_without_neighbours(tmp_path):
    with_d = AVOID.replace('d0 = "balanced"', 'd0 = "balanced"\npolygon_d = -1')
    assert "law.polygon_d: got -1; must be an integer >= 1" in _config_error(tmp_path, with_d)
    lonely = AVOID + '[graph]\nkind = "edges"\nedges = [[0, 1]]\n'
    assert "robot 2 sees no neighbour" in _config_error(tmp_path, lonely)


def test_config_files_are_named_in_their_errors(tmp_path):
    assert "c.toml'; is not UTF-8 text (byte 0xe9" in _config_error(
        tmp_path, b'name = "caf\xe9"\n' + MINIMAL.encode()
    )
    from circform.config import RunConfig

    for bad in ("/dev/zero", tmp_path):
        with pytest.raises(ConfigError, match="not a regular file|is a folder"):
            RunConfig.from_toml(bad)


def test_profiles_in_configs(tmp_path):
    from circform.config import RunConfig

    robots = tmp_path / "robots"
    robots.mkdir()
    (robots / "r.toml").write_text("[robots]\nv = 0.3\n")
    (robots / "a.toml").write_text('[robots]\nprofile = "b.toml"\n')
    (robots / "b.toml").write_text('[robots]\nprofile = "a.toml"\n')
    run = MINIMAL.replace("[robots]\n", '[robots]\nprofile = "../robots/{}"\n').replace(
        "v = 0.2\n", ""
    )
    cfg_path = tmp_path / "runs" / "c.toml"
    cfg_path.parent.mkdir()
    cfg_path.write_text(run.format("r.toml"))
    cfg = RunConfig.from_toml(cfg_path)
    assert cfg.v == 0.3
    again = RunConfig.from_dict(cfg.to_dict())  # the round trip keeps the resolved profile
    assert again.to_dict() == cfg.to_dict()
    for name, words in (("a.toml", "do not nest"), ("../../etc/x.toml", "outside")):
        cfg_path.write_text(run.format(name))
        with pytest.raises(ConfigError, match=words):
            RunConfig.from_toml(cfg_path)
    with pytest.raises(ConfigError, match="robots.profile: .*name it in the file"):
        cfg.with_overrides({"robots.profile": "/etc/passwd"})


# -- simulate: wrong types, NumPy scalars, limits ----------------------------------------------


def _sim_kwargs(**changes):
    from circform.graphs import complete
    from circform.laws import BearingOnlyLaw

    kw = dict(graph=complete(4), law=BearingOnlyLaw(0.2, 0.1), v=0.2, dt=0.1, t_final=1.0,
              backend="numpy")  # fmt: skip
    kw.update(changes)
    return kw


X0 = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 1.0], [0.0, 1.0, 2.0], [1.0, 1.5, 3.0]])


def test_simulate_takes_numpy_scalars_wherever_a_number_goes():
    from circform.sim import simulate

    plain = simulate(X0, **_sim_kwargs(omega_max=1.5, record_every=2))
    numpy = simulate(
        X0,
        **_sim_kwargs(
            omega_max=np.float32(1.5),
            record_every=np.int64(2),
            v=np.float64(0.2),
            dt=np.float64(0.1),
            t_final=np.float32(1.0),
        ),
    )
    assert np.array_equal(plain.x, numpy.x)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"law": None}, "law"),
        ({"law": "bearing_only"}, "law"),
        ({"sensor": 3}, "sensor"),
        ({"actuator": "a"}, "actuator"),
        ({"plant": object()}, "plant"),
        ({"rng": 5}, "rng"),
        ({"graph": None}, "graph"),
        ({"omega_max": None}, "omega_max"),
        ({"v": "0.2"}, "v"),
        ({"record_every": 2.0}, "record_every"),
        ({"config": [1]}, "config"),
        ({"limits": 3}, "limits"),
    ],
)
def test_simulate_wrong_types_are_type_errors(change, field):
    from circform.sim import simulate

    with pytest.raises(TypeError) as info:
        simulate(X0, **_sim_kwargs(**change))
    assert isinstance(info.value, ConfigError) and str(info.value).startswith(f"{field}: got")


def test_simulate_refuses_beyond_its_limits():
    from circform.sim import simulate

    with pytest.raises(ConfigError, match="TiB"):
        simulate(X0, **_sim_kwargs(t_final=1e10))
    tight = budget.Limits(memory_bytes=1e3, time_s=math.inf)
    with pytest.raises(ConfigError, match="memory limit 1000 B"):
        simulate(X0, **_sim_kwargs(limits=tight))
    simulate(X0, **_sim_kwargs(limits=budget.Limits(math.inf, math.inf)))


def test_analyze_ring_flags_are_checked(capsys):
    from circform.cli.main import main

    for flag, value in (("--v", "inf"), ("--kappa", "nan"), ("--omega0", "nan")):
        assert main(["analyze", "ring", "--n", "3", flag, value]) == 2
        assert capsys.readouterr().err.startswith(f"circform: error: {flag}: got")


# -- compiled path: memory follows the trials run ---------------------------------------------


@pytest.mark.parametrize("batch", [1, 3, 33])
def test_compiled_records_only_the_trials_run(batch):
    import tracemalloc

    from circform.config import RunConfig
    from circform.sim import simulate

    cfg = RunConfig.from_toml(PAPER / "fig8.toml").with_overrides(
        {"sim.backend": "numba", "init.batch": batch}
    )
    x0, kw = cfg.initial_states(), cfg.simulate_kwargs()
    simulate(x0, **{**kw, "t_final": 0.5})  # compiled (or loaded from the cache) outside
    tracemalloc.start()
    try:
        traj = simulate(x0, **kw)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    records = traj.x.nbytes + traj.omega.nbytes + traj.n_visible.nbytes
    # 32 lanes per chunk are computed, but only the real trials are stored: before, a single
    # trial allocated 32 trials' records and a transposed copy (about 64 x `records`)
    assert peak < 2.5 * records + 2e6, (peak, records)
    alone = simulate(x0[-1:], **kw)
    assert np.array_equal(traj.x[-1], alone.x[0])  # a trial's bits do not depend on B


def test_api_values_are_checked_where_users_pass_them():
    from circform import graphs
    from circform.analysis import metrics
    from circform.errors import StateError
    from circform.sim import random_initial_states
    from circform.trajectory import Trajectory

    rng = np.random.default_rng(0)
    x = random_initial_states(rng, np.int64(2), np.int64(5), arena=np.float32(3.0))
    assert x.shape == (2, 5, 3)
    for kwargs, field in (({"batch": 2.5}, "init.batch"), ({"n": None}, "robots.n"),
                          ({"rng": None}, "rng")):  # fmt: skip
        args = {"rng": rng, "batch": 1, "n": 5} | kwargs
        with pytest.raises(ConfigTypeError, match=f"^{field}: got"):
            random_initial_states(args["rng"], args["batch"], args["n"], arena=3.0)
    bad = x.copy()
    bad[1, 3, 0] = np.nan
    for call in (
        lambda: metrics.center_spread(bad, 0.2, 0.2),
        lambda: metrics.min_pairwise_distance(bad),
        lambda: metrics.potential_energy(bad, graphs.complete(5), 1.0),
        lambda: metrics.convergence(np.arange(1.0), bad[:, None], v=0.2, omega0=0.2),
    ):
        with pytest.raises(StateError, match=r"x\[.*\]: got nan; every entry must be finite"):
            call()
    with pytest.raises(StateError, match=r"theta\[2\]: got inf"):
        metrics.order_parameter(np.array([0.0, 1.0, np.inf]))
    with pytest.raises(ConfigError, match="d0"):
        metrics.potential_energy(x, graphs.complete(5), np.nan)
    with pytest.raises(ConfigError, match=r"graph.adjacency\[0\]\[1\]: got .*2.5"):
        graphs.from_adjacency(np.array([[0, 2.5], [1, 0]]))
    with pytest.raises(ConfigTypeError, match="^path: got None"):
        Trajectory.load(None)
