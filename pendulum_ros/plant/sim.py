"""Fixed-step simulation of a rig: zero-order-hold input, saturation, encoders, noise.

One :class:`RigSimulator` is one rig on the bench. ``step(u)`` holds u for one
sample period (integrated with classic RK4 on ``substeps`` sub-intervals, the
compiled :func:`~pendulum_ros.plant.kernels.rk4`) and returns the measurement
taken at the end of the period, as the rig's I/O card would: encoder counts
times the conversion constant, plus optional white noise from a seeded generator.
The true state stays available as ``state`` (the ground truth of the sim driver).
"""

from __future__ import annotations

import math
import random

import numpy as np
import numpy.typing as npt

from ..loop.saturation import saturate
from ..params import ModelCoefficients, RigParams
from ..rig_io.base import Measurement

Array = npt.NDArray[np.float64]


def quantize(value: float, step: float) -> float:
    """What an incremental encoder with ``step`` units per count reports for ``value``.

    Counts are rounded to the nearest integer; a negative ``step`` (k_phi of the
    rotary rig) counts the other way and converts back to the same orientation.
    """
    return round(value / step) * step


def rk4_stepper(c: ModelCoefficients):
    """``step(x, u, h, n) -> x``: ``n`` classic Runge-Kutta steps of (2.11)-(2.14), input held at u.

    The compiled :func:`~pendulum_ros.plant.kernels.rk4` with the coefficients bound once.
    """
    from .kernels import coefficient_vector, rk4  # numba: only where the plant is stepped

    cv = coefficient_vector(c)

    def step(x: list[float], u: float, h: float, n: int = 1) -> list[float]:
        return list(rk4(x[0], x[1], x[2], x[3], u, h, n, cv))

    return step


class RigSimulator:
    """The nonlinear rig sampled at its period, with ZOH input and encoder quantization.

    Parameters
    ----------
    rig : the rig parameters (``rig.model`` is simulated)
    x0 : initial state [p', p, phi', phi]; default hanging at rest
    quantized : report encoder-quantized positions (the real rig does)
    noise : add the YAML's ``encoder.noise_std`` white noise
    seed : seed of the noise generator (runs are reproducible)
    substeps : RK4 steps per sample period; default keeps the step <= 1 ms
    coefficients : simulate these instead of ``rig.model`` (e.g. frictionless)
    """

    def __init__(
        self,
        rig: RigParams,
        x0: npt.ArrayLike | None = None,
        *,
        quantized: bool = True,
        noise: bool = True,
        seed: int = 0,
        substeps: int | None = None,
        coefficients: ModelCoefficients | None = None,
    ) -> None:
        self.rig = rig
        self.coefficients = coefficients if coefficients is not None else rig.model
        self.dt = rig.sample_period
        self.substeps = substeps if substeps is not None else max(1, math.ceil(self.dt / 1e-3 - 1e-9))
        self.quantized = quantized
        self.noise_std = rig.encoder.noise_std if noise else (0.0, 0.0)
        self._rng = random.Random(seed)
        self._x = [0.0, 0.0, 0.0, 0.0] if x0 is None else [float(v) for v in np.asarray(x0, dtype=float)]
        if len(self._x) != 4 or not all(math.isfinite(v) for v in self._x):
            raise ValueError(f"x0 must be 4 finite numbers, got {x0!r}")
        self.t = 0.0
        self.steps = 0
        self.last_u = 0.0
        from .kernels import coefficient_vector, entry, rk4  # numba: only where the plant is stepped

        self._rk4 = entry(rk4)
        self._cv = coefficient_vector(self.coefficients)
        self._h = self.dt / self.substeps

    @property
    def state(self) -> Array:
        """True state [p', p, phi', phi] (the ground truth)."""
        return np.array(self._x)

    @property
    def state_values(self) -> tuple[float, float, float, float]:
        """:attr:`state` as a tuple of floats (no array built: the per-sample record of a run)."""
        pd, p, phid, phi = self._x
        return pd, p, phid, phi

    def saturate(self, u: float) -> float:
        """Clip u to the input limit; a non-finite u is treated as 0 (never moves the rig)."""
        return saturate(u, self.rig.input_limit) if math.isfinite(u) else 0.0

    def measure(self) -> Measurement:
        """Positions as the encoders report them now."""
        _pd, p, _phid, phi = self._x
        if self.quantized:
            p = quantize(p, self.rig.encoder.position_per_count)
            phi = quantize(phi, self.rig.encoder.angle_per_count)
        sp, sa = self.noise_std
        if sp:
            p += self._rng.gauss(0.0, sp)
        if sa:
            phi += self._rng.gauss(0.0, sa)
        return Measurement(position=p, angle=phi)

    def step(self, u: float) -> Measurement:
        """Hold the (saturated) input for one sample period; return the new measurement."""
        u = self.saturate(float(u))
        self.last_u = u
        pd, p, phid, phi = self._x
        self._x = list(self._rk4(pd, p, phid, phi, u, self._h, self.substeps, self._cv))
        self.steps += 1
        self.t = self.steps * self.dt
        return self.measure()

    def set_state(self, x: npt.ArrayLike) -> None:
        """Place the rig in a state (the sim backend's 'hold the pendulum there')."""
        x = [float(v) for v in np.asarray(x, dtype=float)]
        if len(x) != 4 or not all(math.isfinite(v) for v in x):
            raise ValueError(f"state must be 4 finite numbers, got {x!r}")
        self._x = x

    def kick(self, phid_impulse: float) -> None:
        """An impulsive disturbance: add ``phid_impulse`` [rad/s] to the pendulum speed."""
        self._x[2] += float(phid_impulse)
