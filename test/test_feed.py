"""The recorder feed (analysis/feed.py, nodes/feed.py): the composed graph's messages to its
recorder process in batches, read back in order, losses counted per topic, DDS copies dropped."""

from __future__ import annotations

import json

import pytest
import yaml
from graph_helpers import Graph, Observer

from pendulum_ros.analysis.feed import FeedWriter, read_feed
from pendulum_ros.analysis.recording import RECORDED, RecordLedger
from pendulum_ros.cdr import CdrError


def _writer() -> tuple[FeedWriter, int, int]:
    w = FeedWriter(RECORDED)
    return w, w.register("joint_states", "/driver"), w.register("command", "/supervisor")


def test_a_feed_message_reads_back_in_publish_order_with_a_sequence_per_publisher() -> None:
    w, js, cmd = _writer()
    assert w.register("command_stamped", "/supervisor") is None  # not recorded: not fed
    assert w.encode() is None  # nothing waits
    w.add(js, 10, b"a")
    w.add(cmd, 11, b"bb")
    w.add(js, 12, b"")
    got = list(read_feed(w.encode(), RECORDED))
    assert got == [
        (js, "joint_states", "/driver", 1, 10, b"a"),
        (cmd, "command", "/supervisor", 1, 11, b"bb"),
        (js, "joint_states", "/driver", 2, 12, b""),
    ]
    assert w.entries == 0 and w.sent == 3
    w.add(cmd, 13, b"c")
    assert [(seq, raw) for _i, _t, _n, seq, _s, raw in read_feed(w.encode(), RECORDED)] == [(2, b"c")]
    assert list(read_feed(w.encode(force=True), RECORDED)) == []  # the table alone


def test_a_damaged_feed_message_is_refused_after_the_messages_before_the_damage() -> None:
    w, js, _cmd = _writer()
    w.add(js, 1, b"first")
    w.add(js, 2, b"second")
    raw = w.encode()
    assert raw is not None
    at = raw.index(b"second") - 4  # the second message's length: now past the end
    damaged = raw[:at] + (100).to_bytes(4, "little") + raw[at + 4 :]
    got = []
    with pytest.raises(CdrError):
        for item in read_feed(damaged, RECORDED):
            got.append(item[-1])
    assert got == [b"first"]
    with pytest.raises(CdrError):
        list(read_feed(b"\x00\x01\x00\x00" + bytes(12), RECORDED))  # a UInt8MultiArray, not a feed
    with pytest.raises(CdrError):
        list(read_feed(b"\x01", RECORDED))


def test_a_lost_feed_message_is_counted_per_topic_by_the_ledger() -> None:
    """The recorder gives the ledger each fed message with its publisher's sequence number: a feed
    message lost on the way (a frozen recorder past the writer's history) is a gap per topic."""
    w, js, cmd = _writer()
    written: list[tuple[str, int]] = []
    led = RecordLedger(["joint_states", "command"], lambda topic, t, raw: written.append((topic, t)))
    feeds = []
    for k in range(30):
        # a JointState's CDR head: header stamp sec 0, nanosec k ms
        sample = b"\x00\x01\x00\x00" + bytes(4) + (k * 1_000_000).to_bytes(4, "little") + bytes(4)
        w.add(js, 2 * k, sample)
        w.add(cmd, 2 * k + 1, b"\x00\x01\x00\x00" + bytes(8))
        if k % 10 == 9:
            feeds.append(w.encode())
    for raw in (feeds[0], feeds[2]):  # feeds[1] lost
        for index, topic, _node, seq, src, msg in read_feed(raw, RECORDED):
            led.take(topic, msg, src, seq, b"feed" + bytes((index,)))
    led.drain()
    assert led.lost_per_topic == {"joint_states": 10, "command": 10}
    assert led.per_topic == {"joint_states": 20, "command": 20}


@pytest.mark.timeout(300)
def test_a_recorded_graph_with_an_outside_reader_records_each_message_once(tmp_path) -> None:
    """Composed lockstep graph with its recorder process, and a test observer on joint_states and
    command from the start: the observer gets them over DDS, the recorder from the feed, and the
    DDS copies that reach the recorder too are dropped (each sample once in the bag)."""
    bag_dir = tmp_path / "bag"
    n = 3001  # samples t = 0 ... 3 s
    with Graph(tmp_path) as g, Observer(g.domain) as obs:
        # sample 0 waits for the estimator, the supervisor, the recorder and the observer
        graph = g.start(
            "graph",
            "supervisor",
            "--ros-args",
            *("-p", "system:=linear", "-p", "lockstep:=true", "-p", "duration:=3.0"),
            *("-p", "start_readers:=4", "-p", f"record:={bag_dir}"),
        )
        assert graph.wait(timeout=240) == 0, graph.output()
        seen, out = obs.last_stamp, graph.output()
    custom = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]
    per_topic, publishers = json.loads(custom["pendulum_ros.per_topic"]), json.loads(custom["pendulum_ros.publishers"])
    assert custom["pendulum_ros.lost"] == "0"
    for topic in ("joint_states", "state_estimate", "sim/ground_truth", "lqr/command", "reference"):
        assert per_topic[topic] == n, (topic, per_topic[topic])
    assert per_topic["command"] == n + 3  # and the supervisor's three u = 0 on its way out
    assert publishers["joint_states"] == [["/driver", n]] and publishers["command"] == [["/supervisor", n + 3]]
    assert seen is not None and seen > 0.0  # the observer got joint_states over DDS meanwhile
    line = next(ln for ln in out.splitlines() if "recorder feed:" in ln)
    assert int(line.split(" DDS copies dropped")[0].split()[-1]) > 0, line  # and so did the recorder
