"""The recorder's per-message rules (RecordLedger), without rclpy: losses, stamps, counts, flushes."""

from __future__ import annotations

import json
import struct

import pytest

from pendulum_ros import topics
from pendulum_ros.analysis import recording
from pendulum_ros.analysis.recording import RECORDED, RECORDED_TYPES, RecordLedger
from pendulum_ros.cdr import CdrError, stamp_ns

S = 1_000_000_000  # ns


def js(stamp_ns: int) -> bytes:
    """The start of a serialized JointState: CDR little-endian encapsulation, header.stamp, then
    an empty frame_id (what the ledger reads is the stamp only)."""
    sec, nanosec = divmod(stamp_ns, S)
    return b"\x00\x01\x00\x00" + struct.pack("<iII", sec, nanosec, 0)


class Bag:
    """A fake bag: the ledger's writes, in order."""

    def __init__(self) -> None:
        self.rows: list[tuple[str, int, bytes]] = []

    def __call__(self, topic: str, t: int, raw: bytes) -> None:
        self.rows.append((topic, t, raw))

    def times(self, topic: str) -> list[int]:
        return [t for tp, t, _ in self.rows if tp == topic]


def ledger(recorded=RECORDED, **kw) -> tuple[RecordLedger, Bag]:
    bag = Bag()
    return RecordLedger(recorded, bag, **kw), bag


def test_recorded_topics_are_the_graph_topics_but_command_stamped_plus_the_controllers_and_rosout() -> None:
    assert RECORDED == [t for t in topics.TYPES if t != topics.COMMAND_STAMPED] + [
        "lqr/command_stamped",
        "dynamic/command_stamped",
        "/rosout",
    ]
    assert RECORDED_TYPES["lqr/command_stamped"] == "sensor_msgs/msg/JointState"
    assert RECORDED_TYPES["/rosout"] == "rcl_interfaces/msg/Log" and "driver/epoch" in RECORDED
    assert all(RECORDED_TYPES[t] == topics.TYPES[t] for t in topics.TYPES if t in RECORDED_TYPES)


def test_stamp_ns_reads_sec_and_nanosec_after_the_encapsulation_header() -> None:
    assert stamp_ns(js(3 * S + 250)) == 3 * S + 250
    assert stamp_ns(b"\x00\x01\x00\x00" + struct.pack("<iI", -2, 5)) == -2 * S + 5
    with pytest.raises(CdrError):
        stamp_ns(b"\x00\x01\x00\x00\x01\x00")


def test_a_sequence_gap_on_a_sample_topic_is_lost() -> None:
    led, _ = ledger(stamp_source="wall")
    for seq in (1, 2, 5, 6, 9):
        led.take(topics.COMMAND, b"u", 10, seq, b"A")
    assert (led.lost, led.superseded, led.lost_per_topic) == (4, 0, {topics.COMMAND: 4})
    assert led.received == 5 and led.per_topic[topics.COMMAND] == 5


def test_a_sequence_gap_on_a_latched_state_topic_is_superseded_not_lost() -> None:
    led, _ = ledger(stamp_source="wall")
    for topic in topics.LATCHED:
        led.take(topic, b"m", 10, 1, b"A")
        led.take(topic, b"m", 10, 4, b"A")
    assert (led.lost, led.superseded, led.lost_per_topic) == (0, 2 * len(topics.LATCHED), {})


def test_two_publishers_on_one_topic_have_separate_sequences() -> None:
    led, _ = ledger(stamp_source="wall")
    for seq, gid in ((1, b"A"), (1, b"B"), (2, b"A"), (2, b"B"), (3, b"B")):
        led.take(topics.DIAGNOSTICS, b"d", 10, seq, gid)
    assert led.lost == 0
    led.take(topics.DIAGNOSTICS, b"d", 10, 4, b"A")  # A skipped 3
    assert led.lost_per_topic == {topics.DIAGNOSTICS: 1}
    # the same gid on another topic is another sequence too
    led.take(topics.COMMAND, b"u", 10, 100, b"A")
    assert led.lost == 1 and led.before_first == {topics.COMMAND: 99}


def test_a_per_sample_publishers_first_message_counts_what_it_sent_before() -> None:
    """CI: a hand-started recorder of a lockstep run wrote 5526 joint_states and counted 4468 lost,
    7 of 10001 short; messages a publisher sent before the first one taken are counted apart."""
    led, _ = ledger(stamp_source="wall")
    for seq in (8, 9, 11):
        led.take(topics.JOINT_STATES, js(seq * S), 10, seq, b"D")
    led.take(topics.LQR_COMMAND, b"u", 10, 1, b"L")  # from the first: nothing before
    led.take(topics.MODE, b"m", 10, 40, b"S")  # a latched topic's last value: not per sample
    led.take(topics.DIAGNOSTICS, b"d", 10, 12, b"S")  # every node's: not per sample
    assert led.before_first == {topics.JOINT_STATES: 7}
    assert led.lost_per_topic == {topics.JOINT_STATES: 1}
    assert json.loads(led.custom_data()["pendulum_ros.before_first_per_topic"]) == {"joint_states": 7}
    assert led.closing_message("bag").endswith(
        "; sent before the first message it got of their publisher: joint_states 7 (joined late, or missed the start)"
    )


def test_no_sequence_number_no_loss_accounting() -> None:
    led, _ = ledger(stamp_source="wall")
    for _ in range(3):
        led.take(topics.COMMAND, b"u", 10, 0, b"")
    assert (led.lost, led.received) == (0, 3)


def test_joint_states_get_their_own_stamp_and_others_the_sample_published_before_them() -> None:
    led, bag = ledger()
    led.take(topics.JOINT_STATES, js(1 * S), source_ns=100)
    led.take(topics.JOINT_STATES, js(2 * S), source_ns=200)
    led.take(topics.COMMAND, b"u", source_ns=150)  # between the two: the first sample
    assert bag.rows[-1] == (topics.COMMAND, 1 * S, b"u")
    led.take(topics.COMMAND, b"v", source_ns=200)  # at the newest sample's source time: waits
    assert bag.rows[-1] == (topics.COMMAND, 1 * S, b"u")
    led.take(topics.JOINT_STATES, js(3 * S), source_ns=300)
    assert bag.rows[-1] == (topics.COMMAND, 1 * S, b"v")  # published before, not after, sample 2
    assert bag.times(topics.JOINT_STATES) == [1 * S, 2 * S, 3 * S] and led.t_ns == 3 * S


def test_a_message_before_its_joint_states_waits_then_gets_that_samples_stamp() -> None:
    led, bag = ledger()
    led.take(topics.JOINT_STATES, js(1 * S), source_ns=100)
    led.take(topics.COMMAND, b"u", source_ns=150)  # answered sample 1, arrived before sample 2
    led.take(topics.REFERENCE, b"r", source_ns=250)  # after sample 2 too: waits for sample 3
    assert bag.times(topics.COMMAND) == [] and led.received == 1
    led.take(topics.JOINT_STATES, js(2 * S), source_ns=200)
    assert bag.rows[1:] == [(topics.JOINT_STATES, 2 * S, js(2 * S)), (topics.COMMAND, 1 * S, b"u")]
    led.take(topics.JOINT_STATES, js(3 * S), source_ns=300)
    assert bag.rows[-1] == (topics.REFERENCE, 2 * S, b"r")
    assert led.per_topic[topics.JOINT_STATES] == 3 and led.received == 5


def test_a_message_published_before_the_first_joint_states_gets_the_first_stamp() -> None:
    led, bag = ledger()
    led.take(topics.MODE, b"m", source_ns=50)  # nothing known yet: waits
    assert bag.rows == []
    led.take(topics.JOINT_STATES, js(5 * S), source_ns=100)
    assert bag.rows[-1] == (topics.MODE, 5 * S, b"m")
    led.take(topics.COMMAND, b"u", source_ns=60)  # late, older than any sample: the first one
    assert bag.rows[-1] == (topics.COMMAND, 5 * S, b"u")


def test_a_short_joint_states_is_not_a_sample() -> None:
    led, bag = ledger()
    led.take(topics.JOINT_STATES, b"\x00\x01\x00\x00", source_ns=100)
    assert bag.rows == [] and led.t_ns == 0  # waits like any other message
    led.take(topics.JOINT_STATES, js(4 * S), source_ns=200)
    assert bag.rows == [(topics.JOINT_STATES, 4 * S, js(4 * S)), (topics.JOINT_STATES, 4 * S, b"\x00\x01\x00\x00")]


def test_the_joint_states_history_is_trimmed() -> None:
    led, bag = ledger()
    n = recording.JS_HISTORY_MAX + 1
    for k in range(n):
        led.take(topics.JOINT_STATES, js(k * S), source_ns=1000 + k)
    kept = n - recording.JS_HISTORY_TRIM
    assert len(led._js_src) == len(led._js_stamp) == kept
    # older than everything remembered: the oldest stamp left, not the first ever
    led.take(topics.COMMAND, b"u", source_ns=1000)
    assert bag.rows[-1] == (topics.COMMAND, recording.JS_HISTORY_TRIM * S, b"u")
    led.take(topics.COMMAND, b"v", source_ns=1000 + n - 2)
    assert bag.rows[-1] == (topics.COMMAND, (n - 3) * S, b"v")


def test_pending_messages_are_bounded_then_written_with_the_current_stamp() -> None:
    led, bag = ledger()
    led.take(topics.JOINT_STATES, js(7 * S), source_ns=100)
    for k in range(recording.PENDING_MAX):
        led.take(topics.COMMAND, b"u", source_ns=200 + k)
    assert led.received == 1 and len(led._pending) == recording.PENDING_MAX
    led.take(topics.COMMAND, b"u", source_ns=200 + recording.PENDING_MAX)
    assert led._pending == [] and led.received == recording.PENDING_MAX + 2
    assert set(bag.times(topics.COMMAND)) == {7 * S}


def test_a_stamp_before_the_epoch_is_written_as_0() -> None:
    led, bag = ledger()
    led.take(topics.JOINT_STATES, js(-3 * S), source_ns=100)
    led.take(topics.COMMAND, b"u", source_ns=50)
    led.take(topics.REFERENCE, b"r", source_ns=150)
    led.drain()
    assert [t for _, t, _ in bag.rows] == [0, 0, 0]


def test_wall_stamps_are_the_source_time_or_the_wall_clock() -> None:
    led, bag = ledger(stamp_source="wall")
    led.take(topics.JOINT_STATES, js(9 * S), source_ns=123, wall_ns=999)
    led.take(topics.COMMAND, b"u", source_ns=0, wall_ns=999)
    led.take(topics.COMMAND, b"v", source_ns=-5, wall_ns=999)
    assert [t for _, t, _ in bag.rows] == [123, 999, 0]
    assert led._pending == [] and led._js_src == []


def test_end_of_run_drain_writes_the_waiting_messages_with_the_newest_stamp() -> None:
    led, bag = ledger()
    led.take(topics.JOINT_STATES, js(1 * S), source_ns=100)
    led.take(topics.JOINT_STATES, js(2 * S), source_ns=200)
    led.take(topics.COMMAND, b"u", source_ns=250, seq=1, gid=b"A")
    led.take(topics.COMMAND, b"v", source_ns=260, seq=3, gid=b"A")
    led.drain()
    assert bag.rows[-2:] == [(topics.COMMAND, 2 * S, b"u"), (topics.COMMAND, 2 * S, b"v")]
    led.drain()  # nothing left
    assert led.received == 4
    custom = led.custom_data()
    assert list(custom) == [
        "pendulum_ros.received",
        "pendulum_ros.lost",
        "pendulum_ros.lost_per_topic",
        "pendulum_ros.superseded",
        "pendulum_ros.before_first_per_topic",
        "pendulum_ros.per_topic",
        "pendulum_ros.publishers_per_topic",
        "pendulum_ros.publishers",
    ]
    assert custom["pendulum_ros.received"] == "4" and custom["pendulum_ros.lost"] == "1"
    # the joint_states above came without a gid: only command's publisher A is known
    assert json.loads(custom["pendulum_ros.publishers_per_topic"]) == {"command": 1}
    assert json.loads(custom["pendulum_ros.publishers"]) == {"command": [["gid 41", 2]]}
    assert json.loads(custom["pendulum_ros.lost_per_topic"]) == {"command": 1}
    per_topic = json.loads(custom["pendulum_ros.per_topic"])
    assert list(per_topic) == RECORDED and per_topic["joint_states"] == 2 and per_topic["command"] == 2


def test_closing_message() -> None:
    led, _ = ledger(stamp_source="wall")
    assert led.closing_message("bag") == (
        "closed bag: 0 messages written, 0 lost; NO joint_states: no driver was heard"
        " (check ROS_DOMAIN_ID, the namespace, discovery)"
    )
    assert led.no_samples()
    led.take(topics.COMMAND, b"u", 1, 1, b"A")
    led.take(topics.COMMAND, b"u", 1, 3, b"A")
    led.take(topics.MODE, b"m", 1, 1, b"A")
    led.take(topics.MODE, b"m", 1, 5, b"A")
    assert led.closing_message("bag") == (  # the graph's other topics are no rig sample
        "closed bag: 4 messages written, 1 lost (command 1), 3 superseded on depth-1 state topics;"
        " NO joint_states: no driver was heard (check ROS_DOMAIN_ID, the namespace, discovery)"
    )
    led.take(topics.JOINT_STATES, js(1 * S), 1, 1, b"D")
    assert not led.no_samples()
    assert led.closing_message("bag") == (
        "closed bag: 5 messages written, 1 lost (command 1), 3 superseded on depth-1 state topics"
    )
    only_command, _ = ledger(stamp_source="wall", recorded=[topics.COMMAND])
    assert not only_command.no_samples()  # a recorder of other topics expects none


def test_flush_is_due_after_a_write_once_the_period_has_passed() -> None:
    led, _ = ledger(flush_period=1.0, now=10.0)
    assert not led.take(topics.JOINT_STATES, js(1 * S), source_ns=100, now=10.5)
    assert not led.take(topics.COMMAND, b"u", source_ns=150, now=11.2)  # waits: nothing written
    assert led.take(topics.JOINT_STATES, js(2 * S), source_ns=200, now=11.3)
    assert not led.take(topics.JOINT_STATES, js(3 * S), source_ns=300, now=12.2)  # 0.9 s since
    assert led.take(topics.JOINT_STATES, js(4 * S), source_ns=400, now=12.4)


def test_progress_is_reported_every_few_samples_soon_after_any_and_as_a_heartbeat() -> None:
    from pendulum_ros.analysis.recording import ProgressReport

    rep = ProgressReport(samples=20, period=0.005, heartbeat=0.25)
    assert not rep.due(5, 0.0)  # not ready: its joint_states reader is not matched
    rep.ready = True
    assert rep.due(5, 0.0)  # the first report
    assert not rep.due(6, 0.001)  # moved a little, too soon
    assert rep.due(25, 0.002)  # 20 more written
    assert rep.due(26, 0.008)  # moved, period passed
    assert not rep.due(26, 0.1)  # nothing new
    assert rep.due(26, 0.26)  # heartbeat


def test_the_ledger_counts_the_samples_written_in_both_stamp_modes() -> None:
    for source in ("rig", "wall"):
        led = RecordLedger(["joint_states", "command"], lambda *a: None, source)
        led.take("joint_states", js(5_000_000), 10)
        led.take("command", b"\x00\x01\x00\x00" + b"\x00" * 8, 11)
        led.take("joint_states", js(6_000_000), 12)
        assert led.samples == 2 and led.t_ns == 6_000_000, source


def test_the_fast_mcap_path_writes_the_same_bag_as_rosbags(tmp_path) -> None:
    """message_writer appends MCAP records itself: read_bag, the mcap reader and metadata.yaml
    see what rosbags' own write gives, flushed chunks included."""
    import yaml
    from mcap.reader import make_reader

    from pendulum_ros.analysis.bag import _Serializer, flush_chunk, message_writer, new_writer, read_bag

    ser = _Serializer()
    for fast in (False, True):
        path = tmp_path / ("fast" if fast else "slow")
        w = new_writer(path)
        w.open()
        conns = [w.add_connection(f"/t{i}", "sensor_msgs/msg/JointState", typestore=ser.ts) for i in range(3)]
        writes = [message_writer(w, c) if fast else (lambda t, r, c=c, w=w: w.write(c, t, r)) for c in conns]
        for k in range(3000):
            writes[k % 3](7 + k * 1000, bytes(ser.joint_state(k * 1000, ["cart", "pendulum"], (k, 0.5))))
            if k % 700 == 0:
                assert flush_chunk(w)
        w.close()
        bag = read_bag(path)
        assert [len(bag[f"/t{i}"]) for i in range(3)] == [1000, 1000, 1000]
        assert bag["/t1"].fields["position"][:, 0].tolist() == list(range(1, 3000, 3))
        with open(path / f"{path.name}.mcap", "rb") as f:
            stats = make_reader(f).get_summary().statistics
        info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        got = (stats.message_count, stats.message_start_time, stats.message_end_time, info["message_count"])
        assert got == (3000, 7, 7 + 2999 * 1000, 3000), fast
        assert info["duration"]["nanoseconds"] == 2999 * 1000
        assert [t["message_count"] for t in info["topics_with_message_count"]] == [1000, 1000, 1000]


def test_a_strangers_joint_states_and_spoofed_stamps_never_become_the_bags_clock() -> None:
    """The probe's spoofs (1e6 s, 5 s, -100 s, 2**31 - 1 s) from a second publisher, around the
    driver's samples: the bag's time stays the driver's (it once ended at 2**31 - 1 s)."""
    led, bag = ledger()
    drv, rogue = b"d" * 16, b"r" * 16
    src = 100
    for k in range(3):
        led.take(topics.JOINT_STATES, js(k * S // 1000), source_ns=src, gid=drv, now=src * 1e-9)
        src += 1
    for sec in (10**6, 5, -100, 2**31 - 1):
        led.take(topics.JOINT_STATES, js(sec * S), source_ns=src, gid=rogue, now=src * 1e-9)
        src += 1
    for k in range(3, 6):
        led.take(topics.JOINT_STATES, js(k * S // 1000), source_ns=src, gid=drv, now=src * 1e-9)
        src += 1
    times = bag.times(topics.JOINT_STATES)
    assert len(times) == 10 and max(times) == 5 * S // 1000, times  # all written, none as the clock
    assert led.t_ns == 5 * S // 1000


def test_a_spoofed_first_stamp_and_a_far_jump_from_the_clock_publisher_are_not_its_time() -> None:
    led, bag = ledger()
    drv = b"d" * 16
    led.take(topics.JOINT_STATES, js((2**31 - 1) * S), source_ns=1, gid=drv, now=0.0)  # a week+ from 0
    led.take(topics.JOINT_STATES, js(0), source_ns=2, gid=drv, now=0.0)
    led.take(topics.JOINT_STATES, js(60 * S), source_ns=3, gid=drv, now=0.0)  # 60 s on: from nowhere
    led.take(topics.JOINT_STATES, js(S // 1000), source_ns=4, gid=drv, now=0.0)
    assert bag.times(topics.JOINT_STATES) == [0, 0, 0, S // 1000] and led.t_ns == S // 1000


def test_a_restarted_driver_takes_over_the_clock_once_the_old_one_is_silent() -> None:
    led, bag = ledger()
    old, new = b"o" * 16, b"n" * 16
    for k in range(100):
        led.take(topics.JOINT_STATES, js(k * S // 1000), source_ns=k, gid=old, now=k * 1e-3)
    led.take(topics.JOINT_STATES, js(0), source_ns=200, gid=new, now=5.0)  # old silent for 4.9 s
    led.take(topics.JOINT_STATES, js(S // 1000), source_ns=201, gid=new, now=5.001)
    assert led.t_ns == S // 1000 and bag.times(topics.JOINT_STATES)[-2:] == [0, S // 1000]


def test_a_recorder_that_joins_a_running_graph_follows_its_clock_from_the_second_sample() -> None:
    led, bag = ledger()
    drv = b"d" * 16
    t0 = 3600 * S  # the graph has run for an hour
    for k in range(3):
        led.take(topics.JOINT_STATES, js(t0 + k * S // 1000), source_ns=k + 1, gid=drv, now=0.0)
    assert bag.times(topics.JOINT_STATES) == [0, t0 + S // 1000, t0 + 2 * S // 1000]
