"""The live view's scene of a rig and the plot values of each topic (ROS-free, no Foxglove).

Frames (right-handed, z up, metres)::

    world ── cart (linear: translated along x by p)  ── pendulum (rotated about y by -phi)
    world ── arm  (rotary: rotated about z by theta) ── pendulum (at the arm's tip, rotated about x by phi)

In its own frame the pendulum hangs along -z, so phi = 0 hangs down and phi = pi stands up;
seen from -y (linear) or from the arm's tip (rotary), positive phi turns it counter-clockwise,
as in the thesis. The rig YAML gives no lengths: the pendulum and the rotary arm are drawn with
the lengths the model implies (:class:`~pendulum_ros.plant.geometry.RigGeometry`: l = g / omega_n^2,
r = K2 g / omega_n^2), the rail as 2 x ``travel_limit``.

:class:`Throttle` decides when a topic that arrives at the loop's rate is shown again
(30 Hz by default): the visualizer keeps the newest message and decodes only that one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..plant.geometry import RigGeometry
from ..topics import mode_id

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]  # x, y, z, w


@dataclass(frozen=True)
class Transform:
    """``child`` in ``parent``: translation [m], rotation (x, y, z, w)."""

    parent: str
    child: str
    translation: Vec3
    rotation: Quat


def _about(axis: Vec3, angle: float) -> Quat:
    s = math.sin(0.5 * angle)
    return (axis[0] * s, axis[1] * s, axis[2] * s, math.cos(0.5 * angle))


def rig_transforms(geom: RigGeometry, p: float, phi: float) -> tuple[Transform, Transform]:
    """world -> cart/arm -> pendulum for the position ``p`` (m or rad) and angle ``phi`` [rad]."""
    if geom.system == "linear":
        base = Transform("world", geom.joints[0], (p, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        pend = Transform(geom.joints[0], "pendulum", (0.0, 0.0, 0.0), _about((0.0, 1.0, 0.0), -phi))
    else:
        base = Transform("world", geom.joints[0], (0.0, 0.0, 0.0), _about((0.0, 0.0, 1.0), p))
        pend = Transform(geom.joints[0], "pendulum", (geom.arm_radius, 0.0, 0.0), _about((1.0, 0.0, 0.0), phi))
    return base, pend


@dataclass(frozen=True)
class Shape:
    """One primitive of the scene, fixed in ``frame``: kind cube | cylinder (axis z) | sphere."""

    name: str
    kind: str
    frame: str
    center: Vec3
    size: Vec3
    rgba: tuple[float, float, float, float]
    rotation: Quat = (0.0, 0.0, 0.0, 1.0)


_GREY, _BLUE, _RED = (0.6, 0.6, 0.6, 1.0), (0.2, 0.4, 0.8, 1.0), (0.85, 0.2, 0.2, 1.0)


def rig_shapes(geom: RigGeometry) -> tuple[Shape, ...]:
    """The rail (or the arm's hub) and the cart (or arm), the pendulum's rod and bob."""
    L = geom.pendulum_length
    rod, bob = 0.08 * L, 0.25 * L
    if geom.system == "linear":
        base = (
            Shape("rail", "cube", "world", (0.0, 0.0, 0.0), (2.0 * geom.travel_limit, 0.2 * L, 0.1 * L), _GREY),
            Shape("cart", "cube", geom.joints[0], (0.0, 0.0, 0.0), (0.6 * L, 0.5 * L, 0.3 * L), _BLUE),
        )
    else:
        r = geom.arm_radius
        y_axis_to_x = _about((0.0, 1.0, 0.0), 0.5 * math.pi)
        base = (
            Shape("hub", "cylinder", "world", (0.0, 0.0, -0.5 * L), (0.3 * L, 0.3 * L, L), _GREY),
            Shape(
                "arm", "cylinder", geom.joints[0], (0.5 * r, 0.0, 0.0), (rod * 1.5, rod * 1.5, r), _BLUE, y_axis_to_x
            ),
        )
    return base + (
        Shape("rod", "cylinder", "pendulum", (0.0, 0.0, -0.5 * L), (rod, rod, L), _RED),
        Shape("bob", "sphere", "pendulum", (0.0, 0.0, -L), (bob, bob, bob), _RED),
    )


def mode_values(text: str) -> dict[str, object]:
    """The ``mode`` plot channel from a ``supervisor/mode`` text, ``"<mode> <active controller>"``
    (a fault carries its reason in parentheses between them): mode, its number (as on
    ``supervisor/mode_id``: ``topics.MODE_IDS``, 255 for a text that is no mode), controller, text."""
    words = text.split()
    mode = words[0] if words else ""
    controller = words[-1] if len(words) > 1 and not words[-1].endswith(")") else ""
    return {"mode": mode, "number": mode_id(text), "controller": controller, "text": text}


def wrap_upright(phi: float) -> float:
    """phi - pi wrapped to [-pi, pi): 0 at either upright (+pi or -pi)."""
    return phi % (2.0 * math.pi) - math.pi


def joint_state_values(geom: RigGeometry, stamp_ns: int, p: float, phi: float, u: float) -> dict[str, float]:
    """What the ``joint_states`` plot channel carries (t in s of the sample's stamp)."""
    return {"t": stamp_ns * 1e-9, geom.joints[0]: p, "pendulum": phi, "phi_minus_pi": wrap_upright(phi), "u_held": u}


def estimate_values(geom: RigGeometry, stamp_ns: int, x: tuple[float, float, float, float]) -> dict[str, float]:
    """The ``state_estimate`` plot channel: the state x = [p', p, phi', phi] by name."""
    return {
        "t": stamp_ns * 1e-9,
        f"{geom.joints[0]}_velocity": x[0],
        geom.joints[0]: x[1],
        "pendulum_velocity": x[2],
        "pendulum": x[3],
        "phi_minus_pi": wrap_upright(x[3]),
    }


class Throttle:
    """``due(now)`` True at most ``rate`` times a second (``now`` in seconds, any monotonic clock)."""

    def __init__(self, rate: float) -> None:
        if not rate > 0.0:
            raise ValueError(f"rate must be > 0, got {rate!r}")
        self.period = 1.0 / rate
        self._next = -math.inf

    def due(self, now: float) -> bool:
        if now < self._next:
            return False
        # the next slot from now: a late tick does not bring a burst after it
        self._next = now + self.period
        return True
