"""Synthetic runs with known signals, written as bags by the package's own writer (no simulation)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from pendulum_ros.analysis.bag import write_run
from pendulum_ros.params import load_system

#: Mode switches of every fake run [s]: swingup until CATCH, catch until BALANCE, then balance.
CATCH, BALANCE = 1.0, 1.2
#: What the fake estimator gets wrong: estimate = truth + ERROR (positions and velocities).
ERROR = np.array([0.02, 0.01, -0.03, 0.004])


def fake_run(system: str, duration: float = 3.0, upright: float = -math.pi, dt: float = 0.01) -> SimpleNamespace:
    """A run of ``system`` that swings (through a wrap of φ − π) and balances near ``upright``.

    φ: 2.8 sin(6t) in the swing-up (passes ±π - 0.34, so φ − π wraps), then a decaying
    0.1 rad wobble around ``upright``; p: 0.05 sin(2t); u: 0.6 sign(sin 6t), then -0.1.
    """
    rig = load_system(system)
    t = np.arange(0.0, duration + 0.5 * dt, dt)
    swing = t < CATCH
    phi = np.where(swing, 2.8 * np.sin(6 * t), upright + 0.1 * np.exp(-(t - CATCH)) * np.cos(5 * (t - CATCH)))
    phid = np.gradient(phi, dt)
    p = 0.05 * np.sin(2 * t)
    x = np.column_stack([0.1 * np.cos(2 * t), p, phid, phi])
    modes = [SimpleNamespace(value="swingup" if tk < CATCH else "catch" if tk < BALANCE else "balance") for tk in t]
    return SimpleNamespace(
        rig=rig,
        t=t,
        x=x,
        y=np.column_stack([phi, p]),
        x_hat=x + ERROR,
        u=np.where(swing, 0.6 * np.sign(np.sin(6 * t)), -0.1),
        r=np.zeros_like(t),
        mode=modes,
        active=["lqr"] * len(t),
    )


def fake_bag(path, system: str, **kw) -> tuple:
    run = fake_run(system, **kw)
    return write_run(run, path), run
