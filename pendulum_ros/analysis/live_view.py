"""The rig served live to Foxglove over its WebSocket protocol (``foxglove-sdk``; ROS-free).

:class:`LiveView` owns a Foxglove WebSocket server of its own (its own SDK context) and
these channels:

======================  ===========================  ==============================================
channel                 schema (encoding)            what
======================  ===========================  ==============================================
``/tf``                 foxglove.FrameTransforms     world -> cart/arm -> pendulum (analysis/scene.py)
                        (protobuf)
``/scene``              foxglove.SceneUpdate         rail/hub, cart/arm, rod, bob in those frames
                        (protobuf)
``/joint_states``       JSON                         t, cart|arm, pendulum, phi_minus_pi, u_held
``/state_estimate``     JSON                         t, the state by name, phi_minus_pi
``/command``            JSON                         t, u (``command_stamped``: what the driver gets)
``/mode``               JSON                         mode, number (as supervisor/mode_id), controller, text
======================  ===========================  ==============================================

Messages are logged with the wall time of logging (so Foxglove's plots scroll live); ``t``
in each is the sample's run time [s]: its stamp less the driver's epoch (:meth:`LiveView.set_epoch`;
real-time stamps carry the ROS clock, lockstep ones start at 0). Nothing is encoded for a channel no client subscribes
to. The layout shipped as ``config/foxglove_layout.json`` is :func:`layout_json`.
"""

from __future__ import annotations

import json
from typing import Any

from .scene import (
    RigGeometry,
    Shape,
    Transform,
    estimate_values,
    joint_state_values,
    mode_values,
    rig_shapes,
    rig_transforms,
)

#: The file name of the packaged Foxglove layout (under config/)
LAYOUT_FILE = "foxglove_layout.json"


def _number_schema(fields: list[str], strings: tuple[str, ...] = ()) -> dict[str, Any]:
    props = {f: {"type": "number"} for f in fields}
    props.update({f: {"type": "string"} for f in strings})
    return {"type": "object", "properties": props}


def plot_schemas(joint: str) -> dict[str, dict[str, Any]]:
    """The JSON schema of each plot channel for the position joint ``joint`` (cart | arm)."""
    return {
        "/joint_states": _number_schema(["t", joint, "pendulum", "phi_minus_pi", "u_held"]),
        "/state_estimate": _number_schema(
            ["t", f"{joint}_velocity", joint, "pendulum_velocity", "pendulum", "phi_minus_pi"]
        ),
        "/command": _number_schema(["t", "u"]),
        "/mode": _number_schema(["number"], strings=("mode", "controller", "text")),
    }


def _pose(center, rotation):
    from foxglove.messages import Pose, Quaternion, Vector3

    x, y, z, w = rotation
    return Pose(position=Vector3(x=center[0], y=center[1], z=center[2]), orientation=Quaternion(x=x, y=y, z=z, w=w))


def _entity(shape: Shape):
    from foxglove.messages import Color, CubePrimitive, CylinderPrimitive, SceneEntity, SpherePrimitive, Vector3

    kinds = {"cube": (CubePrimitive, "cubes"), "cylinder": (CylinderPrimitive, "cylinders")}
    kind, field = kinds.get(shape.kind, (SpherePrimitive, "spheres"))
    r, g, b, a = shape.rgba
    extra = {"bottom_scale": 1.0, "top_scale": 1.0} if shape.kind == "cylinder" else {}
    prim = kind(
        pose=_pose(shape.center, shape.rotation),
        size=Vector3(x=shape.size[0], y=shape.size[1], z=shape.size[2]),
        color=Color(r=r, g=g, b=b, a=a),
        **extra,
    )
    return SceneEntity(frame_id=shape.frame, id=shape.name, frame_locked=True, **{field: [prim]})


def _transform(t: Transform):
    from foxglove.messages import FrameTransform, Quaternion, Vector3

    x, y, z, w = t.rotation
    return FrameTransform(
        parent_frame_id=t.parent,
        child_frame_id=t.child,
        translation=Vector3(x=t.translation[0], y=t.translation[1], z=t.translation[2]),
        rotation=Quaternion(x=x, y=y, z=z, w=w),
    )


class LiveView:
    """A Foxglove WebSocket server showing one rig (``geom``) on ``host:port`` (0: any free port)."""

    def __init__(self, geom: RigGeometry, host: str = "127.0.0.1", port: int = 8765, name: str = "pendulum_ros"):
        import foxglove
        from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
        from foxglove.messages import SceneUpdate

        self.geom = geom
        self.context = foxglove.Context()
        self.server = foxglove.start_server(name=name, host=host, port=port, context=self.context)
        self.tf = FrameTransformsChannel("/tf", context=self.context)
        self.scene = SceneUpdateChannel("/scene", context=self.context)
        self.plots = {
            topic: foxglove.Channel(topic, schema=schema, context=self.context)
            for topic, schema in plot_schemas(geom.joints[0]).items()
        }
        self._scene_msg = SceneUpdate(entities=[_entity(s) for s in rig_shapes(geom)])
        self.epoch_ns = 0  # the driver's run start [ns]: the plots' t is stamp - this

    def set_epoch(self, epoch_ns: int) -> None:
        """The driver's run start (``driver/epoch``) [ns]: the plots show run time from it."""
        self.epoch_ns = epoch_ns

    @property
    def port(self) -> int:
        return self.server.port

    def show_joint_states(self, stamp_ns: int, p: float, phi: float, u: float) -> None:
        """The rig at the measured (p, phi): frames, the (fixed) shapes and the plot values."""
        from foxglove.messages import FrameTransforms

        if self.tf.has_sinks():
            self.tf.log(FrameTransforms(transforms=[_transform(t) for t in rig_transforms(self.geom, p, phi)]))
        if self.scene.has_sinks():
            self.scene.log(self._scene_msg)
        self._plot("/joint_states", joint_state_values(self.geom, stamp_ns - self.epoch_ns, p, phi, u))

    def show_estimate(self, stamp_ns: int, x: tuple[float, float, float, float]) -> None:
        self._plot("/state_estimate", estimate_values(self.geom, stamp_ns - self.epoch_ns, x))

    def show_command(self, stamp_ns: int, u: float) -> None:
        self._plot("/command", {"t": (stamp_ns - self.epoch_ns) * 1e-9, "u": u})

    def show_mode(self, text: str) -> None:
        """A ``supervisor/mode`` text (``"<mode> <active controller>"``)."""
        self._plot("/mode", mode_values(text))

    def _plot(self, topic: str, values: dict[str, Any]) -> None:
        ch = self.plots[topic]
        if ch.has_sinks():
            ch.log(values)

    def close(self) -> None:
        self.server.stop()


def layout_json() -> str:
    """The Foxglove layout of the live view, for either rig: the 3-D scene, the mode as states
    and as a number, angle and position plots, u (built with ``foxglove.layouts``)."""
    import foxglove.layouts as fl

    def plot(title: str, *paths: str) -> Any:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=[fl.PlotSeries(value=p) for p in paths]))

    three_d = fl.ThreeDeePanel(title="rig", config=fl.ThreeDeeConfig(fixed_frame="world", follow_tf="world"))
    modes = fl.StateTransitionsPanel(
        title="mode",
        config=fl.StateTransitionsConfig(paths=[fl.StateTransitionsSeries(value="/mode.mode", label="mode")]),
    )
    plots = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(content=plot("pendulum [rad]", "/joint_states.pendulum", "/state_estimate.pendulum")),
            fl.SplitItem(content=plot("phi - pi [rad]", "/joint_states.phi_minus_pi")),
            fl.SplitItem(content=plot("cart [m] | arm [rad]", *(f"/joint_states.{j}" for j in ("cart", "arm")))),
            fl.SplitItem(content=plot("u", "/command.u", "/joint_states.u_held")),
            fl.SplitItem(content=plot("mode number", "/mode.number")),
            fl.SplitItem(proportion=0.5, content=modes),
        ],
    )
    content = fl.SplitContainer(direction="row", items=[fl.SplitItem(content=three_d), fl.SplitItem(content=plots)])
    return json.dumps(json.loads(fl.Layout(content=content).to_json()), indent=1, sort_keys=True) + "\n"
