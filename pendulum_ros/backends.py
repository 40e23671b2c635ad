"""Rig I/O backends of the driver: one small interface for simulation and hardware.

A backend is what sits behind the driver node (ros2_control's hardware
interface, in small): ``sample(u)`` holds the normalized input u for one sample
period and returns the positions measured at its end. ``initial()`` is the
measurement before the first sample. ``ground_truth()`` is the true state where
the backend knows it (simulation), else None. ``close()`` leaves the motor at
u = 0. A hardware backend (serial bridge, DAQ card) implements the same
methods; the sim backend is the default.

Failures: ``sample`` and ``initial`` raise ``BackendError`` when the rig cannot
be reached (unplugged cable, no reply); the driver then holds u = 0, latches an
e-stop and calls ``reconnect()`` (True once the rig answers again) until it
succeeds. ``counters()`` returns the backend's health figures (frames sent,
lost, garbled, reconnects...) for the driver's diagnostics.

``measurement_lag`` (class attribute) is how many samples the measurement that
``sample(u)`` returns lags the end of u's hold: 0 here (the end of u's own
hold), 1 for the serial bridge (the measurement taken when u started to be
held, i.e. the end of the previous hold).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from .params import RigParams
from .sim import Measurement, RigSimulator

BACKENDS = ("sim", "serial")


class BackendError(RuntimeError):
    """The rig's I/O failed (unplugged, no reply, garbled beyond recovery)."""


class Backend(Protocol):
    def initial(self) -> Measurement: ...

    def sample(self, u: float) -> Measurement: ...

    def ground_truth(self) -> np.ndarray | None: ...

    def reconnect(self) -> bool: ...

    def counters(self) -> dict[str, int]: ...

    def close(self) -> None: ...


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


def make_backend(name: str, rig: RigParams, **options: float | str) -> Backend:
    if name == "sim":
        return SimBackend(rig, initial_angle=float(options.get("initial_angle", 0.0)), seed=int(options.get("seed", 0)))
    if name == "serial":
        from .serial_backend import DEFAULT_BAUD, SerialBackend

        return SerialBackend(
            rig,
            str(options.get("device", "")),
            int(options.get("baud", DEFAULT_BAUD)),
            float(options.get("timeout", 0.0)) or None,  # 0: the default for the rig's period
        )
    raise ValueError(f"unknown backend {name!r}; expected one of {', '.join(BACKENDS)}")
