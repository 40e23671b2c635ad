"""Closed-loop experiments on the nonlinear model (thesis 3.4, 4.3), both rigs, both controllers.

Success of a swing-up (the criterion of every test here): the supervisor reaches
BALANCE, never leaves it, and from SETTLE_ALLOWANCE (5 s) after the first BALANCE
to the end of the 15 s run the pendulum stays within 0.05 rad of upright. The
allowance covers the catch transient: the catch region itself is pi/6 wide.

Amplitudes are the YAML's. Where the thesis's printed amplitude or frequency
does not work on the identified model, test_thesis_amplitudes_that_fail shows
why; the YAML comments name the tuned value (see docs/control.md).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pendulum_ros.loop.closed_loop import Experiment, run_experiment, summarize
from pendulum_ros.loop.supervisor import Mode
from pendulum_ros.loop.swingup import LAWS
from pendulum_ros.params import load_system
from pendulum_ros.plant.model import pendulum_energy, wrap_down, wrap_upright

SWAP_BUMP_BOUND = 0.05  # |u(k) - u(k-1)| at a controller swap, normalized input (docs/control.md)


def _swung_up_and_balanced(summary) -> bool:
    return math.isfinite(summary.balance_time) and not summary.left_balance and summary.max_dev_settled < 0.05


@pytest.mark.parametrize("interception", ["hard", "soft"])
@pytest.mark.parametrize("controller", ["lqr", "dynamic"])
@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("system", ["linear", "rotary"])
def test_every_law_swings_up_and_the_controller_balances(system, law, controller, interception) -> None:
    rig = load_system(system)
    run = run_experiment(rig, Experiment(law=law, interception=interception, controller=controller, duration=15.0))
    s = summarize(run)
    unit = "m" if system == "linear" else "rad"
    print(s.line(f"{system} {law}/{interception}/{controller}", unit))
    assert _swung_up_and_balanced(s), s
    assert s.catch_time <= s.balance_time
    assert s.max_excursion < rig.travel_limit
    assert np.all(np.abs(run.u) <= rig.input_limit)


def _peak_energy_fraction(run) -> float:
    """Largest pendulum energy reached, as the fraction of the energy of the upright rest."""
    wn = run.rig.model.omega_n
    E = np.array([pendulum_energy(x[2], x[3], wn) for x in run.x])
    return float((E.max() + 2 * wn**2) / (2 * wn**2))


def test_thesis_amplitudes_that_fail_on_the_identified_model() -> None:
    """Where the printed amplitudes do not work in simulation, and why (docs/control.md)."""
    lin, rot = load_system("linear"), load_system("rotary")
    # zero-speed switching (3.5) removes energy whenever |phi| > pi/2 (3.4.2): with the
    # printed amplitudes the swing stalls below the catch region on both rigs
    for rig, u_max in ((lin, 0.6), (rot, 0.26)):
        run = run_experiment(rig, Experiment(law="zero_speed", u_max=u_max, duration=15.0))
        peak = max(abs(wrap_down(v)) for v in run.x[len(run.t) // 2 :, 3])
        assert Mode.CATCH not in run.mode
        assert 2.0 < peak < math.pi - rig.interception.hard_angle, peak
    # the rotary sine (3.9) at the printed 9.6 rad/s is 6 % above the model's
    # downward resonance: the input beats against the swing and never lifts it
    run = run_experiment(rot, Experiment(law="sine", sine_frequency=9.6, duration=15.0))
    assert Mode.CATCH not in run.mode
    assert _peak_energy_fraction(run) < 0.95
    # the linear energy law (3.3) at the printed 0.5 brings the pendulum up too fast to be
    # caught with the hard switch and LQ
    run = run_experiment(lin, Experiment(law="energy", u_max=0.5, controller="lqr", duration=15.0))
    assert not _swung_up_and_balanced(summarize(run))
    # ... the tuned values of the YAML work (the law x controller test above), and so do the
    # printed sine amplitudes once the frequency is the model's resonance (sine_use_resonance)
    for rig in (lin, rot):
        run = run_experiment(rig, Experiment(law="sine", sine_frequency="resonance", duration=15.0))
        assert _swung_up_and_balanced(summarize(run))


def test_sine_at_printed_frequency_works_with_a_larger_amplitude(rotary_rig) -> None:
    run = run_experiment(rotary_rig, Experiment(law="sine", sine_frequency=9.6, u_max=0.4, duration=15.0))
    assert _swung_up_and_balanced(summarize(run))


@pytest.mark.parametrize("system,step", [("linear", 0.1), ("rotary", 1.0)])
def test_step_after_the_catch_is_tracked_without_steady_state_error_by_lq(system, step) -> None:
    rig = load_system(system)
    run = run_experiment(rig, Experiment(law="energy", controller="lqr", duration=30.0, steps=[(8.0, step)]))
    s = summarize(run)
    assert math.isfinite(s.balance_time) and s.balance_time < 8.0 and not s.left_balance
    late = run.t >= 20.0
    mean_error = float(np.mean(run.r[late] - run.x[late, 1]))
    print(f"{system}: step {step}, settle {s.settle_time:.2f} s, mean error over 20-30 s {mean_error:.2e}")
    assert abs(mean_error) < 0.01 * step
    assert math.isfinite(s.settle_time) and s.settle_time < 10.0


def test_sinus_reference_tracking_on_the_rotary_rig(rotary_rig) -> None:
    amp, freq = 0.5, 0.5
    run = run_experiment(rotary_rig, Experiment(law="energy", controller="lqr", duration=25.0, sine=(amp, freq, 6.0)))
    s = summarize(run)
    assert not s.left_balance and s.max_dev_settled < 0.05
    w = run.t >= 12.0
    err = run.r[w] - run.x[w, 1]
    rms_err, rms_ref = float(np.sqrt(np.mean(err**2))), float(np.sqrt(np.mean(run.r[w] ** 2)))
    print(
        f"rotary sinus tracking {amp} rad at {freq} rad/s: RMS error {rms_err:.4f} rad of RMS reference {rms_ref:.3f}"
    )
    assert rms_err < 0.2 * rms_ref
    # the arm really follows: its motion correlates with the reference
    assert np.corrcoef(run.r[w], run.x[w, 1])[0, 1] > 0.95


@pytest.mark.parametrize("weights", ["standard", "conservative"])
def test_repeated_swing_up_after_a_knock(rotary_rig, weights) -> None:
    """4.3.2: an impulse knocks the pendulum over; the supervisor swings it up again by itself."""
    run = run_experiment(
        rotary_rig,
        Experiment(law="energy", controller="lqr", weights=weights, duration=20.0, disturbances=[(8.0, 15.0)]),
    )
    s = summarize(run)
    assert s.falls == 1 and s.swingups == 2
    modes = [m for i, m in enumerate(run.mode) if i == 0 or m != run.mode[i - 1]]
    assert modes == [Mode.SWINGUP, Mode.CATCH, Mode.BALANCE, Mode.FALLEN, Mode.SWINGUP, Mode.CATCH, Mode.BALANCE]
    assert run.mode[-1] == Mode.BALANCE
    late = run.t >= 16.0
    assert max(abs(wrap_upright(v)) for v in run.x[late, 3]) < 0.05
    # u is zero while the supervisor holds the fallen pendulum
    fallen = np.array([m == Mode.FALLEN for m in run.mode])
    assert fallen.any() and np.all(run.u[fallen] == 0.0)


@pytest.mark.parametrize("system", ["linear", "rotary"])
@pytest.mark.parametrize("first", ["lqr", "dynamic"])
def test_swap_mid_balance_keeps_the_pendulum_up_without_a_bump(system, first) -> None:
    rig = load_system(system)
    other = "dynamic" if first == "lqr" else "lqr"
    law = "energy"
    run = run_experiment(rig, Experiment(law=law, controller=first, duration=15.0, swaps=[(8.0, other), (11.0, first)]))
    s = summarize(run)
    assert not s.left_balance and s.max_dev_settled < 0.05
    dt = rig.sample_period
    for t_swap, to in ((8.0, other), (11.0, first)):
        k = int(round(t_swap / dt))
        assert run.active[k - 1] != to and run.active[k] == to
        jump = abs(run.u[k] - run.u[k - 1])
        print(f"{system} swap to {to} at {t_swap}: |du| = {jump:.4f}")
        assert jump <= SWAP_BUMP_BOUND
    assert [e for _t, e in run.events if e.startswith("swap")] == [
        f"swap: {first} -> {other}",
        f"swap: {other} -> {first}",
    ]


def test_runs_are_deterministic(rotary_rig) -> None:
    a = run_experiment(rotary_rig, Experiment(law="energy", duration=4.0, seed=5))
    b = run_experiment(rotary_rig, Experiment(law="energy", duration=4.0, seed=5))
    np.testing.assert_array_equal(a.u, b.u)
