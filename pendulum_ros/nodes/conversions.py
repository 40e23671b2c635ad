"""The one place where messages become core values and back (design: nodes only move data)."""

from __future__ import annotations

import math
import struct
from array import array
from typing import Sequence

from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String


class BadMessage(ValueError):
    """A message that must not reach the core (non-finite, wrong sizes ...)."""


def to_time(t: float) -> Time:
    ns = int(round(t * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def from_time(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def stamp_ns(stamp: Time) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def joint_state(
    t: float,
    names: Sequence[str],
    position: Sequence[float],
    velocity: Sequence[float] = (),
    effort: Sequence[float] = (),
) -> JointState:
    msg = JointState()
    ns = int(round(t * 1e9))
    stamp = msg.header.stamp  # filled in place: no second Time() per message
    stamp.sec = ns // 1_000_000_000
    stamp.nanosec = ns % 1_000_000_000
    msg.name = list(names)
    msg.position = array("d", position)
    msg.velocity = array("d", velocity)
    msg.effort = array("d", effort)
    return msg


class JointStateOut:
    """One outgoing JointState of fixed layout, refilled in place for every sample.

    ``publish`` serializes the message before it returns (rclpy), so a node that
    publishes each sample at once can reuse one message instead of building one
    (Header, Time, three arrays) per sample. ``position``, ``velocity`` and
    ``effort`` are the message's own arrays: assign their items.
    """

    def __init__(self, names: Sequence[str], n_position: int, n_velocity: int = 0, n_effort: int = 0) -> None:
        self.msg = JointState()
        self.msg.name = list(names)
        self.msg.position = array("d", [0.0] * n_position)
        self.msg.velocity = array("d", [0.0] * n_velocity)
        self.msg.effort = array("d", [0.0] * n_effort)
        self.stamp = self.msg.header.stamp
        self.position = self.msg.position
        self.velocity = self.msg.velocity
        self.effort = self.msg.effort

    def copy_stamp(self, stamp: Time) -> None:
        """The stamp of the sample this message answers, exactly (no float round trip)."""
        self.stamp.sec = stamp.sec
        self.stamp.nanosec = stamp.nanosec


def measurement_from(msg: JointState) -> tuple[float, float, float, float]:
    """(t, p, phi, u_held) of a driver ``joint_states`` message; BadMessage if unusable."""
    if len(msg.position) != 2:
        raise BadMessage(f"joint_states needs 2 positions, got {len(msg.position)}")
    p, phi = float(msg.position[0]), float(msg.position[1])
    u = float(msg.effort[0]) if len(msg.effort) >= 1 else 0.0
    if not (math.isfinite(p) and math.isfinite(phi) and math.isfinite(u)):
        raise BadMessage("joint_states holds a non-finite value")
    return from_time(msg.header.stamp), p, phi, u


def estimate_from(msg: JointState) -> tuple[float, tuple[float, float, float, float], float]:
    """(t, x_hat = (p', p, phi', phi), u_held) of a ``state_estimate`` message."""
    if len(msg.position) != 2 or len(msg.velocity) != 2:
        raise BadMessage(
            f"state_estimate needs 2 positions and 2 velocities, got {len(msg.position)}, {len(msg.velocity)}"
        )
    x = (float(msg.velocity[0]), float(msg.position[0]), float(msg.velocity[1]), float(msg.position[1]))
    u = float(msg.effort[0]) if len(msg.effort) >= 1 else 0.0
    if not all(math.isfinite(v) for v in x) or not math.isfinite(u):
        raise BadMessage("state_estimate holds a non-finite value")
    return from_time(msg.header.stamp), x, u


def stamp_from_cdr(raw: bytes) -> int:
    """``header.stamp`` [ns] of a serialized message that starts with a Header (JointState):
    after the 4-byte encapsulation header of little-endian CDR, sec (int32) and nanosec (uint32).
    struct.error if ``raw`` is shorter than that."""
    sec, nanosec = struct.unpack_from("<iI", raw, 4)
    return sec * 1_000_000_000 + nanosec


def command_stamped_from_cdr(raw: bytes) -> tuple[int, float]:
    """(stamp in ns, u) of a serialized ``command_stamped`` (sensor_msgs/JointState in CDR, as a
    ``raw=True`` subscription delivers it); BadMessage unless it is one with exactly 1 effort. u is
    returned as sent, finite or not: the driver's safety layer judges (and counts) the value.

    The driver reads its input this way, and the supervisor the controllers' answers: building
    the Python JointState (Header, Time, names, three arrays) for every sample cost as much as the
    rest of the driver's command path (bench A/B, docs/benchmarks.md).
    """
    try:
        if raw[0] != 0 or raw[1] != 1:  # little-endian CDR, what Fast DDS writes on these machines
            raise BadMessage(f"not a little-endian CDR message (encapsulation {bytes(raw[:2]).hex()})")
        unpack = struct.unpack_from
        stamp = stamp_from_cdr(raw)
        (n,) = unpack("<I", raw, 12)  # frame_id length
        o = 16 + n  # offsets count from the end of the 4-byte encapsulation header
        o += -(o - 4) % 4
        (n_names,) = unpack("<I", raw, o)
        o += 4
        for _ in range(n_names):
            o += -(o - 4) % 4
            (n,) = unpack("<I", raw, o)
            o += 4 + n
        for field in ("position", "velocity", "effort"):
            o += -(o - 4) % 4
            (n,) = unpack("<I", raw, o)
            o += 4
            if n:
                o += -(o - 4) % 8
            if field == "effort":
                if n != 1:
                    raise BadMessage(f"command_stamped needs 1 effort, got {n}")
                (u,) = unpack("<d", raw, o)
            else:
                o += 8 * n
    except (struct.error, IndexError, TypeError) as exc:
        raise BadMessage(f"truncated or malformed JointState: {exc}") from None
    return stamp, u


def float64(value: float) -> Float64:
    msg = Float64()
    msg.data = float(value)
    return msg


def float_from(msg: Float64) -> float:
    v = float(msg.data)
    if not math.isfinite(v):
        raise BadMessage(f"non-finite value {v}")
    return v


def string(value: str) -> String:
    msg = String()
    msg.data = value
    return msg
