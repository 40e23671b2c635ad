"""The supervisor node's per-sample rules on fake clocks: waiting for the controllers' answers,
bridging and fallback, driver silence, estimator stalls, scripted reference steps."""

from __future__ import annotations

import math

import pytest

from pendulum_ros.loop.supervision import (
    WATCH_PERIOD,
    ControllerAnswers,
    LivenessMonitor,
    ModeRepeat,
    ReferenceSteps,
    SupervisorConfig,
    SupervisorLoop,
    parse_steps,
)
from pendulum_ros.loop.supervisor import Mode, Supervisor

DT = 0.005  # sample period [s]
NS = 5_000_000  # the same [ns]
UP = (0.0, 0.0, 0.0, math.pi)


def stamp(k: int) -> int:
    return k * NS


def real_time(stale: int = 3) -> ControllerAnswers:
    return ControllerAnswers(DT, stale, lockstep=False)


# ------------------------------------------------------------------ answers


def test_an_answer_before_the_deadline_finishes_the_sample_on_time() -> None:
    a = real_time()
    a.expect(stamp(0), deadline=10.004)
    assert a.outputs(10.0, Mode.BALANCE, "lqr") is None  # no answer yet, deadline ahead
    assert a.answer("lqr", stamp(0), 0.25)  # the sample waited on
    out = a.outputs(10.001, Mode.BALANCE, "lqr")
    assert out == {"lqr": 0.25, "dynamic": None}
    assert (a.late, a.samples, a.pending) == (0, 1, None)
    assert a.outputs(10.002, Mode.BALANCE, "lqr") is None  # nothing waiting any more


def test_no_answer_by_the_deadline_bridges_and_counts_a_late_answer() -> None:
    a = real_time()
    a.expect(stamp(0), 10.004)
    a.answer("lqr", stamp(0), 0.25)
    a.outputs(10.0, Mode.BALANCE, "lqr")
    a.expect(stamp(1), 10.009)
    assert not a.overdue(10.0085)
    assert a.outputs(10.0085, Mode.BALANCE, "lqr") is None
    assert a.overdue(10.009)
    assert a.outputs(10.009, Mode.BALANCE, "lqr") == {"lqr": 0.25, "dynamic": None}  # bridged
    assert a.late == 1
    # the answer after the deadline changes nothing for that sample, and is not the one waited on
    assert not a.answer("lqr", stamp(1), 0.5)
    assert a.latest["lqr"] == (stamp(1), 0.5)


def test_an_answer_for_another_sample_does_not_finish_the_waiting_one() -> None:
    a = real_time()
    a.expect(stamp(4), 10.0)
    assert not a.answer("lqr", stamp(3), 0.1)  # an older sample's answer
    assert a.answer("dynamic", stamp(4), 0.2)  # the waiting sample: the caller tries to finish it
    assert a.outputs(9.99, Mode.BALANCE, "lqr") is None  # but the active one has not answered
    # the next estimate forces it: both bridged (alive), one late
    assert a.outputs(9.99, Mode.BALANCE, "lqr", force=True) == {"lqr": 0.1, "dynamic": 0.2}
    assert a.late == 1


def test_real_time_waits_only_for_the_active_controller_while_it_acts() -> None:
    a = real_time()
    for mode in (Mode.IDLE, Mode.SWINGUP, Mode.FALLEN, Mode.FAULT):
        a.expect(stamp(0), 10.0)
        assert a.outputs(9.0, mode, "lqr") == {"lqr": None, "dynamic": None}
    assert a.late == 0
    a.expect(stamp(1), 10.0)
    a.answer("dynamic", stamp(1), 0.3)
    assert a.outputs(9.0, Mode.CATCH, "dynamic") == {"lqr": None, "dynamic": 0.3}


def test_lockstep_waits_for_every_live_controller() -> None:
    a = ControllerAnswers(DT, 3, lockstep=True)
    a.expect(stamp(0), 10.0)
    a.answer("lqr", stamp(0), 0.1)
    a.answer("dynamic", stamp(0), 0.2)
    assert a.outputs(9.0, Mode.SWINGUP, "lqr") is not None
    a.expect(stamp(1), 10.0)
    a.answer("lqr", stamp(1), 0.1)
    assert a.outputs(9.0, Mode.SWINGUP, "lqr") is None  # dynamic is alive: its state must keep step
    a.answer("dynamic", stamp(1), 0.2)
    assert a.outputs(9.0, Mode.SWINGUP, "lqr") == {"lqr": 0.1, "dynamic": 0.2}
    a.expect(stamp(2), 10.0)  # in CATCH the active one is waited for even before it ever answered
    b = ControllerAnswers(DT, 3, lockstep=True)
    b.expect(stamp(0), 10.0)
    assert b.outputs(9.0, Mode.SWINGUP, "lqr") is not None
    b.expect(stamp(1), 10.0)
    assert b.outputs(9.0, Mode.CATCH, "lqr") is None


@pytest.mark.parametrize("stale", [1, 3, 5])
def test_a_missing_answer_is_bridged_for_exactly_stale_minus_1_samples_then_the_other_takes_over(
    rotary_rig, stale
) -> None:
    sup = _balancing(rotary_rig)
    a = real_time(stale)
    a.expect(stamp(0), 10.0)
    a.answer("lqr", stamp(0), 0.1)
    assert sup.command(0.0, UP, a.outputs(10.0, sup.mode, sup.active)) == 0.1
    applied = []
    for k in range(1, stale + 1):  # lqr stops answering; dynamic answers every sample
        a.expect(stamp(k), 10.0 + k)
        a.answer("dynamic", stamp(k), -0.2)
        applied.append(sup.command(k * DT, UP, a.outputs(10.0 + k, sup.mode, sup.active)))
        assert sup.active == ("lqr" if k < stale else "dynamic")
    assert applied == [0.1] * (stale - 1) + [-0.2]
    assert a.late == stale
    assert sup.mode == Mode.BALANCE and sup.needs_rearm == "fallback: lqr -> dynamic"
    assert a.fallback_note("lqr", "dynamic") == "fallback: lqr -> dynamic (last answer from lqr: sample t=0.0000 s)"
    assert real_time().fallback_note("lqr", "dynamic") == "fallback: lqr -> dynamic (last answer from lqr: none)"


def test_both_controllers_gone_is_a_fault(rotary_rig) -> None:
    sup = _balancing(rotary_rig)
    a = real_time()
    a.expect(stamp(0), 10.0)
    a.answer("lqr", stamp(0), 0.1)
    a.answer("dynamic", stamp(0), 0.2)
    sup.command(0.0, UP, a.outputs(10.0, sup.mode, sup.active))
    for k in (1, 2, 3):
        a.expect(stamp(k), 10.0 + k)
        u = sup.command(k * DT, UP, a.outputs(10.0 + k, sup.mode, sup.active))
    assert u == 0.0 and sup.mode == Mode.FAULT
    assert sup.fault_reason == "no balance controller alive (active lqr)"
    assert a.late == 3


def test_dropping_the_waiting_sample() -> None:
    a = real_time()
    a.expect(stamp(0), 10.0)
    a.drop()
    assert not a.overdue(11.0) and a.outputs(11.0, Mode.BALANCE, "lqr", force=True) is None
    assert not a.answer("lqr", stamp(0), 0.1)


def _balancing(rig) -> Supervisor:
    sup = Supervisor(rig, "energy")
    sup.start(0.0)
    sup.update(0.0, (0.0, 0.0, 0.0, math.pi - 0.1))
    sup.update(0.5, UP)
    sup.update(0.5 + rig.supervisor.catch_hold, UP)
    assert sup.mode == Mode.BALANCE
    return sup


# ------------------------------------------------------------------ liveness


def ticking(monitor: LivenessMonitor, start: float, n: int, period: float = WATCH_PERIOD) -> tuple[float, list]:
    """n watchdog ticks ``period`` apart after ``start``; (time of the last, reasons)."""
    reasons = []
    t = start
    for _ in range(n):
        t += period
        reasons.append(monitor.tick(t))
    return t, reasons


def test_nothing_to_report_before_the_first_sample() -> None:
    m = LivenessMonitor(DT, 3, driver_timeout=0.1)
    _t, reasons = ticking(m, 0.0, 100)
    assert reasons == [None] * 100 and m.silent == 0.0 and m.newest == 0


def test_driver_silence_below_and_above_the_timeout() -> None:
    m = LivenessMonitor(DT, 3, driver_timeout=0.1)
    m.joint_states(stamp(7), 100.0)
    m.tick(100.0)
    t, reasons = ticking(m, 100.0, 19)  # 0.095 s of silence
    assert reasons == [None] * 19
    t, reasons = ticking(m, t, 2)  # 0.105 s: the 21st tick (the sums round) is past 0.1 s
    assert reasons[0] is None and reasons[1] == (
        "driver silent: no joint_states or state_estimate for 0.105 s of supervisor run time "
        "(0.105 s wall) after the one at t=0.0350 s"
    )
    m.estimate(stamp(8), t)  # an estimate is a sample the driver published too
    assert m.silent == 0.0 and m.tick(t + WATCH_PERIOD) is None and m.newest == stamp(8)


def test_a_stall_of_the_supervisor_itself_counts_at_most_2_periods() -> None:
    m = LivenessMonitor(DT, 3, driver_timeout=0.1)
    m.joint_states(stamp(0), 100.0)
    assert m.tick(100.005) is None  # the first tick only starts the count
    assert m.tick(100.505) is None  # descheduled for 0.5 s: counts 10 ms
    assert m.silent == pytest.approx(2 * WATCH_PERIOD)
    m.joint_states(stamp(1), 100.505)  # the queued sample arrives
    _t, reasons = ticking(m, 100.505, 21)
    assert reasons[:19] == [None] * 19 and reasons[-1] is not None
    assert reasons[-1].startswith("driver silent: no joint_states or state_estimate for 0.10")


def test_driver_timeout_can_change_at_run_time() -> None:
    m = LivenessMonitor(DT, 3, driver_timeout=30.0)
    m.joint_states(stamp(0), 0.0)
    m.tick(0.0)
    t, reasons = ticking(m, 0.0, 50)
    assert set(reasons) == {None}
    m.driver_timeout = 0.1
    assert m.tick(t + WATCH_PERIOD) is not None


def test_an_estimator_suspect_is_cleared_when_the_estimates_catch_up() -> None:
    m = LivenessMonitor(DT, 3, driver_timeout=30.0)
    m.estimate(stamp(1), 0.0)
    m.tick(0.0)
    m.joint_states(stamp(3), 0.001)
    assert not m.est_suspect  # 2 behind
    m.joint_states(stamp(4), 0.002)
    assert m.est_suspect  # 3 behind: suspect, not yet a fault
    m.estimate(stamp(4), 0.003)  # the estimates arrive before the next tick
    assert m.tick(0.005) is None and not m.est_suspect


def test_an_estimator_stall_is_confirmed_only_on_an_on_time_tick() -> None:
    m = LivenessMonitor(DT, 3, driver_timeout=30.0)
    m.estimate(stamp(4), 0.0)
    m.tick(0.0)
    for k in (5, 6, 7):
        m.joint_states(stamp(k), 0.001)
    assert m.tick(0.5) is None and m.est_suspect  # a late tick: this process was not running
    assert m.tick(0.505) == "estimator stalled: last state_estimate at t=0.0200 s, 3 samples behind joint_states"
    assert m.tick(0.51) is not None  # still stalled: the caller's fault is latched anyway


def test_the_first_tick_does_not_confirm_a_stall() -> None:
    m = LivenessMonitor(DT, 3, driver_timeout=30.0)
    m.estimate(stamp(0), 0.0)
    m.joint_states(stamp(5), 0.0)
    assert m.tick(0.001) is None and m.est_suspect  # no previous tick: not known to be on time
    assert m.tick(0.006) is not None


# ------------------------------------------------------------------ reference steps


def test_parse_steps_sorts_and_names_the_bad_item() -> None:
    assert parse_steps(["0.2@3", "-0.1@1.5"]) == [(1.5, -0.1), (3.0, 0.2)]
    assert parse_steps([]) == []
    with pytest.raises(ValueError, match=r"parameter 'reference_steps': '0.2' is not VALUE@T"):
        parse_steps(["0.2"])
    with pytest.raises(ValueError, match=r"'x@1' is not VALUE@T"):
        parse_steps(["x@1"])
    with pytest.raises(ValueError, match=r"'nan@1' is not finite"):
        parse_steps(["nan@1"])


def test_the_latest_step_at_or_before_t_applies() -> None:
    ref = ReferenceSteps(parse_steps(["0.2@3", "-0.1@1.5"]))
    assert ref.at(0.0, 0.05) == 0.05  # the base reference before the first step
    assert ref.at(1.5 - 1e-10, 0.05) == -0.1  # rounding of t = k * dt
    assert ref.at(1.5 - 1e-8, 0.05) == 0.05
    assert ref.at(2.9, 0.05) == -0.1
    assert ref.at(3.0, 0.05) == 0.2
    assert ReferenceSteps([]).at(9.0, -0.3) == -0.3


# ------------------------------------------------------------------ mode text, the whole flow


def test_the_mode_text_is_repeated_once_per_period_and_on_change() -> None:
    m = ModeRepeat(1.0)
    assert m.due("idle lqr", 0.0)
    assert not m.due("idle lqr", 0.5)
    assert m.due("swingup lqr", 0.6)  # a change
    assert not m.due("swingup lqr", 1.6 - 2e-9)
    assert m.due("swingup lqr", 1.6 - 1e-10)  # a period of rig time (t = k * dt rounds)
    assert m.due("swingup lqr", 1.7, force=True)


def test_the_loop_starts_at_the_first_sample_and_finishes_each_on_its_answer(rotary_rig) -> None:
    dt = rotary_rig.sample_period
    cfg = SupervisorConfig(reference_steps=((2 * dt, 0.3),), reference=0.1, controller_timeout=0.5, duration=3 * dt)
    loop = SupervisorLoop(rotary_rig, cfg)
    t0 = 40.0  # the rig's clock at the first sample
    applied, refs = [], []
    for k in range(4):
        stamp_k = round((t0 + k * dt) * 1e9)
        assert loop.finish(100.0 + k, force=True) is None  # nothing still waits
        loop.estimate(t0 + k * dt, stamp_k, (0.0, 0.0, 0.0, 0.0), 100.0 + k)
        loop.wait(100.0 + k)
        assert loop.answers.deadline == 100.5 + k
        u = loop.finish(100.0 + k)  # swing-up: no answer needed
        applied.append(u)
        refs.append(loop.sample[3])
        assert loop.finished == (k == 3)
    assert loop.core.mode == Mode.SWINGUP and loop.t_rel == pytest.approx(3 * dt)
    assert applied[0] != 0.0 and loop.note == "" and not loop.fallback
    assert refs == [0.1, 0.1, 0.3, 0.3]
    assert loop.answers.samples == 4 and loop.answers.late == 0
    loop.apply({"reference": -0.2, "controller_timeout": 0.01, "driver_timeout": 1.0})
    assert (loop.reference, loop.controller_timeout, loop.liveness.driver_timeout) == (-0.2, 0.01, 1.0)
    assert loop.report().startswith("supervisor: 4 samples (")


def test_the_loop_notes_a_fallback_and_a_fault(rotary_rig) -> None:
    loop = SupervisorLoop(rotary_rig, SupervisorConfig())
    loop.core = _balancing(rotary_rig)
    loop.answers.answer("lqr", stamp(0), 0.1)
    loop.answers.answer("dynamic", stamp(3), 0.2)
    loop.sample = (stamp(3), 1.0, UP, 0.0)
    loop.answers.expect(stamp(3), 10.0)
    assert loop.finish(10.0) == 0.2
    assert loop.fallback and loop.note == "fallback: lqr -> dynamic (last answer from lqr: sample t=0.0000 s)"
    loop.sample = (stamp(6), 1.0, UP, 0.0)
    loop.answers.expect(stamp(6), 10.0)
    assert loop.finish(10.0) == 0.0
    assert not loop.fallback and loop.note == "no balance controller alive (active dynamic)"
    assert loop.level() == (2, "fault: no balance controller alive (active dynamic)")


def test_health_faults_latch_once_and_not_after_the_end_of_the_run(rotary_rig) -> None:
    loop = SupervisorLoop(rotary_rig, SupervisorConfig())
    loop.answers.expect(stamp(0), 10.0)
    assert loop.health_fault("driver estop") and loop.answers.pending is None
    assert not loop.health_fault("driver silent: ...")
    assert loop.core.fault_reason == "driver estop" and loop.diagnostics()["mode"] == "fault"
    loop.driver_status = "estop"
    assert loop.request_rearm(1.0).startswith("refused: the driver reports 'estop'")
    loop.driver_status = "ok"
    assert loop.request_rearm(1.0) == "" and loop.core.mode == Mode.IDLE
    assert loop.end_run() and not loop.end_run()
    assert not loop.health_fault("driver silent: ...") and loop.core.mode == Mode.IDLE
