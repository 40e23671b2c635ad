"""Loop timing of a periodic or per-sample callback, for the nodes' diagnostics (no ROS).

``tick(now)`` at the start of each period/sample, ``done(now)`` at its end,
``answered(latency)`` where a node measures a round trip (the driver: sample
published -> command for it received). ``window()`` returns the figures since the
last call and starts a new window; the totals (``ticks``, ``overruns``, ``late``)
keep counting. An overrun is a period that started more than half a period
late (:data:`OVERRUN_FACTOR`, the bench's rule too), or a callback that took
longer than the period. Every figure is a running sum or maximum: nothing is
allocated per sample.

A late answer says why it was late where ``sent()`` was called when its sample went out, on
the thread that then receives the answer (the driver; :func:`thread_usage` read at both ends,
the second reading only for a late answer): ``late_busy``, the thread's own CPU time in between
was over a period (it would have been late alone); else ``late_preempted``, it was switched out
involuntarily meanwhile (another thread or process took its CPU); else ``late_waiting``, it was
off the CPU of its own accord (it waited: for another process's answer, the GIL, a lock). A late
answer without the readings is counted in ``late_answers`` only.
"""

from __future__ import annotations

import math
import resource
import threading

_RUSAGE_THREAD = getattr(resource, "RUSAGE_THREAD", None)


def thread_usage() -> tuple[float, int]:
    """(CPU seconds, involuntary context switches) of the calling thread so far; (NaN, 0) where
    the OS has no per-thread usage. One ``getrusage`` call (about 1 us here)."""
    if _RUSAGE_THREAD is None:
        return math.nan, 0
    r = resource.getrusage(_RUSAGE_THREAD)
    return r.ru_utime + r.ru_stime, r.ru_nivcsw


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
        self.late_preempted = 0  # ... while the thread was switched out involuntarily
        self.late_waiting = 0  # ... while it waited without being preempted
        self.late_busy = 0  # ... while it computed
        self._sent: tuple[float, int] = (math.nan, 0)  # thread_usage() when the pending sample went out
        self._sent_by = 0  # ... on this thread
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

    def sent(self, usage: tuple[float, int] | None = None) -> None:
        """The sample to be answered next went out now (``usage``: :func:`thread_usage` now, by default read)."""
        self._sent = thread_usage() if usage is None else usage
        self._sent_by = threading.get_ident()

    def answered(self, latency: float, usage: tuple[float, int] | None = None) -> None:
        """A round trip of ``latency`` s; a late one is classified (module docstring) from the
        thread's usage since :meth:`sent` (``usage``: :func:`thread_usage` now, by default read)
        when it was sent on this thread."""
        if self.period is not None and latency > self.period and threading.get_ident() == self._sent_by:
            cpu, switches = thread_usage() if usage is None else usage
            self._answered(latency, cpu - self._sent[0], switches - self._sent[1])
        else:
            self._answered(latency)

    def _answered(self, latency: float, cpu: float = math.nan, switches: int = 0) -> None:
        self._lat_n += 1
        self._lat_sum += latency
        if latency > self._lat_max:
            self._lat_max = latency
        if self.period is not None and latency > self.period:
            self.late += 1
            if cpu != cpu:  # NaN: not known
                return
            if cpu > self.period:
                self.late_busy += 1
            elif switches > 0:
                self.late_preempted += 1
            else:
                self.late_waiting += 1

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
        if self._sent_by:  # a callback that says when its samples go out: why its late answers were late
            out.update(late_busy=float(self.late_busy), late_preempted=float(self.late_preempted))
            out["late_waiting"] = float(self.late_waiting)
        self._reset_window()
        return out
