"""A `circform` command that sends itself a stop signal on an event of the run (tests only).

    python tests/signal_child.py EVENT:K[,EVENT:K...] SIGNAL MODE -- circform arguments...

EVENT is where the signal is sent, at its K-th occurrence (counted from 1); several events send
one signal each (``step:3,rmtree:1``: a second signal while the first one unwinds):

- ``step``: the reference loop finished simulated step K (its progress update);
- ``span``: the compiled path finished its K-th span of steps;
- ``part``: a sweep wrote its K-th part file;
- ``staged``: an output folder's staging folder was just made (before the clean-up that removes
  it on a stop is in place);
- ``rmtree``: an output folder's staging folder is being removed (the clean-up of a stop);
- ``replace``: the K-th file of an output folder is being moved into place (its commit).

MODE ``kill`` sends it with ``os.kill(os.getpid(), SIGNAL)`` (the handler's exception goes up
from there); ``swallow`` raises it in this thread and swallows the ``KeyboardInterrupt`` at once,
as code on the way may (Cython's memoryview set-up does, ``circform.stop``): then only the stop
request recorded by the handler can stop the run.

At exit it prints, per event, one line ``signal-child: EVENT fired=<count at the signal>
last=<last count>`` to stderr: ``last - fired`` is how many more steps/spans/parts ran after it.
"""

from __future__ import annotations

import atexit
import os
import signal
import sys
from pathlib import Path

SIGNUM, MODE = 0, "kill"
EVENTS: dict[str, int] = {}
counts: dict[str, dict] = {}


def send(name: str) -> None:
    counts[name]["fired"] = counts[name]["n"]
    if MODE == "kill":
        os.kill(os.getpid(), SIGNUM)
        return
    try:
        signal.raise_signal(SIGNUM)  # the handler runs in this thread, now
    except KeyboardInterrupt:
        pass  # lost, as in a bare `except:` on the way


def tick(name: str) -> None:
    counts[name]["n"] += 1
    if counts[name]["n"] == EVENTS[name]:
        send(name)


def report() -> None:
    for name, c in counts.items():
        print(f"signal-child: {name} fired={c['fired']} last={c['n']}", file=sys.stderr)


def run() -> int:
    """Parse the arguments, patch the event in, run the command."""
    global SIGNUM, MODE, EVENTS, counts
    SIGNUM, MODE = int(sys.argv[2]), sys.argv[3]
    EVENTS = {name: int(k) for name, k in (item.split(":") for item in sys.argv[1].split(","))}
    assert sys.argv[4] == "--"
    counts = {name: {"n": 0, "fired": None} for name in EVENTS}
    atexit.register(report)

    class _Proxy:
        """A module seen through one replaced function (the rest is the module's own)."""

        def __init__(self, module, name: str, fn) -> None:
            self._module, self._name, self._fn = module, name, fn

        def __getattr__(self, attr: str):
            return self._fn if attr == self._name else getattr(self._module, attr)

    if "step" in EVENTS:
        import circform.sim.reference as reference

        class _Progress:
            def __init__(self, *args, **kwargs) -> None:
                pass

            def update(self, k: int) -> None:
                tick("step")

            def close(self) -> None:
                pass

        reference.Progress = _Progress
    if "span" in EVENTS:
        from circform.fast import backend

        _span = backend._Kernel.span

        def span(self, *args):
            out = _span(self, *args)
            tick("span")
            return out

        backend._Kernel.span = span
    if "part" in EVENTS:
        from circform.sweep import runner

        _write_part = runner.write_part

        def write_part(*args):
            out = _write_part(*args)
            tick("part")
            return out

        runner.write_part = write_part
    if "staged" in EVENTS:  # prepare: the staging folder was just made
        from circform.outputs import OutputDir

        _read = OutputDir._read_manifest

        def read_manifest(root):
            tick("staged")
            return _read(root)

        OutputDir._read_manifest = staticmethod(read_manifest)
    if "rmtree" in EVENTS or "replace" in EVENTS:
        from circform import outputs

        _shutil, _os = outputs.shutil, outputs.os

        def rmtree(path, *args, **kwargs):
            if ".circform-staging-" in str(path) and Path(path).exists():
                tick("rmtree")
            return _shutil.rmtree(path, *args, **kwargs)

        def replace(src, dst):
            tick("replace")
            return _os.replace(src, dst)

        if "rmtree" in EVENTS:
            outputs.shutil = _Proxy(_shutil, "rmtree", rmtree)
        if "replace" in EVENTS:
            outputs.os = _Proxy(_os, "replace", replace)
    unknown = set(EVENTS) - {"step", "span", "part", "staged", "rmtree", "replace"}
    assert not unknown, unknown

    from circform.cli.main import main

    return main(sys.argv[5:])


if __name__ == "__main__":  # (a worker process Dask spawns imports this file: nothing runs)
    sys.exit(run())
