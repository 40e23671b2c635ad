"""The supervisor's mode machine on its own: transitions, safe outputs, fallbacks, faults."""

from __future__ import annotations

import math

import pytest

from pendulum_ros.loop.supervisor import Flags, Mode, Supervisor
from pendulum_ros.loop.swingup import Interception, make_law

UP = (0.0, 0.0, 0.0, math.pi)
DOWN = (0.0, 0.0, 0.0, 0.0)


def at(phi: float, p: float = 0.0, phid: float = 0.0):
    return (0.0, p, phid, phi)


def test_idle_until_started_and_safe_output(rig) -> None:
    sup = Supervisor(rig, "energy")
    assert sup.update(0.0, DOWN).mode == Mode.IDLE
    assert sup.command(0.0, DOWN, {"lqr": 0.7}) == 0.0
    sup.start(0.0)
    assert sup.update(0.0, DOWN).mode == Mode.SWINGUP
    assert sup.command(0.0, DOWN, {}) != 0.0  # the first push


def test_catch_then_balance_after_the_hold_time(rig) -> None:
    sup = Supervisor(rig, "energy", "hard")
    sup.start(0.0)
    # the balance controllers restart outside CATCH/BALANCE and integrate only in BALANCE from
    # the published mode (BalanceRunner): the mode and its one change event are what they see
    f = sup.update(0.0, at(math.pi - 0.4))
    assert f.mode == Mode.CATCH and f.events == ["mode: swingup -> catch"]
    dt = rig.sample_period
    t = 0.0
    while sup.mode == Mode.CATCH:
        t += dt
        f = sup.update(t, at(math.pi - 0.1))
        assert f.events == ([] if f.mode == Mode.CATCH else ["mode: catch -> balance"])
        assert t < 1.0
    assert f.mode == Mode.BALANCE
    assert t == pytest.approx(rig.supervisor.catch_hold, abs=2 * dt)
    assert sup.command(t, at(math.pi - 0.1), {"lqr": 0.3}) == 0.3
    assert sup.update(t + dt, at(math.pi - 0.1)) == Flags(Mode.BALANCE, [])


def test_missed_catch_goes_back_to_swing_up_with_the_reswing_law(rig) -> None:
    sup = Supervisor(rig, "sine")
    sup.start(0.0)
    sup.update(0.0, at(math.pi - 0.4))
    f = sup.update(0.01, at(math.pi - 1.2))
    assert f.mode == Mode.SWINGUP and "missed catch" in f.events
    assert sup.law.name == rig.supervisor.reswing_law


def test_fall_holds_zero_then_swings_up_again(rig) -> None:
    sup = Supervisor(rig, "energy")
    sup.start(0.0)
    sup.update(0.0, at(math.pi - 0.1))
    sup.update(0.5, at(math.pi))
    sup.update(0.5 + rig.supervisor.catch_hold, at(math.pi))
    assert sup.mode == Mode.BALANCE
    f = sup.update(2.0, at(math.pi - 1.2))
    assert f.mode == Mode.FALLEN and "fallen" in f.events
    assert sup.command(2.0, at(math.pi - 1.2), {"lqr": 0.9}) == 0.0
    sup.update(2.0 + rig.supervisor.fallen_hold / 2, DOWN)
    assert sup.mode == Mode.FALLEN
    sup.update(2.0 + rig.supervisor.fallen_hold, DOWN)
    assert sup.mode == Mode.SWINGUP and sup.swingups == 2


def _balancing(rig, active: str = "lqr") -> Supervisor:
    sup = Supervisor(rig, "energy", active=active)
    sup.start(0.0)
    sup.update(0.0, at(math.pi - 0.1))
    sup.update(0.5, UP)
    sup.update(0.5 + rig.supervisor.catch_hold, UP)
    assert sup.mode == Mode.BALANCE
    return sup


def test_fallback_to_the_other_controller_and_fault_when_none_is_alive(rig) -> None:
    sup = _balancing(rig)
    assert sup.command(1.0, UP, {"lqr": None, "dynamic": 0.2}) == 0.2
    assert sup.active == "dynamic"
    assert any("fallback: lqr -> dynamic" in e for e in sup.update(1.01, UP).events)
    assert sup.command(1.02, UP, {"lqr": None, "dynamic": float("nan")}) == 0.0
    assert sup.mode == Mode.FAULT and "no balance controller alive" in sup.fault_reason


def test_fault_latches_until_rearm(rig) -> None:
    sup = _balancing(rig)
    sup.fault(1.0, "operator e-stop")
    assert sup.command(1.0, UP, {"lqr": 0.5}) == 0.0
    sup.start(1.1)
    sup.stop(1.1)
    assert sup.update(1.2, UP).mode == Mode.FAULT
    sup.rearm(1.3)
    assert sup.mode == Mode.IDLE
    sup.start(1.4)
    assert sup.mode == Mode.SWINGUP


def test_travel_limit_and_non_finite_estimate_fault(rig) -> None:
    sup = _balancing(rig)
    f = sup.update(1.1, at(math.pi, p=rig.travel_limit * 1.01))
    assert f.mode == Mode.FAULT and "travel limit" in sup.fault_reason
    sup = _balancing(rig)
    f = sup.update(1.1, (float("nan"), 0.0, 0.0, math.pi))
    assert f.mode == Mode.FAULT and "non-finite" in sup.fault_reason


def test_select_and_invalid_names(rig) -> None:
    sup = _balancing(rig)
    sup.select("dynamic")
    assert sup.active == "dynamic"
    assert sup.command(1.0, UP, {"dynamic": -0.4}) == -0.4
    with pytest.raises(ValueError, match="unknown controller"):
        sup.select("pid")
    with pytest.raises(ValueError, match="unknown controller"):
        Supervisor(rig, "energy", active="pid")
    with pytest.raises(ValueError, match="unknown interception"):
        Supervisor(rig, "energy", "medium")
    with pytest.raises(ValueError, match="unknown swing-up law"):
        make_law(rig, "pump")


def test_command_is_within_the_input_limit(rig) -> None:
    sup = _balancing(rig)
    assert sup.command(1.0, UP, {"lqr": 7.0}) == rig.input_limit
    assert sup.command(1.0, UP, {"lqr": -7.0}) == -rig.input_limit


def test_soft_switch_blend_follows_3_10(rig) -> None:
    ic = Interception.from_rig(rig, "soft")
    assert ic.alpha(math.pi - math.pi / 6) == pytest.approx(0.0, abs=1e-12)
    assert ic.alpha(math.pi + math.pi / 12) == pytest.approx(1.0)
    for d in (0.3, 0.4, 0.5):
        assert ic.alpha(math.pi + d) == pytest.approx(2 - 12 / math.pi * d)
    assert ic.blend(math.pi + 0.4, 1.0, -1.0) == pytest.approx((1 - ic.alpha(math.pi + 0.4)) - ic.alpha(math.pi + 0.4))
    hard = Interception.from_rig(rig, "hard")
    assert hard.alpha(math.pi + 0.5) == 1.0 and hard.alpha(math.pi + 0.53) == 0.0


def test_soft_catch_blends_law_and_controller_until_full_authority(rig) -> None:
    sup = Supervisor(rig, "energy", "soft")
    sup.start(0.0)
    x = at(math.pi - 0.4, phid=1.0)  # between the soft switch's inner and outer edge
    assert sup.update(0.0, x).mode == Mode.CATCH
    a = sup.interception.alpha(x[3])
    assert 0.0 < a < 1.0
    law = make_law(rig, "energy")(0.0, x)
    expected = (1.0 - a) * law + a * 0.3  # (3.10), bit for bit
    expected = max(-rig.input_limit, min(rig.input_limit, expected))
    assert sup.command(0.0, x, {"lqr": 0.3}) == expected
    sup.update(0.01, at(math.pi - 0.1))  # full-control region reached: the controller keeps it
    assert sup.command(0.02, x, {"lqr": 0.3}) == 0.3


def test_a_nan_command_is_applied_as_zero(rig) -> None:
    sup = _balancing(rig)
    assert sup._limit(float("nan")) == 0.0
    assert sup._limit(float("inf")) == rig.input_limit


class _PlannedLaw:
    """A swing-up law that tracks a plan arriving upright at rest at ``when`` (as ``optimal`` does)."""

    name = "planned"

    def __init__(self, when: float | None) -> None:
        self.when = when

    def reset(self, t: float) -> None:
        pass

    def arrival(self) -> float | None:
        return self.when

    def __call__(self, t: float, x_hat) -> float:
        return 0.0


def _balance_time(rig, law, enter: float, active: str = "lqr") -> float:
    """Rig time of BALANCE for a pendulum that enters the full region at ``enter`` and stays."""
    sup = Supervisor(rig, law, "hard", active=active)
    sup.start(0.0)
    dt = rig.sample_period
    for k in range(int(round(2.0 / dt))):
        t = k * dt
        if sup.update(t, at(math.pi - (0.1 if t >= enter - 1e-9 else 0.8))).mode == Mode.BALANCE:
            return t
    return math.inf


def test_a_planned_law_hands_over_at_its_arrival_without_the_hold(rig) -> None:
    dt, hold = rig.sample_period, rig.supervisor.catch_hold
    # in the full region before the plan's arrival: BALANCE at the arrival, not catch_hold after the entry
    assert _balance_time(rig, _PlannedLaw(0.3), enter=0.2) == pytest.approx(0.3, abs=dt / 2)
    # a pendulum late for its plan (it enters after the arrival), no plan, or the dynamic controller
    # active: the thesis hold
    assert _balance_time(rig, _PlannedLaw(0.3), enter=0.35) == pytest.approx(0.35 + hold, abs=1.5 * dt)
    assert _balance_time(rig, _PlannedLaw(None), enter=0.2) == pytest.approx(0.2 + hold, abs=1.5 * dt)
    assert _balance_time(rig, _PlannedLaw(0.3), enter=0.2, active="dynamic") == pytest.approx(0.2 + hold, abs=1.5 * dt)


def test_the_travel_limit_faults_before_the_limit_and_brakes_to_a_stop(rig) -> None:
    lim, u_max = rig.travel_limit, rig.input_limit
    slow = (0.01 * lim, 0.8 * lim, 0.0, math.pi)  # moving outward, stops well inside the limit
    sup = _balancing(rig)
    assert sup.update(1.0, slow).mode == Mode.BALANCE and sup.stop_point(slow) < lim
    fast = (5.0 * lim, 0.8 * lim, 0.0, math.pi)  # would not stop inside the limit even at full braking
    assert sup.stop_point(fast) > lim
    f = sup.update(1.01, fast)
    assert f.mode == Mode.FAULT and "travel limit" in sup.fault_reason and "braking" in sup.fault_reason
    # full input against the motion while it goes on (whatever the controllers say), then u = 0, latched
    assert sup.command(1.01, fast, {"lqr": 0.9}) == -u_max
    back = (-0.01, 0.95 * lim, 0.0, math.pi)
    assert sup.command(1.02, back, {"lqr": 0.9}) == 0.0
    assert sup.command(1.03, fast, {"lqr": 0.9}) == 0.0 and sup.mode == Mode.FAULT
    # the mirror image, and a fault for another reason does not brake
    sup = _balancing(rig)
    sup.update(1.0, tuple(-v if i < 2 else v for i, v in enumerate(fast)))
    assert sup.command(1.0, (-5.0 * lim, -0.8 * lim, 0.0, math.pi), {"lqr": -0.9}) == u_max
    sup = _balancing(rig)
    sup.fault(1.0, "operator e-stop")
    assert sup.command(1.0, fast, {"lqr": 0.9}) == 0.0
