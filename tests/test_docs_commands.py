"""Every command shown in README.md and docs/*.md runs as printed.

Commands are found, not listed: every line of a ``sh``/``bash``/``shell``/``console`` block and
every inline ```circform ...``` span of the prose, plus every ``python`` block that imports
circform (a program; other ``python`` blocks are API signatures). A span with a placeholder
(``CONFIG``, ``DIR``, ``[--json]``, ``<x>``, ``...``) is a syntax description and is not run.

Each command runs as printed, through ``bash`` with ``set -o pipefail``, in a fresh temporary
directory holding copies of ``examples/``, ``bench/`` and ``docs/`` (so its relative paths resolve
and whatever it writes stays there), with this venv's ``circform`` and ``python`` first on the
``PATH``, ROS on a domain of its own with localhost discovery. It must exit 0; a command with
``--out DIR`` must have written ``DIR``; and the ``key=value`` words of the comment lines printed
under it in the docs (``# converged=True ...``; words, not numbers) must appear in its output.

The commands of :data:`LONG` (benchmarks and studies of minutes) run only with
``pytest -m benchmark``; in the default suite their arguments are still parsed by the real
parser (``circform``) or ``--help`` (bench scripts), and their files must exist. ``make`` and
``pip`` lines are install steps, not run here (``make test`` runs this suite). Commands that
differ only in their ``--out`` folder run once.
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
)  # fmt: skip
"""Commands run only with ``pytest -m benchmark``: (regex on the command, the name the README's
Development section gives it, why it is long)."""

NOT_RUN = (r"^make\b", r"^pip\b")
"""Install steps: shown in the docs, not run by this test."""

PLACEHOLDER = re.compile(r"(^|[\s=/])[A-Z][A-Z0-9_]+\b|\[|<|\.\.\.|\bN\b")
EXPECTED = re.compile(r"\b([a-z_]+)=(True|False|[a-z_]+)(?=\s|$)")


@dataclass
class DocCommand:
    text: str
    kind: str  # "shell" or "python"
    where: list[str] = field(default_factory=list)
    expected: list[str] = field(default_factory=list)

    @property
    def key(self) -> str:
        return re.sub(r"(--out\s+)\S+", r"\1<out>", self.text)

    @property
    def long(self) -> str | None:
        return next((why for pat, _, why in LONG if re.search(pat, self.text)), None)


def _fences(lines: list[str]):
    """``(lang, first_line_number, body_lines)`` of every fenced block, and the prose lines."""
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
            block.append(line)
    yield "prose", 0, prose


def _shell_lines(body: list[str]):
    """Commands of a shell block (continuations joined), each with its comment lines below."""
    out: list[tuple[str, list[str]]] = []
    pending = ""
    for raw in body:
        line = raw.strip()
        if line.startswith("$ "):
            line = line[2:]
        if not line:
            continue
        if line.startswith("#") and not pending:
            if out:
                out[-1][1].append(line)
            continue
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        out.append(((pending + line).strip(), []))
        pending = ""
    return out


def is_inline_command(span: str) -> bool:
    """An inline ```circform ...``` span is a command when it has an option or a file argument
    and no placeholder; ```circform run``` alone names the command, ```circform run CONFIG```
    describes its syntax."""
    words = span.split()
    return (
        words[0] == "circform"
        and any(w.startswith("-") or "/" in w or w.endswith(".toml") for w in words[1:])
        and not PLACEHOLDER.search(span[len("circform") :])
    )


def find_commands() -> list[DocCommand]:
    found: dict[str, DocCommand] = {}

    def add(text: str, kind: str, where: str, comments: list[str]) -> None:
        cmd = DocCommand(text, kind)
        cmd = found.setdefault(cmd.key, cmd)
        cmd.where.append(where)
        for comment in comments:
            cmd.expected += [f"{k}={v}" for k, v in EXPECTED.findall(comment)]

    for path in DOC_FILES:
        rel = path.relative_to(ROOT)
        for lang, start, body in _fences(path.read_text().splitlines()):
            if lang in SHELL_LANGS:
                for text, comments in _shell_lines(body):
                    add(text, "shell", f"{rel}:{start}", comments)
            elif lang == "python" and re.search(
                r"^\s*import circform|^from circform", "\n".join(body), re.M
            ):
                add("\n".join(body), "python", f"{rel}:{start}", [])
            elif lang == "prose":
                text = "\n".join(line for _, line in body)
                for match in re.finditer(r"`(circform[^`]*)`", text):
                    span = " ".join(match.group(1).split())
                    if is_inline_command(span):
                        line = body[text[: match.start()].count("\n")][0]
                        add(span, "shell", f"{rel}:{line}", [])
    return [c for c in found.values() if not any(re.search(p, c.text) for p in NOT_RUN)]


COMMANDS = find_commands()


def _params(*, long: bool) -> list:
    """Every command (the default suite runs the short ones and parses the long ones), or the
    long ones only, marked ``benchmark``."""
    marks = [pytest.mark.benchmark] if long else []
    return [
        pytest.param(cmd, id=f"{cmd.where[0]}:{_short(cmd)}", marks=marks)
        for cmd in COMMANDS
        if cmd.long or not long
    ]


def _short(cmd: DocCommand) -> str:
    first = cmd.text.splitlines()[0].split("#")[0].strip()
    return first if len(first) <= 70 else first[:67] + "..."


def _workdir(tmp_path: Path) -> Path:
    for name in COPIED:
        shutil.copytree(ROOT / name, tmp_path / name)
    return tmp_path


def _env(tmp_path: Path) -> dict[str, str]:
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONUNBUFFERED": "1"}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env.pop("PYTHONPATH", None)
    try:
        from .ros_support import isolated_env
    except ImportError:  # without the ros extra the ROS commands fail with their own message
        return env
    return {**env, **isolated_env(tmp_path / "roslog"), "PATH": env["PATH"]}


def run_as_printed(cmd: DocCommand, cwd: Path) -> subprocess.CompletedProcess:
    if cmd.kind == "python":
        script = cwd / "snippet.py"
        script.write_text(cmd.text)
        argv = [sys.executable, str(script)]
    else:
        argv = ["bash", "-c", f"set -o pipefail\n{cmd.text}"]
    proc = subprocess.Popen(
        argv, cwd=cwd, env=_env(cwd), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, start_new_session=True,
    )  # fmt: skip
    try:
        out, err = proc.communicate(timeout=HANG_GUARD_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        pytest.fail(f"{cmd.text!r} still running after {HANG_GUARD_S} s:\n{out}\n{err}")
    finally:
        try:  # nothing it started may outlive it
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return subprocess.CompletedProcess(argv, proc.returncode, out, err)


def check_ran(cmd: DocCommand, cwd: Path, result: subprocess.CompletedProcess) -> None:
    where = ", ".join(cmd.where)
    assert result.returncode == 0, (
        f"{where}: {cmd.text!r} exited {result.returncode}\n{result.stdout[-3000:]}\n"
        f"{result.stderr[-3000:]}"
    )
    for out_dir in out_dirs(cmd):
        assert (cwd / out_dir).exists(), f"{where}: {cmd.text!r} wrote no {out_dir}"
    output = result.stdout + result.stderr
    for word in cmd.expected:
        assert word in output, f"{where}: the docs say {cmd.text!r} prints {word!r}:\n{output}"
    for pattern, check in EXTRA_CHECKS.items():
        if re.search(pattern, cmd.text):
            check(cmd, cwd)


def out_dirs(cmd: DocCommand) -> list[str]:
    if cmd.kind != "shell":
        return []
    argv = shlex.split(cmd.text, comments=True)
    return [argv[k + 1] for k, arg in enumerate(argv[:-1]) if arg == "--out"]


def seven_robots_converge(cmd: DocCommand, cwd: Path) -> None:
    """README: fig9 with ``--set robots.n=7`` (and the heptagon's ``d0``) balances."""
    summary = json.loads((cwd / out_dirs(cmd)[0] / "summary.json").read_text())
    assert summary["n"] == 7 and summary["converged"] is True, summary
    assert summary["final_polygon_d"] in (3, 4), summary


def sweep_writes_its_default_folder(cmd: DocCommand, cwd: Path) -> None:
    """Without ``--out`` a sweep writes ``out/<file stem>/`` (as ``circform paper`` out/paper)."""
    if "--out" not in cmd.text:
        stem = Path(shlex.split(cmd.text, comments=True)[2]).stem
        assert (cwd / "out" / stem / "trials.parquet").is_file()


EXTRA_CHECKS = {
    r"examples/paper/fig9\.toml .*--set robots\.n=7": seven_robots_converge,
    r"^circform sweep ": sweep_writes_its_default_folder,
}
"""Checks beyond "exit 0" of particular commands (regex on the command -> check)."""


@pytest.mark.parametrize("cmd", _params(long=False))
def test_docs_command_runs_as_printed(cmd: DocCommand, tmp_path: Path) -> None:
    if cmd.long:
        check_parses(cmd)
        return
    cwd = _workdir(tmp_path)
    check_ran(cmd, cwd, run_as_printed(cmd, cwd))


@pytest.mark.parametrize("cmd", _params(long=True))
def test_long_docs_command_runs_as_printed(cmd: DocCommand, tmp_path: Path) -> None:
    cwd = _workdir(tmp_path)
    check_ran(cmd, cwd, run_as_printed(cmd, cwd))


def check_parses(cmd: DocCommand) -> None:
    """A long command's arguments parse and the files it names exist (without running it)."""
    argv = shlex.split(cmd.text, comments=True)
    for arg in argv[1:]:
        if re.search(r"\.(toml|py)$", arg):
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


def test_the_finder_sees_the_docs_commands():
    """The commands the README is known to show are found, placeholders are not, and the README
    names every kind of command that runs only with ``-m benchmark``."""
    texts = [c.text.split(" #")[0].strip() for c in COMMANDS]  # without the trailing comment
    assert any(t.startswith("circform run examples/paper/fig8.toml") for t in texts)
    assert any(t.startswith("circform sweep examples/sweeps/ring_roa_small.toml") for t in texts)
    assert any(c.kind == "python" and "cf.simulate(" in c.text for c in COMMANDS)
    assert "circform paper --out out/paper" in texts
    assert any(re.search(p, t) for t in texts for p in EXTRA_CHECKS)
    assert not any("CONFIG" in t or "[--json]" in t or t.startswith("make") for t in texts)
    readme = " ".join((ROOT / "README.md").read_text().split())
    for _, name, _ in LONG:
        assert name in readme, f"README's Development section must name {name}"
