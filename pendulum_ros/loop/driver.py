"""The driver's per-sample rules: the last line before the motor (pure logic, no ROS; clocks are arguments).

- :class:`DriverSafety`: what u reaches the motor (below);
- :class:`GuardedRig`: the backend behind the safety layer (any failure: e-stop, u = 0;
  reconnection; the homing offset; the u held over each sample);
- :class:`CommandLedger`: which sample a command answers and whether it is fresh enough to act
  on; when the held command expires; in lockstep, whether the pending sample timed out;
- :class:`RecorderGate`: in lockstep, whether the next sample must wait for the recorder;
- :class:`ReconnectThrottle`, :func:`run_over`, :func:`status_text`, :func:`status_level`,
  :func:`diagnostic_values`, :func:`report_text`: the driver node's other rules and texts.

The node (``pendulum_ros.nodes.driver``) only converts messages, calls these and publishes.

Safety
------
One :class:`DriverSafety` per driver. Per sample the driver calls
:meth:`DriverSafety.output` for the u to apply, and :meth:`DriverSafety.observe`
with the measured position afterwards. Commands go through
:meth:`DriverSafety.accept`. The rules, in order of precedence:

1. **E-stop latch.** While latched, u = 0. It latches on a call of
   :meth:`estop` (the driver's ``driver/estop`` service, an exception, a backend
   error) and when the cart/arm is about to leave its travel range
   (:meth:`observe`); only :meth:`reset` clears it, and only when the rig is
   back inside the range.
2. **Homing.** With ``require_homing`` (the linear rig on hardware: the cart's
   zero is wherever it was when the encoder powered up), u = 0 until
   :meth:`home` marks the current position as zero.
3. **Command watchdog.** u = 0 when no valid command arrived for
   ``watchdog_periods`` samples.
4. **Validation.** A non-finite command or one outside the input limit is
   rejected and counted (it never reaches the motor, and does not feed the
   watchdog).

Travel range: the e-stop latches when ``|p|`` or the point where the cart/arm
would coast to with u = 0 leaves ``travel_limit - margin``. The coasting
distance under u = 0 of ``p'' = -b p' - mu sgn(p')`` from speed v is
``v/b - mu/b^2 ln(1 + b v / mu)`` (v/b without Coulomb friction), taken from
the speed the cart/arm may reach before u = 0 acts (two samples of full input
on top of the estimate); the pendulum's push on the cart/arm (K1 terms) is
what ``margin`` is for.

Stale commands
--------------
A command's stamp names the ``joint_states`` sample it answers; the driver remembers when (its
own wall clock) it published each of its last :data:`RECENT` samples (:class:`CommandLedger`).
Real time: a command is applied only if that sample went out at most ``max_answer_age`` ago
(twice the watchdog) and is not older than the one held, and the held command expires by the
same rule, so a driver that was itself frozen never resumes with an answer to a sample from
before the freeze, in whatever order the backlog arrives. Lockstep: only the first answer to the
sample now pending counts; a late answer to a sample that timed out is dropped, not paired with
the next one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

from ..params import RigParams
from ..rig_io.base import Backend, BackendError, ForeignWriter, Measurement
from .saturation import saturate


def coast_distance(v: float, b: float, mu: float) -> float:
    """How far a cart/arm moving at v travels with u = 0 (signed like v)."""
    s = abs(v)
    if b <= 0:
        return math.copysign(math.inf, v) if s > 0 else 0.0
    d = s / b
    if mu > 0:
        d -= mu / (b * b) * math.log1p(b * s / mu)
    return math.copysign(d, v)


@dataclass
class SafetyCounters:
    commands: int = 0
    rejected_nonfinite: int = 0
    rejected_range: int = 0
    rejected_stale: int = 0
    rejected_malformed: int = 0
    rejected_foreign: int = 0  # not from the one verified commander (loop.inputs)
    watchdog_trips: int = 0
    watchdog_samples: int = 0
    estops: int = 0
    resets: int = 0
    resets_refused: int = 0
    max_abs_u: float = 0.0


@dataclass
class DriverSafety:
    """Safety rules of the driver for one rig.

    Parameters
    ----------
    rig : rig parameters (input and travel limits, the model's b and mu for the coasting distance)
    watchdog_periods : u = 0 after this many samples without a valid command (>= 1)
    margin : distance inside ``travel_limit`` at which the e-stop latches [m or rad]
    require_homing : hold u = 0 until :meth:`home`
    """

    rig: RigParams
    watchdog_periods: int = 3
    margin: float = 0.0
    require_homing: bool = False
    counters: SafetyCounters = field(default_factory=SafetyCounters)

    def __post_init__(self) -> None:
        if self.watchdog_periods < 1:
            raise ValueError(f"watchdog_periods must be >= 1, got {self.watchdog_periods}")
        if not (0.0 <= self.margin < self.rig.travel_limit):
            raise ValueError(f"travel margin must be in [0, {self.rig.travel_limit}), got {self.margin}")
        self.estop_reason = ""
        self.homed = not self.require_homing
        self.u_cmd = 0.0
        self._age = self.watchdog_periods  # no command yet: starved
        self._starved = True
        self._p_hist: list[float] = []
        self.position = 0.0
        self.velocity = 0.0
        self._dt = self.rig.sample_period

    # ------------------------------------------------------------------ inputs
    @property
    def soft_limit(self) -> float:
        return self.rig.travel_limit - self.margin

    @property
    def latched(self) -> bool:
        return bool(self.estop_reason)

    def accept(self, u: float, fresh: bool = True) -> bool:
        """A command from the graph; False (and counted) when rejected.

        ``fresh=False``: the caller found that the command answers a sample too old to act on (the
        driver: not among its recent samples, or published longer ago than the watchdog allows);
        a stale command never replaces the held one, even when it is 0, which the watchdog gives anyway.
        """
        self.counters.commands += 1
        if not isinstance(u, (int, float)) or not math.isfinite(u):
            self.counters.rejected_nonfinite += 1
            return False
        if abs(u) > self.rig.input_limit:
            self.counters.rejected_range += 1
            return False
        if not fresh:
            self.counters.rejected_stale += 1
            return False
        self.u_cmd = float(u)
        self._age = 0
        return True

    def malformed(self) -> None:
        """A command message that holds no single u (counted, never applied)."""
        self.counters.commands += 1
        self.counters.rejected_malformed += 1

    def foreign(self) -> None:
        """A command while the input is not its one verified commander's alone (counted, never applied)."""
        self.counters.commands += 1
        self.counters.rejected_foreign += 1

    def estop(self, reason: str, counted: bool = True) -> None:
        """Latch the e-stop (u = 0 until :meth:`reset`); the first reason is kept.

        ``counted=False`` for the planned stop at the end of a run, which is not an incident.
        """
        if not self.estop_reason:
            self.estop_reason = reason
            self.counters.estops += 1 if counted else 0

    def refine(self, reason: str) -> None:
        """A latched e-stop's reason replaced by a more precise one for the same cause (a second
        publisher the graph has named since); not a new e-stop."""
        if self.estop_reason:
            self.estop_reason = reason

    def reset(self) -> tuple[bool, str]:
        """Clear the e-stop if the rig is inside its travel range again."""
        if not self.estop_reason:
            return True, "not latched"
        if not self._inside():
            self.counters.resets_refused += 1
            return False, (
                f"still outside the travel range: position {self.position:.3f}, "
                f"coasting to {self.position + self._coast():.3f}, soft limit +-{self.soft_limit:.3f}; "
                "move it back by hand"
            )
        cleared, self.estop_reason = self.estop_reason, ""
        self.counters.resets += 1
        self.u_cmd = 0.0
        self._age = self.watchdog_periods  # a fresh command is needed before the motor moves
        return True, f"cleared ({cleared})"

    def home(self) -> tuple[bool, str]:
        """Mark the current position as zero (the caller offsets its positions); u must be 0."""
        if self.u_cmd != 0.0 and not self._starved and not self.latched:
            return False, "the motor is driven; stop it (u = 0 or e-stop) before homing"
        self.homed = True
        self._p_hist.clear()
        self.position = 0.0
        self.velocity = 0.0
        return True, "homed: this position is now 0"

    # ------------------------------------------------------------------ per sample
    def output(self, expired: bool = False) -> float:
        """The u to hold over the next sample; ``expired``: the caller's clock says the last
        command is too old (a driver that was itself frozen must not resume with it)."""
        if expired:
            self._age = max(self._age, self.watchdog_periods)
        if self._age >= self.watchdog_periods:
            if not self._starved:
                self.counters.watchdog_trips += 1
                self._starved = True
            self.counters.watchdog_samples += 1
            u = 0.0
        else:
            self._starved = False
            u = self.u_cmd
        self._age += 1
        if self.estop_reason or not self.homed:
            u = 0.0
        u = saturate(u, self.rig.input_limit)
        if abs(u) > self.counters.max_abs_u:
            self.counters.max_abs_u = abs(u)
        return u

    def observe(self, position: float, dt: float) -> None:
        """The measured cart/arm position at the end of a sample; may latch the e-stop."""
        if not math.isfinite(position):
            self.estop("non-finite position measurement")
            return
        h = self._p_hist
        h.append(position)
        if len(h) > 3:
            del h[0]
        self.position = position
        self._dt = dt
        self.velocity = (h[-1] - h[0]) / (dt * (len(h) - 1)) if len(h) > 1 else 0.0
        if self.homed and not self._inside():
            self.estop(
                f"travel limit: position {position:.3f}, coasting to {position + self._coast():.3f}, "
                f"soft limit +-{self.soft_limit:.3f}"
            )

    def _coast(self) -> float:
        """Where the cart/arm may still get to: the coasting distance from the current speed,
        plus what the estimate's lag (one sample) and the u already held (one more sample,
        at most full input) may add."""
        m = self.rig.model
        v = self.velocity
        if v == 0.0:
            return 0.0
        dt = self._dt
        v_worst = v + math.copysign(2.0 * m.K * self.rig.input_limit * dt, v)
        return v * dt + coast_distance(v_worst, m.b, m.mu)

    def _inside(self) -> bool:
        lim = self.soft_limit
        return abs(self.position) <= lim and abs(self.position + self._coast()) <= lim


#: How many of its latest samples the driver remembers (sample index and wall time published),
#: to tell what a command answers.
RECENT = 256
#: Wall seconds between reconnection attempts of a failed backend.
RECONNECT_PERIOD = 0.2


class CommandLedger:
    """The driver's recent samples, and what a command stamped with one of them may do.

    Parameters
    ----------
    dt : sample period [s]
    lag : the backend's ``measurement_lag`` [samples]: sample k is stamped ``epoch + (k - lag) dt``
        (``epoch`` while k < lag)
    max_answer_age : real time: a command answering a sample published longer ago than this
        (wall clock) is stale, and so is a held one [s]
    lockstep : only the first answer to the pending sample is fresh
    recent : length of the ring of published samples

    epoch_ns : the stamp of the run's start [ns], a multiple of the sample period: 0 in lockstep
        (simulation time from 0); real time: the ROS clock at the run's start (:meth:`start`)

    Wall times are arguments (``now``, any monotonic clock in seconds), never read here; so is
    the ROS clock (``start``).
    """

    def __init__(
        self, dt: float, lag: int, max_answer_age: float, lockstep: bool, recent: int = RECENT, epoch_ns: int = 0
    ) -> None:
        self.dt = dt
        self.dt_ns = int(round(dt * 1e9))
        self.epoch_ns = epoch_ns
        self.started = lockstep  # lockstep: epoch 0 from the start; real time: set by start()
        self.lag = lag
        self.max_answer_age = max_answer_age
        self.lockstep = lockstep
        self.recent = recent
        self._sent_k = [-1] * recent  # ring: sample index published in this slot ...
        self._sent_wall = [-math.inf] * recent  # ... and when
        self.newest = -1  # the last sample published
        self.published_at = -math.inf  # ... and when
        self.answered = True  # the newest sample needs no answer (none published yet)
        self.held_k = -1  # the sample the held command answers
        self.held_wall = -math.inf  # ... and when that sample went out

    def start(self, ros_now_ns: int, k: int) -> int:
        """Real time, the first tick: sample ``k`` (the one this tick publishes) is measured at
        the ROS clock ``ros_now_ns``; the epoch becomes that instant on the sample grid less
        ``k - lag`` periods, so stamps stay multiples of the period and sample k is stamped within
        half a period of the ROS clock. Returns the epoch [ns]."""
        on_grid = (ros_now_ns + self.dt_ns // 2) // self.dt_ns * self.dt_ns
        self.epoch_ns = on_grid - max(0, k - self.lag) * self.dt_ns
        self.started = True
        return self.epoch_ns

    def stamp_ns(self, k: int) -> int:
        """The ``joint_states`` stamp of sample k [ns]: the time of its measurement."""
        return self.epoch_ns + ((k - self.lag) * self.dt_ns if k >= self.lag else 0)

    def stamp(self, k: int) -> float:
        """:meth:`stamp_ns` in s."""
        return self.stamp_ns(k) / 1e9

    def published(self, k: int, now: float) -> None:
        """Sample k went out at ``now``; it is pending until answered (or settled)."""
        i = k % self.recent
        self._sent_k[i] = k
        self._sent_wall[i] = now
        self.newest = k
        self.published_at = now
        self.answered = False

    @property
    def pending(self) -> int | None:
        """The sample waiting for its first answer, if any."""
        return None if self.answered else self.newest

    def answered_sample(self, stamp: int) -> int | None:
        """The sample a command stamped ``stamp`` [ns] answers, if it is one of the last ``recent``
        published; None otherwise (a stale or made-up stamp).

        The stamp may be off the sample grid by dt/4. With ``lag`` the first samples all carry
        stamp ``epoch``: it names the newest of them. One integer subtraction more than with
        stamps from 0.
        """
        stamp -= self.epoch_ns
        k = round(stamp / self.dt_ns) + self.lag
        if abs(stamp - (k - self.lag) * self.dt_ns) > self.dt_ns // 4:
            return None
        if stamp == 0 and k > self.newest:
            k = self.newest
        if k < 0 or k > self.newest or self._sent_k[k % self.recent] != k:
            return None
        return k

    def fresh(self, k: int | None, now: float) -> bool:
        """Whether a command answering sample k (None: no known sample) may be acted on at ``now``.

        Lockstep: only an answer to the pending sample. Real time: an answer to a recent sample,
        not older than the one held, published at most ``max_answer_age`` ago.
        """
        if k is None:
            return False
        if self.lockstep:
            return k == self.pending
        return k >= self.held_k and now - self._sent_wall[k % self.recent] <= self.max_answer_age

    def take(self, stamp: int, u: float, now: float, safety: DriverSafety) -> bool:
        """A command (``stamp`` [ns], u) at ``now``: judged fresh or stale, then offered to ``safety``
        (:meth:`DriverSafety.accept`); True when it was accepted as the first answer to the pending
        sample (the caller then counts the latency and, in lockstep, steps the rig)."""
        k = self.answered_sample(stamp)
        return safety.accept(u, self.fresh(k, now)) and self.accepted(k)  # type: ignore[arg-type]

    def accepted(self, k: int) -> bool:
        """A command answering (fresh) sample k is now the held one; True when it is the first
        answer to the pending sample (which is then answered)."""
        self.held_k, self.held_wall = k, self._sent_wall[k % self.recent]
        if k != self.pending:
            return False
        self.answered = True
        return True

    def settle(self) -> None:
        """The pending sample needs no answer any more (lockstep timeout, end of the run)."""
        self.answered = True

    def expired(self, now: float) -> bool:
        """Real time: the held command answers a sample published more than ``max_answer_age``
        ago (or there is none): the watchdog's u = 0 applies however few ticks ran since."""
        return now - self.held_wall > self.max_answer_age

    def timed_out(self, now: float, timeout: float) -> bool:
        """Lockstep: the pending sample went out more than ``timeout`` ago without an answer."""
        return not self.answered and now - self.published_at > timeout


class RecorderGate:
    """Lockstep backpressure: the driver does not outrun its recorder.

    Sample k (joint_states stamp ``stamp_ns``) goes out only while the recorder has written a
    ``joint_states`` at most ``max_lag`` samples older (its progress reports, :meth:`progress`);
    before its first report, only once it reported at all (it is up and matched). The graph's
    reader queues and histories hold 1000 samples, so a recorder held within ``max_lag`` of the
    driver never has one overwritten. Never a deadlock: when the recorder stays silent for
    ``timeout`` s while the driver waits (dead, frozen), the gate opens for the rest of the run
    (``gave_up``; what the recorder then misses it counts as lost, from sequence gaps).

    Parameters
    ----------
    max_lag : samples the recorder may be behind; 0: no gate (real time, or no recorder)
    dt : sample period [s]
    timeout : wall seconds of recorder silence after which the driver stops waiting

    Wall times are arguments (``now``, any monotonic clock in seconds), never read here.
    """

    def __init__(self, max_lag: int, dt: float, timeout: float) -> None:
        if max_lag < 0 or timeout <= 0:
            raise ValueError(f"record gate: max_lag >= 0 and timeout > 0, got {max_lag}, {timeout}")
        self.max_lag, self.timeout = max_lag, timeout
        self.lag_ns = max_lag * int(round(dt * 1e9))
        self.written_ns: int | None = None  # the newest joint_states stamp the recorder wrote
        self.heard = -math.inf  # when it last reported
        self.since: float | None = None  # when the current wait began
        self.gave_up = False
        self.start_since: float | None = None  # when sample 0 began to wait for a recorder (may_start)
        self.start_gave_up = False
        self.waits = 0  # samples that had to wait
        self.waited = 0.0  # wall seconds spent waiting in all

    @property
    def active(self) -> bool:
        return self.max_lag > 0 and not self.gave_up

    def progress(self, written_ns: int, now: float) -> None:
        """A progress report: the recorder has written joint_states up to stamp ``written_ns``."""
        self.written_ns = written_ns if self.written_ns is None else max(self.written_ns, written_ns)
        self.heard = now

    def caught_up(self, stamp_ns: int) -> bool:
        """Whether the recorder has reported writing the joint_states stamped ``stamp_ns``."""
        return self.written_ns is not None and self.written_ns >= stamp_ns

    def may_publish(self, stamp_ns: int, now: float) -> bool:
        """Whether the sample stamped ``stamp_ns`` may go out at ``now`` (False: hold it and ask again)."""
        if not self.active:
            return True
        if self.written_ns is not None and stamp_ns - self.written_ns <= self.lag_ns:
            self._end_wait(now)
            return True
        if self.since is None:
            self.since, self.waits = now, self.waits + 1
        if now - max(self.heard, self.since) > self.timeout:
            self.gave_up = True
            self._end_wait(now)
            return True
        return False

    def may_start(self, recorder_seen: bool, now: float) -> bool:
        """Whether a lockstep run's sample 0 may go out, whatever ``max_lag`` says: once a
        recorder that is in the graph (``recorder_seen``) has reported (it is ready: every reader
        matched on its side too; discovery completes on the two sides at slightly different
        times, and a sample sent before is lost with no sequence gap to count it by), at once
        when none is there, and after ``timeout`` s of waiting for a silent one (``start_gave_up``)."""
        if self.written_ns is not None or not recorder_seen or self.start_gave_up:
            return True
        if self.start_since is None:
            self.start_since = now
        if now - self.start_since > self.timeout:
            self.start_gave_up = True
            return True
        return False

    def _end_wait(self, now: float) -> None:
        if self.since is not None:
            self.waited += now - self.since
            self.since = None

    def describe(self) -> str:
        """For the driver's report ("" without a gate)."""
        if not self.max_lag:
            return ""
        text = f"recorder gate: {self.waits} samples waited {self.waited:.3g} s"
        return text + (f"; recorder silent for {self.timeout:g} s, stopped waiting" if self.gave_up else "")


class ReconnectThrottle:
    """At most one reconnection attempt per ``period`` [s] (wall clock passed in)."""

    def __init__(self, period: float = RECONNECT_PERIOD) -> None:
        self.period = period
        self._last = -math.inf

    def due(self, now: float) -> bool:
        """Whether to try now (and if so, the next try is ``period`` later)."""
        if now - self._last < self.period:
            return False
        self._last = now
        return True


class Log(Protocol):
    """Where :class:`GuardedRig` reports failures (the node's logger; ``logging.Logger`` in tests)."""

    def error(self, message: str) -> Any: ...

    def warning(self, message: str) -> Any: ...

    def info(self, message: str) -> Any: ...


class GuardedRig:
    """The backend behind :class:`DriverSafety`: the driver's side of the rig, no ROS.

    Every failure of the backend latches the e-stop with u = 0 and never raises: a
    :class:`~pendulum_ros.rig_io.base.ForeignWriter` (someone else writes on the rig's link)
    with its reason, the rig staying connected; any other
    :class:`~pendulum_ros.rig_io.base.BackendError` also marks the rig disconnected until
    :meth:`try_reconnect` succeeds (then the e-stop stays latched until a reset); any other
    exception is followed by a best-effort ``sample(0)``. ``on_failure`` runs after each
    failure (the node publishes its status). Logs only on failures, never per sample.

    Attributes
    ----------
    k : samples stepped so far
    u_held : the u held over the sample that ended at the latest measurement: u itself, or the
        one before when the backend measures as u starts (``measurement_lag`` 1: serial bridge)
    offset : homing: the raw position that reads 0 [m or rad]
    """

    def __init__(
        self, backend: Backend, safety: DriverSafety, dt: float, log: Log, on_failure: Callable[[], None]
    ) -> None:
        self.backend, self.safety, self.dt, self.log, self.on_failure = backend, safety, dt, log, on_failure
        self.lag = int(getattr(backend, "measurement_lag", 0))
        self.k = 0
        self.u_held = 0.0
        self._u_last = 0.0
        self.offset = 0.0
        self.meas: Measurement | None = None
        self.connected = True
        self.backend_errors = 0
        self.foreign_writers = 0  # ForeignWriter reports of the backend
        self.throttle = ReconnectThrottle()

    def guard(self, fn: Callable[..., Any], *args: Any) -> bool:
        """Run a backend call; True if it worked, else the e-stop is latched with u = 0."""
        try:
            fn(*args)
            return True
        except ForeignWriter as exc:  # the link still works: stay connected, its u = 0 frames keep it ours
            self.foreign_writers += 1
            self.safety.estop(str(exc))
            if math.log10(self.foreign_writers).is_integer():  # the 1st, 10th, 100th...: never per sample
                self.log.error(f"{exc} ({self.foreign_writers} times); u = 0, e-stop latched")
        except BackendError as exc:
            self.backend_errors += 1
            self.connected = False
            self.safety.estop(f"backend: {exc}")
            self.log.error(f"backend error: {exc}; u = 0, e-stop latched, reconnecting")
        except Exception as exc:  # noqa: BLE001 - the motor must stop whatever went wrong
            self.safety.estop(f"exception: {type(exc).__name__}: {exc}")
            self.log.error(f"exception in the driver: {exc!r}; u = 0, e-stop latched")
            try:
                self.backend.sample(0.0)
            except Exception:  # noqa: BLE001 - a backend that cannot even take u = 0 is gone
                self.connected = False
        self.on_failure()
        return False

    def read_initial(self) -> bool:
        """The measurement before the first sample (again after a reconnection)."""
        return self.guard(self._read_initial)

    def _read_initial(self) -> None:
        self.meas = self.backend.initial()
        self.safety.observe(self.meas.position - self.offset, self.dt)

    def step(self, u: float) -> bool:
        """Hold u for one sample; the measurement at its end goes to the safety layer."""
        return self.guard(self._step, u)

    def _step(self, u: float) -> None:
        self.meas = self.backend.sample(u)
        self.u_held = self._u_last if self.lag else u
        self._u_last = u
        self.k += 1
        self.safety.observe(self.meas.position - self.offset, self.dt)

    def measured(self) -> tuple[float, float]:
        """The latest positions, the homing offset taken off (m or rad, rad)."""
        m = self.meas
        return m.position - self.offset, m.angle  # type: ignore[union-attr]

    def available(self, now: float) -> bool:
        """Whether the rig is connected; if not, a (throttled) reconnection is tried, and the
        sample is skipped either way."""
        if self.connected:
            return True
        self.try_reconnect(now)
        return False

    def try_reconnect(self, now: float) -> None:
        """Disconnected: try the backend again, at most once per :data:`RECONNECT_PERIOD`."""
        if not self.throttle.due(now):
            return
        try:
            ok = self.backend.reconnect()
        except Exception as exc:  # noqa: BLE001 - any failure to reconnect means: still disconnected
            ok = False
            self.log.warning(f"reconnect failed: {exc}")
        if ok:
            self.connected = True
            if self.read_initial():
                self.log.info("backend reconnected; e-stop stays latched until driver/reset")

    # the operator's requests (``driver/estop``, ``driver/reset``, ``driver/home``): success, answer
    def estop(self) -> tuple[bool, str]:
        """Latch the e-stop (anyone may)."""
        self.safety.estop("driver/estop service")
        return True, f"e-stop latched ({self.safety.estop_reason}); u = 0 until driver/reset"

    def reset(self) -> tuple[bool, str]:
        """Clear the e-stop: refused while disconnected or outside the travel range."""
        if not self.connected:
            return False, "the backend is disconnected; reconnect first"
        return self.safety.reset()

    def home(self) -> tuple[bool, str]:
        """This position reads 0 from now on (refused while the motor is driven). A bridge
        zeroes its own counter: the zero survives a driver restart."""
        ok, text = self.safety.home()
        if ok and hasattr(self.backend, "home"):
            self.guard(self.backend.home)
            self.offset = 0.0
        elif ok and self.meas is not None:
            self.offset = self.meas.position
        return ok, text

    def stop(self) -> None:
        """u = 0 at the rig for good (exit, end of run); best effort when the backend is gone."""
        self.safety.estop("driver stopped", counted=False)
        try:
            self.backend.close()
        except Exception as exc:  # noqa: BLE001 - on the way out the e-stop is latched whatever happens
            self.log.error(f"backend close failed: {exc}")


def run_over(t: float, duration: float) -> bool:
    """A run of ``duration`` [s] rig time (0: unlimited) is over once the rig time t passed it."""
    return bool(duration) and t > duration + 1e-9


def status_text(rig: GuardedRig) -> str:
    """``driver/status``: ``disconnected: <why>``, ``estop: <why>``, ``not homed`` or ``ok``."""
    safety = rig.safety
    if not rig.connected:
        return f"disconnected: {safety.estop_reason}"
    if safety.latched:
        return f"estop: {safety.estop_reason}"
    if not safety.homed:
        return "not homed"
    return "ok"


def status_level(rig: GuardedRig) -> int:
    """Diagnostics level: 2 (ERROR) disconnected or e-stop, 1 (WARN) not homed, 0 (OK)."""
    if not rig.connected or rig.safety.latched:
        return 2
    return 0 if rig.safety.homed else 1


def diagnostic_values(rig: GuardedRig, status: str, lockstep_timeouts: int, readers: int) -> dict[str, object]:
    """The driver's diagnostics values; ``readers``: of ``joint_states`` (is the recorder listening?)."""
    safety, c = rig.safety, rig.safety.counters
    return {
        "status": status,
        "estop": safety.latched,
        "estop_reason": safety.estop_reason,
        "homed": safety.homed,
        "connected": rig.connected,
        "commands": c.commands,
        "rejected_nonfinite": c.rejected_nonfinite,
        "rejected_range": c.rejected_range,
        "rejected_stale": c.rejected_stale,
        "rejected_malformed": c.rejected_malformed,
        "rejected_foreign": c.rejected_foreign,
        "watchdog_trips": c.watchdog_trips,
        "lockstep_timeouts": lockstep_timeouts,
        "backend_errors": rig.backend_errors,
        "position": safety.position,
        "joint_states_subscribers": readers,
        **{f"backend_{k}": v for k, v in rig.backend.counters().items()},
    }


def report_text(rig: GuardedRig, lockstep_timeouts: int, status: str) -> str:
    """The line the driver prints on exit."""
    c = rig.safety.counters
    backend = ", ".join(f"{k} {v}" for k, v in rig.backend.counters().items())
    return (
        f"driver: {rig.k} samples, {lockstep_timeouts} lockstep timeouts, "
        f"commands rejected: {c.rejected_nonfinite} non-finite, {c.rejected_range} out of range, "
        f"{c.rejected_stale} stale, {c.rejected_malformed} malformed, {c.rejected_foreign} foreign; "
        f"{c.watchdog_trips} watchdog trips, {c.estops} e-stops, {rig.backend_errors} backend errors"
        + (f", backend: {backend}" if backend else "")
        + (f"; status {status}" if status != "ok" else "")
    )
