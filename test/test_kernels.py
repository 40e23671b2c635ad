"""The compiled kernels against the pure-Python arithmetic they replace, and their on-disk cache."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pendulum_ros.loop.estimators import ExtendedKalmanFilter, LinearObserver, observer_design
from pendulum_ros.params import ModelCoefficients
from pendulum_ros.plant import kernels
from pendulum_ros.plant.model import C_OUT, accelerations
from pendulum_ros.plant.sim import rk4_stepper


def _python_rk4(x: list[float], u: float, h: float, n: int, c: ModelCoefficients) -> tuple[float, ...]:
    """The pure-Python RK4 the simulator ran before the kernels (operation for operation)."""
    pd, p, phid, phi = x
    hh, h6 = 0.5 * h, h / 6.0
    for _ in range(n):
        a1, b1 = accelerations(pd, phid, phi, u, c)
        pd2, phid2 = pd + hh * a1, phid + hh * b1
        a2, b2 = accelerations(pd2, phid2, phi + hh * phid, u, c)
        pd3, phid3 = pd + hh * a2, phid + hh * b2
        a3, b3 = accelerations(pd3, phid3, phi + hh * phid2, u, c)
        pd4, phid4 = pd + h * a3, phid + h * b3
        a4, b4 = accelerations(pd4, phid4, phi + h * phid3, u, c)
        pd, p, phid, phi = (
            pd + h6 * (a1 + 2 * a2 + 2 * a3 + a4),
            p + h6 * (pd + 2 * pd2 + 2 * pd3 + pd4),
            phid + h6 * (b1 + 2 * b2 + 2 * b3 + b4),
            phi + h6 * (phid + 2 * phid2 + 2 * phid3 + phid4),
        )
    return pd, p, phid, phi


def _coefficient_sets(rig) -> list[ModelCoefficients]:
    return [rig.model, rig.design_model, replace(rig.model, mu=0.0), replace(rig.model, mu_p=0.0)]


def test_accelerations_are_the_python_arithmetic_bit_for_bit(rig) -> None:
    rng = np.random.default_rng(7)
    for c in _coefficient_sets(rig):
        cv = kernels.coefficient_vector(c)
        for pd, phid, phi, u in rng.uniform([-3, -30, -20, -1], [3, 30, 20, 1], size=(3000, 4)):
            for scale in (1.0, 1e-4):  # inside the smoothed-sgn band too
                want = accelerations(pd * scale, phid * scale, phi, u, c)
                assert kernels.accelerate(pd * scale, phid * scale, phi, c.K * u, cv) == want


def test_rk4_is_the_python_integrator_bit_for_bit(rig) -> None:
    rng = np.random.default_rng(8)
    for c in _coefficient_sets(rig):
        step = rk4_stepper(c)
        for x0 in rng.uniform([-2, -1, -20, -10], [2, 1, 20, 10], size=(300, 4)):
            x, u = [float(v) for v in x0], float(rng.uniform(-1, 1))
            for h, n in ((1e-3, 1), (1e-3, 5), (5e-3, 1)):
                assert tuple(step(x, u, h, n)) == _python_rk4(x, u, h, n, c)


def test_entry_is_the_dispatched_kernel_bit_for_bit(rig) -> None:
    """The callers' entry points (no dispatcher) compute what the dispatcher's call computes; an
    array of another dtype is refused, as by the dispatcher."""
    rng = np.random.default_rng(10)
    cv = kernels.coefficient_vector(rig.model)
    rk4 = kernels.entry(kernels.rk4)
    ekf = kernels.entry(kernels.ekf_step)
    Q, R = np.ascontiguousarray(np.diag([1e-3, 1e-6, 1e-2, 1e-6])), np.ascontiguousarray(np.diag([1e-4, 1e-4]))
    for x0 in rng.uniform([-2, -1, -20, -10], [2, 1, 20, 10], size=(200, 4)):
        x, u = [float(v) for v in x0], float(rng.uniform(-1, 1))
        assert rk4(*x, u, 1e-3, 5, cv) == kernels.rk4(*x, u, 1e-3, 5, cv)
        xa, xb = np.array(x), np.array(x)
        Pa, Pb = np.diag([1.0, 1e-4, 1.0, 1e-4]), np.diag([1.0, 1e-4, 1.0, 1e-4])
        ekf(xa, Pa, u, x[3] + 0.01, x[1] - 0.01, 5e-3, Q, R, cv)
        kernels.ekf_step(xb, Pb, u, x[3] + 0.01, x[1] - 0.01, 5e-3, Q, R, cv)
        assert xa.tobytes() == xb.tobytes() and Pa.tobytes() == Pb.tobytes()
    with pytest.raises(TypeError):
        rk4(0.0, 0.0, 0.0, 0.0, 0.0, 1e-3, 1, cv.astype(np.float32))


def _numpy_ekf_update(ekf: ExtendedKalmanFilter, x, P, u: float, y) -> tuple[np.ndarray, np.ndarray]:
    """The EKF sample as numpy matrix algebra (BLAS products, LAPACK inverse)."""
    c, h = ekf.c, 1e-6
    J = np.zeros((4, 4))
    J[1, 0] = J[3, 2] = 1.0
    for col, e in ((0, (h, 0.0, 0.0)), (2, (0.0, h, 0.0)), (3, (0.0, 0.0, h))):
        a1, b1 = accelerations(x[0] + e[0], x[2] + e[1], x[3] + e[2], u, c)
        a0, b0 = accelerations(x[0] - e[0], x[2] - e[1], x[3] - e[2], u, c)
        J[0, col], J[2, col] = (a1 - a0) / (2 * h), (b1 - b0) / (2 * h)
    F = np.eye(4) + ekf.dt * J
    xm = np.array(_python_rk4(list(x), u, ekf.dt, 1, c))
    Pm = F @ P @ F.T + ekf.Qd
    K = Pm @ C_OUT.T @ np.linalg.inv(C_OUT @ Pm @ C_OUT.T + ekf.Rd)
    return xm + K @ (np.asarray(y) - C_OUT @ xm), (np.eye(4) - K @ C_OUT) @ Pm


def test_ekf_step_is_the_numpy_filter_to_rounding(rig) -> None:
    """Same formulas, products in another order: equal to a few ulps per sample, over a swing."""
    ekf = ExtendedKalmanFilter(rig)
    ekf.reset([0.0, 0.0, 0.0, 0.3])
    t = np.arange(1, 1 + int(2.0 / rig.sample_period)) * rig.sample_period
    for k, tk in enumerate(t):
        u = 0.8 * math.sin(6.0 * tk)
        y = (0.3 + 2.5 * math.sin(4.0 * tk), 0.05 * math.sin(3.0 * tk))
        x0, P0 = ekf.x.copy(), ekf.P.copy()
        want_x, want_P = _numpy_ekf_update(ekf, x0, P0, u, y)
        got = ekf.update(u, y)
        np.testing.assert_allclose(got, want_x, rtol=1e-12, atol=1e-13, err_msg=f"sample {k}")
        np.testing.assert_allclose(ekf.P, want_P, rtol=1e-10, atol=1e-16 * np.max(np.abs(want_P)))
        assert got is not x0 and got is ekf.x


def test_observer_step_is_the_numpy_observer_to_rounding(rig) -> None:
    d = observer_design(rig, "kalman")
    obs = LinearObserver(d)
    obs.reset([0.01, 0.02, -0.1, 0.05])
    rng = np.random.default_rng(9)
    for _ in range(500):
        x0 = obs.x
        u, y = float(rng.uniform(-1, 1)), tuple(rng.uniform(-0.1, 0.1, 2))
        want = d.Phi @ x0 + d.Gamma_u[:, 0] * u + d.Gamma_y @ np.asarray(y)
        got = obs.update(u, y)
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-15)
        assert got is not x0


def test_a_second_process_loads_the_kernels_from_the_cache(tmp_path: Path) -> None:
    """The first import compiled (or loaded) every kernel; a new process only loads them."""
    code = (
        "from pendulum_ros.plant import kernels as k\n"
        "fns = (k.accelerate, k.rk4, k.model_jacobian, k.ekf_step, k.observer_step)\n"
        "print(sum(len(f.stats.cache_misses) for f in fns), sum(len(f.stats.cache_hits) for f in fns))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(Path(kernels.__file__).parents[2])}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    misses, hits = (int(v) for v in out.stdout.split())
    assert (misses, hits) == (0, 5)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_state_propagates_as_non_finite(rig, bad) -> None:
    """No exception from inside a kernel: a non-finite state comes back non-finite."""
    x = kernels.rk4(0.0, 0.0, bad, 1.0, 0.0, 1e-3, 1, kernels.coefficient_vector(rig.model))
    assert not all(math.isfinite(v) for v in x)
