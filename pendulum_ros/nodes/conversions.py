"""The one place where messages become core values and back (design: nodes only move data).

The per-sample topics travel serialized: a ``raw=True`` subscription hands its callback
``bytes`` and a publisher takes ``bytes`` (no Python message object on either side). The CDR
itself is :mod:`pendulum_ros.cdr`'s; this module is the bridge between it and the core's values:
a fixed layout per topic (:class:`~pendulum_ros.cdr.JointStateTemplate`, the fast path), the
general parser when a message has another layout (other names, a frame_id, other array sizes),
and the checks a value passes before it reaches the core (:class:`BadMessage` otherwise; a
:class:`~pendulum_ros.cdr.CdrError` is one).

Every reader also takes a message object (it is serialized first): tests and tools hand those.
Stamps are integer nanoseconds, made from a rig time ``t`` [s] as ``int(round(t * 1e9))``
(:func:`to_ns`) and read back as ``sec + nanosec * 1e-9`` (:func:`t_from_ns`), exactly as the
message objects did, so a lockstep graph and the core simulation agree bit for bit.
"""

from __future__ import annotations

import math
from array import array
from typing import Any, Sequence

from builtin_interfaces.msg import Time
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from .. import cdr
from ..cdr import CdrError, JointStateTemplate, encode_float64, encode_string, encode_time

__all__ = [
    "BadMessage",
    "JointStateTemplate",
    "command_layout",
    "command_stamped_from_cdr",
    "encode_float64",
    "encode_string",
    "encode_time",
    "estimate_from",
    "estimate_layout",
    "float_from",
    "joint_state",
    "measurement_from",
    "measurement_layout",
    "string_from",
    "t_from_ns",
    "to_ns",
    "to_time",
    "truth_layout",
]

_NS = 1_000_000_000


class BadMessage(ValueError):
    """A message that must not reach the core (non-finite, wrong sizes, malformed CDR ...)."""


def to_ns(t: float) -> int:
    """The stamp [ns] of rig time ``t`` [s]."""
    return int(round(t * 1e9))


def t_from_ns(stamp: int) -> float:
    """Rig time [s] of a stamp [ns], as ``sec + nanosec * 1e-9`` of its builtin_interfaces/Time."""
    sec, nsec = divmod(stamp, _NS)
    return sec + nsec * 1e-9


def to_time(t: float) -> Time:
    """A builtin_interfaces/Time of rig time ``t`` [s] (message objects: tools and tests)."""
    sec, nsec = divmod(to_ns(t), _NS)
    return Time(sec=sec, nanosec=nsec)


def joint_state(
    t: float,
    names: Sequence[str],
    position: Sequence[float],
    velocity: Sequence[float] = (),
    effort: Sequence[float] = (),
) -> JointState:
    """A JointState object stamped at rig time ``t`` [s] (tools and tests; the loop sends bytes)."""
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(to_ns(t), _NS)
    msg.name = list(names)
    msg.position = array("d", position)
    msg.velocity = array("d", velocity)
    msg.effort = array("d", effort)
    return msg


def _raw(msg: Any) -> bytes:
    """What a raw subscription hands over; a message object is serialized first."""
    return msg if type(msg) is bytes else serialize_message(msg)


# ------------------------------------------------------------------ the loop's layouts
def measurement_layout(names: Sequence[str]) -> JointStateTemplate:
    """``joint_states`` as the driver sends it: 2 positions, ``effort = [u_held, 0]``."""
    return JointStateTemplate(names, 2, 0, 2)


def truth_layout(names: Sequence[str]) -> JointStateTemplate:
    """``sim/ground_truth``: 2 positions, 2 velocities."""
    return JointStateTemplate(names, 2, 2, 0)


def estimate_layout(names: Sequence[str]) -> JointStateTemplate:
    """``state_estimate`` as the estimator sends it: 2 positions, 2 velocities, ``effort = [u_held, 0]``."""
    return JointStateTemplate(names, 2, 2, 2)


def command_layout(joint: str) -> JointStateTemplate:
    """``command_stamped`` and ``<controller>/command_stamped``: ``name = [joint]``, ``effort = [u]``."""
    return JointStateTemplate([joint], 0, 0, 1)


def _fields(raw: bytes) -> cdr.JointStateFields:
    try:
        return cdr.decode_joint_state(raw)
    except CdrError as exc:
        raise BadMessage(str(exc)) from None


# ------------------------------------------------------------------ readers
def measurement_from(msg: bytes | JointState, layout: JointStateTemplate) -> tuple[int, float, float, float]:
    """(stamp [ns], p, phi, u_held) of a driver ``joint_states`` message; BadMessage if unusable.

    Exactly 2 positions; ``effort[0]`` is u (an empty effort: u = 0); every value finite.
    """
    raw = _raw(msg)
    v = layout.read(raw)
    if v is not None:
        stamp, p, phi, u = v[0] * _NS + v[1], v[2], v[3], v[4]
    else:
        f = _fields(raw)
        if len(f.position) != 2:
            raise BadMessage(f"joint_states needs 2 positions, got {len(f.position)}")
        stamp, (p, phi), u = f.stamp, f.position, f.effort[0] if f.effort else 0.0
    if not (math.isfinite(p) and math.isfinite(phi) and math.isfinite(u)):
        raise BadMessage("joint_states holds a non-finite value")
    return stamp, p, phi, u


def estimate_from(
    msg: bytes | JointState, layout: JointStateTemplate
) -> tuple[int, tuple[float, float, float, float], float]:
    """(stamp [ns], x_hat = (p', p, phi', phi), u_held) of a ``state_estimate`` message.

    Exactly 2 positions and 2 velocities; ``effort[0]`` is u (an empty effort: u = 0); every
    value finite; BadMessage otherwise.
    """
    raw = _raw(msg)
    v = layout.read(raw)
    if v is not None:
        stamp, x, u = v[0] * _NS + v[1], (v[4], v[2], v[5], v[3]), v[6]
    else:
        f = _fields(raw)
        if len(f.position) != 2 or len(f.velocity) != 2:
            raise BadMessage(
                f"state_estimate needs 2 positions and 2 velocities, got {len(f.position)}, {len(f.velocity)}"
            )
        stamp, u = f.stamp, f.effort[0] if f.effort else 0.0
        x = (f.velocity[0], f.position[0], f.velocity[1], f.position[1])
    if not (all(math.isfinite(a) for a in x) and math.isfinite(u)):
        raise BadMessage("state_estimate holds a non-finite value")
    return stamp, x, u


def command_stamped_from_cdr(raw: bytes | JointState, layout: JointStateTemplate | None = None) -> tuple[int, float]:
    """(stamp in ns, u) of a serialized ``command_stamped`` (a JointState, as a ``raw=True``
    subscription delivers it); BadMessage unless it is one with exactly 1 effort. u is returned as
    sent, finite or not: the driver's safety layer judges (and counts) the value.

    ``layout`` (:func:`command_layout`): the fast path for the graph's own commands; any other
    well-formed JointState with one effort is read by the general parser.
    """
    raw = _raw(raw)
    if layout is not None:
        v = layout.read(raw)
        if v is not None:
            return v[0] * _NS + v[1], v[2]
    try:
        return cdr.decode_command(raw)
    except CdrError as exc:
        raise BadMessage(str(exc)) from None


def float_from(msg: bytes | Any) -> float:
    """``data`` of a std_msgs/Float64; BadMessage if malformed or non-finite."""
    try:
        v = cdr.decode_float64(_raw(msg))
    except CdrError as exc:
        raise BadMessage(str(exc)) from None
    if not math.isfinite(v):
        raise BadMessage(f"non-finite value {v}")
    return v


def string_from(msg: bytes | Any) -> str:
    """``data`` of a std_msgs/String; BadMessage if malformed."""
    try:
        return cdr.decode_string(_raw(msg))
    except CdrError as exc:
        raise BadMessage(str(exc)) from None
