"""recorder: writes the graph's topics to a rosbag2 bag with the ``rosbags`` library.

Subscribes (serialized, no decoding) to every topic of ``pendulum_ros.topics``
under its namespace before the run starts, records each under its live name (namespace and
remaps applied: ``-r joint_states:=js`` is ``/js`` in the bag), and writes each message with the
rig time of the sample it belongs to: the stamp of the last ``joint_states``
published before it (by source timestamp; lockstep: simulation time; real time: the ROS clock,
as the driver stamps; ``/rosout`` and ``diagnostics`` too, so they line up with the samples), or the
wall clock (``stamp_source:=wall``). Losses are counted from the publishers'
sequence numbers (a gap is a message DDS did not deliver) and reported in the
log and in the bag's metadata (``custom_data``). MCAP chunks are closed and
flushed every ``flush_period`` seconds, so a killed recorder loses at most that
much (``python -m pendulum_ros recover BAG`` rebuilds such a bag). Refuses to
overwrite a bag, or to start one on a read-only file system or with less than
``min_free_mb`` free; closes it when the node is destroyed (end of run, Ctrl-C,
SIGTERM). A write error (disk full, I/O) closes the bag valid at its last flushed
chunk (``analysis.bag.RecordingBag``), logs one ERROR line and sets ``failure``.
Publishers are counted per topic; a per-sample topic fed by two at once is warned
of (two graphs in one namespace) and shown in the bag's metadata. The rules per message are the ROS-free
``pendulum_ros.analysis.recording.RecordLedger``; this node converts and writes.
"""

from __future__ import annotations

import importlib
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_rosout_default
from rosgraph_msgs.msg import Clock

from .. import topics
from ..analysis.bag import MIN_FREE_MB, WRITE_ERRORS, RecordingBag, offered_qos
from ..analysis.recording import (
    PROGRESS,
    RECORDED,
    RECORDED_TYPES,
    ProgressReport,
    RecorderAlerts,
    RecordLedger,
    close_recording,
    recorder_status,
)
from .common import PUBLISH_DEPTH, Health, create_timer
from .exclusive import node_of
from .feed import FeedTaker
from .parameters import Param, declare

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


#: Steady seconds between two checks of readiness / progress heartbeats without messages
PROGRESS_HEARTBEAT_TIMER = 0.05
#: The recorder's progress (``recording.PROGRESS``): only the newest value matters
PROGRESS_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)


def _unknown_topics(wanted: Sequence[str]) -> str:
    unknown = [t for t in wanted if t and t not in RECORDED]
    return f"unknown topic(s) {', '.join(unknown)}; known: {', '.join(RECORDED)}" if unknown else ""


PARAMS = (
    Param("record", "", "bag folder to write", check=lambda v: "" if v else "a bag folder is needed"),
    Param("storage", "mcap", "mcap or sqlite3"),  # an unknown one: BagError from new_writer
    Param("stamp_source", "rig", "rig (joint_states stamps) or wall"),
    Param("flush_period", 1.0, "close and flush an MCAP chunk this often", unit="wall s", low=0.05, high=60.0),
    Param("topics", [""], "topics to record (relative names); empty: all of the graph's", check=_unknown_topics),
    Param(
        "min_free_mb", MIN_FREE_MB, "free space the bag's file system needs at the start", unit="MB", low=0.0, high=1e6
    ),
    Param("feed", False, "take the composed graph's messages from its recorder feed (the graph sets it for its own)"),
)


@dataclass(frozen=True)
class RecorderConfig:
    """The recorder's parameters (msg_docs/recorder.md)."""

    record: Path  # bag folder (must not exist)
    storage: str  # mcap | sqlite3
    stamp_source: str  # rig | wall
    flush_period: float  # between two flushed MCAP chunks [wall s]
    topics: tuple[str, ...]  # relative names; all of RECORDED when none was given
    min_free_mb: float = MIN_FREE_MB  # free space needed at the start [MB]
    feed: bool = False  # the graph's messages come in its recorder feed (analysis/feed.py)

    @classmethod
    def from_values(cls, v: Mapping[str, Any]) -> RecorderConfig:
        wanted = tuple(t for t in v["topics"] if t) or tuple(RECORDED)
        return cls(
            Path(v["record"]), v["storage"], v["stamp_source"], v["flush_period"], wanted, v["min_free_mb"], v["feed"]
        )


def _reader_qos(topic: str) -> QoSProfile:
    """/rosout: its writers' own profile (reliable, transient local, depth 1000, lifespan 10 s), so
    the nodes' start-up lines before this reader matched are recorded too."""
    if topic == topics.ROSOUT:
        return qos_profile_rosout_default
    return RECORD_STATE_QOS if topic in topics.LATCHED else RECORD_QOS


def _ledger(node: Node, cfg: RecorderConfig) -> RecordLedger:
    """The ledger over the node's bag; its ROS clock judges a real-time run's first stamp (asked
    then only, never per message), its namespace which /rosout lines are this rig's."""
    clock = lambda: node.get_clock().now().nanoseconds  # noqa: E731
    ns = node.get_namespace()  # /rosout: only this namespace's lines
    return RecordLedger(cfg.topics, node.bag.write, cfg.stamp_source, cfg.flush_period, time.monotonic(), clock, ns)


def _msg_class(msgtype: str):
    package, _, name = msgtype.split("/")  # "sensor_msgs/msg/JointState"
    return getattr(importlib.import_module(f"{package}.msg"), name)


def _message_info(info) -> tuple[int, int, bytes]:
    """(source time [ns], publication sequence number, publisher gid) of a MessageInfo (0s if none)."""
    if info is None:
        return 0, 0, b""
    try:  # what rmw_fastrtps gives: every key, the gid's data as bytes
        return info["source_timestamp"], info["publication_sequence_number"] or 0, info["publisher_gid"]["data"]
    except (KeyError, TypeError):
        gid = info.get("publisher_gid") or {}
        return (
            int(info.get("source_timestamp") or 0),
            info.get("publication_sequence_number") or 0,
            bytes(gid.get("data", b"")) if isinstance(gid, dict) else b"",
        )


def _diagnostic_values(node: RecorderNode) -> dict:
    led = node.ledger
    values = {"received": led.received, "lost": led.lost, "superseded": led.superseded, "bag": str(node.path)}
    if node.feed is not None:
        values.update(node.feed.counts())
    return {**values, "error": node.failure} if node.failure else values


#: How long every reader must have been matched before the recorder reports ready [s]
MATCH_SETTLE = 0.3


def _report_progress(node: RecorderNode, now: float) -> None:
    """``recorder/progress`` when due (:class:`~pendulum_ros.analysis.recording.ProgressReport`),
    the first once :func:`_all_matched`."""
    rep, led = node.report, node.ledger
    if not rep.ready:
        rep.ready = _all_matched(node, now)
    if rep.due(led.samples, now):
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(led.t_ns, 1_000_000_000)
        node.progress_pub.publish(msg)


def _all_matched(node: RecorderNode, now: float) -> bool:
    """Ready (a lockstep driver may then start) once joint_states and every other recorded topic
    that has publishers in the graph are matched to all of them, for ``MATCH_SETTLE`` s: a
    publisher that sends only while someone listens (nodes/outputs.py) must have matched
    this reader too, and discovery completes on the two sides at slightly different times."""
    subs = node.subscriptions_by_topic
    matched = subs[topics.JOINT_STATES].get_publisher_count() > 0 and all(
        sub.get_publisher_count() >= node.count_publishers(topic) for topic, sub in subs.items()
    )
    if not matched:
        node._matched_since = None
        return False
    if node._matched_since is None:
        node._matched_since = now
    return now - node._matched_since >= MATCH_SETTLE


def _name_publishers(node: RecorderNode) -> None:
    """The nodes of the publisher gids the ledger has not named yet (from the ROS graph)."""
    for topic in node.ledger.unnamed_topics():
        infos = node.get_publishers_info_by_topic(node.resolve_topic_name(topic))
        node.ledger.name((bytes(i.endpoint_gid), node_of(i) or "(unnamed)") for i in infos)


class RecorderNode(Node):
    """The ``recorder`` node: subscriptions, the bag and the progress report around the
    ledger. In its own process :func:`pendulum_ros.nodes.record_loop.run_recorder` takes the
    messages from the subscriptions (:meth:`take`, :meth:`after_batch`); in the composed process
    (``record_in_process:=true``) an executor calls the subscriptions' callbacks. A write error
    closes the bag at its last flushed chunk and sets :attr:`failure` (one ERROR line)."""

    #: its callbacks take MessageInfo (sequence numbers): run_nodes spins it apart (see common.py)
    needs_message_info = True

    def __init__(self, **kwargs) -> None:
        super().__init__("recorder", **kwargs)
        self.config = cfg = RecorderConfig.from_values(declare(self, PARAMS))
        self.path = cfg.record
        self.failure = ""  # why the recording stopped before the end ("" while it goes on)
        # BagError (a ValueError): exists, unknown storage, too little space, cannot be created
        self.bag = RecordingBag(cfg.record, cfg.storage, cfg.min_free_mb)
        self.ledger = _ledger(self, cfg)
        self.subscriptions_by_topic: dict[str, object] = {}
        self.feed = FeedTaker(self) if cfg.feed else None  # first: its messages are taken before the others
        self._subscribe(cfg.topics)
        self.report = ProgressReport()
        self._matched_since: float | None = None
        # progress is the newest joint_states written: a recorder of other topics only reports none
        # (a driver would wait for it; it crashed on its missing joint_states reader)
        recorded_js = topics.JOINT_STATES in cfg.topics
        self.progress_pub = self.create_publisher(Clock, PROGRESS, PROGRESS_QOS) if recorded_js else None
        self._flush_due, self.alerts = False, RecorderAlerts()
        self.health = Health(
            self,
            None,
            lambda: _diagnostic_values(self),
            lambda: recorder_status(self.ledger, self.failure),
            hardware_id=f"{socket.gethostname()}/{cfg.storage}",  # no rig: the machine and the bag format
        )
        create_timer(self, PROGRESS_HEARTBEAT_TIMER, lambda: self.after_batch(time.monotonic()))
        self.get_logger().info(
            f"recording {len(cfg.topics)} topics to {self.path}; if this process is killed, "
            f"rebuild the bag with: python -m pendulum_ros recover {self.path}"
        )

    @property
    def received(self) -> int:
        """Messages written so far (run_nodes' side executor waits until this stops growing)."""
        return self.ledger.received

    def _subscribe(self, names: Sequence[str]) -> None:
        from rosbags.typesys import Stores, get_typestore

        ts = get_typestore(Stores.ROS2_KILTED)
        for topic in names:
            msgtype = RECORDED_TYPES[topic]
            latched = topic in topics.LATCHED
            qos = [offered_qos(latched, PUBLISH_DEPTH)]
            sub = self.create_subscription(
                _msg_class(msgtype),
                topic,
                lambda raw, info, tp=topic: self._on(tp, raw, info),
                _reader_qos(topic),
                raw=True,
            )
            self.subscriptions_by_topic[topic] = sub
            # the live name: namespace and remaps applied (-r joint_states:=js records /js)
            self.bag.add_topic(topic, sub.topic_name, msgtype, typestore=ts, offered_qos_profiles=qos)

    def _on(self, topic: str, raw: bytes, info=None) -> None:
        """A subscription's callback (executor-driven, in the composed process)."""
        now = time.monotonic()
        self.take(topic, raw, info, now, time.time_ns())
        self.after_batch(now)

    def take(self, topic: str, raw: bytes, info, now: float, wall_ns: int) -> None:
        """One message taken from ``topic``'s subscription with its MessageInfo (none after a failure)."""
        if self.failure:
            return
        src, seq, gid = _message_info(info)
        one = ((topic, raw, src, seq, gid),)
        messages = one if self.feed is None else self.feed.messages(topic, raw, gid, one)
        try:
            for topic, raw, src, seq, gid in messages:
                if self.ledger.take(topic, raw, src, seq, gid, now, wall_ns):
                    self._flush_due = True
        except WRITE_ERRORS as exc:
            self._fail(exc)

    def after_batch(self, now: float) -> None:
        """After some messages (or none: the heartbeat timer): flush when due, report progress,
        warn of new losses and of mixed publishers (each at most once a second)."""
        led = self.ledger
        if self.failure:
            return
        if self._flush_due:
            self._flush_due = False
            try:
                self.bag.flush()
            except WRITE_ERRORS as exc:
                self._fail(exc)
                return
        if self.progress_pub is not None:
            _report_progress(self, now)
        if led.unnamed:
            _name_publishers(self)
        for line in self.alerts.due(led, self.path, now):
            self.get_logger().warning(line)

    def _fail(self, exc: BaseException) -> None:
        """A write error: the bag back to its last flushed chunk and closed, one ERROR line,
        diagnostics at ERROR at once; nothing more is taken."""
        self.finish(exc)
        self.health.publish()

    def finish(self, error: BaseException | None = None) -> str:
        """The end of the recording (or a write ``error``): the bag closed, one line logged;
        the failure ("" when the bag is complete and valid)."""
        bag = getattr(self, "bag", None)
        if bag is None:  # closed already, or never opened
            return self.failure
        if self.ledger.unnamed:
            _name_publishers(self)
        self.bag = None
        self.failure, line = close_recording(self.ledger, bag, self.path, error)
        led = self.ledger
        log = self.get_logger()
        warn = led.lost or led.before_first or led.mixed() or led.no_samples()
        (log.error if self.failure else log.warning if warn else log.info)(line)
        if self.feed is not None:
            log.info(self.feed.summary())
        return self.failure

    def destroy_node(self) -> None:
        self.finish()
        super().destroy_node()


def main(argv: Sequence[str] | None = None) -> int:
    from .record_loop import run_recorder

    return run_recorder(RecorderNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
