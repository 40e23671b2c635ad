"""The planned minimum-time swing-up (plant/planner.py) and its tracking law ``optimal`` (loop/optimal.py).

All in simulation time, in-process. Each rig is planned once per session (the plan cache is the
session's, conftest._plan_cache), so the law tests below read it from there.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from pendulum_ros.cache import cache_dir
from pendulum_ros.loop.closed_loop import Experiment, run_experiment, summarize
from pendulum_ros.loop.optimal import OptimalSwingUp
from pendulum_ros.loop.supervisor import Mode
from pendulum_ros.loop.swingup import Interception, make_law
from pendulum_ros.params import load_system
from pendulum_ros.plant.planner import DEFAULT_TRAVEL, PlanOptions, plan_for_rig, plan_key
from pendulum_ros.plant.sim import RigSimulator

#: Time from start to BALANCE as a multiple of T*: issue 14's targets.
TARGET = {"linear": 1.35, "rotary": 1.3}


def law_of(run) -> OptimalSwingUp:
    """The law a run's supervisor used (rebuilt: the same plan from the cache, the same design)."""
    return make_law(run.rig, "optimal")


@pytest.fixture(scope="module")
def plans():
    return {s: plan_for_rig(load_system(s)) for s in ("linear", "rotary")}


@pytest.mark.parametrize("system", ["linear", "rotary"])
def test_the_plan_integrated_by_the_simulator_ends_upright(plans, system) -> None:
    rig = load_system(system)
    plan = plans[system]
    assert plan.status == "Solve_Succeeded"
    # the bound of issue 14 (0.63 s linear, 0.36 s rotary), within a few percent
    assert {"linear": 0.60, "rotary": 0.33}[system] < plan.T < {"linear": 0.67, "rotary": 0.39}[system]
    assert np.all(np.abs(plan.u) <= 1.0 + 1e-6)
    assert np.all(np.abs(plan.x[:, 1]) <= DEFAULT_TRAVEL[system] + 1e-6)
    # open loop on the unsmoothed model, the plan's input held per sample as the rig holds it
    sim = RigSimulator(rig, quantized=False, noise=False)
    dt = rig.sample_period
    for k in range(int(math.ceil(plan.T / dt - 1e-9))):
        sim.step(plan.mean_input(k * dt, min((k + 1) * dt, plan.T)))
    pd, _p, phid, phi = sim.state
    print(f"{system}: T* {plan.T:.4f} s, open-loop end pd {pd:.3f} phid {phid:.3f} phi-pi {phi - math.pi:.4f}")
    assert abs(phi - math.pi) < 0.05 and abs(phid) < 1.5 and abs(pd) < {"linear": 0.05, "rotary": 0.8}[system]


def test_the_cache_is_keyed_by_the_model_and_the_options(plans, tmp_path, monkeypatch) -> None:
    rig = load_system("linear")
    again = plan_for_rig(rig)  # the module's plan, now from the session cache
    assert again.from_cache and again.T == plans["linear"].T and np.array_equal(again.x, plans["linear"].x)
    assert again.solve_time == plans["linear"].solve_time > 0  # the cold solve's time is kept
    key = plan_key(rig.model, PlanOptions(), 0.3)
    assert key != plan_key(replace(rig.model, K=rig.model.K * 1.01), PlanOptions(), 0.3)
    assert key != plan_key(rig.model, PlanOptions(u_max=0.9), 0.3)
    assert key != plan_key(rig.model, PlanOptions(), 0.25)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache_dir() == tmp_path / "pendulum_ros"
    # a coarse plan into an empty cache: planned, stored, then read
    coarse = PlanOptions(intervals=30)
    first = plan_for_rig(rig, coarse)
    assert not first.from_cache and len(list((tmp_path / "pendulum_ros").glob("plan_linear_*.npz"))) == 1
    second = plan_for_rig(rig, coarse)
    assert second.from_cache and second.T == first.T
    with pytest.raises(ValueError, match="travel"):
        plan_for_rig(rig, PlanOptions(travel=rig.travel_limit * 2))


@pytest.mark.parametrize("interception", ["hard", "soft"])
@pytest.mark.parametrize("system", ["linear", "rotary"])
def test_optimal_reaches_balance_near_the_bound(plans, system, interception) -> None:
    """Nonlinear model, quantized encoders, the YAML's estimator: as ``simulate --swingup optimal``."""
    rig = load_system(system)
    run = run_experiment(rig, Experiment(law="optimal", interception=interception, duration=2.0))
    s = summarize(run)
    T = plans[system].T
    print(s.line(f"{system} optimal/{interception}", "m" if system == "linear" else "rad"), f"T* {T:.3f}")
    assert run.mode[-1] == Mode.BALANCE and s.swingups == 1 and not s.left_balance
    assert s.balance_time <= TARGET[system] * T
    # the handover is the plan's arrival (the first sample at or after T*), not catch_hold after the entry
    full = Interception.from_rig(rig, interception).full_angle
    enters = next(k for k, x in enumerate(law_of(run).tracking.x_ref) if abs(x[3] - math.pi) < full)
    assert s.balance_time < enters * rig.sample_period + rig.supervisor.catch_hold
    assert s.balance_time == pytest.approx(math.ceil(T / rig.sample_period - 1e-9) * rig.sample_period, abs=1e-9)
    assert np.all(np.abs(run.u) <= rig.input_limit)
    assert s.swingup_excursion <= DEFAULT_TRAVEL[system] and s.max_excursion < rig.travel_limit


def test_not_at_rest_hanging_the_law_hands_over_to_the_energy_law(plans) -> None:
    rig = load_system("rotary")
    law = make_law(rig, "optimal")
    assert isinstance(law, OptimalSwingUp) and law.name == "optimal"
    law.reset(1.0)
    # from rest: the plan's first input (the error is zero)
    assert law(1.0, (0.0, 0.0, 0.0, 0.0)) == law.tracking.u_ref[0] and law.state == "track"
    # tracking lost (phi error > LOST_ANGLE) mid-swing: the thesis law from then on
    ref = make_law(rig, "energy")
    x = (0.0, 0.0, 3.0, 2.5)
    assert law(1.05, x) == ref(1.05, x) and law.state == "fallback"
    # a re-swing from a moving pendulum: the thesis law from its first sample
    law.reset(5.0)
    x = (0.5, 0.2, 4.0, 1.0)
    assert law(5.0, x) == ref(5.0, x) and law.state == "fallback"
    # in closed loop: a start swinging, far from rest, still ends balancing
    run = run_experiment(rig, Experiment(law="optimal", x0=(0.0, 0.0, 6.0, 0.5), duration=4.0))
    assert run.mode[-1] == Mode.BALANCE


def test_the_lockstep_graph_with_swingup_law_optimal_is_simulate_bit_for_bit(plans, tmp_path) -> None:
    """The composed graph (supervisor's swingup_law:=optimal, the plan from the session's cache)
    applies the same u, sample for sample, as the core loop of ``simulate``."""
    from graph_helpers import Graph

    from pendulum_ros.analysis.bag import read_bag

    bag_dir = tmp_path / "bag"
    args = ["system:=rotary", "lockstep:=true", "duration:=1.0", f"record:={bag_dir}", "swingup_law:=optimal"]
    with Graph(tmp_path) as g:
        p = g.start("graph", "supervisor", "--ros-args", *[a for x in args for a in ("-p", x)])
        assert p.wait(timeout=180) == 0, p.output()
    bag = read_bag(bag_dir)
    u = np.array(bag["/command"].fields["data"])
    assert list(u[-3:]) == [0.0, 0.0, 0.0]  # the supervisor's closing zeros
    core = run_experiment(load_system("rotary"), Experiment(law="optimal", duration=1.0))
    assert Mode.BALANCE in core.mode
    assert len(u) - 3 == len(core.u) + 1  # the graph also answers the sample at t = 1.0
    np.testing.assert_array_equal(u[: len(core.u)], core.u)
    modes = [m.split()[0] for m in bag["/supervisor/mode"].fields["data"]]
    assert "balance" in modes


def test_design_reports_t_star_and_the_cold_planning_time(plans, capsys) -> None:
    import json

    from pendulum_ros.cli import design

    assert design.main(["--system", "rotary", "--optimal"]) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if "T* =" in x)
    assert f"T* = {plans['rotary'].T:.4f} s" in line and "IPOPT: Solve_Succeeded" in line
    assert f"planning from a cold cache: {plans['rotary'].solve_time:.2f} s" in out and "read from the cache" in out
    assert design.main(["--system", "rotary", "--json"]) == 0
    assert "optimal_swingup" not in json.loads(capsys.readouterr().out)  # planned only when asked


def test_a_diverging_run_faults_and_brakes_inside_the_travel_limit(plans) -> None:
    """A plant far off the plan's model (rotary, K2 at 0.7 of the YAML's): the catch is missed, the
    re-swing runs the arm towards its limit; the supervisor faults while the arm can still stop,
    brakes, and the arm (the true one, not the estimate) stays inside travel_limit."""
    rig = load_system("rotary")
    run = run_experiment(rig, Experiment(law="optimal", duration=3.0, plant=replace(rig.model, K2=0.7 * rig.model.K2)))
    faults = [(t, e) for t, e in run.events if e.startswith("fault:")]
    assert run.mode[-1] == Mode.FAULT and len(faults) == 1 and "braking" in faults[0][1], run.events
    assert np.max(np.abs(run.x[:, 1])) < rig.travel_limit
    k = int(round(faults[0][0] / rig.sample_period))
    assert run.u[k] == -np.sign(run.x_hat[k, 0]) * rig.input_limit  # braking, not coasting
    assert run.u[-1] == 0.0 and abs(run.x[-1, 0]) < 1.0  # then u = 0 and the arm has stopped
