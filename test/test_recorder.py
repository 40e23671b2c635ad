"""The recorder: every message of a 1 kHz run, valid after SIGINT/SIGTERM, recoverable after SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import time

import pytest
import yaml
from graph_helpers import RECORDER_GRACE, Graph, Observer, wait_for

from pendulum_ros.analysis.bag import read_bag


def _custom(bag_dir) -> dict:
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return meta["custom_data"]


def test_a_20_s_linear_run_at_1_khz_is_recorded_completely(tmp_path) -> None:
    bag_dir = tmp_path / "bag"
    with Graph(tmp_path) as g:
        p = g.start(
            "graph",
            "supervisor",
            "--ros-args",
            "-p",
            "system:=linear",
            "-p",
            "lockstep:=true",
            "-p",
            "duration:=20.0",
            "-p",
            f"record:={bag_dir}",
            "-p",
            "reference_steps:=['0.05@8']",
        )
        assert p.wait(timeout=600) == 0, p.output()
        out = p.output()
    n = 20001  # samples t = 0 ... 20 s at 1 ms, each answered by every node
    expected = {
        "joint_states": n,
        "sim/ground_truth": n,
        "state_estimate": n,
        "command": n,
        "reference": n,
        "lqr/command": n,
        "dynamic/command": n,
        "lqr/command_stamped": n,
        "dynamic/command_stamped": n,
    }
    # and the supervisor's three u = 0 on its way out: the recorder (its own process) records
    # until the graph's last message
    expected["command"] = n + 3
    bag = read_bag(bag_dir)
    counts = {t.lstrip("/"): len(v) for t, v in bag.items()}
    for topic, count in expected.items():
        assert counts[topic] == count, (topic, counts[topic], count)
    assert bag["/command"].fields["data"][-3:].tolist() == [0.0, 0.0, 0.0]
    custom = _custom(bag_dir)
    assert custom["pendulum_ros.lost"] == "0"
    assert json.loads(custom["pendulum_ros.per_topic"])["joint_states"] == n
    assert "0 lost" in out
    # an independent reader: the mcap library
    from mcap.reader import make_reader

    with open(next(bag_dir.glob("*.mcap")), "rb") as fh:
        summary = make_reader(fh).get_summary()
    by_channel = {summary.channels[cid].topic: c for cid, c in summary.statistics.channel_message_counts.items()}
    assert by_channel["/joint_states"] == n and by_channel["/command"] == n + 3
    assert summary.statistics.message_count == sum(counts.values())


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_recorder_closes_a_valid_bag_on_a_signal(tmp_path, sig) -> None:
    bag_dir = tmp_path / "bag"
    # real time: a lockstep graph may outrun a recorder in another process (recorder.md)
    args = ["--ros-args", "-p", "system:=rotary"]
    with Graph(tmp_path) as g:
        rec = g.start("recorder", "recorder", "--ros-args", "-p", f"record:={bag_dir}")
        g.start("graph", "supervisor", *args)
        with Observer(g.domain) as obs:
            wait_for(lambda: obs.mode.startswith("balance"), 120, "balance")
        rec.signal(sig)
        assert rec.wait(timeout=20) == 0, rec.output()
    bag = read_bag(bag_dir)
    assert (bag_dir / "metadata.yaml").exists()
    # on failure: what each topic holds and the recorder's last lines (a reader that received nothing)
    seen = f"{ {t: len(d) for t, d in bag.items()} }\n{rec.tail(30)}"
    assert len(bag["/joint_states"]) > 100 and "balance" in {
        m.split()[0] for m in bag["/supervisor/mode"].fields["data"]
    }, seen
    assert _custom(bag_dir)["pendulum_ros.lost"] == "0"


def test_a_killed_recording_is_recovered_losing_at_most_a_second(tmp_path) -> None:
    from conftest import run_module

    bag_dir = tmp_path / "bag"
    with Graph(tmp_path) as g:
        rec = g.start("recorder", "recorder", "--ros-args", "-p", f"record:={bag_dir}", "-p", "stamp_source:=rig")
        g.start("graph", "supervisor", "--ros-args", "-p", "system:=rotary")  # real time: stamps on the ROS clock
        with Observer(g.domain) as obs:
            wait_for(lambda: obs.run_time() > 4.0, 60, "4 s of recording")
            rec.signal(signal.SIGKILL)
            killed_at = obs.last_stamp
            time.sleep(0.2)
        assert "recover" in rec.output()
    assert not (bag_dir / "metadata.yaml").exists()
    out = run_module("recover", str(bag_dir))
    assert out.returncode == 0, out.stderr
    bag = read_bag(tmp_path / "bag_recovered")
    last = bag["/joint_states"].t[-1]
    print(f"killed at stamp {killed_at:.3f} s, recovered up to {last:.3f} s")
    assert killed_at - last <= 1.0 + 0.3


def test_recorder_refuses_to_overwrite(tmp_path) -> None:
    (tmp_path / "bag").mkdir()
    with Graph(tmp_path) as g:
        rec = g.start("recorder", "recorder", "--ros-args", "-p", f"record:={tmp_path / 'bag'}")
        assert rec.wait(timeout=30) == 2
        assert "refusing to overwrite" in rec.output()


def test_recorder_topic_list_and_qos_metadata(tmp_path) -> None:
    bag_dir = tmp_path / "bag"
    with Graph(tmp_path) as g:
        g.start(
            "graph",
            "supervisor",
            "--ros-args",
            "-p",
            "system:=rotary",
            "-p",
            "lockstep:=true",
            "-p",
            "standalone:=false",
        )
        rec = g.start(
            "recorder",
            "recorder",
            "--ros-args",
            "-p",
            f"record:={bag_dir}",
            "-p",
            "topics:=['joint_states', 'supervisor/mode']",
        )
        # without joint_states: no progress to report (it crashed on its missing joint_states reader)
        no_js_dir = tmp_path / "no_js"
        no_js = g.start(
            "no_js",
            "recorder",
            "--ros-args",
            "-p",
            f"record:={no_js_dir}",
            "-p",
            "topics:=['reference', 'supervisor/mode']",
        )
        with Observer(g.domain) as obs:
            wait_for(lambda: obs.mode.startswith("balance"), 120, "balance")
        assert rec.stop(RECORDER_GRACE) == 0, rec.output()
        assert no_js.stop(RECORDER_GRACE) == 0, no_js.output()
        assert "Traceback" not in no_js.output(), no_js.output()
        bad = g.start("bad", "recorder", "--ros-args", "-p", f"record:={tmp_path / 'b2'}", "-p", "topics:=['odom']")
        assert bad.wait(timeout=30) == 2 and "unknown topic(s) odom" in bad.output()
    assert sorted(read_bag(bag_dir)) == ["/joint_states", "/supervisor/mode"]
    no_js_bag = read_bag(no_js_dir)
    assert sorted(no_js_bag) == ["/reference", "/supervisor/mode"] and len(no_js_bag["/reference"].t) > 0
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    qos = {
        t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"][0]
        for t in meta["topics_with_message_count"]
    }
    assert (
        qos["/supervisor/mode"]["durability"] == "transient_local" and qos["/joint_states"]["reliability"] == "reliable"
    )


#: Freezes of the recorder in :func:`_overrun` (one 0.8 s freeze once overran nothing: the
#: writers blocked on the full shared-memory port instead)
FREEZES = 4


def _overrun(tmp_path, gate: int) -> tuple[dict, dict, dict, str]:
    """A composed lockstep linear graph (10 s) beside a recorder process that is frozen
    (SIGSTOP) 4 times for 0.8 s wall from the catch on: longer than the publishers' 1000-sample
    histories last at lockstep speed (about 3 samples per ms). The driver waits for the recorder
    when ``gate`` > 0; gate or none, sample 0 waits for the recorder to report it is ready.
    Not longer: a reader frozen past Fast DDS's 1 s shared-memory port health check can stop
    receiving for good (msg_docs/recorder.md), as it did in CI with 3 s."""
    bag_dir = tmp_path / f"bag_{gate}"
    with Graph(tmp_path) as g:
        rec = g.start(f"recorder_{gate}", "recorder", "--ros-args", "-p", f"record:={bag_dir}")
        graph = g.start(
            f"graph_{gate}",
            "supervisor",
            "--ros-args",
            *("-p", "system:=linear", "-p", "lockstep:=true", "-p", "duration:=10.0"),
            *("-p", "start_readers:=3", "-p", f"record_gate:={gate}"),
        )
        wait_for(lambda: "swingup -> catch" in graph.output(), 240, "the catch")
        for _ in range(FREEZES):  # each freeze shorter than the 1 s port health check
            os.kill(rec.p.pid, signal.SIGSTOP)
            try:
                time.sleep(0.8)
            finally:
                os.kill(rec.p.pid, signal.SIGCONT)
            time.sleep(0.2)
        rc = graph.wait(timeout=300)
        if gate == 0 and rc != 0 and "cannot publish data" in graph.output():
            # seen in 2 of 4 runs here: Fast DDS refused a publish while the frozen reliable reader
            # held the writer's full history (the graph then ends with an error); without the gate
            pytest.xfail("without the gate a frozen recorder made a publish fail in the graph (Fast DDS)")
        assert rc == 0, graph.output()
        assert rec.stop(grace=30) == 0, rec.output()
        out = rec.output()
    custom = _custom(bag_dir)
    counts = ("per_topic", "lost_per_topic", "before_first_per_topic")
    return (*(json.loads(custom[f"pendulum_ros.{c}"]) for c in counts), out)


def test_a_frozen_recorder_loses_counted_samples_without_the_gate_and_none_with_it(tmp_path) -> None:
    """Backpressure (RecorderGate): the lockstep driver holds its samples while the recorder is
    more than record_gate samples behind, so nothing is lost; without it the graph overwrites
    the histories the frozen recorder had not fetched, and every lost message is counted."""
    n = 10001  # samples t = 0 ... 10 s at 1 ms
    per_sample = ("joint_states", "state_estimate", "reference", "sim/ground_truth", "lqr/command")
    written, lost, before, out = _overrun(tmp_path, 200)
    assert lost == {} and before == {}, (lost, before)
    for topic in per_sample:
        assert written[topic] == n, (topic, written[topic])
    written, lost, before, out = _overrun(tmp_path, 0)
    assert sum(lost.values()) > 0, (written, lost)
    assert before == {}, before  # sample 0 waited for the recorder, gate or none
    for topic in per_sample:
        assert written[topic] + lost.get(topic, 0) == n, (topic, written[topic], lost)
    assert "lost so far" in out  # a WARN while recording, not only at the end
