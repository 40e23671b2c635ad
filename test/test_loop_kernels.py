"""The loop's fast path against its textbook formulation.

- The dynamic controller's kernels (``loop/kernels.py``) against the double loop of 4.2 written
  with numpy block by block (z = A z + B e, y = C z + D e; the steady state solved, the catch
  initialization as a matrix product): equal to rounding, sample by sample from the same state.
- The estimator's in-place filter steps against the allocating ``update`` of each filter: equal
  bit for bit (the same kernels on the same numbers).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pendulum_ros.loop.dynamic import DynamicController, DynamicDesign
from pendulum_ros.loop.estimators import ExtendedKalmanFilter, LinearObserver, StateEstimator
from pendulum_ros.plant.model import wrap_upright


class _NumpyLoop:
    """The double loop with numpy, one block at a time (the formulation before the kernels)."""

    def __init__(self, d: DynamicDesign, limit: float) -> None:
        self.blocks = (d.F, d.C_x, d.C_phi)
        self.init_gain, self.limit = d.init_gain, limit
        n = [len(b.B) for b in self.blocks]
        self.cuts = (n[0], n[0] + n[1])

    def split(self, z):
        a, b = self.cuts
        return [z[:a].copy(), z[a:b].copy(), z[b:].copy()]

    @staticmethod
    def out(b, z, e):
        return float(b.C @ z) + b.D * e

    @staticmethod
    def adv(b, z, e):
        return b.A @ z + b.B * e

    def compute(self, z, x, r):
        zf, zx, zp = self.split(z)
        f, cx, cp = self.blocks
        e_x = self.out(f, zf, r) - x[1]
        e_phi = self.out(cx, zx, e_x) - wrap_upright(x[3])
        u = self.out(cp, zp, e_phi)
        if abs(u) > self.limit:
            u = math.copysign(self.limit, u)
            zp = cp.C * ((u - cp.D * e_phi) / float(cp.C @ cp.C))
        return u, np.concatenate([self.adv(f, zf, r), self.adv(cx, zx, e_x), self.adv(cp, zp, e_phi)])

    def reset(self, z, x):
        f = self.blocks[0]
        zf = np.linalg.solve(np.eye(len(f.B)) - f.A, f.B * x[1])
        return np.concatenate([zf, self.init_gain @ np.array([x[0], 0.0, x[2], wrap_upright(x[3])])])

    def track(self, z, u_applied, x, r):
        zf, _zx, _zp = self.split(z)
        f, cx, cp = self.blocks
        r_f = self.out(f, zf, r)
        e_x = r_f - x[1]
        zc = self.init_gain @ np.array([x[0], x[1] - r_f, x[2], wrap_upright(x[3])])
        zx, zp = zc[: len(cx.B)], zc[len(cx.B) :]
        e_phi = self.out(cx, zx, e_x) - wrap_upright(x[3])
        zp = zp + cp.C * ((u_applied - self.out(cp, zp, e_phi)) / float(cp.C @ cp.C))
        return np.concatenate([self.adv(f, zf, r), self.adv(cx, zx, e_x), self.adv(cp, zp, e_phi)])


def _close(got, want) -> None:
    np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-12 * (1.0 + np.max(np.abs(want))))


def test_dynamic_kernels_are_the_block_formulas_to_rounding(rig) -> None:
    """compute (inside and beyond the input limit), reset and track, from the same states."""
    ctrl = DynamicController(rig)
    ref = _NumpyLoop(ctrl.design, rig.input_limit)
    rng = np.random.default_rng(12)
    lim = rig.travel_limit
    saturated = 0

    def draw(s: float) -> tuple[float, float, float, float]:
        return (s * rng.normal(0, 0.5), s * rng.uniform(-lim, lim), s * rng.normal(0, 2.0), math.pi + s * rng.normal())

    for _ in range(400):
        s = 10.0 ** rng.uniform(-3, 0)  # from near the equilibrium to far beyond the input limit
        r = float(s * rng.uniform(-lim, lim))
        ctrl.reset(draw(s))  # a state the loop reaches: a catch, then a few samples
        for _ in range(int(rng.integers(0, 5))):
            ctrl.compute(draw(s), r)
        z0, x = ctrl.get_state(), draw(s)
        ctrl.set_state(z0)
        u = ctrl.compute(x, r)
        want_u, want_z = ref.compute(z0, x, r)
        saturated += abs(want_u) >= rig.input_limit
        assert u == pytest.approx(want_u, rel=1e-11, abs=1e-12)
        _close(ctrl.z, want_z)
        ctrl.set_state(z0)
        ctrl.reset(x)
        _close(ctrl.z, ref.reset(z0, x))
        ctrl.set_state(z0)
        u_applied = float(rng.uniform(-rig.input_limit, rig.input_limit))
        ctrl.track(u_applied, x, r)
        _close(ctrl.z, ref.track(z0, u_applied, x, r))
    assert 50 < saturated < 350  # both branches of the anti-windup were exercised


def test_dynamic_state_round_trip(rig) -> None:
    """get_state is a copy; set_state brings the controller back to the same numbers."""
    ctrl = DynamicController(rig)
    x = (0.1, 0.02, -0.3, math.pi - 0.05)
    ctrl.reset(x)
    snap = ctrl.get_state()
    a = ctrl.compute(x, 0.0)
    assert snap is not ctrl.z and not np.array_equal(snap, ctrl.z)
    ctrl.set_state(snap)
    assert ctrl.compute(x, 0.0) == a


def test_the_kernels_wrap_is_the_models_bit_for_bit() -> None:
    from pendulum_ros.loop.kernels import wrap_upright as wrap_kernel

    values = np.concatenate([np.random.default_rng(3).uniform(-60, 60, 20000), [0.0, -0.0, math.pi, -math.pi, 1e-300]])
    for v in values:
        assert wrap_kernel(float(v)) == wrap_upright(float(v))


@pytest.mark.parametrize("kind", ["kalman", "place", "ekf"])
def test_state_estimator_steps_in_place_as_the_filters_update(rig, kind) -> None:
    """StateEstimator advances its filters in place; the numbers are each filter's ``update``."""
    from pendulum_ros.loop.estimators import observer_design

    est = StateEstimator(rig, kind=kind)
    ekf = ExtendedKalmanFilter(rig)
    lin = LinearObserver(observer_design(rig, kind)) if kind != "ekf" else None
    t = np.arange(int(3.0 / rig.sample_period)) * rig.sample_period
    phis = math.pi * (1 - np.exp(-t)) + 0.05 * np.sin(9 * t)  # from down to near the upright
    ps = 0.05 * np.sin(2 * t)
    us = 0.5 * np.sin(5 * t)
    using, y_prev = False, None
    seen_linear = 0
    for k in range(len(t)):
        phi, p, u = float(phis[k]), float(ps[k]), float(us[k - 1]) if k else 0.0
        got = est.update(phi, p, u)
        if k == 0:
            ekf.reset([0.0, p, 0.0, phi])
        else:
            ekf.update(u, (phi, p))
        d = wrap_upright(phi)
        if lin is not None and abs(d) < est.linear_region:
            if using:
                lin.update(u, y_prev)
            else:
                lin.reset([ekf.x[0], ekf.x[1], ekf.x[2], wrap_upright(ekf.x[3])])
                using = True
            want = (lin.x[0], p, lin.x[2], phi)
            seen_linear += 1
        else:
            using = False
            want = (ekf.x[0], p, ekf.x[2], phi)
        y_prev = (d, p)
        assert isinstance(got, tuple) and all(type(v) is float for v in got)
        assert got == tuple(float(v) for v in want), k
        assert est.using_linear == using
    assert (seen_linear > 100) == (kind != "ekf")
