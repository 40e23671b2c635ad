#!/usr/bin/env python3
"""Cost per message of the CDR codec (pendulum_ros.cdr) against rclpy's serialization.

    .venv/bin/python scripts/bench_codec.py [--number 20000] [--system linear]

For each fixed layout the graph publishes: encode (``JointStateTemplate.encode`` vs refilling a
reused message and ``serialize_message``) and decode (the template's fast path, the general
parser vs ``deserialize_message`` and reading the values). Prints the best of 5 repeats [us].
"""

from __future__ import annotations

import argparse
import timeit
from array import array

from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String

from pendulum_ros import cdr
from pendulum_ros.params import load_system

STAMP = 1_234 * 1_000_000_000 + 567_890_123


def _best(fn, number: int) -> float:
    """Best per-call time [us] of ``fn`` over 5 repeats of ``number`` calls."""
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6


def _message(names, pos, vel, eff) -> JointState:
    m = JointState()
    m.name = list(names)
    m.position, m.velocity, m.effort = array("d", pos), array("d", vel), array("d", eff)
    return m


def _row(label: str, ours: float, rclpy: float) -> None:
    print(f"  {label:<34} {ours:7.2f} us   rclpy {rclpy:7.2f} us   x{rclpy / ours:5.1f}")


def bench_joint_state(topic: str, names, sizes: tuple[int, int, int], number: int) -> None:
    t = cdr.JointStateTemplate(names, *sizes)
    pos, vel, eff = (tuple(0.1 * (i + 1) for i in range(n)) for n in sizes)
    msg = _message(names, pos, vel, eff)
    raw = t.encode(STAMP, pos, vel, eff)
    print(f"{topic}: names {list(names)}, sizes {sizes}, {t.size} bytes")

    def refill_and_serialize() -> bytes:  # what a node that reuses its message (JointStateOut) pays
        stamp = msg.header.stamp
        stamp.sec, stamp.nanosec = divmod(STAMP, 1_000_000_000)
        for dst, src in ((msg.position, pos), (msg.velocity, vel), (msg.effort, eff)):
            for i, v in enumerate(src):
                dst[i] = v
        return serialize_message(msg)

    def deserialize_and_read():
        m = deserialize_message(raw, JointState)
        s = m.header.stamp
        return s.sec * 1_000_000_000 + s.nanosec, (*m.position, *m.velocity, *m.effort)

    _row(
        "encode (template)", _best(lambda: t.encode(STAMP, pos, vel, eff), number), _best(refill_and_serialize, number)
    )
    rclpy_read = _best(deserialize_and_read, number)
    _row("decode (template, fast path)", _best(lambda: t.decode(raw), number), rclpy_read)
    _row("decode_joint_state (general)", _best(lambda: cdr.decode_joint_state(raw), number), rclpy_read)
    if sizes == (0, 0, 1):
        _row("decode_command (general walk)", _best(lambda: cdr.decode_command(raw), number), rclpy_read)
    print(f"  {'stamp_ns':<34} {_best(lambda: cdr.stamp_ns(raw), number):7.2f} us")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--number", type=int, default=20_000)
    ap.add_argument("--system", default="linear")
    args = ap.parse_args()
    joints = list(load_system(args.system).joints)
    for topic, names, sizes in (
        ("joint_states", joints, (2, 0, 2)),
        ("sim/ground_truth", joints, (2, 2, 0)),
        ("state_estimate", joints, (2, 2, 2)),
        ("command_stamped", joints[:1], (0, 0, 1)),
    ):
        bench_joint_state(topic, names, sizes, args.number)
    n = args.number
    f64, f64_raw = Float64(data=0.5), cdr.encode_float64(0.5)
    print("std_msgs/Float64")
    _row("encode_float64", _best(lambda: cdr.encode_float64(0.5), n), _best(lambda: serialize_message(f64), n))
    _row(
        "decode_float64",
        _best(lambda: cdr.decode_float64(f64_raw), n),
        _best(lambda: deserialize_message(f64_raw, Float64).data, n),
    )
    s, s_raw = String(data="balance"), cdr.encode_string("balance")
    print("std_msgs/String")
    _row("encode_string", _best(lambda: cdr.encode_string("balance"), n), _best(lambda: serialize_message(s), n))
    _row(
        "decode_string",
        _best(lambda: cdr.decode_string(s_raw), n),
        _best(lambda: deserialize_message(s_raw, String).data, n),
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
