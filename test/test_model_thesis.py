"""The linearization, poles, zeros and transfer functions against the thesis's printed numbers.

Which coefficients reproduce the printed matrices (docs/model.md):
- linear rig: the simplified (2.15)-(2.16); the identified table of 2.3 does not
  (row 1 of A differs by ~7 %, see test_table_coefficients_do_not_give_the_linear_matrices).
- rotary rig: neither (2.17)-(2.18) as printed nor exactly table 2.3; the design
  coefficients in config/rotary.yaml are recovered from (2.24) itself
  (scripts/recover_design_model.py) and lie within 3 % of table 2.3.
One printed entry disagrees with the printed equations: A[0, 2] of (2.19) is
+0.00357, but the Jacobian of (2.11)-(2.12) at the upright is -2 delta K1 / d < 0
(+0.00357 is the downward entry, which the thesis prints with the same value).
The row test below therefore compares the row with that sign corrected; the
uncorrected row still passes the 2 % row criterion (the entry is 0.1 % of the row).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pendulum_ros.analysis.report import design_report
from pendulum_ros.plant.model import (
    design_linearization,
    downward_resonance,
    f,
    linearize,
    numerical_jacobian,
    transfer_functions,
)

THESIS = {
    "linear": dict(
        A=[[-4.298, 0, 0.00357, 0.7758], [1, 0, 0, 0], [-60.76, 0, -0.5904, 128.47], [0, 0, 1, 0]],
        B=[6.541, 0, 92.45, 0],
        A_down=[[-4.298, 0, 0.00357, 0.7758], [1, 0, 0, 0], [60.76, 0, -0.5904, -128.47], [0, 0, 1, 0]],
        B_down=[6.541, 0, -92.45, 0],
        poles=[-11.918, -3.884, 0.0, 10.913],
        zeros_x=[-11.113, 10.573],
        tf_phi=([92.45, 0], [1, 4.889, -126.1, -505.1]),
        tf_x=([6.541, 3.532, -768.6], [1, 4.889, -126.1, -505.1, 0]),
    ),
    "rotary": dict(
        A=[[-3.595, 0, -0.01497, 2.765], [1, 0, 0, 0], [-6.257, 0, -0.4461, 82.429], [0, 0, 1.0, 0]],
        B=[115.28, 0, 200.66, 0],
        poles=[-9.4736, -3.3522, 0.0, 8.7852],
        zeros_x=[-9.0225, 8.6025],
        tf_phi=([200.7, 0], [1, 4.041, -80.92, -279]),
        tf_x=([115.3, 48.42, -8947], [1, 4.041, -80.92, -279, 0]),
    ),
}
#: The one printed entry that contradicts the equations (see module docstring).
SIGN_TYPOS = {"linear": [(0, 2)]}


def _row_errors(A, B, A_ref, B_ref):
    M = np.hstack([np.asarray(A), np.asarray(B).reshape(4, 1)])
    M_ref = np.hstack([np.asarray(A_ref, float), np.asarray(B_ref, float).reshape(4, 1)])
    return np.linalg.norm(M - M_ref, axis=1) / np.linalg.norm(M_ref, axis=1)


def test_upright_A_B_rows_within_2_percent(rig) -> None:
    ref = THESIS[rig.system]
    lin = design_linearization(rig)
    A_ref = np.array(ref["A"], float)
    for i, j in SIGN_TYPOS.get(rig.system, []):
        assert np.sign(lin.A[i, j]) == -np.sign(A_ref[i, j]), "the documented sign typo is not where it was"
        uncorrected = _row_errors(lin.A, lin.B, A_ref, ref["B"])
        assert uncorrected.max() < 0.02, uncorrected
        A_ref[i, j] = -A_ref[i, j]
    errors = _row_errors(lin.A, lin.B, A_ref, ref["B"])
    assert errors.max() < 0.02, errors
    # the sign-corrected entry itself is then close, too
    for i, j in SIGN_TYPOS.get(rig.system, []):
        assert lin.A[i, j] == pytest.approx(A_ref[i, j], rel=0.02)
    np.testing.assert_array_equal(lin.C, [[0, 0, 0, 1], [0, 1, 0, 0]])
    np.testing.assert_array_equal(lin.D, [[0], [0]])


def test_linear_downward_model_matches_the_printed_one(linear_rig) -> None:
    ref = THESIS["linear"]
    lin = linearize(linear_rig.design_model, 0.0)
    errors = _row_errors(lin.A, lin.B, ref["A_down"], ref["B_down"])
    assert errors.max() < 0.02, errors
    assert lin.A[0, 2] > 0  # here the printed +0.00357 is right


def test_poles_and_zeros_within_2_percent(rig) -> None:
    ref = THESIS[rig.system]
    lin = design_linearization(rig)
    poles = np.sort(np.linalg.eigvals(lin.A).real)
    np.testing.assert_allclose(poles, sorted(ref["poles"]), rtol=0.02, atol=1e-9)
    assert np.allclose(np.linalg.eigvals(lin.A).imag, 0)
    p_phi, p_x = transfer_functions(lin)
    np.testing.assert_allclose(np.sort(p_x.zeros().real), ref["zeros_x"], rtol=0.02)
    np.testing.assert_allclose(p_phi.zeros(), [0.0], atol=1e-9)


def test_transfer_functions_match_the_printed_ones(rig) -> None:
    ref = THESIS[rig.system]
    p_phi, p_x = transfer_functions(design_linearization(rig))
    for tf, (num, den) in ((p_phi, ref["tf_phi"]), (p_x, ref["tf_x"])):
        assert len(tf.den) == len(den) and len(tf.num) == len(num)
        np.testing.assert_allclose(tf.den, den, rtol=0.02, atol=1e-6)
        np.testing.assert_allclose(tf.num, num, rtol=0.02, atol=1e-6)


def test_table_coefficients_do_not_give_the_linear_matrices(linear_rig) -> None:
    """Why the YAML keeps a separate design set: table 2.3 misses (2.19) by far more than 2 %."""
    ref = THESIS["linear"]
    errors = _row_errors(*(lambda lin: (lin.A, lin.B))(linearize(linear_rig.model)), ref["A"], ref["B"])
    assert errors[0] > 0.05


def test_rotary_table_coefficients_are_close_to_the_recovered_design_set(rotary_rig) -> None:
    table, design = rotary_rig.model, rotary_rig.design_model
    for name in ("K", "K1", "K2", "b", "omega_n"):
        assert getattr(design, name) == pytest.approx(getattr(table, name), rel=0.03), name


@pytest.mark.parametrize("phi0", [0.0, math.pi, -math.pi, 2 * math.pi])
def test_analytic_linearization_is_the_jacobian(rig, phi0) -> None:
    lin = linearize(rig.design_model, phi0)
    A, B = numerical_jacobian(rig.design_model, [0.0, 0.3, 0.0, phi0])
    np.testing.assert_allclose(lin.A, A, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(lin.B, B, rtol=1e-6, atol=1e-6)


def test_linearize_rejects_a_non_equilibrium(rig) -> None:
    with pytest.raises(ValueError, match="not an equilibrium"):
        linearize(rig.design_model, 1.0)


def test_equilibria_are_equilibria(rig) -> None:
    for phi0 in (0.0, math.pi, 3 * math.pi):
        np.testing.assert_allclose(f(0.0, [0, 0.2, 0, phi0], 0.0, rig.model), 0.0, atol=1e-12)


def test_downward_resonance_is_near_the_thesis_sine_frequency(rig) -> None:
    """(3.7): the sine is chosen 'around the resonance' of phi/u at the downward position."""
    w = downward_resonance(rig)
    assert w == pytest.approx(rig.swingup.sine_frequency, rel=0.12)
    down_poles = np.linalg.eigvals(linearize(rig.model, 0.0).A)
    assert w == pytest.approx(np.max(down_poles.imag), rel=0.05)


def test_design_report_has_the_promised_keys(rig) -> None:
    rep = design_report(rig)
    for key in ("A", "B", "C", "D", "poles", "zeros_phi", "zeros_x", "tf_phi", "tf_x"):
        assert key in rep
    assert set(rep["tf_phi"]) == {"num", "den"} and set(rep["tf_x"]) == {"num", "den"}
    assert all(len(p) == 2 for p in rep["poles"])
