"""The supervisor node's watch over its inputs, beside the mode machine (no ROS, no clock of its own).

- :class:`ControllerAnswers`: per sample, wait for the active balance controller's answer up to a
  deadline, bridge a missing answer with the latest one for at most ``stale_samples - 1``
  samples, then report the controller as gone (the mode machine falls back or faults);
- :class:`LivenessMonitor`: a silent driver (counted in the supervisor's own watchdog ticks) and
  a stalled estimator (suspected on a sample, confirmed at the next on-time tick);
- :func:`parse_steps` and :class:`ReferenceSteps`: the scripted reference steps.

Times are arguments: ``now`` is the caller's steady (wall) clock in s, stamps are the samples'
stamps in ns, ``t`` is rig time from the first sample in s.
"""

from __future__ import annotations

import math
from typing import Mapping, Sequence

from .supervisor import CONTROLLED, CONTROLLERS, Mode

#: Period of the supervisor's watchdog timer [s]. Driver silence is counted in watchdog ticks,
#: each worth at most 2 periods, so a stall of the supervisor's own process (descheduled on a
#: loaded machine, with the driver's samples queued behind it) is not taken for a silent driver.
WATCH_PERIOD = 0.005


class ControllerAnswers:
    """The balance controllers' latest answers and the sample the supervisor waits on.

    A controller is *alive* for the sample with stamp s when its latest answer is for a sample
    less than ``stale_samples`` periods before s: a missing answer is bridged with its latest u
    for at most ``stale_samples - 1`` samples, then it counts as gone (``None`` in
    :meth:`outputs`; :meth:`Supervisor.command <pendulum_ros.loop.supervisor.Supervisor.command>`
    then lets the other controller take over, or faults with none alive).

    Parameters
    ----------
    sample_period : the rig's sample period [s]
    stale_samples : a controller this many samples behind counts as gone (>= 1)
    lockstep : wait for every live controller (their state must not depend on scheduling), not
        only for the active one while it acts (CATCH, BALANCE)
    """

    def __init__(self, sample_period: float, stale_samples: int, lockstep: bool) -> None:
        self.dt_ns = int(round(sample_period * 1e9))
        self.stale_ns = stale_samples * self.dt_ns
        self.lockstep = lockstep
        self.latest: dict[str, tuple[int, float]] = {}  # name -> (stamp [ns], u) of its latest answer
        self.pending: int | None = None  # stamp of the sample waiting for answers [ns]
        self.deadline = math.inf  # caller's clock [s]
        self.late = 0  # samples finished without the answers waited for (deadline or next sample)
        self.samples = 0  # samples finished
        self._outputs: dict[str, float | None] = {n: None for n in CONTROLLERS}

    def expect(self, stamp: int, deadline: float) -> None:
        """Wait for answers to the sample ``stamp`` [ns] until ``deadline`` (caller's clock) [s]."""
        self.pending = stamp
        self.deadline = deadline

    def drop(self) -> None:
        """Stop waiting (a fault or the end of the run sends u = 0 instead)."""
        self.pending = None

    def answer(self, name: str, stamp: int, u: float) -> bool:
        """Controller ``name`` answered sample ``stamp`` [ns] with ``u``; True if that is the
        sample waited on (the caller tries to finish it)."""
        self.latest[name] = (stamp, u)
        return self.pending is not None and stamp == self.pending

    def overdue(self, now: float) -> bool:
        """A sample is waiting and its deadline has passed."""
        return self.pending is not None and now >= self.deadline

    def _answered(self, name: str, stamp: int) -> bool:
        last = self.latest.get(name)
        return last is not None and last[0] == stamp

    def _alive(self, name: str, stamp: int) -> bool:
        last = self.latest.get(name)
        return last is not None and stamp - last[0] < self.stale_ns

    def _waiting(self, stamp: int, mode: Mode, active: str) -> bool:
        acting = mode in CONTROLLED
        if self.lockstep:
            return any(
                (self._alive(n, stamp) or n == active and acting) and not self._answered(n, stamp) for n in CONTROLLERS
            )
        return acting and not self._answered(active, stamp)

    def outputs(self, now: float, mode: Mode, active: str, force: bool = False) -> Mapping[str, float | None] | None:
        """Each controller's u for the waiting sample (None: gone), or None while still waiting.

        Waits while an answer that matters is missing, ``now`` is before the deadline and not
        ``force`` (the next sample came). Finishing with an answer missing counts as late.
        The mapping is reused from sample to sample.
        """
        stamp = self.pending
        if stamp is None:
            return None
        waiting = self._waiting(stamp, mode, active)
        if waiting and not force and now < self.deadline:
            return None
        out = self._outputs
        for n in CONTROLLERS:
            out[n] = self.latest[n][1] if self._alive(n, stamp) else None
        self.late += 1 if waiting else 0
        self.samples += 1
        self.pending = None
        return out

    def fallback_note(self, gone: str, now_active: str) -> str:
        """The log line of a fallback from ``gone`` to ``now_active``."""
        last = self.latest.get(gone)
        return f"fallback: {gone} -> {now_active} (last answer from {gone}: " + (
            f"sample t={last[0] * 1e-9:.4f} s)" if last else "none)"
        )


class LivenessMonitor:
    """Is the driver silent, is the estimator stalled? Fed with the stamps of ``joint_states``
    and ``state_estimate`` and run once per watchdog tick; :meth:`tick` returns a fault reason.

    - driver silent: no sample (``joint_states`` or ``state_estimate``) for more than
      ``driver_timeout`` s of the supervisor's own run time. Each tick adds the time since the
      previous one, but at most 2 watch periods: a later tick means this process itself was not
      running, and the driver's samples may be queued behind it.
    - estimator stalled: a ``joint_states`` sample ``stale_samples`` periods ahead of the latest
      estimate makes the estimator suspect; the suspicion is dropped when the estimates catch up
      and confirmed at the next on-time tick (at most 2 periods after the previous one). Samples
      can arrive in a burst ahead of estimates already on their way (a reader that matched late
      at start-up, DDS threads descheduled), and that is not a stalled estimator.

    Parameters
    ----------
    sample_period : the rig's sample period [s]
    stale_samples : the estimator this many samples behind is suspect
    driver_timeout : silence that is a fault [s]; may be changed at any time
    watch_period : period of the caller's watchdog timer [s]
    """

    def __init__(
        self, sample_period: float, stale_samples: int, driver_timeout: float, watch_period: float = WATCH_PERIOD
    ) -> None:
        self.dt_ns = int(round(sample_period * 1e9))
        self.stale_ns = stale_samples * self.dt_ns
        self.driver_timeout = driver_timeout
        self.max_tick = 2 * watch_period
        self.js_stamp: int | None = None  # latest joint_states [ns]
        self.est_stamp: int | None = None  # latest state_estimate [ns]
        self.data_wall: float | None = None  # caller's clock at the latest sample of either [s]
        self.silent = 0.0  # seconds the supervisor was awake since the latest sample
        self.est_suspect = False
        self.last_tick: float | None = None

    def joint_states(self, stamp: int, now: float) -> None:
        """A ``joint_states`` sample stamped ``stamp`` [ns] arrived at ``now`` [s]."""
        self.js_stamp = stamp
        self.data_wall = now
        self.silent = 0.0
        if self.est_stamp is not None and stamp - self.est_stamp >= self.stale_ns:
            self.est_suspect = True  # the next on-time tick confirms it

    def estimate(self, stamp: int, now: float) -> None:
        """A ``state_estimate`` stamped ``stamp`` [ns] arrived at ``now`` [s] (a sample the driver
        published, too)."""
        self.est_stamp = stamp
        self.data_wall = now
        self.silent = 0.0

    @property
    def newest(self) -> int:
        """Stamp of the newest sample seen [ns] (0 before the first)."""
        return max((s for s in (self.js_stamp, self.est_stamp) if s is not None), default=0)

    def tick(self, now: float) -> str | None:
        """One watchdog tick at ``now`` [s]: the fault reason, or None when all is well."""
        last = self.last_tick
        on_time = last is not None and now - last <= self.max_tick
        if last is not None and self.data_wall is not None:
            self.silent += min(now - last, self.max_tick)
        self.last_tick = now
        reason = None
        if self.est_suspect and self.js_stamp is not None and self.est_stamp is not None:
            behind = self.js_stamp - self.est_stamp
            if behind < self.stale_ns:
                self.est_suspect = False  # the estimates caught up
            elif on_time:
                reason = (
                    f"estimator stalled: last state_estimate at t={self.est_stamp * 1e-9:.4f} s, "
                    f"{behind / self.dt_ns:.0f} samples behind joint_states"
                )
        if reason is None and self.data_wall is not None and self.silent > self.driver_timeout:
            stamp = self.js_stamp if self.js_stamp is not None else self.est_stamp
            reason = (
                f"driver silent: no joint_states or state_estimate for {self.silent:.3f} s of "
                f"supervisor run time ({now - self.data_wall:.3f} s wall) after the one at "
                f"t={(stamp or 0) * 1e-9:.4f} s"
            )
        return reason


def parse_steps(items: Sequence[str]) -> list[tuple[float, float]]:
    """["VALUE@T", ...] -> [(T, VALUE)] sorted by T; ValueError naming the bad item."""
    steps = []
    for item in items:
        try:
            value, t = item.split("@")
            steps.append((float(t), float(value)))
        except ValueError:
            raise ValueError(f"parameter 'reference_steps': {item!r} is not VALUE@T") from None
        if not all(math.isfinite(v) for v in steps[-1]):
            raise ValueError(f"parameter 'reference_steps': {item!r} is not finite")
    return sorted(steps)


class ReferenceSteps:
    """Scripted reference: the value of the latest step at or before t, else the base reference.

    ``steps`` are ``[(T, VALUE)]`` (T in rig seconds from the first sample), e.g. from
    :func:`parse_steps`; a step at T applies from the sample at T on (1 ns of rounding allowed).
    """

    def __init__(self, steps: Sequence[tuple[float, float]]) -> None:
        self.steps = tuple(sorted(steps))

    def at(self, t: float, base: float) -> float:
        """The reference at rig time ``t`` [s]; ``base`` (the ``reference`` parameter) before the first step."""
        r = base
        for ts, value in self.steps:
            if t >= ts - 1e-9:
                r = value
        return r
