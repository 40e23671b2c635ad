"""Nodes in-process (no graph): the rig file read by the core's one reader, the estimator's and the
lqr_controller's parameters declared from their tables into frozen configs, bad inputs counted."""

from __future__ import annotations

import dataclasses
import math

import pytest
import yaml
from graph_helpers import new_domain

from pendulum_ros.params import RIG_KEYS, ConfigError, default_config, load_rig


@pytest.fixture
def make_node():
    """``make_node(NodeClass, "-p", "a:=b", ...)``: the node on its own context and domain."""
    import rclpy
    from rclpy.context import Context

    made = []

    def make(cls, *ros_args: str):
        ctx = Context()
        rclpy.init(context=ctx, domain_id=new_domain(), args=["x", "--ros-args", *ros_args])
        made.append(ctx)
        node = cls(context=ctx)
        made.append(node)
        return node

    yield make
    for obj in reversed(made):
        if hasattr(obj, "destroy_node"):
            obj.destroy_node()
        else:
            rclpy.shutdown(context=obj)


def _rig_file(tmp_path, system: str, **changes) -> str:
    doc = yaml.safe_load(default_config(system).read_text())
    for dotted, value in changes.items():
        section, key = dotted.split("__")
        doc["/**"]["ros__parameters"][section][key] = value
    path = tmp_path / f"{system}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return str(path)


@pytest.mark.timeout(60)
def test_a_malformed_config_file_names_file_line_and_column_as_the_core_does(tmp_path, make_node) -> None:
    from pendulum_ros.nodes.estimator import EstimatorNode

    path = tmp_path / "broken.yaml"
    path.write_text("/**:\n  ros__parameters:\n    system: rotary\n    lqr: [1, 2\n")
    with pytest.raises(ConfigError) as core:
        load_rig(path)
    with pytest.raises(ConfigError) as node:
        make_node(EstimatorNode, "-p", "system:=rotary", "-p", f"config:={path}")
    assert str(node.value) == str(core.value)
    assert str(node.value).startswith(f"{path}: malformed YAML at line 5, column 1: ")


@pytest.mark.timeout(60)
def test_rig_keys_from_the_file_and_overrides_are_the_nodes_parameters(make_node) -> None:
    from pendulum_ros.nodes.estimator import EstimatorNode

    node = make_node(EstimatorNode, "-p", "system:=rotary", "-p", "model.K:=100.0")
    assert node.rig.model.K == 100.0 and node.rig.source.endswith("rotary.yaml + parameters")
    assert node.get_parameter("model.K").value == 100.0
    assert node.get_parameter("sample_period").value == 0.005
    declared = {name.split(".")[0] for name in node._parameters}
    assert set(RIG_KEYS) <= declared


@pytest.mark.timeout(60)
def test_estimator_kind_is_declared_once_into_a_frozen_config(tmp_path, make_node) -> None:
    from pendulum_ros.nodes.estimator import KINDS, EstimatorConfig, EstimatorNode

    assert KINDS == ("yaml", "kalman", "place", "ekf")
    node = make_node(EstimatorNode, "-p", "system:=linear")
    assert node.config == EstimatorConfig("yaml") and node.core.kind == "kalman"
    with pytest.raises(dataclasses.FrozenInstanceError):
        node.config.kind = "place"  # type: ignore[misc]
    ekf = make_node(EstimatorNode, "-p", "system:=linear", "-p", "kind:=ekf")
    assert ekf.core.kind == "ekf" and ekf.core.linear is None
    # the rig file's kind (yaml): ekf from the file works as well
    path = _rig_file(tmp_path, "rotary", estimator__kind="ekf")
    from_file = make_node(EstimatorNode, "-p", "system:=rotary", "-p", f"config:={path}")
    assert from_file.core.kind == "ekf" and from_file.core.linear is None
    assert from_file.describe_parameter("kind").read_only
    with pytest.raises(
        ValueError, match=r"^parameter 'kind': must be one of yaml, kalman, place, ekf, got 'luenberger'$"
    ):
        make_node(EstimatorNode, "-p", "system:=linear", "-p", "kind:=luenberger")


@pytest.mark.timeout(60)
def test_estimator_counts_bad_joint_states(make_node) -> None:
    from pendulum_ros.nodes.conversions import joint_state
    from pendulum_ros.nodes.estimator import EstimatorNode

    node = make_node(EstimatorNode, "-p", "system:=rotary")
    node._on_joint_states(joint_state(0.0, ["arm", "pendulum"], (0.0, math.nan), (), (0.0,)))
    node._on_joint_states(joint_state(0.0, ["arm", "pendulum"], (1e6, 0.0), (), (0.0,)))
    assert node.bad.count == 2
    node._on_joint_states(joint_state(0.0, ["arm", "pendulum"], (0.0, 0.0), (), (0.0,)))
    assert node.bad.count == 2 and node.health.level() == (1, "2 bad messages")


@pytest.mark.timeout(60)
def test_lqr_weights_are_declared_once_into_a_frozen_config(make_node) -> None:
    from pendulum_ros.nodes.controllers import DynamicControllerNode, LqrConfig, LqrControllerNode

    node = make_node(LqrControllerNode, "-p", "system:=rotary", "-p", "weights:=conservative")
    assert node.config == LqrConfig("conservative")
    assert node.runner.controller.design.weights == "conservative"
    assert node.describe_parameter("weights").read_only
    assert make_node(LqrControllerNode, "-p", "system:=rotary").config == LqrConfig("standard")
    with pytest.raises(ValueError, match=r"^parameter 'weights': must be one of standard, conservative, got 'soft'$"):
        make_node(LqrControllerNode, "-p", "system:=rotary", "-p", "weights:=soft")
    assert not make_node(DynamicControllerNode, "-p", "system:=rotary").has_parameter("weights")


@pytest.mark.timeout(60)
def test_controller_counts_bad_references_and_estimates(make_node) -> None:
    from std_msgs.msg import Float64

    from pendulum_ros.nodes.controllers import LqrControllerNode
    from pendulum_ros.nodes.conversions import joint_state

    node = make_node(LqrControllerNode, "-p", "system:=rotary")
    node._on_reference(Float64(data=0.2))
    node._on_reference(Float64(data=math.nan))
    node._on_reference(Float64(data=1e9))
    assert node.reference == 0.2 and node.bad.count == 2
    node._on_estimate(joint_state(0.0, ["arm", "pendulum"], (0.0,), (0.0,), (0.0,)))
    assert node.bad.count == 3 and node.health.values()["bad_messages"] == 3
