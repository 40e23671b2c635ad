"""The fixed-step simulator against physics: conservation, frequencies, growth rates, encoders."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from pendulum_ros.plant.model import frictionless, linearize, total_energy
from pendulum_ros.plant.sim import RigSimulator, quantize


def _run(sim: RigSimulator, seconds: float, u: float = 0.0) -> np.ndarray:
    n = round(seconds / sim.dt)
    out = np.empty((n + 1, 4))
    out[0] = sim.state
    for k in range(n):
        sim.step(u)
        out[k + 1] = sim.state
    return out


def test_energy_is_conserved_without_friction_and_input(rig) -> None:
    c = frictionless(rig.model)
    sim = RigSimulator(rig, [0.05, 0.0, 0.0, 2.0], quantized=False, noise=False, coefficients=c)
    traj = _run(sim, 10.0)
    energy = np.array([total_energy(x, c) for x in traj[:: max(1, len(traj) // 2000)]])
    drift = np.max(np.abs(energy - energy[0])) / energy[0]
    assert drift < 1e-3, drift
    # the pendulum really swung, exchanging energy with the cart/arm
    assert np.ptp(traj[:, 3]) > 3.0 and np.ptp(traj[:, 0]) > 0.01


def _zero_crossings(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    idx = np.where((y[:-1] < 0) & (y[1:] >= 0))[0]
    return t[idx] - y[idx] * (t[idx + 1] - t[idx]) / (y[idx + 1] - y[idx])


def test_free_downward_oscillation_has_the_implied_damped_frequency(rig) -> None:
    """Coulomb terms off: the swing is the complex pole pair of the downward linearization."""
    c = replace(rig.model, mu=0.0, mu_p=0.0)
    sim = RigSimulator(rig, [0.0, 0.0, 0.0, 0.1], quantized=False, noise=False, coefficients=c)
    traj = _run(sim, 6.0)
    t = np.arange(len(traj)) * sim.dt
    crossings = _zero_crossings(t, traj[:, 2])  # phidot upward crossings, one a period
    measured = 2 * math.pi / np.mean(np.diff(crossings[1:]))
    poles = np.linalg.eigvals(linearize(c, 0.0).A)
    osc = poles[np.argmax(poles.imag)]
    assert measured == pytest.approx(osc.imag, rel=0.005)
    # ... and decays at the rate of its real part
    peaks = [np.max(np.abs(traj[(t >= a) & (t < a + 2 * math.pi / osc.imag), 3])) for a in (1.0, 4.0)]
    rate = math.log(peaks[1] / peaks[0]) / 3.0
    assert rate == pytest.approx(osc.real, rel=0.05)
    # the thesis's omega_n is close to it (the cart coupling shifts it a little)
    assert osc.imag == pytest.approx(rig.model.omega_n, rel=0.1)


def test_upright_is_unstable_with_the_growth_rate_of_the_unstable_pole(rig) -> None:
    c = rig.design_model
    lin = linearize(c, math.pi)
    eig, vec = np.linalg.eig(lin.A)
    k = int(np.argmax(eig.real))
    v = np.real(vec[:, k])
    v /= np.max(np.abs(v))
    x0 = np.array([0.0, 0.0, 0.0, math.pi]) + 1e-7 * v
    sim = RigSimulator(rig, x0, quantized=False, noise=False, coefficients=c)
    traj = _run(sim, 1.2)
    t = np.arange(len(traj)) * sim.dt
    dev = np.abs(traj[:, 3] - math.pi)
    window = (t > 0.2) & (dev < 1e-2)
    rate = np.polyfit(t[window], np.log(dev[window]), 1)[0]
    assert rate == pytest.approx(eig[k].real, rel=0.01)
    assert dev[-1] > 1e3 * dev[0]


def test_quantization_produces_exactly_the_encoder_step(rig) -> None:
    sim = RigSimulator(rig, quantized=True, noise=False)
    kp, ka = rig.encoder.position_per_count, rig.encoder.angle_per_count
    positions, angles = [], []
    for i in range(4000):
        sim.set_state([0.0, i * abs(kp) / 37.0, 0.0, 1.0 + i * abs(ka) / 41.0])
        m = sim.measure()
        positions.append(m.position)
        angles.append(m.angle)
    for values, step in ((np.array(positions), kp), (np.array(angles), ka)):
        counts = values / step
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
        steps = np.diff(values)
        nonzero = steps[np.abs(steps) > 1e-15]
        np.testing.assert_allclose(np.abs(nonzero), abs(step), rtol=1e-9)
    assert quantize(0.49 * 2.0, 2.0) == 0.0 and quantize(0.51 * 2.0, 2.0) == 2.0
    assert quantize(1.0, -3.1403e-3) == pytest.approx(round(1.0 / 3.1403e-3) * 3.1403e-3)


def test_input_is_saturated_and_non_finite_input_is_zero(rig) -> None:
    sim = RigSimulator(rig, noise=False)
    sim.step(5.0)
    assert sim.last_u == rig.input_limit
    sim.step(-7.0)
    assert sim.last_u == -rig.input_limit
    for bad in (float("nan"), float("inf"), -float("inf")):
        sim.step(bad)
        assert sim.last_u == 0.0
    assert np.all(np.isfinite(sim.state))


def test_zero_order_hold_matches_an_adaptive_solver(rig) -> None:
    """u is held over each sample: 50 samples of a varying input against solve_ivp (Coulomb off)."""
    from scipy.integrate import solve_ivp

    from pendulum_ros.plant.model import f

    c = replace(rig.model, mu=0.0, mu_p=0.0)
    sim = RigSimulator(rig, [0.0, 0.0, 0.0, 0.5], quantized=False, noise=False, coefficients=c)
    x = sim.state
    for k in range(50):
        u = 0.6 * math.sin(0.3 * k)
        sim.step(u)
        x = solve_ivp(lambda t, s, u=u: f(t, s, u, c), (0.0, sim.dt), x, rtol=1e-11, atol=1e-13).y[:, -1]
    np.testing.assert_allclose(sim.state, x, rtol=1e-7, atol=1e-10)
    assert sim.t == pytest.approx(50 * rig.sample_period)


def test_noise_is_seeded(rig) -> None:
    noisy = replace(rig, encoder=replace(rig.encoder, noise_std=(1e-3, 1e-3)))

    def record(seed: int) -> list[tuple[float, float]]:
        sim = RigSimulator(noisy, seed=seed)
        return [(m.position, m.angle) for m in (sim.step(0.1) for _ in range(50))]

    assert record(3) == record(3)
    assert record(3) != record(4)


def test_bad_initial_state_is_rejected(rig) -> None:
    with pytest.raises(ValueError):
        RigSimulator(rig, [0.0, float("nan"), 0.0, 0.0])
    with pytest.raises(ValueError):
        RigSimulator(rig, [0.0, 0.0])
