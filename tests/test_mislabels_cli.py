"""Identity errors where a user reads a run: ``circform run``'s printed line, and the run so far
that a stopped live view keeps.

``mislabeled=X%`` is the fraction of the seen neighbour slots that held another robot's
detection (``summary.json``'s ``mislabeled.fraction``), printed for cameras that can get an
identity wrong (``identity = "marker"`` or ``"associate"``) and for nothing else."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from circform.analysis.identities import slot_counts
from circform.cli.main import main
from circform.cli.run import percent
from circform.config import RunConfig, run_config
from circform.sim.observe import partial_trajectory
from circform.trajectory import Trajectory

from .conftest import PAPER, ROOT

RING = ROOT / "examples" / "cameras" / "ring_markers.toml"
FOV90 = ROOT / "examples" / "cameras" / "fov90.toml"
SHORT = ("--no-plots", "--quiet", "--set", "sim.t_final=20.0", "--set", "sim.record_every=2")


def _run_line(config, out, capsys, *overrides: str) -> tuple[str, dict]:
    sets = [arg for o in overrides for arg in ("--set", o)]
    status = main(["run", str(config), "--out", str(out), *SHORT, *sets])
    printed = capsys.readouterr()
    assert status in (0, 1), printed.err
    line = printed.out.strip().splitlines()[-1]
    summary = json.loads((out / "summary.json").read_text())
    return line, summary[0] if isinstance(summary, list) else summary


@pytest.mark.parametrize(
    ("overrides", "some_wrong"),
    [
        (("sensing.misid_rate=0.3",), True),  # marker misreads: many
        (("sensing.misid_rate=0.0",), False),  # markers read right: 0%, still printed
        (('sensing.identity="associate"', "sensing.misid_rate=0.0"), None),  # tracks
    ],
)
def test_run_line_shows_the_mislabelled_fraction_of_seen_slots(
    tmp_path, capsys, overrides, some_wrong
):
    """The printed fraction is the record's: mislabelled over seen slots, counted here from the
    saved bits of ``trajectory.npz``, over every robot and sample."""
    out = tmp_path / "run"
    line, summary = _run_line(RING, out, capsys, *overrides)
    traj = Trajectory.load(out / "trajectory.npz")
    seen, wrong = int(slot_counts(traj.seen).sum()), int(slot_counts(traj.mislabeled).sum())
    assert seen > 500  # 10 slots a sample, 101 samples, most seen by the omni camera
    assert summary["mislabeled"]["seen_slots"] == seen
    assert summary["mislabeled"]["mislabeled_slots"] == wrong
    assert f" mislabeled={percent(wrong / seen)} " in line
    shown = float(re.search(r" mislabeled=([0-9.]+)%", line).group(1))
    assert shown == pytest.approx(100.0 * wrong / seen, rel=0.05, abs=0.05)
    if some_wrong is True:  # 30% misreads: each is a neighbour slot holding another robot
        assert 0.15 < wrong / seen < 0.45 and shown > 10.0
    elif some_wrong is False:
        assert wrong == 0 and " mislabeled=0% " in line


@pytest.mark.parametrize(
    ("config", "overrides"),
    [
        (
            RING,
            ('sensing.identity="identified"', "sensing.misid_rate=0.0"),
        ),  # the true identities: nothing to get wrong
        (FOV90, ()),  # pursuit on the complete graph, identified detections
        (PAPER / "fig6.toml", ('sensing.kind="bearing"', "sensing.fov_deg=150.0")),  # no camera
    ],
)
def test_run_line_says_nothing_of_identities_that_cannot_be_wrong(
    tmp_path, capsys, config, overrides
):
    line, summary = _run_line(config, tmp_path / "run", capsys, *overrides)
    assert summary["mislabeled"] is None
    assert "mislabeled" not in line and "converged=" in line


def test_percent_never_rounds_a_rare_error_to_zero():
    assert percent(None) == "-"
    assert percent(0.0) == "0%"
    assert percent(0.017) == "1.7%"
    assert percent(0.00031) == "0.031%"
    assert percent(1.0 / 7200) == "0.014%"
    assert percent(1.0) == "100.0%"


def test_a_run_stopped_mid_way_keeps_the_identity_record_of_the_samples_so_far():
    """A live view keeps the samples it was handed; stopped at sample 30 (an observer raising
    KeyboardInterrupt there: an event, not a clock), the run so far it builds carries the same
    ``seen`` and ``mislabeled`` bits as the whole run's first 31 samples, and its summary counts
    them."""
    cfg = RunConfig.from_toml(RING).with_overrides(
        {"sim.t_final": 10.0, "sim.record_every": 1, "sensing.misid_rate": 0.3}
    )
    whole = run_config(cfg, observer=lambda s: None)  # the observable (reference) loop
    kept: list = []

    def observer(sample) -> None:
        kept.append(sample)
        if sample.index == 30:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_config(cfg, observer=observer)
    so_far = partial_trajectory(kept, whole.config, "interrupted at t = 3 s")
    assert len(so_far.t) == 31 and whole.mislabeled is not None
    np.testing.assert_array_equal(so_far.seen, whole.seen[:, :31])
    np.testing.assert_array_equal(so_far.mislabeled, whole.mislabeled[:, :31])
    record = so_far.summary()["mislabeled"]
    assert record["mislabeled_slots"] == int(slot_counts(whole.mislabeled[:, :31]).sum()) > 0
    assert record["seen_slots"] == int(slot_counts(whole.seen[:, :31]).sum())
