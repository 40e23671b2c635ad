"""recorder: writes the graph's topics to a rosbag2 bag with the ``rosbags`` library.

Subscribes (serialized, no decoding) to every topic of ``pendulum_ros.topics``
under its namespace before the run starts, and writes each message with the
rig time of the sample it belongs to: the stamp of the last ``joint_states``
published before it (by source timestamp; lockstep: simulation time), or the
wall clock (``stamp_source:=wall``). Losses are counted from the publishers'
sequence numbers (a gap is a message DDS did not deliver) and reported in the
log and in the bag's metadata (``custom_data``). MCAP chunks are closed and
flushed every ``flush_period`` seconds, so a killed recorder loses at most that
much (``python -m pendulum_ros recover BAG`` rebuilds such a bag). Refuses to
overwrite a bag; closes it when the node is destroyed (end of run, Ctrl-C,
SIGTERM).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Sequence

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .. import topics
from ..analysis.bag import new_writer
from .common import PUBLISH_DEPTH, Health, descriptor, run_nodes
from .conversions import stamp_from_cdr

#: deep reader queue: bursts are absorbed, not dropped
RECORD_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
#: The state topics (mode, driver status): transient local like their writers, but a deep reader
#: queue, so a mode that lasted a few samples is not replaced before this node takes it (a lockstep
#: bag once lost "catch" between "swingup" and "balance" with depth 1)
RECORD_STATE_QOS = QoSProfile(
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

MSG_CLASSES = {
    "sensor_msgs/msg/JointState": ("sensor_msgs.msg", "JointState"),
    "std_msgs/msg/Float64": ("std_msgs.msg", "Float64"),
    "std_msgs/msg/String": ("std_msgs.msg", "String"),
    "diagnostic_msgs/msg/DiagnosticArray": ("diagnostic_msgs.msg", "DiagnosticArray"),
}
# command_stamped is left out: the same u as command, which a bag of the core simulation has too
RECORDED = [t for t in topics.TYPES if t != topics.COMMAND_STAMPED] + [
    f"{c}/command_stamped" for c in ("lqr", "dynamic")
]


def _offered_qos(latched: bool):
    """The QoS the graph's publishers offer (for ``ros2 bag play``): reliable, keep last;
    transient local for the mode topic."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    never = QosTime(sec=0x7FFFFFFF, nsec=0xFFFFFFFF)
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=1 if latched else PUBLISH_DEPTH,
        reliability=QosReliability.RELIABLE,
        durability=QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
        deadline=never,
        lifespan=never,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=never,
        avoid_ros_namespace_conventions=False,
    )


def _msg_class(msgtype: str):
    import importlib

    module, name = MSG_CLASSES[msgtype]
    return getattr(importlib.import_module(module), name)


class RecorderNode(Node):
    #: its callbacks take MessageInfo (sequence numbers): run_nodes spins it apart (see common.py)
    needs_message_info = True

    def __init__(self, **kwargs) -> None:
        super().__init__("recorder", **kwargs)
        out = self.declare_parameter("record", "", descriptor("bag folder to write", read_only=True)).value
        storage = self.declare_parameter("storage", "mcap", descriptor("mcap or sqlite3", read_only=True)).value
        self.stamp_source = self.declare_parameter(
            "stamp_source", "rig", descriptor("rig (joint_states stamps) or wall", read_only=True)
        ).value
        self.flush_period = self.declare_parameter(
            "flush_period",
            1.0,
            descriptor("close and flush an MCAP chunk this often [wall s]", read_only=True, low=0.05, high=60.0),
        ).value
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
        self.lost = 0
        self.lost_per_topic: dict[str, int] = {}
        self.superseded = 0
        self.per_topic: dict[str, int] = {}
        self._seq: dict[tuple[str, bytes], int] = {}
        self._last_flush = time.monotonic()
        self._pending: list[tuple] = []
        self._js_src: list[int] = []
        self._js_stamp: list[int] = []
        wanted = [
            t
            for t in self.declare_parameter(
                "topics",
                [""],
                descriptor("topics to record (relative names); empty: all of the graph's", read_only=True),
            ).value
            if t
        ]
        unknown = [t for t in wanted if t not in RECORDED]
        if unknown:
            raise ValueError(f"parameter 'topics': unknown topic(s) {', '.join(unknown)}; known: {', '.join(RECORDED)}")
        ns = self.get_namespace().rstrip("/")
        for topic in wanted or RECORDED:
            msgtype = topics.TYPES.get(topic, "sensor_msgs/msg/JointState")
            latched = topic in topics.LATCHED
            qos = RECORD_STATE_QOS if latched else RECORD_QOS
            conn = self.writer.add_connection(
                f"{ns}/{topic}", msgtype, typestore=ts, offered_qos_profiles=[_offered_qos(latched)]
            )
            self.per_topic[topic] = 0
            self.create_subscription(
                _msg_class(msgtype),
                topic,
                lambda raw, info, c=conn, tp=topic: self._on(c, tp, raw, info),
                qos,
                raw=True,
            )
        self.health = Health(
            self,
            None,
            lambda: {
                "received": self.received,
                "lost": self.lost,
                "superseded": self.superseded,
                "bag": str(self.path),
            },
            lambda: (1, f"{self.lost} messages lost") if self.lost else (0, "recording"),
        )
        self.get_logger().info(
            f"recording {len(RECORDED)} topics to {path}; if this process is killed, "
            f"rebuild the bag with: python -m pendulum_ros recover {path}"
        )

    def _on(self, conn, topic: str, raw: bytes, info=None) -> None:
        src = 0
        if info is not None:
            src = int(info.get("source_timestamp") or 0)
            seq = info.get("publication_sequence_number")
            gid = info.get("publisher_gid") or {}
            if seq:
                key = (topic, bytes(gid.get("data", b"")) if isinstance(gid, dict) else b"")
                last = self._seq.get(key)
                if last is not None and seq > last + 1:
                    if topic in topics.LATCHED:
                        # a depth-1 state topic: the writer replaced a value before this reader
                        # fetched it, as its QoS allows; the newest value is never lost
                        self.superseded += seq - last - 1
                    else:
                        self.lost += seq - last - 1
                        self.lost_per_topic[topic] = self.lost_per_topic.get(topic, 0) + seq - last - 1
                self._seq[key] = seq
        if self.stamp_source == "wall":
            self._write(conn, topic, src or time.time_ns(), raw)
        elif topic == topics.JOINT_STATES and len(raw) >= 12:
            self.t_ns = stamp_from_cdr(raw)
            self._js_src.append(src)
            self._js_stamp.append(self.t_ns)
            if len(self._js_src) > 20_000:
                del self._js_src[:10_000], self._js_stamp[:10_000]
            self._write(conn, topic, self.t_ns, raw)
            if self._pending:
                still = []
                for item in self._pending:
                    if item[2] < src:
                        self._write(item[0], item[1], self._sample_of(item[2]), item[3])
                    else:
                        still.append(item)
                self._pending = still
        elif self._js_src and src < self._js_src[-1]:
            self._write(conn, topic, self._sample_of(src), raw)
        else:
            # published after the newest joint_states seen: wait for the next one
            self._pending.append((conn, topic, src, raw))
            if len(self._pending) > 100_000:  # no joint_states coming: do not hold memory forever
                self._drain_pending()

    def _sample_of(self, src: int) -> int:
        """Stamp of the last joint_states published before source time ``src``."""
        import bisect

        i = bisect.bisect_left(self._js_src, src) - 1
        return self._js_stamp[i] if i >= 0 else (self._js_stamp[0] if self._js_stamp else 0)

    def _drain_pending(self) -> None:
        for conn, topic, _src, raw in self._pending:
            self._write(conn, topic, self.t_ns, raw)
        self._pending = []

    def _write(self, conn, topic: str, t: int, raw: bytes) -> None:
        # a stamp before the epoch (a broken or hostile publisher) is not a bag time
        self.writer.write(conn, t if t >= 0 else 0, raw)
        self.received += 1
        self.per_topic[topic] += 1
        now = time.monotonic()
        if now - self._last_flush >= self.flush_period:
            self._flush()
            self._last_flush = now

    def _flush(self) -> None:
        storage = getattr(self.writer, "storage", None)
        close_chunk, bio = getattr(storage, "close_chunk", None), getattr(storage, "bio", None)
        chunk = getattr(storage, "chunk", None)
        if close_chunk is not None and bio is not None and chunk is not None and chunk.msgs:
            close_chunk()
            bio.flush()

    def destroy_node(self) -> None:
        writer = getattr(self, "writer", None)
        if writer is not None:
            import json

            self._drain_pending()
            writer.set_custom_data("pendulum_ros.received", str(self.received))
            writer.set_custom_data("pendulum_ros.lost", str(self.lost))
            writer.set_custom_data("pendulum_ros.lost_per_topic", json.dumps(self.lost_per_topic))
            writer.set_custom_data("pendulum_ros.superseded", str(self.superseded))
            writer.set_custom_data("pendulum_ros.per_topic", json.dumps(self.per_topic))
            writer.close()
            self.writer = None
            level = self.get_logger().warning if self.lost else self.get_logger().info
            level(
                f"closed {self.path}: {self.received} messages written, {self.lost} lost"
                + (f" ({', '.join(f'{t} {n}' for t, n in self.lost_per_topic.items())})" if self.lost else "")
                + (f", {self.superseded} superseded on depth-1 state topics" if self.superseded else "")
            )
        super().destroy_node()


def main(argv: Sequence[str] | None = None) -> int:
    return run_nodes([RecorderNode], argv)


if __name__ == "__main__":
    raise SystemExit(main())
