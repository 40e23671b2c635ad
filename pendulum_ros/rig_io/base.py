"""The driver's backend interface: one small ``Backend`` for simulation and hardware.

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
succeeds. ``ForeignWriter`` (a ``BackendError``) says that someone else writes on the rig's
link while the backend still holds it: the driver latches the e-stop with that reason and
stays connected (its u = 0 frames keep the link). ``counters()`` returns the backend's health figures (frames sent,
lost, garbled, reconnects...) for the driver's diagnostics.

``measurement_lag`` (class attribute) is how many samples the measurement that
``sample(u)`` returns lags the end of u's hold: 0 here (the end of u's own
hold), 1 for the serial bridge (the measurement taken when u started to be
held, i.e. the end of the previous hold).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


class BackendError(RuntimeError):
    """The rig's I/O failed (unplugged, no reply, garbled beyond recovery)."""


class ForeignWriter(BackendError):
    """Another writer on the rig's link (frames the backend did not send or ask for); the link
    itself still works. The message starts with "foreign writer on the link"."""

    def __init__(self, detail: str) -> None:
        super().__init__(f"foreign writer on the link: {detail}")


@dataclass(slots=True)
class Measurement:
    """What the rig's I/O reports at the end of a sample: positions only (m or rad, rad)."""

    position: float
    angle: float


class Backend(Protocol):
    def initial(self) -> Measurement: ...

    def sample(self, u: float) -> Measurement: ...

    def ground_truth(self) -> np.ndarray | None: ...

    def reconnect(self) -> bool: ...

    def counters(self) -> dict[str, int]: ...

    def close(self) -> None: ...
