"""The driver's per-sample rules without ROS (core: ``pendulum_ros.loop.driver``), on fake clocks.

CommandLedger: which sample a command's stamp names, whether it is fresh enough to act on, when
the held command expires, when a lockstep sample timed out. GuardedRig: the backend behind the
safety layer. The in-process node tests (test_faults.py) drive the same rules through the node.
"""

from __future__ import annotations

import logging
import math

import pytest

from pendulum_ros.loop.driver import (
    RECENT,
    RECONNECT_PERIOD,
    CommandLedger,
    DriverSafety,
    GuardedRig,
    ReconnectThrottle,
    diagnostic_values,
    report_text,
    run_over,
    status_level,
    status_text,
)
from pendulum_ros.params import load_system
from pendulum_ros.rig_io.base import BackendError, Measurement

DT = 0.005
DT_NS = 5_000_000
MAX_AGE = 2 * 3 * DT  # twice a 3-sample watchdog


def ledger(lag: int = 0, lockstep: bool = False, recent: int = RECENT) -> CommandLedger:
    return CommandLedger(DT, lag, MAX_AGE, lockstep, recent)


def ns(k: int, lag: int = 0) -> int:
    """The stamp [ns] of sample k, as a command carries it."""
    return max(k - lag, 0) * DT_NS


def publish(led: CommandLedger, ks, t0: float = 0.0) -> float:
    """Publish samples ``ks`` one period apart from t0; the wall time of the last."""
    t = t0
    for i, k in enumerate(ks):
        t = t0 + i * DT
        led.published(k, t)
    return t


# ------------------------------------------------------------------ which sample a stamp names
def test_stamps_of_the_samples_and_back() -> None:
    for lag in (0, 1):
        led = ledger(lag)
        publish(led, range(10))
        assert [led.stamp(k) for k in range(3)] == ([0.0, DT, 2 * DT] if lag == 0 else [0.0, 0.0, DT])
        for k in range(lag + 1, 10):
            assert led.answered_sample(round(led.stamp(k) * 1e9)) == k


def test_stamp_zero_with_lag_one_names_the_newest_of_the_first_samples() -> None:
    # the serial bridge measures as u starts: samples 0 and 1 both carry stamp 0
    led = ledger(lag=1)
    assert led.answered_sample(0) is None  # nothing published yet
    led.published(0, 0.0)
    assert led.answered_sample(0) == 0
    led.published(1, DT)
    assert led.answered_sample(0) == 1
    led.published(2, 2 * DT)
    assert led.answered_sample(0) == 1  # sample 1 is the last one stamped 0
    assert led.answered_sample(DT_NS) == 2


def test_stamps_off_the_sample_grid_within_a_quarter_period() -> None:
    led = ledger()
    publish(led, range(10))
    q = DT_NS // 4
    assert led.answered_sample(ns(5) + q) == 5
    assert led.answered_sample(ns(5) - q) == 5
    assert led.answered_sample(ns(5) + q + 1) is None
    assert led.answered_sample(ns(5) - q - 1) is None
    assert led.answered_sample(ns(5) + DT_NS // 2) is None  # half way: names no sample


def test_made_up_stamps_name_no_sample() -> None:
    led = ledger()
    publish(led, range(10))
    assert led.answered_sample(ns(10)) is None  # not published yet
    assert led.answered_sample(ns(500)) is None
    assert led.answered_sample(-DT_NS) is None


def test_the_ring_forgets_sample_k_when_k_plus_recent_goes_out() -> None:
    led = ledger(recent=8)
    publish(led, range(8))
    assert led.answered_sample(ns(0)) == 0
    led.published(8, 8 * DT)  # takes sample 0's slot
    assert led.answered_sample(ns(0)) is None
    assert led.answered_sample(ns(8)) == 8
    assert led.answered_sample(ns(1)) == 1  # still remembered
    big = ledger()
    publish(big, range(RECENT + 1))
    assert big.answered_sample(ns(0)) is None and big.answered_sample(ns(1)) == 1
    assert big.answered_sample(ns(RECENT)) == RECENT


# ------------------------------------------------------------------ real time: fresh or stale
def test_real_time_an_answer_older_than_the_held_one_is_stale() -> None:
    led = ledger()
    now = publish(led, range(6))
    assert led.fresh(4, now) and led.fresh(2, now)
    led.accepted(4)
    assert (led.held_k, led.held_wall) == (4, 4 * DT)
    assert not led.fresh(3, now)
    assert led.fresh(4, now) and led.fresh(5, now)
    assert not led.fresh(None, now)


def test_real_time_an_answer_to_a_sample_sent_longer_ago_than_max_answer_age_is_stale() -> None:
    led = ledger()
    led.published(0, 0.0)
    assert led.fresh(0, MAX_AGE)  # at most max_answer_age: still fresh
    assert not led.fresh(0, MAX_AGE + 1e-9)


def test_a_frozen_driver_resumes_with_no_answer_from_before_the_freeze() -> None:
    # the node's version: test_faults.py::test_a_frozen_driver_never_resumes_with_an_answer_from_before_the_freeze
    led = ledger()
    safety = DriverSafety(load_system("rotary"), watchdog_periods=3)
    t = publish(led, range(20), t0=100.0)
    assert led.take(ns(19), 0.5, t, safety) and not led.expired(t)
    led.published(20, t + DT)  # sample 20 goes out, then the process is stopped for 0.8 s
    now = t + DT + 0.8
    assert led.expired(now)  # the held answer (to 19) is too old: the watchdog's u = 0 applies
    before = safety.counters.rejected_stale
    for u in (0.5, 0.0):  # the backlog: the answer to 20 and a faulted supervisor's zero, either order
        assert not led.take(ns(20), u, now, safety)
    assert safety.counters.rejected_stale == before + 2
    led.published(21, now)
    assert led.take(ns(21), 0.25, now + 1e-3, safety) and safety.u_cmd == 0.25


# ------------------------------------------------------------------ lockstep
def test_lockstep_drops_a_late_answer_to_a_timed_out_sample() -> None:
    led = ledger(lockstep=True)
    assert led.pending is None and not led.timed_out(1e9, 0.2)  # nothing sent: nothing to wait for
    led.published(0, 0.0)
    assert led.pending == 0 and not led.timed_out(0.2, 0.2)
    assert led.fresh(0, 0.01) and led.accepted(0)
    led.published(1, 0.01)
    assert led.timed_out(0.25, 0.2)
    led.settle()  # the driver steps with u = 0
    assert led.pending is None and not led.timed_out(0.3, 0.2)
    led.published(2, 0.3)
    assert not led.fresh(1, 0.31)  # the late answer to sample 1 does not drive sample 2
    assert led.fresh(2, 0.31)


def test_lockstep_a_second_answer_to_the_same_sample_is_ignored() -> None:
    led = ledger(lockstep=True)
    safety = DriverSafety(load_system("rotary"))
    led.published(3, 0.0)
    assert led.take(ns(3), 0.1, 0.001, safety)
    assert not led.take(ns(3), 0.9, 0.002, safety)
    assert safety.u_cmd == 0.1 and safety.counters.rejected_stale == 1
    assert not led.fresh(2, 0.002)  # nor an answer to an older sample


def test_lockstep_only_the_pending_sample_whatever_its_age() -> None:
    led = ledger(lockstep=True)
    publish(led, range(3))
    assert led.fresh(2, 1e6)  # lockstep waits: wall age does not matter
    assert not led.fresh(1, 0.0)


def test_only_the_first_answer_to_the_pending_sample_counts_as_its_answer() -> None:
    led = ledger()  # real time: a later answer replaces the held u, but the sample is answered once
    led.published(0, 0.0)
    assert led.accepted(0)
    assert not led.accepted(0)
    led.published(1, DT)
    assert not led.accepted(0) and led.accepted(1)
    led.settle()  # end of the run: nothing pending
    led.published(2, 2 * DT)
    led.settle()
    assert led.pending is None and not led.accepted(2)


# ------------------------------------------------------------------ expiry of the held command
def test_the_held_command_expires_max_answer_age_after_its_sample_went_out() -> None:
    led = ledger()
    assert led.expired(0.0)  # nothing held
    led.published(0, 0.0)
    led.published(1, DT)
    led.accepted(0)
    assert not led.expired(MAX_AGE)
    assert led.expired(MAX_AGE + 1e-9)
    led.accepted(1)  # a newer answer renews it
    assert not led.expired(MAX_AGE + 1e-9)


# ------------------------------------------------------------------ the other rules
def test_reconnect_throttle_and_end_of_run() -> None:
    th = ReconnectThrottle()
    assert th.due(0.0) and not th.due(RECONNECT_PERIOD / 2) and th.due(RECONNECT_PERIOD)
    assert not run_over(1e9, 0.0)  # 0: until stopped
    assert not run_over(3.0, 3.0) and not run_over(3.0 + 1e-10, 3.0) and run_over(3.0 + 1e-8, 3.0)


class FakeBackend:
    measurement_lag = 0

    def __init__(self) -> None:
        self.p = 0.0
        self.applied: list[float] = []
        self.fail: Exception | None = None  # raised by initial() and sample()
        self.fail_once = False  # ... only by the next call
        self.reconnects = 0
        self.rig_answers = True
        self.closed = False

    def _raise(self) -> None:
        if self.fail:
            exc = self.fail
            if self.fail_once:
                self.fail = None
            raise exc

    def initial(self) -> Measurement:
        self._raise()
        return Measurement(self.p, 0.0)

    def sample(self, u: float) -> Measurement:
        self.applied.append(u)
        self._raise()
        return Measurement(self.p, 0.1)

    def ground_truth(self):
        return None

    def reconnect(self) -> bool:
        self.reconnects += 1
        return self.rig_answers

    def counters(self) -> dict[str, int]:
        return {"frames_sent": len(self.applied)}

    def close(self) -> None:
        self.closed = True


def make_guarded(p0: float = 0.0):
    rig = load_system("rotary")
    backend = FakeBackend()
    backend.p = p0
    failures: list[str] = []
    safety = DriverSafety(rig, watchdog_periods=3, margin=0.1 * rig.travel_limit)
    io = GuardedRig(backend, safety, rig.sample_period, logging.getLogger("test"), lambda: failures.append("x"))
    assert io.read_initial()
    return io, backend, failures


@pytest.fixture
def guarded():
    return make_guarded()


def test_guarded_rig_steps_and_holds_u(guarded) -> None:
    io, backend, failures = guarded
    assert io.step(0.3) and io.step(-0.2)
    assert (io.k, io.u_held, backend.applied, failures) == (2, -0.2, [0.3, -0.2], [])
    assert status_text(io) == "ok" and status_level(io) == 0
    io.lag = 1  # the serial bridge: the measurement is taken as u starts
    io.step(0.5)
    assert io.u_held == -0.2


def test_guarded_rig_latches_on_an_exception_and_stops_the_motor(guarded) -> None:
    io, backend, failures = guarded
    backend.fail, backend.fail_once = ZeroDivisionError("a bug"), True
    assert not io.step(0.4)
    assert io.safety.latched and "ZeroDivisionError" in io.safety.estop_reason
    assert backend.applied == [0.4, 0.0] and io.connected and failures == ["x"]  # best-effort u = 0
    assert io.k == 0 and status_text(io).startswith("estop: exception") and status_level(io) == 2


def test_guarded_rig_disconnects_reconnects_throttled_and_stays_latched(guarded) -> None:
    io, backend, failures = guarded
    backend.fail = BackendError("no reply")
    assert not io.step(0.4)
    assert not io.connected and io.backend_errors == 1 and failures == ["x"]
    assert status_text(io) == "disconnected: backend: no reply"
    assert io.reset() == (False, "the backend is disconnected; reconnect first")
    backend.rig_answers = False
    assert not io.available(50.0) and not io.available(50.0 + RECONNECT_PERIOD / 2)
    assert backend.reconnects == 1  # throttled
    backend.rig_answers, backend.fail = True, None
    assert not io.available(50.0 + RECONNECT_PERIOD)  # reconnected; this sample is skipped
    assert io.connected and io.available(50.3) and backend.reconnects == 2
    assert status_text(io) == "estop: backend: no reply"  # until driver/reset
    assert io.reset()[0] and status_text(io) == "ok"


def test_guarded_rig_homing_offset_and_operator_requests() -> None:
    io, backend, _ = make_guarded(p0=0.7)
    io.step(0.0)
    assert io.home() == (True, "homed: this position is now 0")
    assert io.offset == 0.7 and io.measured() == (0.0, 0.1)
    ok, text = io.estop()
    assert ok and "driver/estop service" in text and io.safety.latched
    io.stop()
    assert backend.closed


def test_diagnostics_and_report_texts(guarded) -> None:
    io, _, _ = guarded
    io.step(0.1)
    io.safety.accept(math.nan)
    values = diagnostic_values(io, "ok", 2, 4)
    assert values["rejected_nonfinite"] == 1 and values["lockstep_timeouts"] == 2
    assert values["joint_states_subscribers"] == 4 and values["backend_frames_sent"] == 1
    assert list(values)[:5] == ["status", "estop", "estop_reason", "homed", "connected"]
    text = report_text(io, 2, "ok")
    assert text.startswith("driver: 1 samples, 2 lockstep timeouts, commands rejected: 1 non-finite")
    assert text.endswith("backend: frames_sent 1")
    assert report_text(io, 0, "finished").endswith("; status finished")
