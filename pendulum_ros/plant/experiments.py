"""The identification experiments of 2.3, run through a driver backend.

- ``free``: the pendulum released from ``angle`` with the cart/arm at rest, u = 0
  (omega_n, delta, mu_p);
- ``step``: a square wave of input steps at the downward position (b, mu, K);
- ``chirp``: a swept sine from 0.3 to 2 omega_n of the model (the interaction
  terms K1, K2 and everything together).

Amplitudes are kept safe: a fraction of the input limit, small enough that
the pendulum does not swing over and the cart/arm stays well inside its travel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import RigParams
from ..rig_io.base import Backend
from ..rig_io.sim_backend import SimBackend
from .identify import Record

KINDS = ("free", "step", "chirp")


@dataclass(frozen=True)
class Plan:
    kind: str
    duration: float
    amplitude: float
    angle: float

    def inputs(self, rig: RigParams) -> np.ndarray:
        dt = rig.sample_period
        t = np.arange(int(round(self.duration / dt))) * dt
        if self.kind == "free":
            return np.zeros_like(t)
        if self.kind == "step":
            return self.amplitude * np.where(np.sin(2 * math.pi * t / 2.0) >= 0, 1.0, -1.0)
        w0, w1 = 0.3 * rig.model.omega_n, 2.0 * rig.model.omega_n
        return self.amplitude * np.sin(w0 * t + (w1 - w0) * t**2 / (2 * t[-1]))


def default_plan(rig: RigParams, kind: str, duration: float | None = None, amplitude: float | None = None) -> Plan:
    if kind not in KINDS:
        raise ValueError(f"unknown experiment {kind!r}; expected one of {', '.join(KINDS)}")
    safe = {"linear": {"step": 0.3, "chirp": 0.25}, "rotary": {"step": 0.1, "chirp": 0.08}}[rig.system]
    amp = amplitude if amplitude is not None else safe.get(kind, 0.0)
    if not 0 <= amp <= 0.5 * rig.input_limit:
        raise ValueError(f"amplitude must be in [0, {0.5 * rig.input_limit}] (half the input limit), got {amp}")
    return Plan(
        kind,
        duration if duration is not None else {"free": 8.0, "step": 8.0, "chirp": 10.0}[kind],
        amp,
        0.8 if kind == "free" else 0.0,
    )


def run_plan(
    rig: RigParams, plan: Plan, backend: Backend | None = None, seed: int = 0
) -> tuple[Record, np.ndarray | None]:
    """Run the plan on ``backend`` (default: the sim backend, the initial angle set); return the
    record and the ground truth (N x 4, or None on hardware)."""
    backend = backend or SimBackend(rig, initial_angle=plan.angle, seed=seed)
    u = plan.inputs(rig)
    n = len(u)
    p, phi = np.empty(n), np.empty(n)
    truth = np.empty((n, 4)) if backend.ground_truth() is not None else None
    m = backend.initial()
    for k in range(n):
        p[k], phi[k] = m.position, m.angle
        if truth is not None:
            truth[k] = backend.ground_truth()
        m = backend.sample(float(u[k]))
    backend.close()
    t = np.arange(n) * rig.sample_period
    return Record(t=t, u=u, p=p, phi=phi, label=plan.kind), truth
