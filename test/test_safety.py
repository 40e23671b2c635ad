"""The driver's safety layer (core: DriverSafety), and 1,000 randomized runs against the travel limits.

The randomized runs are what the driver guarantees whatever the graph does: a
command source (adversarial bang-bang toward a rail, random full-scale steps,
or the whole closed loop with disturbances and reference steps past the
limits) drives the simulated rig through DriverSafety; the cart/arm must never
pass ``travel_limit``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pendulum_ros.loop.balance import BalanceRunner
from pendulum_ros.loop.closed_loop import Experiment, run_experiment
from pendulum_ros.loop.driver import DriverSafety, coast_distance
from pendulum_ros.loop.estimators import StateEstimator
from pendulum_ros.loop.lqr import LqController
from pendulum_ros.loop.supervisor import Supervisor
from pendulum_ros.params import load_system
from pendulum_ros.plant.sim import RigSimulator


def safety(rig, **kw) -> DriverSafety:
    kw.setdefault("margin", 0.1 * rig.travel_limit)
    return DriverSafety(rig, **kw)


def test_invalid_commands_are_rejected_and_counted(rig) -> None:
    s = safety(rig)
    for bad in (math.nan, math.inf, -math.inf, 1.0000001, -3.0, 1e308):
        assert not s.accept(bad)
    assert s.accept(0.5) and s.accept(-1.0)
    c = s.counters
    assert (c.rejected_nonfinite, c.rejected_range, c.commands) == (3, 3, 8)
    assert s.output() == -1.0  # the last valid one


def test_watchdog_zeroes_u_after_n_samples_without_a_valid_command(rig) -> None:
    s = safety(rig, watchdog_periods=3)
    assert s.output() == 0.0  # nothing received yet
    s.accept(0.4)
    assert [s.output() for _ in range(5)] == [0.4, 0.4, 0.4, 0.0, 0.0]
    s.accept(math.nan)  # invalid commands do not feed the watchdog
    assert s.output() == 0.0
    s.accept(0.2)
    assert s.output() == 0.2
    assert s.counters.watchdog_trips == 1  # fed -> starved once (start-up is not a trip)


def test_estop_latches_until_reset(rig) -> None:
    s = safety(rig)
    s.accept(0.3)
    s.estop("operator")
    s.accept(0.3)
    assert s.output() == 0.0 and s.latched
    ok, text = s.reset()
    assert ok and "operator" in text and not s.latched
    assert s.output() == 0.0  # a fresh command is needed after a reset
    s.accept(0.3)
    assert s.output() == 0.3


def test_travel_limit_latches_and_reset_is_refused_outside_the_range(rig) -> None:
    s = safety(rig)
    dt = rig.sample_period
    soft = s.soft_limit
    for p in (0.0, 0.5 * soft, soft * 1.01):
        s.observe(p, 1.0)  # slow: no coasting
    assert s.latched and "travel limit" in s.estop_reason
    ok, text = s.reset()
    assert not ok and "outside the travel range" in text
    for _ in range(3):
        s.observe(0.5 * soft, dt)  # moved back by hand, at rest
    ok, _ = s.reset()
    assert ok


def test_full_speed_toward_a_rail_stops_inside_the_hard_limit(rig, figure) -> None:
    """u = +1 from rest: the e-stop latches early enough for the coasting cart/arm to stop in range."""
    s = safety(rig)
    dt = rig.sample_period
    sim = RigSimulator(rig, None, noise=False)
    worst = 0.0
    for _ in range(int(8.0 / dt)):
        s.accept(1.0)
        meas = sim.step(s.output())
        s.observe(meas.position, dt)
        worst = max(worst, abs(sim.state[1]))
    assert s.latched and "travel limit" in s.estop_reason
    assert worst < rig.travel_limit  # the margin absorbs the velocity estimate's lag and the pendulum's push
    figure(
        f"{rig.system}: u = +1 from rest stops at {worst:.3f} (soft limit {s.soft_limit:.3f}, "
        f"hard limit {rig.travel_limit:.3f})"
    )


def test_homing_holds_u_at_zero_until_home(linear_rig) -> None:
    s = safety(linear_rig, require_homing=True)
    s.accept(0.5)
    assert s.output() == 0.0
    ok, text = s.home()
    assert not ok and "driven" in text  # a command is live: refuse while it could move
    s.accept(0.0)
    ok, _ = s.home()
    assert ok and s.homed
    s.accept(0.5)
    assert s.output() == 0.5


@pytest.mark.parametrize("v", [0.05, 0.5, 1.5, 10.0, 30.0])
def test_coast_distance_matches_the_model_with_u_zero(v) -> None:
    rig = load_system("rotary" if v > 2 else "linear")
    m = rig.model
    sim = RigSimulator(rig, [v, 0.0, 0.0, 0.0], quantized=False, noise=False)
    for _ in range(int(5.0 / rig.sample_period)):
        sim.step(0.0)
    travelled = sim.state[1]
    # the pendulum's push (K1 terms) and the smoothed sgn make the difference
    assert travelled == pytest.approx(coast_distance(v, m.b, m.mu), rel=0.03, abs=2e-3)


def test_nominal_runs_never_trip_the_travel_limit(rig) -> None:
    """Swing-up, catch and a reference step (4.3) on both controllers stay clear of the soft limit."""
    step = 0.3 if rig.system == "linear" else 1.0
    m = rig.model
    for controller in ("lqr", "dynamic"):
        run = run_experiment(rig, Experiment(law="energy", controller=controller, duration=12.0, steps=[(8.0, step)]))
        s = safety(rig)
        for p in run.y[:, 1]:
            s.observe(float(p), rig.sample_period)
        assert not s.latched, (controller, s.estop_reason)
        assert np.max(np.abs(run.x[:, 1] + [coast_distance(v, m.b, m.mu) for v in run.x[:, 0]])) < s.soft_limit


# ------------------------------------------------------------------ randomized runs
def _adversarial_run(rig, rng) -> tuple[float, bool]:
    """A command source that tries to hit a rail: bang-bang or random full-scale steps."""
    lim = rig.travel_limit
    s = safety(rig, watchdog_periods=int(rng.integers(1, 20)))
    # any start the driver could still have stopped in range: moving, but not already coasting past it
    m = rig.model
    while True:
        x0 = [
            rng.uniform(-1, 1) * m.K / m.b,
            rng.uniform(-0.8, 0.8) * s.soft_limit,
            rng.uniform(-10, 10),
            rng.uniform(-math.pi, math.pi),
        ]
        if abs(x0[1] + coast_distance(x0[0], m.b, m.mu)) < 0.95 * s.soft_limit:
            break
    sim = RigSimulator(rig, x0, seed=int(rng.integers(1 << 31)))
    strategy = rng.integers(3)
    direction = rng.choice([-1.0, 1.0])
    n = int(rng.uniform(1.0, 3.0) / rig.sample_period)
    dt = rig.sample_period
    worst = abs(x0[1])
    u = 0.0
    s.observe(sim.measure().position, dt)
    for k in range(n):
        if strategy == 0:
            u = direction
        elif strategy == 1 and k % int(rng.integers(5, 200)) == 0:
            u = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 1.0))
        elif strategy == 2:
            u = direction if k % 400 < 300 else -direction
        if rng.random() < dt:  # about one knock on the pendulum a second
            sim.kick(float(rng.normal(0, 5)))
        if rng.random() < 2 * dt:  # an operator who keeps pressing reset, twice a second
            s.reset()
        s.accept(u)
        meas = sim.step(s.output())
        s.observe(meas.position, dt)
        worst = max(worst, abs(sim.state[1]))
    for _ in range(int(3.0 / dt)):  # then the commands stop: the watchdog and the latch still act
        s.observe(sim.step(s.output()).position, dt)
        worst = max(worst, abs(sim.state[1]))
    return worst / lim, s.latched


def _closed_loop_run(rig, rng) -> tuple[float, bool]:
    """The real supervisor + LQ loop with disturbances and reference steps beyond the rails."""
    lim = rig.travel_limit
    s = safety(rig)
    dt = rig.sample_period
    sim = RigSimulator(rig, None, seed=int(rng.integers(1 << 31)))
    est = StateEstimator(rig)
    runner = BalanceRunner(LqController(rig), rig.input_limit)
    sup = Supervisor(rig, str(rng.choice(["energy", "zero_angle", "sine"])), "soft")
    sup.start(0.0)
    steps = sorted((rng.uniform(0, 4), rng.uniform(-2, 2) * lim) for _ in range(3))
    kicks = {int(rng.uniform(0.5, 4) / dt): float(rng.normal(0, 8)) for _ in range(4)}
    meas = sim.measure()
    u_prev, mode_prev, r_prev = 0.0, sup.mode, 0.0
    worst = 0.0
    for k in range(int(4.0 / dt)):
        t = k * dt
        xh = est.update(meas.angle, meas.position, u_prev)
        r = next((v for ts, v in reversed(steps) if t >= ts), 0.0)
        out = runner.step(xh, u_prev, mode_prev, r_prev)
        sup.update(t, xh)
        s.accept(sup.command(t, xh, {"lqr": out, "dynamic": None}))
        if k in kicks:
            sim.kick(kicks[k])
        meas = sim.step(s.output())
        s.observe(meas.position, dt)
        u_prev, mode_prev, r_prev = sim.last_u, sup.mode, r
        worst = max(worst, abs(sim.state[1]))
    for _ in range(int(3.0 / dt)):
        s.observe(sim.step(s.output()).position, dt)
        worst = max(worst, abs(sim.state[1]))
    return worst / lim, s.latched


@pytest.mark.timeout(900)
def test_1000_randomized_runs_never_pass_the_hard_limit(figure) -> None:
    rng = np.random.default_rng(20261212)
    rigs = {name: load_system(name) for name in ("linear", "rotary")}
    results = []
    for i in range(1000):
        name = "linear" if i % 2 else "rotary"
        closed = i % 10 == 0  # 100 closed-loop runs, 900 adversarial ones
        worst, latched = (_closed_loop_run if closed else _adversarial_run)(rigs[name], rng)
        results.append((name, closed, worst, latched))
    worst = max(r[2] for r in results)
    estops = sum(r[3] for r in results)
    for name in rigs:
        w = max(r[2] for r in results if r[0] == name)
        figure(f"{name}: {sum(r[0] == name for r in results)} runs, max |p| = {w:.3f} of the hard limit")
    figure(
        f"1000 runs survived: {sum(r[2] < 1.0 for r in results)}, e-stops latched in {estops}, "
        f"worst max |p| = {worst:.3f} of travel_limit"
    )
    assert worst < 1.0
    assert estops > 100  # the adversaries did reach the soft limit: the latch was exercised
