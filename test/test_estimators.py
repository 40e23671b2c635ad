"""The estimators in closed loop: velocities from the EKF everywhere, from the linear observer near upright."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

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


def _ekf_rig(rig, tmp_path):
    """The packaged rig with ``estimator.kind: ekf``, through the loader."""
    from pendulum_ros.params import default_config, load_rig

    doc = yaml.safe_load(default_config(rig.system).read_text())
    doc["/**"]["ros__parameters"]["estimator"]["kind"] = "ekf"
    path = tmp_path / f"{rig.system}_ekf.yaml"
    path.write_text(yaml.safe_dump(doc))
    return load_rig(path)


@pytest.mark.parametrize("controller", ["lqr", "dynamic"])
def test_estimator_kind_ekf_balances_with_the_ekf_everywhere(rig, tmp_path, controller) -> None:
    """``estimator.kind: ekf``: no linear observer; the EKF's velocities are used near the upright
    too, and the swing-up is caught and balanced (the criterion of test_closed_loop.py)."""
    ekf_rig = _ekf_rig(rig, tmp_path)
    est = StateEstimator(ekf_rig)
    assert est.kind == "ekf" and est.linear is None
    run = run_experiment(ekf_rig, Experiment(law="energy", controller=controller, duration=15.0))
    s = summarize(run)
    assert math.isfinite(s.balance_time) and not s.left_balance and s.max_dev_settled < 0.05, s
    assert np.all(np.abs(run.u) <= rig.input_limit)
    # replayed: the velocities in BALANCE, inside the linear region, are the EKF's
    replay, near = StateEstimator(ekf_rig), 0
    for k in range(len(run.t)):
        xh = replay.update(run.y[k, 0], run.y[k, 1], run.u[k - 1] if k else 0.0)
        np.testing.assert_array_equal(xh, run.x_hat[k])
        assert not replay.using_linear
        near += run.mode[k] == Mode.BALANCE and abs(wrap_upright(run.y[k, 0])) < ekf_rig.interception.soft_outer
    assert near > len(run.t) // 2
    # the YAML's kind and the experiment's estimator="ekf" are one estimator, sample for sample
    same = run_experiment(rig, Experiment(law="energy", controller=controller, duration=3.0, estimator="ekf"))
    np.testing.assert_array_equal(run.x_hat[: len(same.t)], same.x_hat)


def test_a_kind_without_a_linear_observer_is_refused(rig) -> None:
    from pendulum_ros.loop.estimators import observer_design

    with pytest.raises(ValueError, match="unknown observer kind 'ekf'; expected one of kalman, place"):
        observer_design(rig, "ekf")
    with pytest.raises(ValueError, match="unknown estimator kind 'luenberger'"):
        StateEstimator(rig, kind="luenberger")
    assert observer_design(rig, "kalman").kind == "kalman" and observer_design(rig, "place").kind == "place"
