"""Loop timing of a periodic or per-sample callback, for the nodes' diagnostics (no ROS).

``tick(now)`` at the start of each period/sample, ``done(now)`` at its end,
``answered(latency)`` where a node measures a round trip (the driver: sample
published -> command for it received). ``window()`` returns the figures since the
last call and starts a new window; the totals (``ticks``, ``overruns``, ``late``)
keep counting. An overrun is a period that started more than half a period
late (:data:`OVERRUN_FACTOR`, the bench's rule too), or a callback that took
longer than the period. Every figure is a running sum or maximum: nothing is
allocated per sample.
"""

from __future__ import annotations

import math

#: a period that starts more than this many periods after the previous one is an overrun (also in ``bench``)
OVERRUN_FACTOR = 1.5


class LoopStats:
    """Windowed interval, busy-time and latency figures of one callback (see the module docstring).

    Parameters
    ----------
    period : the callback's nominal period [s], or None for an aperiodic one (no overruns, no late answers)
    """

    def __init__(self, period: float | None) -> None:
        self.period = period
        self.ticks = 0
        self.overruns = 0
        self.late = 0  # answers that took longer than a period
        self._last: float | None = None
        self._start = 0.0
        self._reset_window()

    def _reset_window(self) -> None:
        self._n = 0
        self._gap_max = 0.0
        self._busy_sum = 0.0
        self._busy_max = 0.0
        self._lat_n = 0
        self._lat_sum = 0.0
        self._lat_max = 0.0

    def tick(self, now: float) -> None:
        if self._last is not None:
            gap = now - self._last
            if gap > self._gap_max:
                self._gap_max = gap
            if self.period is not None and gap > OVERRUN_FACTOR * self.period:
                self.overruns += 1
        self._last = now
        self._start = now
        self.ticks += 1
        self._n += 1

    def done(self, now: float) -> None:
        busy = now - self._start
        self._busy_sum += busy
        if busy > self._busy_max:
            self._busy_max = busy
        if self.period is not None and busy > self.period:
            self.overruns += 1

    def answered(self, latency: float) -> None:
        self._lat_n += 1
        self._lat_sum += latency
        if latency > self._lat_max:
            self._lat_max = latency
        if self.period is not None and latency > self.period:
            self.late += 1

    def window(self) -> dict[str, float]:
        """Figures of the window just ended (times in ms) and the running totals."""
        n = self._n
        out = {
            "samples_in_window": float(n),
            "max_interval_ms": self._gap_max * 1e3,
            "mean_busy_ms": self._busy_sum / n * 1e3 if n else 0.0,
            "max_busy_ms": self._busy_max * 1e3,
            "mean_latency_ms": self._lat_sum / self._lat_n * 1e3 if self._lat_n else math.nan,
            "max_latency_ms": self._lat_max * 1e3 if self._lat_n else math.nan,
            "samples": float(self.ticks),
            "overruns": float(self.overruns),
            "late_answers": float(self.late),
        }
        self._reset_window()
        return out
