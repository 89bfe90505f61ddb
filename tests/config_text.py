"""The run configuration that tests and bench scripts write to a TOML file, in one place.

Four robots on the complete graph under law (17); each caller changes only what it is about
(``t_final``, ``dt``, the backend, an extra section). Keys left at ``None`` are not written, so
:class:`circform.config.RunConfig` fills its defaults. Imported by the tests
(``from .config_text import run_toml``) and by bench scripts (with the repository root on
``sys.path``: ``from tests.config_text import long_run_toml``).
"""

from __future__ import annotations


def run_toml(
    *,
    n: int = 4,
    kappa: float = 0.1,
    integrator: str | None = "sampled",
    dt: float | None = 0.1,
    t_final: float = 1.0,
    backend: str | None = "numpy",
    extra: str = "",
) -> str:
    """TOML text of a run of ``n`` robots under (17), ``omega0 = 0.2``, ``v = 0.2``; ``extra``
    (whole sections) is appended."""
    sim = [f'integrator = "{integrator}"'] if integrator is not None else []
    sim += [f"dt = {dt!r}"] if dt is not None else []
    sim += [f"t_final = {t_final!r}"]
    sim += [f'backend = "{backend}"'] if backend is not None else []
    lines = [
        "[robots]",
        f"n = {n}",
        "v = 0.2",
        "[law]",
        'kind = "bearing_only"',
        "omega0 = 0.2",
        f"kappa = {kappa!r}",
        "[sim]",
        *sim,
    ]
    return "\n" + "\n".join(lines) + "\n" + extra


def long_run_toml(backend: str = "numpy", **options) -> str:
    """A run that does not end by itself within a test (10^7 steps of 0.01 s): what a signal, a
    kill or a closed pipe interrupts. ``options`` as :func:`run_toml` (they take precedence)."""
    return run_toml(**{"dt": 0.01, "t_final": 100000.0, "backend": backend, **options})
