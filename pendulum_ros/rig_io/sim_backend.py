"""The simulated rig behind the driver: ``RigSimulator`` as a :class:`~pendulum_ros.rig_io.base.Backend`."""

from __future__ import annotations

import math

import numpy as np

from ..params import RigParams
from ..plant.sim import RigSimulator
from .base import Measurement


class SimBackend:
    """The nonlinear model with quantized encoders and seeded noise (``RigSimulator``)."""

    measurement_lag = 0

    def __init__(self, rig: RigParams, *, initial_angle: float = 0.0, seed: int = 0, noise: bool = True) -> None:
        if not math.isfinite(initial_angle):
            raise ValueError(f"initial_angle must be finite, got {initial_angle}")
        self.sim = RigSimulator(rig, [0.0, 0.0, 0.0, initial_angle], seed=seed, noise=noise)

    def initial(self) -> Measurement:
        return self.sim.measure()

    def sample(self, u: float) -> Measurement:
        return self.sim.step(u)

    def ground_truth(self) -> np.ndarray:
        return self.sim.state

    def kick(self, phid_impulse: float) -> None:
        self.sim.kick(phid_impulse)

    def reconnect(self) -> bool:
        return True

    def counters(self) -> dict[str, int]:
        return {}

    def close(self) -> None:
        self.sim.last_u = 0.0
