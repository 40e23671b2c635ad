"""Probes of the exclusive inputs (loop.inputs, nodes/exclusive.py): a second publisher on the
driver's command input, a second graph in the same namespace. Real-time rotary graphs."""

from __future__ import annotations

import time

import numpy as np
import yaml
from graph_helpers import Graph, Observer, wait_for

from pendulum_ros.analysis.bag import read_bag

ROGUE_U = 0.6180339  # a value the graph's own commands never hold: the bag tells them apart


def _graph(name: str, duration: float, *extra: str) -> tuple[str, ...]:
    return ("supervisor", "--ros-args", "-p", "system:=rotary", "-p", f"duration:={duration}", *extra)


def test_a_second_publisher_on_the_command_input_is_never_applied_and_latches_the_estop(tmp_path, figure) -> None:
    from sensor_msgs.msg import JointState

    from pendulum_ros.nodes.common import SAMPLE_QOS

    bag_dir = tmp_path / "bag"
    with Graph(tmp_path) as g:
        graph = g.start("graph", *_graph("graph", 5.0, "-p", f"record:={bag_dir}"))
        with Observer(g.domain) as obs:
            wait_for(lambda: obs.run_time() > 1.0, 60, "the swing-up under way")
            pub = obs.node.create_publisher(JointState, "command_stamped", SAMPLE_QOS)
            wait_for(lambda: pub.get_subscription_count() > 0, 30, "the driver matched")
            sent, end = 0, time.monotonic() + 1.0
            while time.monotonic() < end:  # ~1 kHz, each answering the newest sample (fresh)
                m = JointState(name=["arm"], effort=[ROGUE_U])
                stamp = obs.last_stamp or 0.0
                m.header.stamp.sec, m.header.stamp.nanosec = int(stamp), int(round((stamp % 1) * 1e9))
                pub.publish(m)
                sent += 1
                time.sleep(0.001)
            wait_for(lambda: any(s.startswith("estop") for s in obs.statuses), 10, "the driver's e-stop")
            foreign = obs.diag_value("/driver", "rejected_foreign")
        assert graph.wait(timeout=120) == 0, graph.output()
        out = graph.output()
    bag = read_bag(bag_dir)
    held = bag["/joint_states"].fields["effort"][:, 0]
    assert not np.any(np.isclose(held, ROGUE_U)), "a foreign command was applied"
    statuses = list(bag["/driver/status"].fields["data"])
    estop = [s for s in statuses if s.startswith("estop")][-1]  # named once the graph knows the node
    assert "/command_stamped" in estop and "/test_observer" in estop and "/supervisor" in estop, estop
    assert np.all(held[-50:] == 0.0), "u = 0 at the rig after the e-stop"
    assert estop.split("estop: ", 1)[1] in out  # one ERROR line names it in the log too
    figure(
        f"rogue commander: {sent} foreign commands sent (u = {ROGUE_U}), 0 of them applied in "
        f"{len(held)} samples; the driver refused {foreign} commands while its input was not the "
        f"supervisor's alone (its last diagnostics); {estop}"
    )


def test_a_second_graph_in_the_same_namespace_stops_both_naming_the_collision(tmp_path, figure) -> None:
    def collided(statuses: list[str]) -> list[str]:
        return [s for s in statuses if s.startswith("estop") and "second graph in the same namespace" in s]

    with Graph(tmp_path) as g:
        with Observer(g.domain) as obs:
            first = g.start("first", *_graph("first", 60.0))
            wait_for(lambda: obs.mode.startswith(("swingup", "catch", "balance")), 60, "the first graph running")
            started = time.monotonic()
            second = g.start("second", *_graph("second", 60.0))
            wait_for(lambda: len(collided(obs.statuses)) >= 2, 60, "both drivers e-stopped")
            seen = time.monotonic() - started
            time.sleep(0.5)  # both supervisors have seen their driver's e-stop
            rcs = [first.stop(grace=10), second.stop(grace=10)]
            outs = [first.output(), second.output()]
            estops = collided(obs.statuses)
    for out in outs:
        assert "a second graph in the same namespace" in out, out[-3000:]
        assert "fault" in out and ", 0 e-stops" not in out, out[-3000:]
    figure(
        f"second graph: both drivers e-stopped (u = 0) {seen:.1f} s after the second graph was started "
        f"(its start-up included), exit codes {rcs} after SIGINT; {estops[0]}"
    )


def test_spoofed_stamps_on_joint_states_never_become_the_supervisors_clock(tmp_path, figure) -> None:
    """Lockstep: four joint_states from another node, stamped 1e6 s, 5 s, -100 s and 2**31 - 1 s."""
    from sensor_msgs.msg import JointState

    from pendulum_ros.nodes.common import SAMPLE_QOS

    bag_dir = tmp_path / "bag"
    with Graph(tmp_path) as g:
        # sample 0 waits for a 5th joint_states reader, made once the spoofer's publisher is matched
        # by the estimator, the supervisor and the recorder: a lockstep run lasts a fraction of a
        # second, and the spoofs must meet it (before or during), not come after its end
        args = _graph("graph", 4.0, "-p", "lockstep:=true", "-p", "start_readers:=5", "-p", f"record:={bag_dir}")
        graph = g.start("graph", *args)
        with Observer(g.domain) as obs:
            pub = obs.node.create_publisher(JointState, "joint_states", SAMPLE_QOS)
            wait_for(lambda: pub.get_subscription_count() >= 4, 60, "the estimator, supervisor, recorder, observer")
            obs.node.create_subscription(JointState, "joint_states", lambda _m: None, SAMPLE_QOS)
            for sec in (10**6, 5, -100, 2**31 - 1):
                m = JointState(name=["arm", "pendulum"], position=[0.0, 3.14], velocity=[0.0, 0.0], effort=[0.0, 0.0])
                m.header.stamp.sec = sec
                pub.publish(m)
            # the observer stays (sample 0 waited for its reader; its publisher is seen by every tick)
            assert graph.wait(timeout=120) == 0, graph.output()
        out = graph.output()
    clock = [float(line.split("t=")[1].split(":")[0]) for line in out.splitlines() if "[supervisor]: t=" in line]
    assert clock and max(clock) <= 4.0 + 1e-9, clock  # the supervisor's rig clock stayed the driver's
    assert "2 publishers on /joint_states" in out, out[-3000:]
    bag = read_bag(bag_dir)
    est = bag["/state_estimate"].fields["stamp"]
    assert len(set(est.tolist())) == len(est) and 0.0 <= est.min() and est.max() <= 4.0 + 1e-9  # none passed on
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    span = meta["duration"]["nanoseconds"] * 1e-9
    assert span <= 4.0 + 0.1, span  # the bag's time is the driver's (it once ended at 2**31 - 1 s)
    figure(
        f"spoofed stamps: 4 joint_states from another node (1e6 s, 5 s, -100 s, 2**31-1 s); supervisor clock "
        f"max t = {max(clock):.3f} s, state_estimate stamps each once, max {est.max():.3f} s; bag duration "
        f"{span:.3f} s; fault named the second publisher on /joint_states"
    )
