"""One self-contained HTML page for a run folder or a sweep folder.

A run's page: the title (experiment, law, graph), the summary table (one row per trial of a
batch), the figures (paths at the snapshot, convergence and closest-approach times, ``|p|`` and
centre spread, potential energy), the animation, and the config (as given and as resolved).
A sweep's page: the outcome counts, frequencies and Wilson intervals of every point, the outcome
figures, and the sweep spec.

Everything is inside the one file: figures as PNG data URIs, the video as an MP4 (or WebM) data
URI, the style inline, no script or font from elsewhere. A small inline script marks a figure or a
video that fails to load on the page itself (and records the counts in ``data-images`` /
``data-video`` on ``<body>``, which the browser test reads).
"""

from __future__ import annotations

import base64
import html
import io
import json
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from circform.errors import ConfigError
from circform.viz.encoding import MIME

STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222;
       padding: 0 1em; }
h1 { font-size: 1.4em; } h2 { font-size: 1.15em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; font-size: 0.9em; }
td, th { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left; }
th { background: #f3f3f3; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
figure { margin: 1em 0; } figure img, video { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; color: #555; }
pre { background: #f7f7f7; padding: 0.8em; overflow-x: auto; font-size: 0.8em; }
.broken { color: #b00; font-weight: bold; }
.note { color: #555; font-size: 0.9em; }
"""

CHECK_SCRIPT = """
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var ok = imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; });
  imgs.forEach(function (i) {
    if (!(i.complete && i.naturalWidth > 0)) {
      var p = document.createElement('p'); p.className = 'broken';
      p.textContent = 'This figure failed to load: ' + i.alt; i.parentNode.insertBefore(p, i);
    }
  });
  document.body.setAttribute('data-images', ok.length + '/' + imgs.length);
});
document.querySelectorAll('video').forEach(function (v) {
  v.addEventListener('loadedmetadata', function () {
    document.body.setAttribute('data-video', 'ok ' + v.duration.toFixed(2) + ' s ' +
      v.videoWidth + 'x' + v.videoHeight);
  });
  v.addEventListener('error', function () {
    document.body.setAttribute('data-video', 'error');
    var p = document.createElement('p'); p.className = 'broken';
    p.textContent = 'This browser cannot play the embedded video.';
    v.parentNode.insertBefore(p, v);
  });
});
"""


def data_uri(payload: bytes, mime: str) -> str:
    return f"data:{mime};base64,{base64.b64encode(payload).decode('ascii')}"


def figure_uri(fig: Any, *, dpi: int = 100) -> str:
    """A matplotlib figure as a PNG data URI (the figure is closed)."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return data_uri(buf.getvalue(), "image/png")


def _esc(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _cell(value: Any) -> str:
    if isinstance(value, bool) or value is None:
        return f"<td>{_esc('-' if value is None else value)}</td>"
    if isinstance(value, float):
        return f'<td class="num">{value:.6g}</td>'
    if isinstance(value, int):
        return f'<td class="num">{value}</td>'
    return f"<td>{_esc(value)}</td>"


def table(rows: list[dict[str, Any]], columns: list[str] | None = None) -> str:
    """An HTML table of dict rows (columns: the first row's keys unless given)."""
    if not rows:
        return '<p class="note">(no rows)</p>'
    columns = columns or list(rows[0])
    head = "".join(f"<th>{_esc(c)}</th>" for c in columns)
    body = "".join("<tr>" + "".join(_cell(r.get(c)) for c in columns) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def figure_html(uri: str, caption: str) -> str:
    return (
        f'<figure><img src="{uri}" alt="{_esc(caption)}">'
        f"<figcaption>{_esc(caption)}</figcaption></figure>"
    )


def page(title: str, sections: list[tuple[str, str]]) -> str:
    body = "".join(f"<section><h2>{_esc(h)}</h2>{content}</section>" for h, content in sections)
    return (
        "<!DOCTYPE html>\n"
        f'<html lang="en"><head><meta charset="utf-8"><title>{_esc(title)}</title>'
        f'<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<style>{STYLE}</style></head><body><h1>{_esc(title)}</h1>{body}"
        f"<script>{CHECK_SCRIPT}</script></body></html>\n"
    )


def _config_text(config: dict[str, Any]) -> str:
    try:
        import tomli_w

        return tomli_w.dumps(_drop_none(config))
    except (ImportError, TypeError, ValueError):
        return json.dumps(config, indent=2, default=str)


def _drop_none(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_drop_none(v) for v in value]
    return value


def _write(out: Path, text: str) -> Path:
    from circform.outputs import check_file_target

    check_file_target(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.partial")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(out)
    return out


@dataclass(frozen=True)
class VideoOptions:
    """The embedded animation of a run page: whether, format (``.mp4``, ``.webm``, ``.gif``),
    size, frames per second and speed-up (see :func:`circform.viz.animation.animate`)."""

    animation: bool = True
    video: str = ".mp4"
    size: str | tuple[int, int] = (854, 480)
    fps: float = 20.0
    speed: float = 10.0


def run_report(run_dir: str | Path, out: str | Path | None = None, **options: Any) -> Path:
    """Write the page of a run folder (``trajectory.npz``, optionally ``summary.json``) to
    ``out`` (default ``RUN_DIR/report.html``); ``options`` are :class:`VideoOptions` fields."""
    run_dir = Path(run_dir)
    out = Path(out) if out is not None else run_dir / "report.html"
    title, sections = run_sections(run_dir, VideoOptions(**options))
    return _write(out, page(title, sections))


def run_sections(run_dir: Path, options: VideoOptions) -> tuple[str, list[tuple[str, str]]]:
    """The title and ``(heading, html)`` sections of one run's page."""
    from circform import viz
    from circform.analysis.summary import summarize_all
    from circform.trajectory import Trajectory

    suffix = _video_suffix(options.video)
    traj = Trajectory.load(run_dir / "trajectory.npz")
    view = viz.view_of(traj)
    rows = summarize_all(traj)
    saved = run_dir / "summary.json"
    summary = json.loads(saved.read_text()) if saved.is_file() else rows[0]
    sections: list[tuple[str, str]] = []
    items = [{"quantity": k, "value": v} for k, v in summary.items() if not isinstance(v, dict)]
    summary_html = table(items)
    if traj.batch > 1:
        shown = rows[:100]
        per_run = ("status", "status_reason")  # one run's, the same for every trial
        summary_html += f"<h3>All {traj.batch} trials</h3>" + table(
            [
                {"trial": b, **{k: v for k, v in r.items() if k not in per_run}}
                for b, r in enumerate(shown)
            ]
        )
        if traj.batch > len(shown):
            summary_html += f'<p class="note">first {len(shown)} of {traj.batch} trials</p>'
    sections.append(("Summary", summary_html + f'<p class="note">status: {_esc(traj.status)}</p>'))
    figures = [
        (viz.plot_paths(traj), "Paths and graph at the snapshot times, the convergence time and "
         "the closest approach (trial 0)"),
        (viz.plot_metrics(traj), "|p| and centre spread against time, with the tolerances"),
        (viz.plot_energy(traj), "Potential energy (eq. 18) against time"),
    ]  # fmt: skip
    sections.append(("Figures", "".join(figure_html(figure_uri(f), c) for f, c in figures)))
    if options.animation:
        sections.append(("Animation", _animation_html(traj, suffix, options)))
    user = traj.config.get("user_config")
    resolved = {k: v for k, v in traj.config.items() if k != "user_config"}
    config_html = ""
    if user:
        config_html += "<h3>As given</h3><pre>" + _esc(_config_text(user)) + "</pre>"
    config_html += (
        "<h3>As run (resolved)</h3><pre>" + _esc(json.dumps(resolved, indent=2)) + "</pre>"
    )
    sections.append(("Config", config_html))
    return view.title, sections


def runs_report(folder: str | Path, out: str | Path | None = None, **options: Any) -> Path:
    """Write one page for a folder of run folders (e.g. ``circform paper --out DIR``): its
    ``table.json`` rows and top-level figures (Fig. 7), then every run's sections;
    ``options`` are :class:`VideoOptions` fields."""
    video = VideoOptions(**options)
    folder = Path(folder)
    out = Path(out) if out is not None else folder / "report.html"
    runs = sorted(p for p in folder.iterdir() if (p / "trajectory.npz").is_file())
    sections: list[tuple[str, str]] = []
    table_json = folder / "table.json"
    if table_json.is_file():
        rows = json.loads(table_json.read_text())
        if isinstance(rows, list) and rows and all(isinstance(r, dict) for r in rows):
            columns = list(dict.fromkeys(k for r in rows for k in r))
            sections.append(("Table", table(rows, columns)))
    pngs = sorted(folder.glob("*.png"))
    if pngs:
        sections.append(("Figures", "".join(
            figure_html(data_uri(p.read_bytes(), "image/png"), p.name) for p in pngs)))  # fmt: skip
    for run in runs:
        title, parts = run_sections(run, video)
        sections.append((f"{run.name}: {title}", ""))
        sections.extend((f"{run.name}: {heading}", html_) for heading, html_ in parts)
    return _write(out, page(f"runs in {folder.name}", sections))


def _video_suffix(video: str) -> str:
    suffix = video if video.startswith(".") else f".{video}"
    if suffix not in (".mp4", ".webm", ".gif"):
        raise ConfigError("video", video, "allowed: mp4, webm, gif")
    return suffix


def _animation_html(traj: Any, suffix: str, options: VideoOptions) -> str:
    from circform.viz.animation import animate

    fps, speed, size = options.fps, options.speed, options.size
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"run{suffix}"
        result = animate(traj, path, fps=fps, speed=speed, size=size, compact=True)
        payload = path.read_bytes()
    uri = data_uri(payload, MIME[suffix])
    caption = (
        f"{result.frames} frames at {result.fps:g} frames/s, {speed:g}x speed-up, "
        f"t = {result.sim_start_s:g}..{result.sim_end_s:g} s ({len(payload) / 1e6:.1f} MB)"
    )
    if suffix == ".gif":
        return figure_html(uri, caption)
    return (
        f'<figure><video controls muted loop playsinline preload="auto" src="{uri}"></video>'
        f"<figcaption>{_esc(caption)}</figcaption></figure>"
    )


def sweep_report(sweep_dir: str | Path, out: str | Path | None = None) -> Path:
    """Write the page of a sweep folder (``sweep.json``, ``summary.json``, the trials table) to
    ``out`` (default ``SWEEP_DIR/report.html``)."""
    from circform.sweep.plots import plot_sweep
    from circform.sweep.spec import sweep_from_dict
    from circform.sweep.table import read_table

    sweep_dir = Path(sweep_dir)
    out = Path(out) if out is not None else sweep_dir / "report.html"
    meta = json.loads((sweep_dir / "sweep.json").read_text())
    summary_path = sweep_dir / "summary.json"
    if not summary_path.is_file():
        raise ConfigError(
            "source", str(sweep_dir), "has no summary.json: the sweep has not finished"
        )
    summary = json.loads(summary_path.read_text())
    spec = sweep_from_dict(meta["spec"])
    rows = []
    for point in summary["points"]:
        row: dict[str, Any] = {"point": point["point"]}
        row.update({k: json.dumps(v) if isinstance(v, list | dict) else v
                    for k, v in point["overrides"].items()})  # fmt: skip
        row["trials"] = point["trials"]
        for label, count in point["counts"].items():
            lo, hi = point["wilson95"][label]
            row[label] = f"{count} ({point['frequencies'][label]:.3f} [{lo:.3f}, {hi:.3f}])"
        rows.append(row)
    columns = list(dict.fromkeys(k for r in rows for k in r))
    sections = [
        ("Outcomes per point", table(rows, columns) + '<p class="note">count (frequency '
         "[Wilson 95 % interval])</p>"),
    ]  # fmt: skip
    if (sweep_dir / "trials.parquet").is_file():
        with tempfile.TemporaryDirectory() as tmp:
            pngs = plot_sweep(read_table(sweep_dir), spec, Path(tmp))
            figs = "".join(
                figure_html(data_uri(p.read_bytes(), "image/png"), p.stem.replace("_", " "))
                for p in pngs
            )
        sections.append(("Figures", figs))
    sections.append(("Sweep spec", "<pre>" + _esc(_config_text(meta["spec"])) + "</pre>"))
    return _write(out, page(f"sweep {summary.get('name', sweep_dir.name)}", sections))


def write_report(source: str | Path, out: str | Path | None = None, **options: Any) -> Path:
    """The page of ``source``: a sweep folder (``sweep.json``; it has no animation, so the
    :class:`VideoOptions` do not apply), a run folder (``trajectory.npz``, see
    :func:`run_report`) or a folder of run folders such as ``circform paper``'s (see
    :func:`runs_report`). An unknown option is a TypeError."""
    source = Path(source)
    VideoOptions(**options)  # unknown keywords fail here, for every kind of folder
    if out is not None:  # before anything is computed (a device or FIFO is never replaced)
        from circform.outputs import check_file_target

        check_file_target(out)
    if (source / "sweep.json").is_file():
        return sweep_report(source, out)
    if (source / "trajectory.npz").is_file():
        return run_report(source, out, **options)
    if source.is_dir() and any((p / "trajectory.npz").is_file() for p in source.iterdir()):
        return runs_report(source, out, **options)
    raise ConfigError(
        "source",
        str(source),
        "expected a run folder (trajectory.npz), a folder of run folders, or a sweep folder "
        "(sweep.json)",
    )
