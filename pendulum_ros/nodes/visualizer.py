"""visualizer: the running rig served to Foxglove over its WebSocket protocol (opt-in).

``python -m pendulum_ros visualizer --ros-args -p system:=linear`` (or ``visualize:=true`` on
the composed graph, which starts this as a process of its own) serves the rig on
``ws://host:port`` (core: analysis/live_view.py ``LiveView``, analysis/scene.py). It stays off
the loop's path: its subscriptions are raw (no message objects) and best effort with a depth
of 1 (the loop's writers neither wait for its acknowledgements nor resend to it) and no
executor runs them (they belong to a second node, ``visualizer_taps``, that is never spun): DDS
keeps the newest sample of each, and a ``rate`` Hz timer takes that one (``take_message``, as
record_loop.py does), decodes and shows it. No Python runs per loop sample. The mode and the
driver's epoch (the plots show run time from it) are latched (transient local). msg_docs/visualizer.md.
"""

from __future__ import annotations

import sys
from typing import Sequence

from builtin_interfaces.msg import Time
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from .. import topics
from ..analysis.live_view import LiveView
from ..cdr import CdrError, stamp_ns
from ..plant.geometry import RigGeometry
from .common import STATE_QOS, create_timer, run_node
from .conversions import (
    BadMessage,
    command_layout,
    command_stamped_from_cdr,
    estimate_from,
    estimate_layout,
    measurement_from,
    measurement_layout,
    string_from,
)
from .parameters import Param, declare
from .recorder_process import SideProcess
from .rig_parameters import declare_rig

PARAMS = (
    Param("host", "127.0.0.1", "address the Foxglove WebSocket server binds to (0.0.0.0: every interface)"),
    Param("port", 8765, "port of the Foxglove WebSocket server (0: any free port)", unit="1", low=0, high=65535),
    Param("rate", 30.0, "how often the newest sample of each topic is shown", unit="Hz", low=1.0, high=120.0),
    Param(
        "estimate_and_command",
        False,
        "also show state_estimate and command_stamped: each is one more reader the loop's process sends "
        "every sample to (msg_docs/visualizer.md: its cost)",
    ),
)
#: The newest sample only; best effort: the loop's reliable writers do not wait for this reader
LATEST_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
#: Wall seconds the composed graph gives its visualizer process after SIGINT before SIGKILL
STOP_GRACE = 5.0


def _never(_raw: bytes) -> None:  # pragma: no cover - a tap's callback: no executor runs it
    pass


class VisualizerNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("visualizer", **kwargs)
        self.rig = declare_rig(self)
        cfg = declare(self, PARAMS)
        names = list(self.rig.joints)
        self.layouts = {topics.JOINT_STATES: measurement_layout(names)}
        if cfg["estimate_and_command"]:
            self.layouts[topics.STATE_ESTIMATE] = estimate_layout(names)
            self.layouts[topics.COMMAND_STAMPED] = command_layout(names[0])
        self.bad = 0
        try:
            self.view = LiveView(RigGeometry.from_rig(self.rig), cfg["host"], cfg["port"])
        except Exception as exc:  # noqa: BLE001 - the SDK's own error type: the address is taken or not ours
            raise ValueError(f"cannot serve Foxglove on {cfg['host']}:{cfg['port']}: {exc}") from None
        # taps: subscriptions no executor runs (their callbacks never fire); the timer takes from them
        self.taps_node = Node(
            "visualizer_taps",
            context=self.context,
            namespace=self.get_namespace(),
            start_parameter_services=False,
            enable_rosout=False,
        )
        self.taps = {
            t: self.taps_node.create_subscription(JointState, t, _never, LATEST_QOS, raw=True) for t in self.layouts
        }
        for latched, msg_type in ((topics.MODE, String), (topics.DRIVER_EPOCH, Time)):
            self.taps[latched] = self.taps_node.create_subscription(msg_type, latched, _never, STATE_QOS, raw=True)
        self.timer = create_timer(self, 1.0 / cfg["rate"], self._show)
        self.get_logger().info(f"Foxglove WebSocket server on ws://{cfg['host']}:{self.view.port} ({cfg['rate']:g} Hz)")

    def _take(self, topic: str) -> bytes | None:
        """The newest sample of ``topic`` since the last take (None: none)."""
        sub = self.taps[topic]
        with sub.handle:
            got = sub.handle.take_message(sub.msg_type, True)
        return got[0] if got is not None else None

    def _show(self) -> None:
        latest = {t: raw for t in self.taps if (raw := self._take(t)) is not None}
        try:
            if topics.DRIVER_EPOCH in latest:  # the plots' t: run time from the driver's start
                self.view.set_epoch(stamp_ns(latest[topics.DRIVER_EPOCH]))
            if topics.MODE in latest:
                self.view.show_mode(string_from(latest[topics.MODE]))
            if topics.JOINT_STATES in latest:
                stamp, p, phi, u = measurement_from(latest[topics.JOINT_STATES], self.layouts[topics.JOINT_STATES])
                self.view.show_joint_states(stamp, p, phi, u)
            if topics.STATE_ESTIMATE in latest:  # with estimate_and_command
                stamp, x, _u = estimate_from(latest[topics.STATE_ESTIMATE], self.layouts[topics.STATE_ESTIMATE])
                self.view.show_estimate(stamp, x)
            if topics.COMMAND_STAMPED in latest:
                stamp, u = command_stamped_from_cdr(
                    latest[topics.COMMAND_STAMPED], self.layouts[topics.COMMAND_STAMPED]
                )
                self.view.show_command(stamp, u)
        except (BadMessage, CdrError):
            self.bad += 1

    def close(self) -> None:
        self.view.close()
        self.taps_node.destroy_node()
        if self.bad:
            print(f"visualizer: {self.bad} unreadable messages skipped", file=sys.stderr)


class VisualizerProcess(SideProcess):
    """``python -m pendulum_ros visualizer`` beside the composed graph (``visualize:=true``): the
    graph's ROS arguments plus ``port``, at the recorder's lower priority (recorder_process.py)."""

    def __init__(self, ros_args: Sequence[str], port: int) -> None:
        super().__init__("visualizer", ros_args, "-p", f"port:={port}")

    def stop(self) -> int:
        self.end(STOP_GRACE)
        return self.p.returncode


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(VisualizerNode, argv, on_exit=lambda node: node.close())


if __name__ == "__main__":
    raise SystemExit(main())
