"""Every command shown in README.md and docs/*.md runs as printed.

Commands are found, not listed: every line of a ``sh``/``bash``/``shell``/``console`` block and
every inline ```circform ...``` span of the prose, plus every ``python`` block that imports
circform (a program; other ``python`` blocks are API signatures). An inline span is a command
when it has an option or a file argument and no placeholder (``CONFIG``, ``DIR``, ``[--json]``,
``<x>``, ``...``); ```circform run``` alone names a command and is not run.

A document is read top to bottom, as a user would: its commands run in order, in one temporary
directory per document holding copies of ``examples/``, ``bench/`` and ``docs/`` (so relative
paths resolve, a command finds what an earlier one wrote, and nothing is written into the
repository), through ``bash`` with ``set -o pipefail``, with this venv's ``circform`` and
``python`` first on the ``PATH`` and ROS discovery on this host (a simulated-time launch claims a
free domain of its own). Each
must exit 0; its ``--out`` must exist afterwards; and the ``key=value`` words of the comment
lines printed under it in the docs (``# converged=True ...``; words, not numbers) must appear in
its output. :data:`EXTRA_CHECKS` check more of some commands. A block whose first line is
``# name.py`` (or ``.toml``, ...) is a file the reader saves: it is written into the directory
at its place in the document, not run.

The commands of :data:`LONG` run only with ``pytest -m benchmark`` (the README names them); in
the default suite their arguments are parsed by the real parser (``circform``) or ``--help``
(bench scripts) and the files they name must exist, and so for a command that reads what only a
long command wrote. ``make`` and ``pip`` lines are install steps, not run. A command that differs
only in its ``--out`` from one an earlier document ran (a sweep without ``--out`` counts as one
with its default) is not run again: where a later command of its document reads what it writes,
the outputs that earlier run wrote are copied in instead (as they were right after it ran; the
command is run when this document is tested alone). A ``--live`` command (paced to wall time,
its stream not checked here) runs for fewer simulated seconds and on a free port
(:data:`PACED`).
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC_FILES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHELL_LANGS = {"sh", "bash", "shell", "console"}
COPIED = ("examples", "bench", "docs")
HANG_GUARD_S = 900
"""Kill a command still running after this long (a hang guard, not a speed requirement)."""

LONG = (
    (r"^python bench/", "`python bench/...`", "a benchmark (minutes)"),
    (r"^circform analyze roa\b.*--trials 1000\b", "`circform analyze roa ... --trials 1000`",
     "10,000 trials with horizons up to 2100 s"),
    (r"^circform robustness\b", "`circform robustness`", "16 seeds x 4 impairments x 2 configs"),
    (r"^circform sweep .*--dask\b", "`--dask local`", "starts a Dask LocalCluster of processes"),
    (r"^circform sweep examples/sweeps/fig8_sensing_robustness\.toml",
     "`fig8_sensing_robustness.toml`", "a sweep of sensing impairments"),
    (r"^circform ros launch\b", "`circform ros launch`",
     "starts a ROS 2 graph of processes (tests/test_ros_*.py run launches)"),
    (r"^circform animate\b|--animate\b|--render\b",
     "video rendering (`circform animate`, `--animate`, `--render`)",
     "renders hundreds of frames"),
)  # fmt: skip
"""Commands run only with ``pytest -m benchmark``: (regex on the command, the name the README's
Development section gives it, why it is long)."""

NOT_RUN = (r"^make\b", r"^pip\b")
"""Install steps: shown in the docs, not run by this test."""

PACED = (
    (r"^circform run .*--live\b(?!.*--speed inf)", ("--set", "sim.t_final=20")),
    (r"^circform run .*--live\b(?!.*--port\b)", ("--port", "0")),
)
"""Changes to ``--live`` commands, whose streams nothing here checks (tests/test_scene_live.py
does): (regex, extra arguments). A ``--live --speed 20`` run of a 200 s config streams for 10
wall seconds whatever the machine; 20 simulated seconds exercise the same server, pacing and
exit. And the server listens on a free port (``--port 0``): on a shared machine another process
may hold the default 8765."""

PLACEHOLDER = re.compile(r"(^|[\s=/])[A-Z][A-Z0-9_]+\b|\[|<|\.\.\.|\bN\b")
EXPECTED = re.compile(r"\b([a-z_]+)=(True|False|[a-z_]+)(?=\s|$)")
OUTPUT_OPTIONS = ("--out", "--animate", "--json-out")


@dataclass
class DocCommand:
    text: str
    kind: str  # "shell", "python" (a program) or "file" (a block the docs save as a file)
    doc: str
    line: int
    expected: list[str] = field(default_factory=list)

    @property
    def where(self) -> str:
        return f"{self.doc}:{self.line}"

    @property
    def key(self) -> str:
        if self.kind == "file":
            return f"file:{self.doc}:{self.line}"
        text = self.text.split(" #")[0].strip()
        if text.startswith("circform sweep ") and "--out" not in text.split():
            text += " --out out/default"  # the same run as with its default --out
        return re.sub(r"(--out\s+)\S+", r"\1<out>", text)

    @property
    def long(self) -> bool:
        return any(re.search(pattern, self.text) for pattern, _, _ in LONG)

    @property
    def argv(self) -> list[str]:
        return shlex.split(self.text, comments=True) if self.kind == "shell" else []

    @property
    def outputs(self) -> list[str]:
        """Paths the command writes: its ``--out``/``--animate`` values (a sweep without
        ``--out`` writes ``out/<file stem>``)."""
        if self.kind == "file":
            return [saved_name(self.text)]
        argv = self.argv
        outs = [argv[k + 1] for k, a in enumerate(argv[:-1]) if a in OUTPUT_OPTIONS]
        if argv[:2] == ["circform", "sweep"] and "--out" not in argv and len(argv) > 2:
            outs.append(f"out/{Path(argv[2]).stem}")
        return outs

    def reads(self, path: str) -> bool:
        """Whether an argument (other than an output) is ``path`` or lies under it."""
        inputs = [a for a in self.argv if a not in self.outputs]
        return any(a == path or a.startswith(path.rstrip("/") + "/") for a in inputs)


def _fences(lines: list[str]):
    """``(lang, first_line_number, body)`` of every fenced block; then ``("prose", 0, lines)``."""
    prose, block, lang, start = [], None, "", 0
    for number, line in enumerate(lines, 1):
        if line.startswith("```"):
            if block is None:
                block, lang, start = [], line[3:].strip().lower(), number
            else:
                yield lang, start, block
                block = None
            continue
        if block is None:
            prose.append((number, line))
        else:
            block.append((number, line))
    yield "prose", 0, prose


def _shell_lines(body: list[tuple[int, str]]):
    """``(line, command, comment lines below it)`` of a shell block, continuations joined."""
    out: list[tuple[int, str, list[str]]] = []
    pending, first = "", 0
    for number, raw in body:
        line = raw.strip()
        if line.startswith("$ "):
            line = line[2:]
        if not line:
            continue
        if line.startswith("#") and not pending:
            if out:
                out[-1][2].append(line)
            continue
        first = first or number
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        out.append((first, (pending + line).strip(), []))
        pending, first = "", 0
    return out


def is_inline_command(span: str) -> bool:
    """An inline ```circform ...``` span is a command when it has an option or a file argument
    and no placeholder."""
    words = span.split()
    return (
        words[0] == "circform"
        and any(w.startswith("-") or "/" in w or w.endswith(".toml") for w in words[1:])
        and not PLACEHOLDER.search(span[len("circform") :])
    )


SAVED_FILE = re.compile(r"^#\s*([\w.-]+\.(?:py|toml|yaml|json))\s*$")
"""A block whose first line is ``# name.ext`` is a file the reader saves (docs/EXTENDING.md)."""


def saved_name(text: str) -> str:
    return SAVED_FILE.match(text.splitlines()[0]).group(1)


def doc_commands(path: Path) -> list[DocCommand]:
    """The commands of one document in reading order, each once (its first place)."""
    rel = str(path.relative_to(ROOT))
    found: list[DocCommand] = []
    for lang, start, body in _fences(path.read_text().splitlines()):
        code = "\n".join(text for _, text in body)
        if lang != "prose" and body and SAVED_FILE.match(body[0][1]):
            found.append(DocCommand(code + "\n", "file", rel, start))
        elif lang in SHELL_LANGS:
            for line, text, comments in _shell_lines(body):
                words = [f"{k}={v}" for c in comments for k, v in EXPECTED.findall(c)]
                found.append(DocCommand(text, "shell", rel, line, words))
        elif lang == "python":
            if re.search(r"^\s*(import circform|from circform)", code, re.M):
                found.append(DocCommand(code, "python", rel, start))
        elif lang == "prose":
            text = "\n".join(line for _, line in body)
            for match in re.finditer(r"`(circform[^`]*)`", text):
                span = " ".join(match.group(1).split())
                if is_inline_command(span):
                    line = body[text[: match.start()].count("\n")][0]
                    found.append(DocCommand(span, "shell", rel, line))
    found.sort(key=lambda c: c.line)
    unique: dict[str, DocCommand] = {}
    for cmd in found:
        if any(re.search(p, cmd.text) for p in NOT_RUN):
            continue
        if cmd.key in unique:
            unique[cmd.key].expected += cmd.expected
        else:
            unique[cmd.key] = cmd
    return list(unique.values())


DOCS = {str(p.relative_to(ROOT)): doc_commands(p) for p in DOC_FILES}
COMMANDS = [c for cmds in DOCS.values() for c in cmds]


def plan(doc: str, *, include_long: bool) -> list[tuple[DocCommand, str]]:
    """``(command, "run" | "parse" | "seen")`` for each command of ``doc``, in order.

    ``parse``: long (without ``include_long``), or it reads what only a parsed command would
    have written. ``seen``: an earlier document runs the same command and no later command of
    this document reads what it writes; ``reuse``: one does, so the earlier run's outputs are
    copied in (or, when that run is not at hand, the command runs). The expected words of every
    occurrence of a command are checked where it runs.
    """
    earlier: dict[str, DocCommand] = {}
    for name, cmds in DOCS.items():
        if name == doc:
            break
        for cmd in cmds:
            earlier.setdefault(cmd.key, cmd)
    cmds = DOCS[doc]
    written: set[str] = set()
    unwritten: set[str] = set()  # outputs of commands that are only parsed
    steps = []
    for k, cmd in enumerate(cmds):
        if cmd.kind == "file":
            steps.append((cmd, "write"))
            written.update(cmd.outputs)
            continue
        reads_unwritten = any(cmd.reads(p) for p in unwritten - written)
        needed_later = any(later.reads(p) for later in cmds[k + 1 :] for p in cmd.outputs)
        if (cmd.long and not include_long) or reads_unwritten:
            action = "parse"
            unwritten.update(cmd.outputs)
        elif cmd.key in earlier:
            action = "reuse" if needed_later else "seen"
            if needed_later:
                written.update(cmd.outputs)
        else:
            action = "run"
            written.update(cmd.outputs)
        steps.append((cmd, action))
    return steps


def _all_expected(cmd: DocCommand) -> list[str]:
    return sorted({w for c in COMMANDS if c.key == cmd.key for w in c.expected})


def _workdir(tmp_path: Path) -> Path:
    tmp_path.mkdir(parents=True, exist_ok=True)
    for name in COPIED:
        shutil.copytree(ROOT / name, tmp_path / name)
    return tmp_path


def _env(cwd: Path) -> dict[str, str]:
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONUNBUFFERED": "1"}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env.pop("PYTHONPATH", None)
    # ROS: a simulated-time `circform ros launch` claims a free domain of its own; discovery stays
    # on this host and node logs in the work directory
    env.pop("ROS_DOMAIN_ID", None)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_LOG_DIR=str(cwd / "roslog"))
    return env


def run_as_printed(cmd: DocCommand, cwd: Path) -> subprocess.CompletedProcess:
    if cmd.kind == "python":
        script = cwd / f"snippet_{cmd.line}.py"
        script.write_text(cmd.text)
        argv = [sys.executable, script.name]
    else:
        text = cmd.text.split(" #")[0].rstrip()
        for pattern, extra in PACED:
            if re.search(pattern, text):
                text = f"{text} {shlex.join(extra)}"
        argv = ["bash", "-c", f"set -o pipefail\n{text}"]
    proc = subprocess.Popen(
        argv, cwd=cwd, env=_env(cwd), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, start_new_session=True,
    )  # fmt: skip
    try:
        out, err = proc.communicate(timeout=HANG_GUARD_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        pytest.fail(f"{cmd.where}: {cmd.text!r} still running after {HANG_GUARD_S} s")
    finally:
        try:  # nothing it started may outlive it
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return subprocess.CompletedProcess(argv, proc.returncode, out, err)


def check_ran(cmd: DocCommand, cwd: Path, result: subprocess.CompletedProcess) -> None:
    assert result.returncode == 0, (
        f"{cmd.where}: {cmd.text!r} exited {result.returncode}\n{result.stdout[-3000:]}\n"
        f"{result.stderr[-3000:]}"
    )
    for path in cmd.outputs:
        assert (cwd / path).exists(), f"{cmd.where}: {cmd.text!r} wrote no {path}"
    output = result.stdout + result.stderr
    for word in _all_expected(cmd):
        assert word in output, f"{cmd.where}: the docs say {cmd.text!r} prints {word!r}:\n{output}"
    for pattern, check in EXTRA_CHECKS.items():
        if re.search(pattern, cmd.text):
            check(cmd, cwd, output)


def check_parses(cmd: DocCommand) -> None:
    """A command's arguments parse and the files it names exist (without running it)."""
    argv = cmd.argv
    for arg in argv[1:]:
        if re.search(r"\.(toml|py)$", arg) and arg not in cmd.outputs:
            assert (ROOT / arg).is_file(), f"{cmd.where}: {cmd.text!r} names {arg}: no such file"
    if argv[0] == "circform":
        from circform.cli.main import build_parser

        args = build_parser().parse_args(argv[1:])  # SystemExit(2) on a bad argument
        assert callable(args.func)
    else:
        proc = subprocess.run(
            [sys.executable, *argv[1:], "--help"], cwd=ROOT, capture_output=True, text=True,
            timeout=HANG_GUARD_S,
        )  # fmt: skip
        assert proc.returncode == 0, f"{cmd.where}: {cmd.text!r} --help: {proc.stderr}"


def seven_robots_converge(cmd: DocCommand, cwd: Path, output: str) -> None:
    """README: fig9 with ``--set robots.n=7`` (and the heptagon's ``d0``) balances."""
    summary = json.loads((cwd / cmd.outputs[0] / "summary.json").read_text())
    assert summary["n"] == 7 and summary["converged"] is True, summary
    assert summary["final_polygon_d"] in (3, 4), summary


def sweep_writes_its_table(cmd: DocCommand, cwd: Path, output: str) -> None:
    """A sweep writes ``trials.parquet`` into its ``--out``, by default ``out/<file stem>``."""
    assert (cwd / cmd.outputs[0] / "trials.parquet").is_file()


def paper_table_as_printed(cmd: DocCommand, cwd: Path, output: str) -> None:
    """The README's copy of what ``make run`` prints is what ``circform paper`` prints."""
    text = (ROOT / "README.md").read_text()
    block = re.search(r"```\n(experiment .*?)```", text, re.S)
    assert block, "README: no printed table of `circform paper`"
    printed = [line.rstrip() for line in output.splitlines()]
    for line in block.group(1).rstrip().splitlines():
        assert line.rstrip() in printed, (
            f"README's paper table has {line!r}; the run printed:\n{output}"
        )


def quickstart_as_printed(cmd: DocCommand, cwd: Path, output: str) -> None:
    """README's Python quickstart: it prints trial 0's summary, saves the run (5 robots) and the
    figure of its four snapshots (one panel each)."""
    from circform.trajectory import Trajectory

    assert "'converged'" in output and "'convergence_time_s'" in output, output
    traj = Trajectory.load(cwd / "run.npz")
    assert traj.batch == 100 and traj.summary()["n"] == 5
    assert traj.summary()["converged"] in (True, False)
    assert (cwd / "paths.png").stat().st_size > 10_000
    snapshots = re.search(r"plot_paths\(snapshots=(\[[^]]*\])\)", cmd.text)
    assert snapshots, "the quickstart no longer plots snapshots"
    fig = traj.plot_paths(snapshots=json.loads(snapshots.group(1)))
    try:
        assert len(fig.axes) == 4
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


EXTRA_CHECKS = {
    r"traj\.save\(\"run\.npz\"\)": quickstart_as_printed,
    r"examples/paper/fig9\.toml .*--set robots\.n=7": seven_robots_converge,
    r"^circform sweep ": sweep_writes_its_table,
    r"^circform paper\b": paper_table_as_printed,
}
"""Checks beyond "exit 0" of particular commands (regex on the command -> check)."""


RAN: dict[str, tuple[DocCommand, Path]] = {}
"""Outputs of the commands run so far in this session, by :attr:`DocCommand.key`: the command
and a folder holding copies of its outputs as they were right after it ran (for ``reuse``)."""


def _copy(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if src.is_dir():
        shutil.copytree(src, dst, dirs_exist_ok=True)
    else:
        shutil.copy2(src, dst)


def _keep_outputs(cmd: DocCommand, cwd: Path, store: Path) -> None:
    """Copy what ``cmd`` wrote to ``store`` if a later document reuses it."""
    names = list(DOCS)
    later = [c for name in names[names.index(cmd.doc) + 1 :] for c in DOCS[name]]
    if cmd.key in RAN or not cmd.outputs or not any(c.key == cmd.key for c in later):
        return
    kept = store / f"{len(RAN)}"
    for k, path in enumerate(cmd.outputs):
        _copy(cwd / path, kept / str(k))
    RAN[cmd.key] = (cmd, kept)


def _reuse(cmd: DocCommand, cwd: Path) -> bool:
    """Copy in the outputs an earlier document's run of the same command wrote (False: none)."""
    earlier = RAN.get(cmd.key)
    if earlier is None or len(earlier[0].outputs) != len(cmd.outputs):
        return False
    for k, path in enumerate(cmd.outputs):
        _copy(earlier[1] / str(k), cwd / path)
    return True


def _run_document(doc: str, tmp_path: Path, *, include_long: bool) -> None:
    cwd = _workdir(tmp_path / "work")
    store = tmp_path / "kept"
    for cmd, action in plan(doc, include_long=include_long):
        if action == "write":
            (cwd / cmd.outputs[0]).write_text(cmd.text)
        elif action == "run" or (action == "reuse" and not _reuse(cmd, cwd)):
            check_ran(cmd, cwd, run_as_printed(cmd, cwd))
            _keep_outputs(cmd, cwd, store)
        elif action == "parse":
            check_parses(cmd)


@pytest.mark.parametrize("doc", [d for d, cmds in DOCS.items() if cmds])
def test_docs_commands_run_as_printed(doc: str, tmp_path: Path) -> None:
    _run_document(doc, tmp_path, include_long=False)


@pytest.mark.benchmark
@pytest.mark.parametrize("doc", [d for d, cmds in DOCS.items() if any(c.long for c in cmds)])
def test_docs_commands_with_the_long_ones(doc: str, tmp_path: Path) -> None:
    _run_document(doc, tmp_path, include_long=True)


def test_the_finder_sees_the_docs_commands():
    """The commands the README is known to show are found, placeholders are not, and the README
    names every kind of command that runs only with ``-m benchmark``."""
    texts = [c.text.split(" #")[0].strip() for c in COMMANDS]  # without the trailing comment
    assert any(t.startswith("circform run examples/paper/fig8.toml") for t in texts)
    assert any(t.startswith("circform sweep examples/sweeps/ring_roa_small.toml") for t in texts)
    assert any(c.kind == "python" and "cf.simulate(" in c.text for c in COMMANDS)
    quickstart = [c for c in COMMANDS if c.kind == "python" and c.doc == "README.md"][0]
    assert re.search(next(iter(EXTRA_CHECKS)), quickstart.text)  # README's first python block
    assert "circform paper --out out/paper" in texts
    assert all(any(re.search(p, c.text) for c in COMMANDS) for p in EXTRA_CHECKS)
    assert not any("CONFIG" in t or "[--json]" in t or t.startswith("make") for t in texts)
    readme = " ".join((ROOT / "README.md").read_text().split())
    for _, name, _ in LONG:
        assert name in readme, f"README's Development section must name {name}"


def test_the_plan_reads_documents_in_order():
    """A command that reads what only a parsed (long) command wrote is parsed too; a command an
    earlier document ran is not run again unless a later one needs its output."""
    run = DocCommand("circform run a.toml --out out/a --animate out/a.mp4", "shell", "x.md", 1)
    report = DocCommand("circform report out/a", "shell", "x.md", 2)
    assert run.long and run.outputs == ["out/a", "out/a.mp4"]
    assert report.reads("out/a") and not run.reads("out/a")
    DOCS["x.md"] = [run, report]
    try:
        assert [a for _, a in plan("x.md", include_long=False)] == ["parse", "parse"]
        assert [a for _, a in plan("x.md", include_long=True)] == ["run", "run"]
    finally:
        del DOCS["x.md"]
    sweep = DocCommand("circform sweep examples/sweeps/ring_roa_small.toml", "shell", "y.md", 1)
    assert sweep.outputs == ["out/ring_roa_small"]
    again = DocCommand(
        "circform sweep examples/sweeps/ring_roa_small.toml --out out/x", "shell", "z.md", 1
    )
    page = DocCommand("circform report out/x", "shell", "z.md", 2)
    assert again.key == sweep.key  # the default --out is an --out like any other
    DOCS["y.md"], DOCS["z.md"] = [sweep], [again, page]
    try:
        assert [a for _, a in plan("z.md", include_long=False)] == ["reuse", "run"]
        DOCS["z.md"] = [again]
        assert [a for _, a in plan("z.md", include_long=False)] == ["seen"]
    finally:
        del DOCS["y.md"], DOCS["z.md"]


def test_a_reused_run_is_copied_as_it_was_right_after_it_ran(tmp_path):
    """The outputs kept for a later document are a snapshot: what a later command of the first
    document wrote into them is not copied."""
    first = DocCommand("circform paper --out out/p", "shell", "README.md", 1)
    again = DocCommand("circform paper --out out/q", "shell", "docs/VIZ.md", 2)
    assert first.key == again.key and first.key in {c.key for c in DOCS["docs/VIZ.md"]}
    (tmp_path / "a" / "out" / "p").mkdir(parents=True)
    (tmp_path / "a" / "out" / "p" / "table.json").write_text("[]")
    saved = dict(RAN)
    RAN.pop(first.key, None)
    try:
        _keep_outputs(first, tmp_path / "a", tmp_path / "kept")
        (tmp_path / "a" / "out" / "p" / "report.html").write_text("later")
        assert _reuse(again, tmp_path / "b")
        assert sorted(p.name for p in (tmp_path / "b" / "out" / "q").iterdir()) == ["table.json"]
        RAN.pop(first.key)
        assert not _reuse(again, tmp_path / "c")  # nothing at hand: the command will run
    finally:
        RAN.clear()
        RAN.update(saved)
