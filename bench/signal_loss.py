"""Reproduction loop: is a stop signal ever lost by `circform run`?

    nice -n 10 python bench/signal_loss.py --rounds 200 --log /tmp/signal_loss.log
    python bench/signal_loss.py --rounds 30 --backend numba

Each round starts ``circform run LONG.toml --out DIR`` (a run of 10^7 steps that never ends by
itself: ``long_run_toml`` of ``tests/config_text.py``), waits for its staging folder
``DIR/.circform-staging-<pid>`` (the event: the command is past its checks), waits 0-99 ms more
(varied by round, so the signal lands at many places: the lazy imports, the set-up, the loop),
sends SIGTERM, SIGHUP or SIGINT in turn and gives the process 10 s. A round is *lost* when the
process is still running then (it is dumped and killed), or exits with another status than 128 +
signal, or leaves ``DIR`` not as it was.

The child is instrumented: every :class:`circform.stop.Terminated` prints where it was raised,
every unraisable exception is printed, and SIGUSR1 dumps every thread's stack (faulthandler),
sent to a hung child before it is killed. The log keeps everything of a round that is not clean.

What it found (before ``circform.stop``): 2 rounds in 200 hung (1 in 15-80 in earlier loops).
Both had received the signal early, while ``RunConfig.simulate_kwargs`` imported
``numpy.random`` for its first ``default_rng``: the handler's exception was raised inside
``collections.abc.Sequence.register``, called by the module set-up of the Cython extension
``numpy.random._generator`` (Cython's typed-memoryview support code), which wraps that call in
a bare ``try: ... except: pass``; the exception vanished and the run went on simulating.

After (``circform.stop``: the request is recorded and the loops raise it): 200 rounds, 0 hung,
1 not clean: a SIGINT that landed right after ``OutputDir.prepare`` made the staging folder,
before the clean-up that removes it was in place, left that folder behind (exit 130 all the
same). Since then the folder is made in a deferred section and the stop raised inside the
clean-up (``tests/test_stop_signals.py``, ``staged`` event).
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.config_text import long_run_toml  # noqa: E402

CHILD = """
import faulthandler, signal, sys, traceback
faulthandler.register(signal.SIGUSR1, all_threads=True)
from circform import stop
_init = stop.Terminated.__init__
def probe(self, signum):
    stack = "".join(traceback.format_stack()[:-1])
    sys.stderr.write(f"[probe] Terminated({signum}) raised at:\\n{stack}")
    _init(self, signum)
stop.Terminated.__init__ = probe
_hook = sys.unraisablehook
def unraisable(u):
    sys.stderr.write(f"[probe] unraisable: {u.exc_type} {u.err_msg} {u.object!r}\\n")
    _hook(u)
sys.unraisablehook = unraisable
from circform.cli.main import main
sys.exit(main(sys.argv[1:]))
"""

SIGNALS = (signal.SIGTERM, signal.SIGHUP, signal.SIGINT)
GRACE_S = 10.0


def default_signals() -> None:
    for sig in SIGNALS:  # a loop started under nohup or in the background must still deliver
        signal.signal(sig, signal.SIG_DFL)


def one_round(r: int, backend: str, log) -> bool:
    sig = SIGNALS[r % len(SIGNALS)]
    with tempfile.TemporaryDirectory() as tmp:
        config = Path(tmp) / "long.toml"
        config.write_text(long_run_toml(backend))
        out = Path(tmp) / "out"
        out.mkdir()
        (out / "summary.json").write_text('{"earlier": true}')
        cmd = [sys.executable, "-c", CHILD, "run", str(config), "--out", str(out)]
        proc = subprocess.Popen(
            [*cmd, "--no-plots", "--quiet"],
            stderr=subprocess.PIPE,
            text=True,
            preexec_fn=default_signals,
        )
        started = time.monotonic()
        while not any(p.name.startswith(".circform-staging") for p in out.iterdir()):
            if proc.poll() is not None:
                break
            time.sleep(0.005)
        time.sleep((r * 7919 % 100) / 1000)  # 0-99 ms, varied by round
        proc.send_signal(sig)
        try:
            _, err = proc.communicate(timeout=GRACE_S)
            hung = False
        except subprocess.TimeoutExpired:
            hung = True
            proc.send_signal(signal.SIGUSR1)  # faulthandler: where is it?
            time.sleep(1.0)
            proc.kill()
            _, err = proc.communicate()
        left = sorted(p.name for p in out.iterdir())
        kept = left == ["summary.json"] and (out / "summary.json").read_text() == (
            '{"earlier": true}'
        )
        ok = not hung and proc.returncode == 128 + sig and kept
        print(
            f"round {r} {sig.name} rc={proc.returncode} hung={hung} folder_kept={kept} "
            f"ok={ok} wall={time.monotonic() - started:.2f}s",
            file=log,
            flush=True,
        )
        if not ok:
            print(f"---- stderr ----\n{err}\n---- end ----", file=log, flush=True)
        return ok


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=100)
    parser.add_argument("--backend", choices=["numpy", "numba"], default="numpy")
    parser.add_argument("--log", type=Path, default=None, help="every round's line (and more)")
    args = parser.parse_args()
    log = open(args.log, "w") if args.log else sys.stdout  # noqa: SIM115
    lost = 0
    try:
        for r in range(args.rounds):
            lost += not one_round(r, args.backend, log)
    finally:
        line = f"TOTAL rounds={args.rounds} lost={lost} backend={args.backend}"
        print(line, file=log, flush=True)
        if log is not sys.stdout:
            print(line)
            log.close()
    return 1 if lost else 0


if __name__ == "__main__":
    sys.exit(main())
