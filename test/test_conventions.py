"""ROS conventions other tools rely on (issue 15, item 5), checked in-process from outputs:
diagnostics (hardware_id, WARN while trouble counters grow, no "nan"), the numeric mode topic,
parameter descriptions with units, package.xml against the imports, bag metadata."""

from __future__ import annotations

import math

import pytest
from graph_helpers import new_domain

from pendulum_ros.perf.health import TripWatch, diagnostic_text


@pytest.fixture(scope="module")
def nodes(tmp_path_factory):
    """Every node of the graph in-process, each on its own context and domain (nothing spins):
    the rotary rig's and a linear supervisor and driver, by name."""
    import rclpy
    from rclpy.context import Context

    from pendulum_ros.nodes.controllers import DynamicControllerNode, LqrControllerNode
    from pendulum_ros.nodes.driver import DriverNode
    from pendulum_ros.nodes.estimator import EstimatorNode
    from pendulum_ros.nodes.recorder import RecorderNode
    from pendulum_ros.nodes.supervisor import SupervisorNode
    from pendulum_ros.nodes.visualizer import VisualizerNode

    bag = tmp_path_factory.mktemp("rec") / "bag"
    rotary = ("-p", "system:=rotary")
    wanted = {
        "supervisor": (SupervisorNode, (*rotary, "-p", "standalone:=true")),
        "driver": (DriverNode, (*rotary, "-p", "require_homing:=false")),
        "estimator": (EstimatorNode, rotary),
        "lqr_controller": (LqrControllerNode, rotary),
        "dynamic_controller": (DynamicControllerNode, rotary),
        "recorder": (RecorderNode, ("-p", f"record:={bag}")),
        "linear_supervisor": (SupervisorNode, ("-p", "system:=linear", "-p", "standalone:=true")),
        "linear_driver": (DriverNode, ("-p", "system:=linear")),
        "visualizer": (VisualizerNode, (*rotary, "-p", "port:=0")),
    }
    made, contexts = {}, []
    try:
        for name, (cls, args) in wanted.items():
            ctx = Context()
            rclpy.init(context=ctx, domain_id=new_domain(), args=["x", "--ros-args", *args])
            contexts.append(ctx)
            made[name] = cls(context=ctx)
        yield made
    finally:
        for node in made.values():
            node.destroy_node()
        for ctx in contexts:
            rclpy.shutdown(context=ctx)


class _Sent:
    """Stands in for a Health's publisher: keeps what it would have sent."""

    def __init__(self) -> None:
        self.msgs: list = []

    def publish(self, msg) -> None:
        self.msgs.append(msg)


def _status(node):
    """One diagnostics status of ``node`` as published: (level, message, hardware_id, values)."""
    sent = _Sent()
    node.health.pub = sent
    node.health.publish()
    (st,) = sent.msgs[0].status
    return st.level[0], st.message, st.hardware_id, {kv.key: kv.value for kv in st.values}


# ------------------------------------------------------------------ diagnostics
def test_diagnostic_text_never_says_nan() -> None:
    assert [diagnostic_text(v) for v in (math.nan, math.inf, -math.inf)] == ["n/a"] * 3
    assert diagnostic_text(0.123456) == "0.1235" and diagnostic_text(3) == "3" and diagnostic_text(True) == "True"


def test_trip_watch_warns_in_the_window_a_counter_grew_and_clears_after() -> None:
    counts = {"watchdog_trips": 0, "late_answers": 0}
    watch = TripWatch(lambda: dict(counts))
    assert watch.level(0, "ok") == (0, "ok")
    counts["watchdog_trips"] = 2
    counts["late_answers"] = 1
    assert watch.level(0, "ok") == (1, "ok; watchdog_trips +2, late_answers +1 in the last status period")
    assert watch.level(0, "ok") == (0, "ok")  # nothing grew since
    counts["late_answers"] = 4
    level, message = watch.level(2, "estop: x")  # never lowers the node's own level
    assert level == 2 and message == "estop: x; late_answers +3 in the last status period"


@pytest.mark.timeout(60)
def test_driver_diagnostics_hardware_id_warn_on_watchdog_trip_and_no_nan(nodes) -> None:
    node = nodes["driver"]
    level, message, hw, values = _status(node)
    assert hw == "rotary/sim", hw
    assert level == 0 and "watchdog_trips +" not in message, message
    assert values["mean_latency_ms"] == "n/a" and "nan" not in " ".join(values.values()).lower(), values
    assert node.safety.accept(0.1)  # a command, then none: the watchdog trips
    for _ in range(node.config.watchdog_periods + 1):
        node.safety.output()
    level, message, _, values = _status(node)
    assert level == 1 and "watchdog_trips +1" in message and values["watchdog_trips"] == "1", (level, message)
    level, message, _, _ = _status(node)  # no trip since: back to OK
    assert level == 0 and "watchdog_trips" not in message, message


@pytest.mark.timeout(60)
def test_supervisor_warns_on_late_controller_answers_and_names_the_rig(nodes) -> None:
    node = nodes["linear_supervisor"]
    level, _, hw, values = _status(node)
    assert hw == "linear" and level == 0 and values["late_controller_answers"] == "0"
    node.loop.answers.late += 3  # three samples finished without the answers waited for
    level, message, _, _ = _status(node)
    assert level == 1 and "late_controller_answers +3" in message, message
    assert _status(node)[0] == 0


@pytest.mark.timeout(60)
def test_every_node_names_its_hardware(nodes) -> None:
    for name in ("estimator", "lqr_controller", "dynamic_controller", "supervisor"):
        assert _status(nodes[name])[2] == "rotary", name
    assert _status(nodes["linear_driver"])[2] == "linear/sim"
    level, _, hw, values = _status(nodes["recorder"])
    assert hw.endswith("/mcap") and len(hw) > len("/mcap") and "nan" not in " ".join(values.values()), (hw, values)


# ------------------------------------------------------------------ parameter descriptions
_NUMERIC = (2, 3, 7, 8)  # rcl_interfaces ParameterType: integer, double, integer array, double array


def _undescribed(node, system: str) -> list[str]:
    """The parameters of ``node`` without a description of their own, and the numeric ones whose
    description does not end in ``[unit]`` (``[1]``: dimensionless)."""
    import re

    bad = []
    system = system.split("_")[0]
    for name in sorted(node._parameters):
        if name == "use_sim_time":  # rclpy's own
            continue
        d = node.describe_parameter(name)
        text = d.description
        if not text or "rig parameter (see" in text:
            bad.append(f"{system} {node.get_name()} {name}: no description")
        elif d.type in _NUMERIC and not re.search(r" \[[^\]]+\]$", text):
            bad.append(f"{system} {node.get_name()} {name}: no unit in {text!r}")
    return bad


@pytest.mark.timeout(60)
def test_every_declared_parameter_has_a_description_and_numbers_a_unit(nodes) -> None:
    bad = [line for name, node in nodes.items() for line in _undescribed(node, name)]
    seen = sum(len(node._parameters) for node in nodes.values())
    assert seen > 300 and not bad, "\n".join(bad)
    sup = nodes["supervisor"]
    assert nodes["linear_supervisor"].describe_parameter("travel_limit").description.endswith("[m]")
    assert nodes["linear_driver"].describe_parameter("travel_margin").description.endswith("[m]")
    # the rig's units: rotary positions are angles; ranges where the core loader has an interval
    assert sup.describe_parameter("travel_limit").description.endswith("[rad]")
    assert sup.describe_parameter("model.K").description.endswith("[rad/s^2]")
    (rng,) = sup.describe_parameter("sample_period").floating_point_range
    assert (rng.from_value, rng.to_value) == (1e-4, 0.1)
    assert sup.describe_parameter("interception.hard_angle").additional_constraints == "range (0, pi/2)"


def test_rig_descriptions_cover_every_key_of_both_rig_files() -> None:
    import yaml

    from pendulum_ros.nodes.rig_parameters import RIG_DESCRIPTIONS
    from pendulum_ros.params import RIG_KEYS, default_config

    def flat(d, prefix=""):
        for k, v in d.items():
            yield from flat(v, f"{prefix}{k}.") if isinstance(v, dict) else [f"{prefix}{k}"]

    for system in ("linear", "rotary"):
        doc = yaml.safe_load(default_config(system).read_text())["/**"]["ros__parameters"]
        keys = set(flat({k: v for k, v in doc.items() if k in RIG_KEYS}))
        assert keys <= set(RIG_DESCRIPTIONS), sorted(keys - set(RIG_DESCRIPTIONS))


# ------------------------------------------------------------------ numeric mode topic
def test_every_mode_has_a_number_and_the_topic_is_latched_and_recorded() -> None:
    from pendulum_ros import topics
    from pendulum_ros.analysis.recording import RECORDED_TYPES
    from pendulum_ros.loop.supervisor import Mode

    assert sorted(topics.MODE_IDS) == sorted(m.value for m in Mode)
    assert len(set(topics.MODE_IDS.values())) == len(Mode) and topics.UNKNOWN_MODE_ID not in topics.MODE_IDS.values()
    assert topics.mode_id("balance lqr") == 3 and topics.mode_id("fault dynamic (driver estop)") == 5
    assert topics.mode_id("") == topics.mode_id("nonsense x") == 255
    assert RECORDED_TYPES[topics.MODE_ID] == "std_msgs/msg/UInt8" and topics.MODE_ID in topics.LATCHED


@pytest.mark.timeout(60)
def test_supervisor_publishes_the_mode_number_with_the_text(nodes) -> None:
    node = nodes["supervisor"]
    ids, texts = _Sent(), _Sent()
    node.out.mode_id_pub, node.out.mode_pub = ids, texts
    node._publish_mode(force=True)
    node.core.stop(0.0)
    assert [m.data for m in ids.msgs] == [0] and len(texts.msgs) == 1
    assert node.out.mode_id_pub.msgs[0].__class__.__name__ == "UInt8"


# ------------------------------------------------------------------ bag metadata
@pytest.fixture(scope="module")
def simulated_bag(tmp_path_factory):
    from pendulum_ros.analysis.bag import write_run
    from pendulum_ros.loop.closed_loop import Experiment, run_experiment
    from pendulum_ros.params import default_config, load_rig

    rig = load_rig(default_config("rotary"))
    path = tmp_path_factory.mktemp("bag") / "run"
    return write_run(run_experiment(rig, Experiment(duration=3.0)), path)


def test_simulated_bag_has_mode_ids_that_follow_the_mode_texts(simulated_bag) -> None:
    from pendulum_ros import topics
    from pendulum_ros.analysis.bag import read_bag

    bag = read_bag(simulated_bag)
    texts, ids = bag["/supervisor/mode"], bag["/supervisor/mode_id"]
    assert list(ids.t) == list(texts.t) and len(ids) >= 2
    assert [int(i) for i in ids.fields["data"]] == [topics.mode_id(m) for m in texts.fields["data"]]
    assert {int(i) for i in ids.fields["data"]} >= {topics.MODE_IDS["swingup"]}


def test_bag_metadata_says_kilted_and_carries_type_hashes(simulated_bag, tmp_path) -> None:
    import yaml
    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_typestore

    from pendulum_ros.analysis.bag import RecordingBag

    ts = get_typestore(Stores.ROS2_KILTED)
    rec = RecordingBag(tmp_path / "rec")  # the recorder's bag
    write = rec.add_topic("mode_id", "/supervisor/mode_id", "std_msgs/msg/UInt8", typestore=ts)
    write(5, ts.serialize_cdr(ts.types["std_msgs/msg/UInt8"](data=3), "std_msgs/msg/UInt8"))
    assert rec.close({"pendulum_ros.lost": "0"}) == ""
    for bag in (simulated_bag, tmp_path / "rec"):
        meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        assert meta["ros_distro"] == "kilted", meta["ros_distro"]
        hashes = {
            t["topic_metadata"]["type"]: t["topic_metadata"]["type_description_hash"]
            for t in meta["topics_with_message_count"]
        }
        assert hashes["std_msgs/msg/UInt8"] == ts.hash_rihs01("std_msgs/msg/UInt8") and all(
            h.startswith("RIHS01_") for h in hashes.values()
        ), hashes
        (mcap_file,) = bag.glob("*.mcap")
        with open(mcap_file, "rb") as fh:
            reader = make_reader(fh)
            summary = reader.get_summary()
            channels = {c.topic: c.metadata for c in summary.channels.values()}
            records = list(reader.iter_metadata())
        assert channels and all(m["topic_type_hash"] == hashes[meta_type(meta, t)] for t, m in channels.items())
        assert all("offered_qos_profiles" in m for m in channels.values())
        (rosbag2,) = [r for r in records if r.name == "rosbag2"]
        assert "ros_distro: kilted" in rosbag2.metadata["serialized_metadata"]
        with open(mcap_file, "rb") as fh:  # the chunk's channel records (a streaming reader) say it too
            from mcap.records import Channel
            from mcap.stream_reader import StreamReader

            streamed = [r for r in StreamReader(fh).records if isinstance(r, Channel)]
        assert streamed and all("topic_type_hash" in c.metadata for c in streamed)


def meta_type(meta: dict, topic: str) -> str:
    return next(
        t["topic_metadata"]["type"] for t in meta["topics_with_message_count"] if t["topic_metadata"]["name"] == topic
    )


# ------------------------------------------------------------------ package.xml
#: The rosdep key of each third-party module pendulum_ros imports (ROS packages: their own name)
ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "numba": "python3-numba",
    "matplotlib": "python3-matplotlib",
    "control": "python3-control-pip",
    "rosbags": "python3-rosbags-pip",
    "mcap": "python3-mcap-pip",
    "casadi": "casadi-pip",
    "foxglove": "python3-foxglove-sdk-pip",
}
#: ROS packages imported as Python modules of the same name
ROS_PACKAGES = {
    "rclpy",
    "rcl_interfaces",
    "builtin_interfaces",
    "rosidl_runtime_py",
    "sensor_msgs",
    "std_msgs",
    "std_srvs",
    "rosgraph_msgs",
    "diagnostic_msgs",
    "ament_index_python",
}
#: exec_depends that are no import: the Fast DDS profile every process loads
NOT_IMPORTED = {"rmw_fastrtps_cpp"}


def _third_party_imports() -> set[str]:
    import ast
    import sys
    from pathlib import Path

    import pendulum_ros

    found = set()
    for path in Path(pendulum_ros.__file__).parent.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                found |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
    return {m for m in found if m not in sys.stdlib_module_names and m != "pendulum_ros"}


def test_package_xml_has_an_exec_depend_for_every_import_and_no_other() -> None:
    import xml.etree.ElementTree as ET
    from pathlib import Path

    import yaml

    root = Path(__file__).resolve().parents[1]
    depends = {e.text.strip() for e in ET.parse(root / "package.xml").getroot().iter("exec_depend")}
    imports = _third_party_imports()
    unknown = imports - set(ROSDEP_KEYS) - ROS_PACKAGES
    assert not unknown, f"imports without a rosdep key in this test's table: {sorted(unknown)}"
    needed = {ROSDEP_KEYS.get(m, m) for m in imports}
    assert needed <= depends, f"missing exec_depend: {sorted(needed - depends)}"
    extra = depends - needed - NOT_IMPORTED
    assert not extra, f"exec_depend nothing imports: {sorted(extra)}"
    # the pip keys rosdistro has no entry for are defined in the package's rosdep file, each
    # installing the PyPI package of that name that requirements.in lists
    local = yaml.safe_load((root / "rosdep" / "pendulum_ros.yaml").read_text())
    requirements = {line.split("#")[0].strip() for line in (root / "requirements.in").read_text().splitlines()}
    for key in (k for k in depends if k.startswith("python3-") and k.endswith("-pip")):
        (package,) = local[key]["ubuntu"]["pip"]["packages"]
        assert local[key]["debian"]["pip"]["packages"] == [package], key
        assert package in requirements or package == "foxglove-sdk", (key, package)


# ------------------------------------------------------------------ remaps
def _context(*ros_args: str):
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=new_domain(), args=["x", "--ros-args", *ros_args])
    return ctx


@pytest.mark.timeout(60)
def test_a_node_targeted_rename_renames_that_node_only_and_a_global_one_is_refused() -> None:
    import rclpy

    from pendulum_ros.nodes.common import live_node_name
    from pendulum_ros.nodes.graph import refuse_one_name_for_all

    one, every = _context("-r", "driver:__node:=rig_driver"), _context("-r", "__node:=rig")
    try:
        assert [live_node_name(one, n) for n in ("driver", "estimator", "supervisor")] == [
            "rig_driver",
            "estimator",
            "supervisor",
        ]
        refuse_one_name_for_all(one)  # no error: the nodes keep distinct names
        with pytest.raises(ValueError, match=r"-r __node:=rig would give every node .* -r ROLE:__node:=NAME"):
            refuse_one_name_for_all(every)
    finally:
        rclpy.shutdown(context=one)
        rclpy.shutdown(context=every)


@pytest.mark.timeout(60)
def test_the_recorder_names_each_topic_as_it_is_live_under_remaps_and_namespace(tmp_path) -> None:
    import rclpy
    import yaml

    from pendulum_ros.nodes.recorder import RecorderNode

    ctx = _context("-r", "joint_states:=js", "-r", "__ns:=/rig1", "-p", f"record:={tmp_path / 'bag'}")
    try:
        RecorderNode(context=ctx).destroy_node()  # destroyed: the bag is closed
    finally:
        rclpy.shutdown(context=ctx)
    meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    names = {t["topic_metadata"]["name"] for t in meta["topics_with_message_count"]}
    assert "/rig1/js" in names and "/rig1/state_estimate" in names and "/rig1/supervisor/mode_id" in names, names
    assert not any(n.endswith("/joint_states") for n in names), names
