"""The nodes' readers of their serialized inputs (``conversions``) against rclpy's own
serialization: for every JointState rclpy writes (any names, frame_id, sizes, stamps, non-finite
values) they give what the message object says under the rules of each topic, or BadMessage
(never anything else) for every other shape, a truncation or random bytes; the graph's own
layouts (the fast path) read the same; what the nodes encode is what rclpy reads back."""

from __future__ import annotations

import math
import random
import struct

import pytest

from pendulum_ros.nodes.conversions import (
    BadMessage,
    command_layout,
    command_stamped_from_cdr,
    encode_float64,
    encode_string,
    estimate_from,
    estimate_layout,
    float_from,
    joint_state,
    measurement_from,
    measurement_layout,
    string_from,
    t_from_ns,
    to_ns,
    truth_layout,
)

S = 1_000_000_000
NAMES = ["cart", "pendulum"]


def _random_joint_state(rng: random.Random, names=None):
    from sensor_msgs.msg import JointState

    m = JointState()
    m.header.stamp.sec = rng.choice([0, 1, -5, 2**31 - 1, -(2**31), rng.randrange(-(2**31), 2**31)])
    m.header.stamp.nanosec = rng.randrange(0, 10**9)
    m.header.frame_id = "f" * rng.randrange(0, 9) if names is None else ""
    m.name = names if names is not None else ["n" * rng.randrange(0, 7) for _ in range(rng.randrange(0, 4))]

    def value():
        return (
            rng.choice([math.inf, -math.inf, math.nan])
            if rng.random() < 0.03
            else rng.choice([rng.uniform(-2, 2), -0.0])
        )

    sizes = rng.choice([(2, 0, 2), (2, 2, 2), (0, 0, 1)]) if rng.random() < 0.5 else (None,) * 3  # the graph's
    m.position = [value() for _ in range(sizes[0] if sizes[0] is not None else rng.choice([0, 1, 2, 2, 3]))]
    m.velocity = [value() for _ in range(sizes[1] if sizes[1] is not None else rng.choice([0, 1, 2, 2, 3]))]
    m.effort = [value() for _ in range(sizes[2] if sizes[2] is not None else rng.choice([0, 1, 1, 2, 5]))]
    return m


def _bits(values) -> bytes:
    return struct.pack(f"<{len(values)}d", *values)


def _stamp(m) -> int:
    return m.header.stamp.sec * S + m.header.stamp.nanosec


# the rules of each topic, on the message object (what the nodes did before they read bytes)
def _expected_measurement(m):
    if len(m.position) != 2:
        return None
    p, phi = m.position
    u = m.effort[0] if len(m.effort) else 0.0
    return (_stamp(m), p, phi, u) if all(math.isfinite(v) for v in (p, phi, u)) else None


def _expected_estimate(m):
    if len(m.position) != 2 or len(m.velocity) != 2:
        return None
    x = (m.velocity[0], m.position[0], m.velocity[1], m.position[1])
    u = m.effort[0] if len(m.effort) else 0.0
    return (_stamp(m), x, u) if all(math.isfinite(v) for v in (*x, u)) else None


def _same(got, want) -> bool:
    flat = [v for item in got for v in (item if isinstance(item, tuple) else (item,))]
    ref = [v for item in want for v in (item if isinstance(item, tuple) else (item,))]
    return flat[0] == ref[0] and _bits(flat[1:]) == _bits(ref[1:])


def _check(read, expected, raw) -> str:
    if expected is None:
        with pytest.raises(BadMessage):
            read(raw)
        return "refused"
    assert _same(read(raw), expected), (read(raw), expected)
    return "read"


@pytest.mark.parametrize("names", [None, NAMES])  # any layout (general parser); the graph's names (fast path)
def test_the_readers_read_what_rclpy_serializes(names) -> None:
    from rclpy.serialization import serialize_message

    rng = random.Random(3)
    js, est, cmd = measurement_layout(NAMES), estimate_layout(NAMES), command_layout(NAMES[0])
    seen: dict[str, int] = {}
    for _ in range(3000):
        m = _random_joint_state(rng, names)
        raw = serialize_message(m)
        sizes = (len(m.position), len(m.velocity), len(m.effort))
        for layout in (js, est, cmd):  # rclpy's bytes of a graph layout, its buffer's tail cut: the fast path
            if names is not None and sizes == layout.counts and m.name == list(layout.names):
                assert layout.read(raw[: layout.size]) is not None
                raw = raw[: layout.size]
                seen["fast path"] = seen.get("fast path", 0) + 1
        for what, read, expected in (
            ("measurement", lambda r: measurement_from(r, js), _expected_measurement(m)),
            ("estimate", lambda r: estimate_from(r, est), _expected_estimate(m)),
        ):
            outcome = _check(read, expected, raw)
            seen[f"{what} {outcome}"] = seen.get(f"{what} {outcome}", 0) + 1
            assert _check(read, expected, m) == outcome  # a message object reads the same
        if len(m.effort) == 1:
            for layout in (None, cmd):
                stamp, u = command_stamped_from_cdr(raw, layout)
                assert stamp == _stamp(m) and _bits([u]) == _bits(m.effort)  # non-finite too: the driver judges
            seen["command read"] = seen.get("command read", 0) + 1
        else:
            for layout in (None, cmd):
                with pytest.raises(BadMessage):
                    command_stamped_from_cdr(raw, layout)
            seen["command refused"] = seen.get("command refused", 0) + 1
        for cut in range(0, 20):  # shorter than any JointState with one effort or two positions
            for read in (
                command_stamped_from_cdr,
                lambda r: measurement_from(r, js),
                lambda r: estimate_from(r, est),
            ):
                with pytest.raises(BadMessage):
                    read(raw[:cut])
    assert all(n > 100 for n in seen.values()) and len(seen) == (6 if names is None else 7), seen


def test_the_graph_layouts_are_what_rclpy_reads_and_take_the_fast_path() -> None:
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    rng = random.Random(4)
    js, truth, est, cmd = measurement_layout(NAMES), truth_layout(NAMES), estimate_layout(NAMES), command_layout("cart")
    for _ in range(2000):
        t = rng.uniform(-100.0, 100.0)
        stamp = to_ns(t)
        v = [rng.uniform(-2, 2) for _ in range(5)]
        raw = js.encode(stamp, v[:2], (), (v[2], 0.0))
        m = deserialize_message(raw, JointState)
        assert list(m.name) == NAMES and _stamp(m) == stamp == to_ns(t) and js.read(raw) is not None
        # the stamp as a message object made it (builtin_interfaces/Time of int(round(t * 1e9)))
        ref = joint_state(t, NAMES, v[:2])
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (ref.header.stamp.sec, ref.header.stamp.nanosec)
        assert t_from_ns(stamp) == ref.header.stamp.sec + ref.header.stamp.nanosec * 1e-9
        assert _same(measurement_from(raw, js), (stamp, v[0], v[1], v[2]))
        raw = est.encode(stamp, (v[1], v[3]), (v[0], v[2]), (v[4], 0.0))
        assert est.read(raw) is not None
        assert _same(estimate_from(raw, est), _expected_estimate(deserialize_message(raw, JointState)))
        assert _same(estimate_from(raw, est), (stamp, tuple(v[:4]), v[4]))
        raw = truth.encode(stamp, (v[1], v[3]), (v[0], v[2]))
        m = deserialize_message(raw, JointState)
        assert _bits(m.position) + _bits(m.velocity) == _bits((v[1], v[3], v[0], v[2]))
        raw = cmd.encode(stamp, (), (), (v[4],))
        assert cmd.read(raw) is not None and command_stamped_from_cdr(raw, cmd) == (stamp, v[4])
        assert list(deserialize_message(raw, JointState).effort) == [v[4]]


def test_float_and_string_readers() -> None:
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64, String

    for x in (0.0, -0.0, 1.5, -1e308, 5e-324):
        assert _bits([float_from(serialize_message(Float64(data=x)))]) == _bits([x])
        assert _bits([float_from(encode_float64(x))]) == _bits([x]) and float_from(Float64(data=x)) == x
    for x in (math.nan, math.inf, -math.inf):
        for msg in (encode_float64(x), Float64(data=x)):
            with pytest.raises(BadMessage):
                float_from(msg)
    for bad in (b"", b"\x00\x01\x00\x00", b"\x00\x00\x00\x00" + bytes(8)):  # short; big-endian
        with pytest.raises(BadMessage):
            float_from(bad)
    for s in ("", "balance lqr", "x" * 1000, "\u00ff"):
        assert string_from(serialize_message(String(data=s))) == s == string_from(encode_string(s))
    with pytest.raises(BadMessage):
        string_from(b"\x00\x01\x00\x00\x09\x00\x00\x00abc")


def test_garbage_bytes_are_a_bad_message_never_a_crash() -> None:
    rng = random.Random(5)
    js, est, cmd = measurement_layout(NAMES), estimate_layout(NAMES), command_layout(NAMES[0])
    readers = [
        command_stamped_from_cdr,
        lambda r: command_stamped_from_cdr(r, cmd),
        lambda r: measurement_from(r, js),
        lambda r: estimate_from(r, est),
        float_from,
        string_from,
    ]
    for n in range(2000):
        raw = bytes([0, 1, 0, 0]) + rng.randbytes(n % 200) if n % 2 else rng.randbytes(n % 200)
        for read in readers:
            try:
                read(raw)
            except BadMessage:
                pass
    for read in readers:
        with pytest.raises(BadMessage):
            read(b"\x00\x00\x00\x00" + bytes(64))  # big-endian encapsulation
