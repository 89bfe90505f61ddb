import json
import subprocess
import sys

import numpy as np
import pytest

from circform.analysis.summary import SUMMARY_KEYS
from circform.cli.main import main
from circform.config import RunConfig
from circform.errors import ConfigError

from .config_text import run_toml
from .conftest import PAPER, ROOT

MINIMAL = run_toml(kappa=0.08, integrator=None, dt=None, t_final=5.0, backend=None)


def write(tmp_path, text, name="c.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_defaults_and_round_trip(tmp_path):
    cfg = RunConfig.from_toml(write(tmp_path, MINIMAL))
    assert cfg.section("graph")["kind"] == "complete"
    assert cfg.section("sim")["integrator"] == "sampled"
    again = RunConfig.from_dict(cfg.to_dict())
    assert again.to_dict() == cfg.to_dict()
    assert cfg.initial_states().shape == (1, 4, 3)


def test_overrides_are_validated():
    cfg = RunConfig.from_toml(PAPER / "fig9.toml")
    assert cfg.with_overrides({"robots.n": 7}).make_graph().n == 7
    assert cfg.resolved_d0() == pytest.approx(2 * np.sin(2 * np.pi / 5))
    with pytest.raises(ConfigError, match="law.kappa"):
        cfg.with_overrides({"law.kappa": -1.0})
    with pytest.raises(ConfigError, match="law.gain"):
        cfg.with_overrides({"law.gain": 1.0})
    with pytest.raises(ConfigError, match="section.key"):
        cfg.with_overrides({"kappa": 1.0})


@pytest.mark.parametrize(
    "patch, field",
    [
        (("kappa = 0.08", "kappa = 0.08\ngain = 2"), "law.gain"),
        (("[sim]", "[simulation]\nx = 1\n[sim]"), "simulation"),
        (("kappa = 0.08", "kappa = -0.08"), "law.kappa"),
        (("n = 4", "n = 1"), "robots.n"),
        (("n = 4", 'n = "four"'), "robots.n"),
        (("t_final = 5.0", "t_final = 5.0\ndt = 0"), "sim.dt"),
        (("omega0 = 0.2", "omega0 = 0"), "law.omega0"),
        (('kind = "bearing_only"', 'kind = "magic"'), "law.kind"),
        (('kind = "bearing_only"', 'kind = "bearing_avoidance"'), "law.kappa_s"),
        (("[sim]", '[sensing]\nkind = "lidar"\n[sim]'), "sensing.kind"),
        (("[sim]", "[sensing]\nnoise = 1\n[sim]"), "sensing.noise"),
        (("[sim]", "[init]\nstates = [[0, 0, 0], [1, 1, 1]]\n[sim]"), "init.states"),
        (("[sim]", '[graph]\nkind = "edges"\nedges = [[0, 9]]\n[sim]'), "graph.edges"),
    ],
)
def test_bad_config_names_the_field(tmp_path, patch, field):
    path = write(tmp_path, MINIMAL.replace(*patch))
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        cfg = RunConfig.from_toml(path)
        cfg.make_sensor()
        cfg.make_graph()
        cfg.initial_states()


def test_profile_lies_underneath(tmp_path):
    write(tmp_path, "[robots]\nv = 0.2\nomega_max = 1.5\n", "profile.toml")
    text = MINIMAL.replace("v = 0.2", 'profile = "profile.toml"')
    cfg = RunConfig.from_toml(write(tmp_path, text))
    assert cfg.section("robots")["omega_max"] == 1.5 and cfg.section("robots")["v"] == 0.2
    bad = MINIMAL.replace("v = 0.2", 'profile = "nope.toml"')
    with pytest.raises(ConfigError, match="robots.profile"):
        RunConfig.from_toml(write(tmp_path, bad))


def test_cli_run_writes_results(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["run", str(PAPER / "fig8.toml"), "--out", str(out), "--set", "sim.t_final=30"])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert tuple(summary) == SUMMARY_KEYS
    assert summary["n"] == 5 and summary["graph"] == "complete" and summary["steps"] == 300
    for name in ("trajectory.npz", "paths.png", "metrics.png", "energy.png"):
        assert (out / name).stat().st_size > 0
    assert "converged=" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, needle",
    [
        (["run", "missing.toml", "--out", "o"], "no such file"),
        (["run", "{good}", "--out", "o", "--set", "law.kappa"], "section.key=value"),
        (["run", "{bad}", "--out", "o"], "law.gain"),
        (["run", "{good}", "--out", "o", "--set", "law.kappa=-1"], "law.kappa"),
        (["paper", "--configs", "nowhere", "--out", "o"], "fig6.toml"),
    ],
)
def test_cli_user_errors_exit_2_with_one_line(tmp_path, args, needle):
    bad = write(tmp_path, MINIMAL.replace("kappa = 0.08", "kappa = 0.08\ngain = 2"), "bad.toml")
    good = write(tmp_path, MINIMAL, "good.toml")
    args = [a.format(bad=bad, good=good) for a in args]
    proc = subprocess.run(
        [sys.executable, "-m", "circform.cli.main", *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("circform: error:"), proc.stderr
    assert needle in lines[0]
    assert "Traceback" not in proc.stderr


def test_cli_help_explains_every_option():
    for argv in (["--help"], ["run", "--help"], ["paper", "--help"]):
        proc = subprocess.run(
            [sys.executable, "-m", "circform.cli.main", *argv], capture_output=True, text=True
        )
        assert proc.returncode == 0
        assert "usage: circform" in proc.stdout
    proc = subprocess.run(
        [sys.executable, "-m", "circform.cli.main", "run", "--help"],
        capture_output=True,
        text=True,
    )
    for option in ("--out", "--set", "--no-plots", "--quiet"):
        assert option in proc.stdout


def test_paper_command_prints_table(tmp_path, capsys):
    code = main(["paper", "--configs", str(PAPER), "--out", str(tmp_path), "--no-plots"])
    assert code == 0
    out = capsys.readouterr().out
    for name in ("fig6", "fig7", "fig8", "fig9"):
        assert name in out
    rows = json.loads((tmp_path / "table.json").read_text())
    assert [r["experiment"] for r in rows] == ["fig6", "fig8", "fig9", "fig7"]
    assert all(r["converged"] for r in rows[:3])
    assert rows[3]["same_initial_poses"]
    # Fig. 7(b)'s claim as measured: the energy of (21) rises, and the table says by how much
    rise = rows[1]["potential_energy_rise"]
    assert rows[1]["potential_energy_monotone"] is rise["monotone"] is False
    assert rows[3]["potential_energy_rise"] == rise
    assert "does NOT hold" in out and f"{100 * rise['rise_fraction']:.1f}%" in out
    assert rows[3]["peak_energy_no_avoidance"] > rows[3]["peak_energy_avoidance"]
    assert ROOT.exists()
