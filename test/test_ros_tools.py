"""The package's stand-ins for ``ros2 param`` and ``ros2 topic`` (no ros2 CLI without a ROS install).

The pure parts (value typing, refusal wording, YAML of a message, QoS choice, the hz report, usage
errors) in process; the verbs against ONE real-time rotary graph shared by the module, each tool
called in process (``main(argv)``, a fresh rclpy Context each time) and once, as the README writes
it, as ``python -m pendulum_ros param set ...``.
"""

from __future__ import annotations

import os
import re
import time

import pytest
from conftest import run_module
from graph_helpers import Graph

from pendulum_ros.nodes import param_tool, topic_tool


def run(capsys, tool, *argv: str) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of ``tool.main(argv)``."""
    capsys.readouterr()
    rc = tool.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


# ------------------------------------------------------------------ pure parts, no graph
def test_values_are_typed_like_ros2_param_set() -> None:
    from rcl_interfaces.msg import ParameterType as T

    cases = {
        "dynamic": (T.PARAMETER_STRING, "string_value", "dynamic"),
        "true": (T.PARAMETER_BOOL, "bool_value", True),
        "3": (T.PARAMETER_INTEGER, "integer_value", 3),
        "0.05": (T.PARAMETER_DOUBLE, "double_value", 0.05),
        "[1.0, 2.5]": (T.PARAMETER_DOUBLE_ARRAY, "double_array_value", [1.0, 2.5]),
        "['0.05@4']": (T.PARAMETER_STRING_ARRAY, "string_array_value", ["0.05@4"]),
        "a: b: c": (T.PARAMETER_STRING, "string_value", "a: b: c"),  # not YAML at all: the text
    }
    for text, (kind, field, value) in cases.items():
        v = param_tool.parameter_value(text)
        assert v.type == kind, text
        got = getattr(v, field)
        assert (list(got) if isinstance(value, list) else got) == value, text


def test_refusals_are_worded_for_people() -> None:
    typed = param_tool.refusal_text("Wrong parameter type, expected '3' got '2'", "reference", "/supervisor")
    assert "the parameter is double, the value integer" in typed and "1.0" in typed
    missing = param_tool.refusal_text("Invalid access to undeclared parameter(s): []", "nope", "/supervisor")
    assert missing.startswith("/supervisor has no parameter nope")
    own = "parameter 'active_controller': must be lqr or dynamic, got 'pid'"
    assert param_tool.refusal_text(own, "active_controller", "/supervisor") == own


def test_messages_print_as_ros2_topic_echo_yaml() -> None:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from sensor_msgs.msg import JointState

    js = JointState(name=["arm", "pendulum"], position=[0.25, 3.0])
    js.header.stamp.sec = 7
    text = topic_tool.message_yaml(js)
    assert text.splitlines()[:3] == ["header:", "  stamp:", "    sec: 7"]
    assert "name:\n- arm\n- pendulum\nposition:\n- 0.25\n- 3.0\nvelocity: []\n" in text and text.endswith("\n---")
    st = DiagnosticStatus(level=DiagnosticStatus.WARN, name="/driver", values=[KeyValue(key="k", value="1")])
    text = topic_tool.message_yaml(DiagnosticArray(status=[st]))
    assert "- level: 1\n  name: /driver\n" in text and "  - key: k\n    value: '1'\n" in text


def test_the_subscription_matches_every_publisher() -> None:
    from rclpy.qos import DurabilityPolicy as D
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy as R

    from pendulum_ros.nodes.common import SAMPLE_QOS, STATE_QOS

    latched = topic_tool.subscription_qos([STATE_QOS, STATE_QOS])
    assert (latched.reliability, latched.durability) == (R.RELIABLE, D.TRANSIENT_LOCAL)
    live = topic_tool.subscription_qos([STATE_QOS], history=False)  # hz: live messages only
    assert (live.reliability, live.durability) == (R.RELIABLE, D.VOLATILE)
    best_effort = QoSProfile(depth=1, reliability=R.BEST_EFFORT)
    mixed = topic_tool.subscription_qos([SAMPLE_QOS, best_effort, STATE_QOS])
    assert (mixed.reliability, mixed.durability) == (R.BEST_EFFORT, D.VOLATILE)


def test_hz_report_is_rate_min_max_std_window() -> None:
    report = topic_tool.hz_report([0.004, 0.006, 0.004, 0.006])
    assert report == "average rate: 200.000\n\tmin: 0.004s max: 0.006s std dev: 0.00100s window: 5"


BAD_USAGE = [
    (param_tool, []),
    (param_tool, ["bogus", "/supervisor"]),
    (param_tool, ["get", "/supervisor"]),
    (param_tool, ["set", "/supervisor", "reference"]),
    (param_tool, ["get", "/supervisor", "x", "--timeout", "nan"]),
    (param_tool, ["list", "/supervisor", "--timeout", "-1"]),
    (topic_tool, []),
    (topic_tool, ["echo"]),
    (topic_tool, ["echo", "x", "--count", "0"]),
    (topic_tool, ["echo", "x", "--count", "1.5"]),
    (topic_tool, ["hz", "x", "--window", "0"]),
    (topic_tool, ["hz", "x", "--duration", "inf"]),
    (topic_tool, ["list", "--spin-time", "-1"]),
]


def test_usage_errors_are_one_line_exit_2(capsys) -> None:
    for tool, argv in BAD_USAGE:
        rc, out, err = run(capsys, tool, *argv)
        assert rc == 2 and out == "" and len(err.splitlines()) == 1, (argv, err)
        assert "Traceback" not in err and ": error: " in err, (argv, err)


def test_help_exits_0_without_ros(capsys) -> None:
    import rclpy

    for tool, argv, head in [
        (param_tool, ["--help"], "usage: pendulum_ros param "),
        (param_tool, ["set", "-h"], "usage: pendulum_ros param set "),
        (topic_tool, ["hz", "--help"], "usage: pendulum_ros topic hz "),
    ]:
        rc, out, err = run(capsys, tool, *argv)
        assert rc == 0 and out.startswith(head) and err == "", (argv, out, err)
    assert not rclpy.ok()  # no ROS context was created


# ------------------------------------------------------------------ one real-time graph
@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    """A real-time rotary composed graph (long enough for the module; killed at the end); the
    tools of this process talk in its ROS domain."""
    tmp = tmp_path_factory.mktemp("ros_tools")
    saved = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    with Graph(tmp) as g:
        proc = g.start("graph", "supervisor", "--ros-args", "-p", "system:=rotary", "-p", "duration:=120.0")
        os.environ.update(ROS_DOMAIN_ID=str(g.domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        try:
            # the graph answers parameter requests once it is up (the first run compiles for a while)
            assert param_tool.main(["get", "/supervisor", "active_controller", "--timeout", "90"]) == 0, proc.tail()
            yield g, proc
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v


def last_mode(capsys, count: int) -> str:
    """The supervisor's mode text: the latched one (1) or the next published after it (2)."""
    rc, out, err = run(capsys, topic_tool, "echo", "supervisor/mode", "--count", str(count))
    assert rc == 0, err
    return [line for line in out.splitlines() if line.startswith("data: ")][-1].removeprefix("data: ")


def test_param_list_get_and_a_runtime_swap(graph, capsys) -> None:
    rc, out, err = run(capsys, param_tool, "list", "/supervisor")
    assert rc == 0 and "  active_controller" in out.splitlines(), err
    rc, out, err = run(capsys, param_tool, "get", "/supervisor", "active_controller")
    assert rc == 0 and out.startswith("String value is: "), err
    active = out.split()[-1]
    assert active in ("lqr", "dynamic")  # lqr unless a late answer already made it fall back
    assert last_mode(capsys, 1).split()[1] == active  # the mode text names the controller in charge
    other = {"lqr": "dynamic", "dynamic": "lqr"}[active]
    rc, out, err = run(capsys, param_tool, "set", "/supervisor", "active_controller", other)
    assert (rc, out) == (0, "Set parameter successful\n"), err
    rc, out, _ = run(capsys, param_tool, "get", "/supervisor", "active_controller", "--hide-type")
    assert (rc, out) == (0, f"{other}\n")
    assert last_mode(capsys, 2).split()[1] == other
    rc, out, err = run(capsys, param_tool, "describe", "/supervisor", "system")
    assert rc == 0 and "  Type: string\n" in out and "    Read only: true\n" in out, err


def test_the_readme_swap_line_works_as_written(graph) -> None:
    g, _ = graph
    env = {"ROS_DOMAIN_ID": str(g.domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    out = run_module("param", "set", "/supervisor", "active_controller", "dynamic", timeout=60, env=env)
    assert (out.returncode, out.stdout) == (0, "Set parameter successful\n"), out.stderr


def test_param_set_refusals_are_named_exit_1(graph, capsys) -> None:
    refusals = {
        ("reference", "1000.0"): "reference out of range",
        ("reference", "1"): "the parameter is double, the value integer",
        ("active_controller", "pid"): "must be lqr or dynamic",
        ("nope", "1"): "/supervisor has no parameter nope",
    }
    for (name, value), why in refusals.items():
        rc, out, err = run(capsys, param_tool, "set", "/supervisor", name, value)
        assert rc == 1 and out == "" and len(err.splitlines()) == 1, (name, value, err)
        assert err.startswith("Setting parameter failed: ") and why in err, (name, value, err)
    rc, out, err = run(capsys, param_tool, "get", "/supervisor", "reference", "--hide-type")
    assert (rc, out) == (0, "0.0\n"), err  # the refused values left it alone


def test_a_node_that_does_not_answer_is_exit_2_within_the_timeout(graph, capsys) -> None:
    start = time.monotonic()
    rc, out, err = run(capsys, param_tool, "get", "/nonexistent", "x", "--timeout", "1")
    took = time.monotonic() - start
    assert rc == 2 and out == "" and len(err.splitlines()) == 1 and "/nonexistent" in err, err
    assert took < 1 + 8, took  # the timeout, plus a context's start and shutdown on a loaded machine
    rc, out, err = run(capsys, topic_tool, "echo", "/nothing_here", "--once", "--timeout", "1")
    assert rc == 2 and out == "" and err == "error: no publisher on /nothing_here within 1 s\n"


def test_topic_list_and_echo(graph, capsys) -> None:
    rc, out, err = run(capsys, topic_tool, "list", "-t")
    assert rc == 0, err
    lines = out.splitlines()
    assert "/joint_states [sensor_msgs/msg/JointState]" in lines and "/driver/status [std_msgs/msg/String]" in lines
    rc, out, err = run(capsys, topic_tool, "echo", "driver/status", "--once")
    assert rc == 0 and re.fullmatch(r"data: \S.*\n---\n", out), (out, err)  # latched: the last status
    rc, out, err = run(capsys, topic_tool, "echo", "joint_states", "--count", "2")
    assert rc == 0 and out.count("\n---\n") == 2 and out.count("name:\n- arm\n- pendulum\n") == 2, err


def test_topic_hz_reports_the_sample_rate(graph, capsys, figure) -> None:
    rc, out, err = run(capsys, topic_tool, "hz", "joint_states", "--duration", "2")
    assert rc == 0, err
    reports = re.findall(r"average rate: ([0-9.]+)\n\tmin: \S+ max: \S+ std dev: \S+ window: (\d+)", out)
    assert reports, out
    rate, window = float(reports[-1][0]), int(reports[-1][1])
    figure(f"topic hz joint_states --duration 2 (rotary, 200 Hz, real time): {rate:.1f} Hz over {window} messages")
    assert window > 1 and 20 < rate < 1000, out  # 200 Hz on an idle machine; loose: a loaded one receives late
