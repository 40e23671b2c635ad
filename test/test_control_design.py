"""Chapter 4 designs against the thesis's printed gains and poles, and the design report keys.

Notes on what is (and is not) comparable:
- The LQ gains of 4.1.1 and the rotary Kalman-Bucy gain of 4.1.2 are reproduced from
  the design coefficients of the YAML within 1 % per entry.
- The printed Kalman-Bucy L lists its columns in output order [p, phi], the reverse
  of y = [phi, p] of (2.20)/(2.25); the test maps them.
- The printed estimator gains of the pole placement are not unique for two outputs;
  only their poles are a specification, and those are tested.
- The linear rig's printed Kalman-Bucy L and poles cannot be reproduced from the
  printed Q, R with G = I (they are ~40 % off); the test documents this and checks
  that our gain is the one those Q, R define (the filter Riccati equation holds).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import run_module

from pendulum_ros.loop.estimators import kalman_gain, observer_design
from pendulum_ros.loop.lqr import extended_system, lqr_design
from pendulum_ros.plant.model import C_OUT, design_linearization

THESIS_LQR = {
    "linear": dict(
        K=[-2.5024, -2.7817, 0.6670, 6.0394, 1.8257],
        poles=[-1.2717 + 0.9392j, -1.2717 - 0.9392j, -3.2567 + 1.7455j, -3.2567 - 1.7455j, -41.1264],
    ),
    "rotary": dict(
        K=[-1.2852, -2.8475, 1.3755, 11.890, 2.2361],
        poles=[-1.6445, -2.9568, -5.5440 + 2.1616j, -5.5440 - 2.1616j, -116.2009],
    ),
}
#: Printed rotary Kalman-Bucy gain, columns in the printed order [theta, phi].
THESIS_KALMAN_ROTARY_COLUMNS = {
    "theta": [2490.1, 94.72, -358.91, -2.823],
    "phi": [-187.95, -2.82, 2903.8, 98.99],
}
THESIS_KALMAN_ROTARY_POLES = [-47.88 + 21.61j, -47.88 - 21.61j, -51.00 + 18.36j, -51.00 - 18.36j]
THESIS_KALMAN_LINEAR_POLES = [-94.14, -48.51, -27.71 + 27.16j, -27.71 - 27.16j]


def _match_poles(actual, expected, rtol) -> None:
    actual = list(np.asarray(actual, dtype=complex))
    for e in expected:
        i = int(np.argmin([abs(a - e) for a in actual]))
        assert abs(actual[i] - e) <= rtol * abs(e), (e, actual)
        actual.pop(i)
    assert not actual


def test_lq_gain_and_poles_within_1_percent(rig) -> None:
    ref = THESIS_LQR[rig.system]
    d = lqr_design(rig)
    np.testing.assert_allclose(d.K[0], ref["K"], rtol=0.01)
    _match_poles(d.E, ref["poles"], rtol=0.01)
    # the integral state is the integral of r - p: the integral gain has the opposite sign of K_p
    assert np.sign(d.K[0, 4]) == -np.sign(d.K[0, 1])


def test_conservative_weights_give_a_slower_position_loop(rig) -> None:
    std, cons = lqr_design(rig, "standard"), lqr_design(rig, "conservative")
    assert np.all(cons.E.real < 0)
    assert abs(cons.K[0, 1]) < abs(std.K[0, 1]) and abs(cons.K[0, 4]) < abs(std.K[0, 4])
    with pytest.raises(ValueError, match="unknown weight set"):
        lqr_design(rig, "aggressive")


def test_extended_system_is_controllable(rig) -> None:
    lin = design_linearization(rig)
    Ae, Be = extended_system(lin.A, lin.B)
    ctrb = np.hstack([np.linalg.matrix_power(Ae, k) @ Be for k in range(5)])
    assert np.linalg.matrix_rank(ctrb) == 5


def test_rotary_kalman_bucy_gain_within_1_percent(rotary_rig) -> None:
    d = observer_design(rotary_rig, "kalman")
    # our columns follow y = [phi, theta]
    np.testing.assert_allclose(d.L[:, 0], THESIS_KALMAN_ROTARY_COLUMNS["phi"], rtol=0.01)
    np.testing.assert_allclose(d.L[:, 1], THESIS_KALMAN_ROTARY_COLUMNS["theta"], rtol=0.01)
    _match_poles(d.poles, THESIS_KALMAN_ROTARY_POLES, rtol=0.01)


def test_linear_kalman_gain_is_the_optimum_of_the_printed_covariances(linear_rig) -> None:
    lin = design_linearization(linear_rig)
    Q, R = linear_rig.estimator.kalman_Q, linear_rig.estimator.kalman_R
    L, P, E = kalman_gain(lin.A, C_OUT, Q, R)
    residual = lin.A @ P + P @ lin.A.T - P @ C_OUT.T @ np.linalg.solve(R, C_OUT @ P) + Q
    assert np.max(np.abs(residual)) < 1e-6 * np.max(np.abs(P @ C_OUT.T @ np.linalg.solve(R, C_OUT @ P)))
    np.testing.assert_allclose(L, P @ C_OUT.T @ np.linalg.inv(R), rtol=1e-9)
    assert np.all(E.real < 0)
    # documented discrepancy: the printed poles are not those of the printed Q, R
    slowest = min(abs(p.real) for p in E)
    assert abs(slowest - 27.71) / 27.71 > 0.2


def test_observer_poles_are_placed_where_the_yaml_asks(rig) -> None:
    d = observer_design(rig, "place")
    _match_poles(d.poles, rig.estimator.place_poles, rtol=1e-6)
    # and the discretized observer is stable at the sample period
    assert np.max(np.abs(np.linalg.eigvals(d.Phi))) < 1.0


def test_design_report_has_the_chapter_4_keys(rig) -> None:
    out = run_module("design", "--system", rig.system, "--json")
    assert out.returncode == 0, out.stderr
    rep = json.loads(out.stdout)
    assert len(rep["lqr"]["K"]) == 5 and len(rep["lqr"]["conservative"]["K"]) == 5
    for key in ("closed_loop_poles",):
        assert all(len(p) == 2 for p in rep["lqr"][key])
        assert all(len(p) == 2 for p in rep["lqr"]["conservative"][key])
    for kind in ("place", "kalman"):
        assert np.array(rep["estimator"][kind]["L"]).shape == (4, 2)
        assert len(rep["estimator"][kind]["poles"]) == 4
    poles = rep["dynamic"]["closed_loop_poles"]
    assert len(poles) == 7 and all(re < 0 for re, _im in poles)
    np.testing.assert_allclose(rep["lqr"]["K"], THESIS_LQR[rig.system]["K"], rtol=0.01)
