"""The estimators in closed loop: velocities from the EKF everywhere, from the linear observer near upright."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pendulum_ros.loop.closed_loop import Experiment, run_experiment, summarize
from pendulum_ros.loop.estimators import StateEstimator
from pendulum_ros.loop.supervisor import Mode
from pendulum_ros.plant.model import wrap_upright


def _rms(v) -> float:
    return float(np.sqrt(np.mean(np.square(v))))


@pytest.mark.parametrize("kind", ["kalman", "place", "ekf"])
def test_velocity_estimates_track_the_true_velocities(rig, kind) -> None:
    run = run_experiment(rig, Experiment(law="energy", estimator=kind, duration=10.0))
    s = summarize(run)
    assert math.isfinite(s.balance_time) and not s.left_balance and s.max_dev_settled < 0.05
    swing = np.array([m == Mode.SWINGUP for m in run.mode])
    bal = np.array([m == Mode.BALANCE for m in run.mode])
    for mask, tol in ((swing, 0.05), (bal, 0.35)):
        err_phid = _rms(run.x_hat[mask, 2] - run.x[mask, 2])
        err_pd = _rms(run.x_hat[mask, 0] - run.x[mask, 0])
        # relative to the motion in that phase
        assert err_phid < tol * _rms(run.x[mask, 2]) + 0.02, (kind, err_phid)
        assert err_pd < tol * _rms(run.x[mask, 0]) + 0.01, (kind, err_pd)
    # positions are the measurements themselves
    np.testing.assert_array_equal(run.x_hat[:, 1], run.y[:, 1])
    np.testing.assert_array_equal(run.x_hat[:, 3], run.y[:, 0])


def test_linear_observer_is_used_near_upright_only(rig) -> None:
    est = StateEstimator(rig)
    est.update(0.0, 0.0, 0.0)
    assert not est.using_linear
    est.update(math.pi - 0.1, 0.0, 0.0)
    assert est.using_linear
    est.update(math.pi - 0.9, 0.0, 0.0)
    assert not est.using_linear
    ekf_only = StateEstimator(rig, kind="ekf")
    ekf_only.update(math.pi, 0.0, 0.0)
    assert not ekf_only.using_linear


def test_linear_observer_starts_from_the_ekf_without_a_jump(rig) -> None:
    run = run_experiment(rig, Experiment(law="energy", duration=6.0))
    d = np.array([abs(wrap_upright(v)) for v in run.y[:, 0]])
    entry = int(np.argmax(d < rig.interception.soft_outer))
    assert entry > 0
    jump = abs(run.x_hat[entry, 2] - run.x_hat[entry - 1, 2])
    typical = np.max(np.abs(np.diff(run.x_hat[entry - 20 : entry, 2])))
    assert jump < 3 * typical + 0.5
