"""The driver's parser of its serialized input (``command_stamped_from_cdr``) against rclpy's own
serialization: same stamp and u for every well-formed message, BadMessage (never anything else)
for every other shape, a truncation or random bytes."""

from __future__ import annotations

import math
import random

import pytest

from pendulum_ros.nodes.conversions import BadMessage, command_stamped_from_cdr


def _random_joint_state(rng: random.Random):
    from sensor_msgs.msg import JointState

    m = JointState()
    m.header.stamp.sec = rng.choice([0, 1, -5, 2**31 - 1, -(2**31), rng.randrange(-(2**31), 2**31)])
    m.header.stamp.nanosec = rng.randrange(0, 10**9)
    m.header.frame_id = "f" * rng.randrange(0, 9)
    m.name = ["n" * rng.randrange(0, 7) for _ in range(rng.randrange(0, 4))]
    m.position = [rng.uniform(-1e3, 1e3) for _ in range(rng.randrange(0, 4))]
    m.velocity = [rng.uniform(-1e3, 1e3) for _ in range(rng.randrange(0, 3))]
    m.effort = [rng.choice([rng.uniform(-2, 2), math.inf, -1e308]) for _ in range(rng.choice([0, 1, 1, 1, 2, 5]))]
    return m


def test_the_parser_reads_what_rclpy_serializes() -> None:
    from rclpy.serialization import serialize_message

    rng = random.Random(3)
    read = refused = 0
    for _ in range(3000):
        m = _random_joint_state(rng)
        raw = serialize_message(m)
        if len(m.effort) == 1:
            stamp, u = command_stamped_from_cdr(raw)
            assert stamp == m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            assert u == m.effort[0]  # non-finite too: the safety layer judges the value
            read += 1
        else:
            with pytest.raises(BadMessage):
                command_stamped_from_cdr(raw)
            refused += 1
        for cut in range(0, 20):  # shorter than any JointState with one effort
            with pytest.raises(BadMessage):
                command_stamped_from_cdr(raw[:cut])
    assert read > 1000 and refused > 1000


def test_garbage_bytes_are_a_bad_message_never_a_crash() -> None:
    rng = random.Random(5)
    for n in range(2000):
        raw = bytes([0, 1, 0, 0]) + rng.randbytes(n % 200) if n % 2 else rng.randbytes(n % 200)
        try:
            command_stamped_from_cdr(raw)
        except BadMessage:
            pass
    with pytest.raises(BadMessage):
        command_stamped_from_cdr(b"\x00\x00\x00\x00" + bytes(64))  # big-endian encapsulation
