"""recorder: writes the graph's topics to a rosbag2 bag with the ``rosbags`` library.

Subscribes (serialized, no decoding) to every topic of ``pendulum_ros.topics``
under its namespace before the run starts, and writes each message with the
rig time of the latest ``joint_states`` stamp (lockstep: simulation time) or
the wall clock (``stamp_source:=wall``). Refuses to overwrite a bag; closes the
bag when the node is destroyed (end of run, Ctrl-C, SIGTERM).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Sequence

from rclpy.node import Node

from .. import topics
from ..bag import new_writer
from .common import SAMPLE_QOS, STATE_QOS, descriptor, run_nodes

MSG_CLASSES = {
    "sensor_msgs/msg/JointState": ("sensor_msgs.msg", "JointState"),
    "std_msgs/msg/Float64": ("std_msgs.msg", "Float64"),
    "std_msgs/msg/String": ("std_msgs.msg", "String"),
}
RECORDED = list(topics.TYPES) + [f"{c}/command_stamped" for c in ("lqr", "dynamic")]


def _msg_class(msgtype: str):
    import importlib

    module, name = MSG_CLASSES[msgtype]
    return getattr(importlib.import_module(module), name)


class RecorderNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("recorder", **kwargs)
        out = self.declare_parameter("record", "", descriptor("bag folder to write", read_only=True)).value
        storage = self.declare_parameter("storage", "mcap", descriptor("mcap or sqlite3", read_only=True)).value
        self.stamp_source = self.declare_parameter("stamp_source", "rig", descriptor("rig (joint_states stamps) or wall", read_only=True)).value
        if not out:
            raise ValueError("parameter 'record': a bag folder is needed")
        from rosbags.typesys import Stores, get_typestore

        path = Path(out)
        self.writer = new_writer(path, storage)  # BagError (a ValueError) if it exists or storage is unknown
        ts = get_typestore(Stores.ROS2_KILTED)
        self.writer.open()
        self.path = path
        self.t_ns = 0
        self.received = 0
        ns = self.get_namespace().rstrip("/")
        for topic in RECORDED:
            msgtype = topics.TYPES.get(topic, "sensor_msgs/msg/JointState")
            conn = self.writer.add_connection(f"{ns}/{topic}", msgtype, typestore=ts)
            qos = STATE_QOS if topic == topics.MODE else SAMPLE_QOS
            self.create_subscription(_msg_class(msgtype), topic, lambda raw, c=conn, tp=topic: self._on(c, tp, raw), qos, raw=True)
        self.get_logger().info(f"recording {len(RECORDED)} topics to {path}")

    def _on(self, conn, topic: str, raw: bytes) -> None:
        if self.stamp_source == "wall":
            t = time.time_ns()
        else:
            if topic == topics.JOINT_STATES and len(raw) >= 12:
                # CDR: 4-byte encapsulation header, then header.stamp sec (int32), nanosec (uint32)
                sec = int.from_bytes(raw[4:8], "little", signed=True)
                nsec = int.from_bytes(raw[8:12], "little")
                self.t_ns = sec * 1_000_000_000 + nsec
            t = self.t_ns
        self.writer.write(conn, t, raw)
        self.received += 1

    def destroy_node(self) -> None:
        writer = getattr(self, "writer", None)
        if writer is not None:
            writer.close()
            self.writer = None
            self.get_logger().info(f"closed {self.path}: {self.received} messages")
        super().destroy_node()


def main(argv: Sequence[str] | None = None) -> int:
    return run_nodes([RecorderNode], argv)


if __name__ == "__main__":
    raise SystemExit(main())
