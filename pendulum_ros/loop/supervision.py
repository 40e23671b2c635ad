"""The supervisor node's watch over its inputs, beside the mode machine (no ROS, no clock of its own).

- :class:`ControllerAnswers`: per sample, wait for the active balance controller's answer up to a
  deadline, bridge a missing answer with the latest one for at most ``stale_samples - 1``
  samples, then report the controller as gone (the mode machine falls back or faults);
- :class:`LivenessMonitor`: a silent driver (counted in the supervisor's own watchdog ticks) and
  a stalled estimator (suspected on a sample, confirmed at the next on-time tick);
- :func:`parse_steps` and :class:`ReferenceSteps`: the scripted reference steps;
- :class:`ModeRepeat`: when the mode text is published (on change and once per period);
- :class:`SupervisorLoop`: all of these and the mode machine, sample by sample as the node runs them.

Times are arguments: ``now`` is the caller's steady (wall) clock in s, stamps are the samples'
stamps in ns (real time: the ROS clock; lockstep: from 0), ``t`` is run time in s: the stamp less
the driver's epoch (``SupervisorLoop.set_epoch``), counted from the first sample until that is known.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from ..params import RigParams
from .supervisor import CONTROLLED, CONTROLLERS, Mode, Supervisor

#: Period of the supervisor's watchdog timer [s]. Driver silence is counted in watchdog ticks,
#: each worth at most 2 periods, so a stall of the supervisor's own process (descheduled on a
#: loaded machine, with the driver's samples queued behind it) is not taken for a silent driver.
WATCH_PERIOD = 0.005
#: The share of the travel limit a position reference may ask for: |r| <= REFERENCE_SHARE *
#: travel_limit. The rest is room for the step response: in ``simulate`` a step to half the
#: travel overshoots to 0.71 m of the linear rig's 1 m (LQ; 0.61 m with the dynamic controller)
#: and to 4.03 rad of the rotary rig's 6.28 rad, inside the driver's e-stop band (latched at
#: 0.9 x travel_limit by default, with the coasting distance on top).
REFERENCE_SHARE = 0.5
#: ``controller_timeout`` may not be shorter than this many sample periods: an answer takes
#: 0.1-0.4 ms to come back in the composed graph here, and a shorter wait turns every sample
#: into a late answer. (The real-time default, 0.8 periods, leaves the rest of the period for
#: the command to reach the driver before its next sample, so the floor is not one period.)
MIN_TIMEOUT_SAMPLES = 0.5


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
        self.epoch_ns = 0  # the driver's run start [ns]: texts give run times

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
            f"sample t={(last[0] - self.epoch_ns) * 1e-9:.4f} s)" if last else "none)"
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
        self.epoch_ns = 0  # the driver's run start [ns]: texts give run times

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
                    f"estimator stalled: last state_estimate at t={(self.est_stamp - self.epoch_ns) * 1e-9:.4f} s, "
                    f"{behind / self.dt_ns:.0f} samples behind joint_states"
                )
        if reason is None and self.data_wall is not None and self.silent > self.driver_timeout:
            stamp = self.js_stamp if self.js_stamp is not None else self.est_stamp
            reason = (
                f"driver silent: no joint_states or state_estimate for {self.silent:.3f} s of "
                f"supervisor run time ({now - self.data_wall:.3f} s wall) after the one at "
                f"t={((stamp or self.epoch_ns) - self.epoch_ns) * 1e-9:.4f} s"
            )
        return reason


def reference_limit(rig: RigParams) -> float:
    """The largest |reference| the supervisor accepts [m or rad]: :data:`REFERENCE_SHARE` of the travel."""
    return REFERENCE_SHARE * rig.travel_limit


def reference_reason(value: float, rig: RigParams) -> str:
    """Why ``value`` is not a usable position reference on ``rig`` ("" when it is)."""
    lim = reference_limit(rig)
    if isinstance(value, (int, float)) and math.isfinite(value) and abs(value) <= lim:
        return ""
    unit = "m" if rig.system == "linear" else "rad"
    return (
        f"must be a finite reference within +-{lim:g} {unit} ({REFERENCE_SHARE:g} x travel_limit "
        f"{rig.travel_limit:g} {unit}), got {value!r}"
    )


def timeout_reason(value: float, rig: RigParams) -> str:
    """Why ``value`` is not a usable ``controller_timeout`` on ``rig`` ("" when it is)."""
    low = MIN_TIMEOUT_SAMPLES * rig.sample_period
    if isinstance(value, (int, float)) and math.isfinite(value) and value >= low - 1e-15:
        return ""
    return f"must be at least {MIN_TIMEOUT_SAMPLES:g} sample periods ({low:g} s), got {value!r}"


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


class ModeRepeat:
    """When to publish the mode text: when forced, when it changed, and once per ``period`` [s]
    of rig time while it does not change (late joiners and bags see it)."""

    def __init__(self, period: float) -> None:
        self.period = period
        self.text = ""
        self.t = -math.inf

    def due(self, text: str, t: float, force: bool = False) -> bool:
        """Publish ``text`` at rig time ``t`` [s]? (If so it counts as published.)"""
        if force or text != self.text or t - self.t >= self.period - 1e-9:
            self.text, self.t = text, t
            return True
        return False


@dataclass(frozen=True)
class SupervisorConfig:
    """The supervisor node's parameters as declared (the writable ones: their start values).

    swingup_law : the first swing-up law (chapter 3); interception : ``"hard"`` or ``"soft"`` (3.3)
    active_controller : ``"lqr"`` or ``"dynamic"``; reference : base reference [m or rad]
    reference_steps : ``(T [s], VALUE)`` sorted; autostart : swing up at the first sample
        (the node's default: :meth:`autostart_default` of its ``backend``)
    duration : end of the run [s of rig time], 0: none; lockstep : the driver runs in lockstep
    controller_timeout : wait for an answer [s, wall]; stale_samples : samples until gone
    driver_timeout : driver silence that is a fault [s of the supervisor's run time]
    """

    swingup_law: str = "energy"
    interception: str = "hard"
    active_controller: str = "lqr"
    reference: float = 0.0
    reference_steps: tuple[tuple[float, float], ...] = ()
    autostart: bool = True
    duration: float = 0.0
    lockstep: bool = False
    controller_timeout: float = 5.0
    stale_samples: int = 3
    driver_timeout: float = 30.0

    def problem(self, rig: RigParams) -> str:
        """The first rule of ``rig`` this config breaks, worded "parameter 'NAME': ..." ("" if none):
        a reference beyond :func:`reference_limit`, a ``controller_timeout`` under
        :data:`MIN_TIMEOUT_SAMPLES` periods, a step at a negative or non-finite time."""
        checks = [("reference", reference_reason(self.reference, rig))]
        for t, value in self.reference_steps:
            why = reference_reason(value, rig) or ("" if math.isfinite(t) and t >= 0 else f"T must be >= 0, got {t!r}")
            checks.append(("reference_steps", why and f"{value!r}@{t!r}: {why}"))
        checks.append(("controller_timeout", timeout_reason(self.controller_timeout, rig)))
        return next((f"parameter '{name}': {why}" for name, why in checks if why), "")

    @staticmethod
    def autostart_default(backend: str) -> bool:
        """In simulation the swing-up starts by itself; on hardware never: the rig moves only
        after an operator's ``start``."""
        return backend == "sim"


class SupervisorLoop:
    """The supervisor node's flow per sample: the mode machine, the controllers' answers, the
    liveness monitor and the reference steps, wired as the node runs them (no ROS, no clock).

    Per ``state_estimate``: :meth:`finish` the previous sample if it still waits (``force``),
    :meth:`estimate` (rig time from the first sample, autostart, mode update, reference),
    :meth:`wait` for the answers, :meth:`finish` when they came or at the deadline.
    ``reference``, ``controller_timeout`` and ``liveness.driver_timeout`` may change at any time
    (:meth:`apply`).
    """

    def __init__(self, rig: RigParams, cfg: SupervisorConfig, watch_period: float = WATCH_PERIOD) -> None:
        problem = cfg.problem(rig)
        if problem:
            raise ValueError(problem)
        period = rig.sample_period
        self.core = Supervisor(rig, cfg.swingup_law, cfg.interception, active=cfg.active_controller)
        self.answers = ControllerAnswers(period, cfg.stale_samples, cfg.lockstep)
        self.liveness = LivenessMonitor(period, cfg.stale_samples, cfg.driver_timeout, watch_period)
        self.steps = ReferenceSteps(cfg.reference_steps)
        self.reference, self.controller_timeout = cfg.reference, cfg.controller_timeout
        self.autostart, self.duration = cfg.autostart, cfg.duration
        self.t0: float | None = None  # run time of the first sample, 0 once the epoch is known [s]
        self.epoch_ns = 0  # the driver's run start (driver/epoch) [ns]: the caller's t is stamp - this
        self.epoch_known = False
        self.t_rel = 0.0  # rig time of the latest sample from the first [s]
        self.finished = False  # the run is over (duration, or the driver finished)
        self.driver_status = ""  # the driver's latest status ("" before the first)
        self.sample: tuple[int, float, Any, float] = (0, 0.0, None, 0.0)  # (stamp [ns], t [s], x_hat, r)
        self.note = ""  # log line of the latest finished sample: a fallback or a fault ("" if none)
        self.fallback = False  # the latest finished sample fell back to the other controller

    def apply(self, changes: Mapping[str, Any]) -> None:
        """Runtime changes of ``reference``, ``controller_timeout``, ``driver_timeout``."""
        self.reference = changes.get("reference", self.reference)
        self.controller_timeout = changes.get("controller_timeout", self.controller_timeout)
        self.liveness.driver_timeout = changes.get("driver_timeout", self.liveness.driver_timeout)

    def estimate(self, t: float, stamp: int, x_hat: Any, now: float) -> list[str]:
        """The estimate of the sample ``stamp`` [ns] at rig clock ``t`` [s], received at ``now``
        [s]: the mode machine's events (mode changes, swaps, faults) for the log."""
        self.liveness.estimate(stamp, now)  # an estimate is a sample the driver published, too
        if self.t0 is None:
            if not self.epoch_known:  # until driver/epoch comes, texts give run time from this sample
                self.answers.epoch_ns = self.liveness.epoch_ns = stamp
            self.t0 = 0.0 if self.epoch_known else t
            if self.autostart:
                self.core.start(0.0)
        self.t_rel = t - self.t0
        events = self.core.update(self.t_rel, x_hat).events
        self.sample = (stamp, self.t_rel, x_hat, self.steps.at(self.t_rel, self.reference))
        return events

    def set_epoch(self, epoch_ns: int) -> None:
        """The driver's run start (its ``driver/epoch``) [ns]: run time counts from it (the caller
        passes t = stamp - epoch), not from the first sample this supervisor happened to see."""
        self.epoch_ns = self.answers.epoch_ns = self.liveness.epoch_ns = epoch_ns
        self.epoch_known = True
        if self.t0 is not None:
            self.t0 = 0.0

    def wait(self, now: float) -> None:
        """Wait for the answers to the latest sample until ``now + controller_timeout`` [s]."""
        self.answers.expect(self.sample[0], now + self.controller_timeout)

    def finish(self, now: float, force: bool = False) -> float | None:
        """The u for the waiting sample once its answers are in (see :meth:`ControllerAnswers.outputs`),
        else None. Sets :attr:`note` and :attr:`fallback`."""
        outputs = self.answers.outputs(now, self.core.mode, self.core.active, force)
        if outputs is None:
            return None
        core = self.core
        _stamp, t, x_hat, _r = self.sample
        mode, active = core.mode, core.active
        u = core.command(t, x_hat, outputs)  # may fall back or fault
        self.fallback = core.active != active
        if self.fallback:
            self.note = self.answers.fallback_note(active, core.active)
        else:
            self.note = core.fault_reason if core.mode != mode else ""
        if self.duration and t >= self.duration - 1e-9:
            self.finished = True
        return u

    def health_fault(self, reason: str) -> bool:
        """Fault from a health check (unless already faulted or finished); True if it faulted now
        (the caller sends u = 0 at once, not at the next estimate)."""
        if self.core.mode == Mode.FAULT or self.finished:
            return False
        self.core.fault(self.t_rel, reason)
        self.answers.drop()
        return True

    def request_rearm(self, t: float) -> str:
        """An operator's re-arm (refused while the driver is not ``ok``): "" or why it was refused."""
        return self.core.request_rearm(t, self.driver_status)

    def end_run(self) -> bool:
        """The run is over (the driver's ``duration``): no more samples or health checks; True the
        first time (the caller sends u = 0)."""
        if self.finished:
            return False
        self.finished = True
        self.answers.drop()
        return True

    def diagnostics(self) -> dict[str, Any]:
        """The supervisor's figures for its diagnostics status."""
        c = self.core
        return {
            "mode": c.mode.value,
            "active_controller": c.active,
            "fault_reason": c.fault_reason,
            "needs_rearm": c.needs_rearm,
            "driver_status": self.driver_status,
            "swingups": c.swingups,
            "late_controller_answers": self.answers.late,
        }

    def level(self) -> tuple[int, str]:
        """Diagnostics level and message: ERROR with the reason in FAULT, else OK and the mode."""
        c = self.core
        return (2, f"fault: {c.fault_reason}") if c.mode == Mode.FAULT else (0, c.mode.value)

    def report(self) -> str:
        """What happened, for the person who started the run."""
        c = self.core
        return (
            f"supervisor: {self.answers.samples} samples ({self.t_rel:.2f} s rig time), swing-ups {c.swingups}, "
            f"mode {c.mode.value}, active {c.active}, late controller answers {self.answers.late}"
        )
