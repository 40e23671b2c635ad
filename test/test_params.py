"""Loading the rig YAML: the packaged files load, and every validation rule gives one clear error."""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
import yaml

from pendulum_ros.params import (
    FEEDBACK_LAWS,
    RIG_KEYS,
    SECTIONS,
    SWINGUP_LAWS,
    ConfigError,
    default_config,
    load_rig,
    load_system,
    read_parameter_file,
)

THESIS_TABLE_2_3 = {
    "linear": dict(K=5.98, K1=0.00537, K2=15.57, b=3.42, mu=0.245, omega_n=10.84, delta=0.098, mu_p=0.184),
    "rotary": dict(K=108.6, K1=0.0335, K2=1.7485, b=3.41, mu=0.246, omega_n=8.83, delta=0.198, mu_p=0.2),
}


def test_packaged_files_hold_the_identified_parameters(rig) -> None:
    for key, value in THESIS_TABLE_2_3[rig.system].items():
        assert getattr(rig.model, key) == value, key
    assert rig.sample_period == {"linear": 0.001, "rotary": 0.005}[rig.system]
    assert rig.input_limit == 1.0
    if rig.system == "rotary":
        assert rig.encoder.position_per_count == 8.5719e-4
        assert rig.encoder.angle_per_count == -3.1403e-3
        assert rig.lqr.reference_rate_limit == 14.0
        np.testing.assert_array_equal(np.diag(rig.lqr.conservative_Q), [1, 0.01, 1, 60, 0.6])
    assert rig.interception.hard_angle == pytest.approx(math.pi / 6)
    assert rig.interception.soft_inner == pytest.approx(math.pi / 12)


def _document(system: str = "linear") -> dict:
    return yaml.safe_load(default_config(system).read_text())


def _write(tmp_path, doc) -> str:
    path = tmp_path / "rig.yaml"
    path.write_text(doc if isinstance(doc, str) else yaml.safe_dump(doc))
    return str(path)


def _set(doc: dict, dotted: str, value) -> dict:
    doc = copy.deepcopy(doc)
    node = doc["/**"]["ros__parameters"]
    *path, last = dotted.split(".")
    for p in path:
        node = node[p]
    if value is _DELETE:
        del node[last]
    else:
        node[last] = value
    return doc


_DELETE = object()

BAD = [
    # (dotted key, value, words the error must contain)
    ("model.K", _DELETE, "missing"),
    ("lqr", _DELETE, "missing"),
    ("estimator.kalman_R", _DELETE, "missing"),
    ("model.b", "fast", "must be a number"),
    ("model.K1", True, "must be a number"),
    ("lqr.Q", [1, 6, 1, 4], "must have 5 entries"),
    ("lqr.Q", "diag", "must be a list"),
    ("sample_period", float("nan"), "must be finite"),
    ("model.omega_n", float("inf"), "must be finite"),
    ("model.b", -0.1, "friction must be >= 0"),
    ("model.mu", -0.2, "friction must be >= 0"),
    ("model.delta", -0.01, "friction must be >= 0"),
    ("model.mu_p", -1.0, "friction must be >= 0"),
    ("design_model.b", -3.0, "friction must be >= 0"),
    ("lqr.Q", [1, -6, 1, 4, 20], "positive semidefinite"),
    (
        "lqr.conservative_Q",
        [[1, 0, 0, 0, 0], [0, 1, 2, 0, 0], [0, 2, 1, 0, 0], [0, 0, 0, 1, 0], [0, 0, 0, 0, 1]],
        "positive semidefinite",
    ),
    ("lqr.Q", [[1, 1, 0, 0, 0], [0, 1, 0, 0, 0], [0, 0, 1, 0, 0], [0, 0, 0, 1, 0], [0, 0, 0, 0, 1]], "symmetric"),
    ("estimator.kalman_Q", [1, 0.001, -1, 0.001], "positive semidefinite"),
    ("lqr.R", 0.0, "must be > 0"),
    ("lqr.conservative_R", -6.0, "must be > 0"),
    ("estimator.kalman_R", [1e-7, 0.0], "positive definite"),
    ("system", "furuta", "unknown system"),
    ("estimator.kind", "luenberger", "must be 'kalman' or 'place'"),
    ("estimator.place_poles", [-42, -39, 36, -24], "must all be < 0"),
    ("sample_period", 0.0, "must be > 0"),
    ("model.K1", 0.1, "K1*K2 must be < 1"),
    ("dynamic.C_phi_den", [0.0, 19.11, -9.661], "leading coefficient"),
    ("dynamic.C_x_num", [1.0, 2.0, 3.0], "proper"),
    ("swingup.energy_u_max", 1.5, "input_limit"),
    ("interception.soft_inner", 0.6, "must be < soft_outer"),
    ("encoder.angle_per_count", 0, "must not be 0"),
    ("joints", ["cart"], "two joint names"),
    # plausible ranges (params.SAMPLE_PERIOD_RANGE, TRAVEL_LIMIT_MAX, WEIGHT_RANGE)
    ("sample_period", 1e6, "must be in [0.0001, 0.1] s"),
    ("sample_period", 1e-5, "must be in [0.0001, 0.1] s"),
    ("input_limit", 1e9, "must be in (0, 1]"),
    ("travel_limit", 1e300, "must be <= 10 m"),
    ("lqr.R", 1e300, "must be in [1e-06, 1e+06]"),
    ("lqr.conservative_R", 1e-7, "must be in [1e-06, 1e+06]"),
    ("lqr.Q", [1, 6, 1, 4, 2e6], "eigenvalues must be <= 1e+06"),
    ("estimator.kalman_Q", [1, 0.001, 2e6, 0.001], "eigenvalues must be <= 1e+06"),
    ("estimator.kalman_R", [1e-13, 1e-7], "smallest eigenvalue must be >= 1e-12"),
]


@pytest.mark.parametrize("key,value,words", BAD, ids=[f"{k}-{w}" for k, _v, w in BAD])
def test_each_rule_gives_one_error_naming_file_and_key(tmp_path, key, value, words) -> None:
    path = _write(tmp_path, _set(_document(), key, value))
    with pytest.raises(ConfigError) as err:
        load_rig(path)
    msg = str(err.value)
    assert msg.startswith(path + ": key '"), msg
    assert f"'{key}" in msg, msg
    assert words in msg, msg
    assert "\n" not in msg


def test_malformed_yaml_names_the_line(tmp_path) -> None:
    path = _write(tmp_path, "/**:\n  ros__parameters:\n    system: [linear\n")
    with pytest.raises(ConfigError, match=r"rig.yaml: malformed YAML at line \d+"):
        load_rig(path)


def test_not_a_parameter_file(tmp_path) -> None:
    with pytest.raises(ConfigError, match="not a ROS 2 parameter file"):
        load_rig(_write(tmp_path, "- 1\n- 2\n"))
    with pytest.raises(ConfigError, match="missing 'ros__parameters'"):
        load_rig(_write(tmp_path, "driver:\n  params: {}\n"))


def test_missing_file(tmp_path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_rig(tmp_path / "nope.yaml")


def test_system_mismatch_and_unknown_system(tmp_path) -> None:
    with pytest.raises(ConfigError, match="file is for 'linear', but 'rotary' was asked for"):
        load_system("rotary", default_config("linear"))
    with pytest.raises(ConfigError, match="unknown system 'furuta'"):
        load_system("furuta")


def test_parameters_are_frozen(linear_rig) -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        linear_rig.model.K = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        linear_rig.lqr.Q[0, 0] = 5.0


def test_rig_keys_are_the_top_level_keys_the_loader_reads(rig) -> None:
    """RIG_KEYS (what a node takes as rig parameters) is every top-level key of the file but
    ``system``, and the loader needs each of them."""
    params = _document(rig.system)["/**"]["ros__parameters"]
    assert set(RIG_KEYS) == set(params) - {"system"}
    assert len(RIG_KEYS) == len(set(RIG_KEYS)) and set(SECTIONS) <= set(RIG_KEYS)
    for key in SECTIONS:
        assert isinstance(params[key], dict), key


@pytest.mark.parametrize("key", RIG_KEYS)
def test_each_rig_key_is_required(tmp_path, key) -> None:
    path = _write(tmp_path, _set(_document("rotary"), key, _DELETE))
    with pytest.raises(ConfigError, match=f"^{path}: key '{key}': missing$"):
        load_rig(path)


def test_the_reswing_law_is_a_feedback_law_of_the_swingup_module(tmp_path) -> None:
    from pendulum_ros.loop.swingup import LAWS, make_law

    assert LAWS is SWINGUP_LAWS and set(FEEDBACK_LAWS) == set(LAWS) - {"sine"}
    rig = load_system("linear")
    for law in LAWS:
        assert make_law(rig, law).name == law  # the names are the laws'
    for law in FEEDBACK_LAWS:
        assert (
            load_rig(_write(tmp_path, _set(_document(), "supervisor.reswing_law", law))).supervisor.reswing_law == law
        )
    with pytest.raises(ConfigError, match=r"must be a feedback law \(energy, energy_target, zero_speed, zero_angle\)"):
        load_rig(_write(tmp_path, _set(_document(), "supervisor.reswing_law", "sine")))


def test_estimator_kind_ekf_is_accepted(tmp_path) -> None:
    rig = load_rig(_write(tmp_path, _set(_document("rotary"), "estimator.kind", "ekf")))
    assert rig.estimator.kind == "ekf"
    with pytest.raises(ConfigError, match="'kalman' or 'place' .* or 'ekf'"):
        load_rig(_write(tmp_path, _set(_document("rotary"), "estimator.kind", "EKF")))


def test_the_one_file_reader_names_line_and_column(tmp_path) -> None:
    path = _write(tmp_path, "/**:\n  ros__parameters:\n    lqr: [1, 2\n")
    with pytest.raises(ConfigError, match=r"^.*rig.yaml: malformed YAML at line 4, column 1: "):
        read_parameter_file(path)
    good = read_parameter_file(default_config("linear"))
    assert good == _document("linear")["/**"]["ros__parameters"]


def test_the_rotary_travel_limit_may_be_two_turns_and_no_more(tmp_path) -> None:
    doc = _set(_document("rotary"), "travel_limit", 4 * math.pi)
    assert load_rig(_write(tmp_path, doc)).travel_limit == 4 * math.pi
    with pytest.raises(ConfigError, match=r"key 'travel_limit': must be <= 12.5664 rad for the rotary rig"):
        load_rig(_write(tmp_path, _set(_document("rotary"), "travel_limit", 4 * math.pi + 0.01)))


def test_the_packaged_rigs_are_inside_every_plausible_range(rig) -> None:
    from pendulum_ros.params import SAMPLE_PERIOD_RANGE, TRAVEL_LIMIT_MAX, WEIGHT_RANGE

    assert SAMPLE_PERIOD_RANGE[0] <= rig.sample_period <= SAMPLE_PERIOD_RANGE[1]
    assert rig.travel_limit <= TRAVEL_LIMIT_MAX[rig.system] and rig.input_limit <= 1
    for R in (rig.lqr.R, rig.lqr.conservative_R):
        assert WEIGHT_RANGE[0] <= R <= WEIGHT_RANGE[1]
