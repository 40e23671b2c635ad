"""The composition module: which nodes the supervisor's process runs, from rclpy's own
parsing of the arguments (``-p``, ``--params-file``), and a caller's factory in a role."""

from __future__ import annotations

import pytest
from graph_helpers import ros_context as ros

from pendulum_ros.nodes.graph import Composition, Graph, factories, read_composition


def test_composition_defaults_to_the_whole_graph_without_a_recorder() -> None:
    with ros("-p", "system:=rotary") as ctx:
        comp = read_composition(ctx)
    assert comp == Composition(standalone=False, record="")
    roles = [r for r, _ in factories(comp)]
    assert roles == ["estimator", "lqr_controller", "dynamic_controller", "supervisor", "driver"]


def test_params_file_sections_choose_standalone_and_record(tmp_path) -> None:
    f = tmp_path / "run.yaml"
    f.write_text(f"supervisor:\n  ros__parameters:\n    record: {tmp_path / 'bag'}\n")
    with ros("--params-file", str(f)) as ctx:
        comp = read_composition(ctx)
    assert comp.record == str(tmp_path / "bag") and not comp.standalone
    # by default the recorder is a process of its own, not a node of this one
    assert comp.recorder_process and "recorder" not in [r for r, _ in factories(comp)]
    f.write_text(f"supervisor:\n  ros__parameters:\n    record: {tmp_path / 'bag'}\n    record_in_process: true\n")
    with ros("--params-file", str(f)) as ctx:
        comp = read_composition(ctx)
    assert not comp.recorder_process and [r for r, _ in factories(comp)][0] == "recorder"
    g = tmp_path / "alone.yaml"
    g.write_text("/**:\n  ros__parameters:\n    standalone: true\n")
    with ros("--params-file", str(g)) as ctx:
        assert [r for r, _ in factories(read_composition(ctx))] == ["supervisor"]


def test_a_bad_composition_parameter_is_one_error() -> None:
    with ros("-p", "standalone:=maybe") as ctx, pytest.raises(ValueError, match="standalone"):
        read_composition(ctx)


def test_a_callers_driver_factory_takes_the_drivers_role() -> None:
    made = []

    def driver():
        from pendulum_ros.nodes.driver import DriverNode

        made.append(DriverNode())
        return made[-1]

    built: list = []
    with ros("-p", "system:=rotary", "-p", "lockstep:=true", default=True):
        graph = Graph(driver)
        try:
            graph.build(built)
            assert list(graph.nodes) == ["estimator", "lqr_controller", "dynamic_controller", "supervisor", "driver"]
            assert graph.nodes["driver"] is made[0]
            assert not graph.finished()
        finally:
            for n in built:
                n.destroy_node()


def test_a_recording_graph_gates_its_lockstep_driver_on_the_recorder() -> None:
    """With record, the driver's role gets record_gate (it waits for the recorder in lockstep)."""
    from pendulum_ros.nodes.recorder_gate import COMPOSED_GATE

    built: list = []
    with ros("-p", "system:=rotary", "-p", "lockstep:=true", default=True):
        comp = Composition(record="/nonexistent/bag", record_in_process=False)
        make = dict(factories(comp))["driver"]
        try:
            built.append(make())
            assert built[0].get_parameter("record_gate").value == COMPOSED_GATE
            assert built[0].record_gate.gate.active
        finally:
            for n in built:
                n.destroy_node()


def test_transport_intra_puts_the_loops_topics_on_the_bus_and_dds_keeps_them_off_it(monkeypatch) -> None:
    """``transport:=intra``: the composed nodes' protocol publishers hand their messages to the
    process's bus (nodes/intra.py); the default (dds) builds no bus; a bad value is one error."""
    from pendulum_ros.nodes.graph import TRANSPORT_VARIABLE
    from pendulum_ros.nodes.intra import bus_of
    from pendulum_ros.nodes.outputs import BusPublisher

    monkeypatch.delenv(TRANSPORT_VARIABLE, raising=False)
    for transport in ("intra", "dds"):
        built: list = []
        with ros("-p", "system:=rotary", "-p", "lockstep:=true", "-p", f"transport:={transport}", default=True):
            graph = Graph()
            try:
                graph.build(built)
                bus = bus_of(graph.nodes["driver"].context)
                js = graph.nodes["driver"].out.js
                if transport == "intra":
                    assert isinstance(js, BusPublisher) and bus is not None
                    # the estimator's and the supervisor's inputs, the controllers' mode and reference
                    assert len(bus.readers_of("/joint_states")) == 2
                    assert len(bus.readers_of("/supervisor/mode")) == 2
                else:
                    assert bus is None and not isinstance(js, BusPublisher)
            finally:
                for n in built:
                    n.destroy_node()
    with ros("-p", "transport:=udp") as ctx, pytest.raises(ValueError, match="transport"):
        read_composition(ctx)


def test_the_profile_read_before_rclpy_init_agrees_with_what_the_node_reads(tmp_path, monkeypatch) -> None:
    """The middleware profile is chosen from the arguments before rclpy.init (nodes/preparse.py);
    for every form of giving the supervisor's parameters, that choice is what rclpy's own parsing
    gives the node: the in-process transport's profile only for the whole graph on the bus."""
    from pendulum_ros.nodes.graph import TRANSPORT_VARIABLE, _profile_fits, in_process_profile

    monkeypatch.delenv(TRANSPORT_VARIABLE, raising=False)
    wild = tmp_path / "wild.yaml"
    wild.write_text("/**:\n  ros__parameters:\n    transport: dds\n")
    nested = tmp_path / "nested.yaml"
    nested.write_text("rig_a:\n  supervisor:\n    ros__parameters:\n      standalone: true\n")
    other = tmp_path / "other.yaml"
    other.write_text("driver:\n  ros__parameters:\n    transport: dds\n")
    cases = {
        (): True,
        ("-p", "transport:=dds"): False,
        ("--param", "transport:=intra"): True,
        ("-p", "standalone:=true"): False,
        ("-p", "supervisor:transport:=dds"): False,
        ("-p", "driver:transport:=dds"): True,  # another node's
        ("-p", f"record:={tmp_path / 'bag'}", "-p", "record_in_process:=true"): False,
        ("-p", "record_in_process:=true"): True,  # no recording: nothing in process
        ("--params-file", str(wild)): False,
        ("--params-file", str(wild), "-p", "transport:=intra"): True,  # the later one wins
        ("-r", "__ns:=/rig_a", "--params-file", str(nested)): False,
        ("--params-file", str(other)): True,
    }
    for args, expected in cases.items():
        assert in_process_profile(["--ros-args", *args]) is expected, args
        with ros(*args) as ctx:
            assert _profile_fits(read_composition(ctx)) is expected, args
    monkeypatch.setenv(TRANSPORT_VARIABLE, "dds")
    assert in_process_profile(["--ros-args"]) is False
    monkeypatch.setenv(TRANSPORT_VARIABLE, "intra")
    assert in_process_profile(["--ros-args", "-p", "transport:=dds"]) is True  # the environment wins
