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
the thread that then receives the answer (the driver): :func:`thread_usage` is read at both ends
(the second reading only for a late answer), and of the latency L, the thread ran ``cpu``, waited
for a CPU ``queued`` (runnable, another thread or process on it) and slept the rest. The answer
is ``late_busy`` when ``cpu`` alone was over a period (it would have been late anyway); else
``late_preempted`` when it waited for a CPU longer than it slept; else ``late_waiting`` (it
blocked of its own accord: a lock, the GIL, another process's answer). A late answer without the
readings is counted in ``late_answers`` only.
"""

from __future__ import annotations

import math
import os
import threading
import time

_SCHEDSTAT = threading.local()  # this thread's /proc/thread-self/schedstat, open


def thread_usage() -> tuple[float, float]:
    """(CPU seconds, seconds waiting for a CPU) of the calling thread so far.

    The CPU from the thread's own clock (``time.thread_time()``, CLOCK_THREAD_CPUTIME_ID: its
    running slice included, about 0.6 us a call), the wait from the kernel's
    ``/proc/thread-self/schedstat`` (its second field, one ``pread`` of about 1.6 us; NaN without
    it). schedstat's first field, the run time, is not used: the kernel adds a running thread's
    current slice to it only at the next tick or switch, so the thread reading its own lags by up to
    a tick (kernel 7.3, HZ=250: over busy 5 ms loops it exceeded their wall time in 101 of 400, by up
    to 3.0 ms; the thread clock in 1 of 400, by 5 us). ``getrusage``'s thread CPU is no substitute:
    here it moved by 0.07 ms over 0.7 ms of computation."""
    cpu = time.thread_time()
    fd = getattr(_SCHEDSTAT, "fd", None)
    if fd is None:
        try:
            fd = _SCHEDSTAT.fd = os.open("/proc/thread-self/schedstat", os.O_RDONLY)
        except OSError:
            fd = _SCHEDSTAT.fd = -1
    if fd >= 0:
        try:
            return cpu, int(os.pread(fd, 64, 0).split()[1]) * 1e-9
        except (OSError, ValueError, IndexError):
            pass
    return cpu, math.nan


#: what made a late answer late (the module docstring); its count is the window's ``late_<kind>``
LATE_KINDS = ("busy", "preempted", "waiting")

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
        self.late_busy = 0  # ... its thread computing for over a period
        self.late_preempted = 0  # ... else waiting for a CPU more than sleeping
        self.late_waiting = 0  # ... else sleeping (blocked)
        self._sent: tuple[float, float] = (math.nan, math.nan)  # thread_usage() when the pending sample went out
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

    def sent(self, usage: tuple[float, float] | None = None) -> None:
        """The sample to be answered next went out now (``usage``: :func:`thread_usage` now, by default read)."""
        self._sent = thread_usage() if usage is None else usage
        self._sent_by = threading.get_ident()

    def answered(self, latency: float, usage: tuple[float, float] | None = None) -> None:
        """A round trip of ``latency`` s; a late one is classified (module docstring) from the
        thread's usage since :meth:`sent` (``usage``: :func:`thread_usage` now, by default read)
        when it was sent on this thread."""
        if self.period is not None and latency > self.period and threading.get_ident() == self._sent_by:
            cpu, queued = thread_usage() if usage is None else usage
            self._answered(latency, cpu - self._sent[0], queued - self._sent[1])
        else:
            self._answered(latency)

    def _answered(self, latency: float, cpu: float = math.nan, queued: float = math.nan) -> None:
        self._lat_n += 1
        self._lat_sum += latency
        if latency > self._lat_max:
            self._lat_max = latency
        if self.period is not None and latency > self.period:
            self.late += 1
            if cpu > self.period:
                self.late_busy += 1
            elif queued > latency - cpu - queued:  # False for NaN: not known
                self.late_preempted += 1
            elif queued == queued and cpu == cpu:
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
            out.update({f"late_{kind}": float(getattr(self, f"late_{kind}")) for kind in LATE_KINDS})
        self._reset_window()
        return out
