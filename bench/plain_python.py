"""The law (17) on the complete graph in plain Python loops: the slowest honest baseline.

One function per integrator, same maths as :func:`circform.sim.run_numpy` (bearing by ``atan2``,
``cos`` of the wrapped bearing, RK4 of the continuous loop or ZOH + exact arc). Used by
``bench/run.py`` on small sizes only, and checked against the reference path there.
"""

from __future__ import annotations

import math


def _omegas(xs, ys, ths, omega0, kappa):
    n = len(xs)
    gain = -math.copysign(1.0, omega0) * kappa
    out = []
    for i in range(n):
        total = 0.0
        for j in range(n):
            if j != i:
                dx = xs[j] - xs[i]
                dy = ys[j] - ys[i]
                if math.hypot(dx, dy) >= 1e-9:
                    total += math.cos(math.atan2(dy, dx) - ths[i])
        out.append(omega0 + gain * total)
    return out


def _wrap(a):
    w = (a + math.pi) % (2.0 * math.pi) - math.pi
    return math.pi if w == -math.pi else w


def run_plain(state, *, omega0, kappa, v, dt, n_steps, integrator):
    """Advance one trial ``state`` (list of ``[x, y, theta]``) by ``n_steps``; return it."""
    xs = [s[0] for s in state]
    ys = [s[1] for s in state]
    ths = [s[2] for s in state]
    n = len(xs)
    for _ in range(n_steps):
        if integrator == "sampled":
            om = _omegas(xs, ys, ths, omega0, kappa)
            for i in range(n):
                a = om[i] * dt
                half = 0.5 * a
                factor = 1.0 - half * half / 6.0 if abs(a) < 1e-6 else math.sin(half) / half
                chord = v * dt * factor
                xs[i] += chord * math.cos(ths[i] + half)
                ys[i] += chord * math.sin(ths[i] + half)
                ths[i] = _wrap(ths[i] + a)
            continue
        ks = []
        sx, sy, st = xs, ys, ths
        for stage in range(4):
            om = _omegas(sx, sy, st, omega0, kappa)
            k = [(v * math.cos(st[i]), v * math.sin(st[i]), om[i]) for i in range(n)]
            ks.append(k)
            if stage < 3:
                h = dt / 2 if stage < 2 else dt
                sx = [xs[i] + h * k[i][0] for i in range(n)]
                sy = [ys[i] + h * k[i][1] for i in range(n)]
                st = [ths[i] + h * k[i][2] for i in range(n)]
        for i in range(n):
            dxs = [ks[s][i] for s in range(4)]
            xs[i] += dt / 6 * (dxs[0][0] + 2 * dxs[1][0] + 2 * dxs[2][0] + dxs[3][0])
            ys[i] += dt / 6 * (dxs[0][1] + 2 * dxs[1][1] + 2 * dxs[2][1] + dxs[3][1])
            ths[i] = _wrap(
                ths[i] + dt / 6 * (dxs[0][2] + 2 * dxs[1][2] + 2 * dxs[2][2] + dxs[3][2])
            )
    return [[xs[i], ys[i], ths[i]] for i in range(n)]
