"""The README's Python quickstart runs as written."""

import re

from .conftest import ROOT


def test_readme_quickstart_runs(tmp_path, monkeypatch, capsys):
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "README has no python block"
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    summary = namespace["traj"].summary()
    assert summary["n"] == 5 and summary["converged"] in (True, False)
    assert (tmp_path / "run.npz").exists()
    printed = capsys.readouterr().out
    assert "'converged'" in printed and "'convergence_time_s'" in printed  # the summary, printed
    assert (tmp_path / "paths.png").stat().st_size > 10_000  # the figure, saved
    assert len(namespace["fig"].axes) == 4
