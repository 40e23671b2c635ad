"""The driver's backends by name (``backend`` parameter): ``sim`` or ``serial``."""

from __future__ import annotations

from ..params import RigParams
from .base import Backend
from .serial_backend import DEFAULT_BAUD, SerialBackend
from .sim_backend import SimBackend

BACKENDS = ("sim", "serial")


def make_backend(name: str, rig: RigParams, **options: float | str) -> Backend:
    if name == "sim":
        return SimBackend(rig, initial_angle=float(options.get("initial_angle", 0.0)), seed=int(options.get("seed", 0)))
    if name == "serial":
        return SerialBackend(
            rig,
            str(options.get("device", "")),
            int(options.get("baud", DEFAULT_BAUD)),
            float(options.get("timeout", 0.0)) or None,  # 0: the default for the rig's period
        )
    raise ValueError(f"unknown backend {name!r}; expected one of {', '.join(BACKENDS)}")
