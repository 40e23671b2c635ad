"""A subscription that takes messages from its one publisher only (the rule: ``loop.inputs``).

:class:`ExclusiveSubscription` hands a message on only while
:class:`~pendulum_ros.loop.inputs.ExclusiveInput` says the input has exactly one, verified
publisher. The subscription's ``matched`` event re-judges the input whenever a publisher comes
or goes, so a message of a verified input costs one attribute test; an unverified input asks
rclpy for the matched-publisher count per message (~1 us), and the graph's list of publishers
on the topic (node names, gids; ~0.1 ms) only when that count changed. The owner's timer or
tick calls :meth:`poll` too (the count, ~1 us), so a publisher that matched while its event
is still queued is judged at the next tick. A violation is logged once as an ERROR and handed
to ``on_violation`` (the driver latches its e-stop, the supervisor faults); after the
operator's reset / re-arm, :meth:`reset` looks afresh. While the input is not verified, its
messages still reach the owner when ``flow()`` says the owner is latched safe (the driver
e-stopped, the supervisor in FAULT: u = 0 whatever the message says), so a lockstep graph
keeps its pace instead of waiting for answers that never come; the estimator and the
controllers only report (the supervisor faults on the same crowding, and the sample-stamp
rule keeps a stranger's clock out). No ``MessageInfo`` is needed, so it
runs on the EventsExecutor with raw (serialized) messages like every other input. With the
in-process transport (nodes/intra.py) the messages of this process's publisher come over the bus
and are judged the same way; DDS brings only the others' (and copies of this process's, dropped).
"""

from __future__ import annotations

import time
from typing import Callable

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node

from ..loop.inputs import ExclusiveInput, Publisher, SampleStamps, full_node_name
from .common import live_node_name
from .intra import bus_of

#: The node name the graph gives a publisher whose node it has not heard of yet
UNKNOWN = "_NODE_NAME_UNKNOWN_"


def node_of(info) -> str:
    """The fully qualified node of a graph endpoint (``TopicEndpointInfo``); "" while the graph
    does not know it (rmw's placeholder)."""
    return "" if info.node_name == UNKNOWN else full_node_name(info.node_namespace, info.node_name)


def report_only() -> bool:
    """``flow`` of an input whose owner only reports a violation (the estimator, the controllers)."""
    return True


class GraphCounted:
    """A subscription whose publisher count adds this process's publishers on the bus (local
    endpoints ignored: its DDS count leaves them out); everything else is the subscription's."""

    def __init__(self, sub, count: Callable[[], int]) -> None:
        self._sub, self.get_publisher_count = sub, count

    def __getattr__(self, name: str):
        return getattr(self._sub, name)


class ExclusiveSubscription:
    """``callback(raw)`` for the messages of the one publisher on ``topic``."""

    def __init__(
        self,
        node: Node,
        msg_type: type,
        topic: str,
        callback: Callable[[bytes], None],
        qos,
        expected: str = "",
        on_violation: Callable[[str], None] | None = None,
        on_unused: Callable[[], None] | None = None,
        sample_period: float = 0.0,
        flow: Callable[[], bool] | None = None,
    ) -> None:
        self.node, self.callback, self.on_violation, self.on_unused = node, callback, on_violation, on_unused
        self.flow = flow
        full = node.resolve_topic_name(topic)
        if expected:  # the role's live name: -r driver:__node:=rig_driver expects /rig_driver
            expected = full_node_name(node.get_namespace(), live_node_name(node.context, expected))
        self.input = ExclusiveInput(full, expected)
        events = SubscriptionEventCallbacks(matched=self._on_matched)
        self.bus = bus = bus_of(node.context)
        take = self._take if bus is None else self._take_dds
        self.sub = node.create_subscription(msg_type, topic, take, qos, raw=True, event_callbacks=events)
        self._count = self.sub.get_publisher_count
        if bus is not None:  # in-process transport: this process's publisher's messages come over the bus
            bus.subscribe(full, self._take)
            bus.inputs.append(self)
            if bus.local_ignored:  # DDS matches no publisher of this process: the bus counts those
                dds_count = self.sub.get_publisher_count  # ~1 us; the graph's count_publishers ~14 us (py-spy)
                self._count = lambda: bus.publishers.get(full, 0) + dds_count()
                self.sub = GraphCounted(self.sub, self._count)
        self.reported = ""
        self.stamps = SampleStamps(int(round(sample_period * 1e9))) if sample_period else None
        self._stamped_by: Publisher | None = None

    def in_order(self, stamp_ns: int) -> bool:
        """Whether a sample's stamp advances as its publisher's sample clock does (``SampleStamps``;
        a new publisher starts afresh); False: the caller refuses the sample and counts it."""
        if self.stamps is None:
            return True
        now = self.input.publisher  # None while the input is not verified (crowded, flowing)
        if now is not None and now != self._stamped_by:  # another publisher, not a re-look at the same one
            self._stamped_by = now
            self.stamps.restart()
        return self.stamps.take(stamp_ns)

    def _take(self, raw: bytes) -> None:
        if self.input.verified:  # the count has not changed since (the matched event says when)
            self.callback(raw)
            return
        if self.input.message(self._count(), self.publishers, time.monotonic()):
            self.callback(raw)
            return
        if self.on_unused is not None:
            self.on_unused()
        self._report()
        if self.flow is not None and self.flow():
            self.callback(raw)  # the owner is latched safe (u = 0): the loop keeps its pace

    def _take_dds(self, raw: bytes) -> None:
        """In-process transport: a DDS message. While the input is verified, its one publisher is
        this process's (the composed graph's node of the role) and the bus delivered the message
        already: dropped. Else it is judged as any message (counted, reported), and never handed
        on: the bus carries the graph's own messages, also those a latched owner takes. With the
        process's own endpoints ignored (config/fastdds_intra.xml) every DDS message is another
        process's: the input is judged afresh (the graph may have named that publisher since)."""
        if self.bus.local_ignored:
            self.input.unused += 1
            self.poll()
            if self.on_unused is not None:
                self.on_unused()
            return
        if self.input.verified:
            return
        if self.input.message(self._count(), self.publishers, time.monotonic()):
            return  # verified now: the copy of a message of this process
        if self.on_unused is not None:
            self.on_unused()
        self._report()

    def _on_matched(self, info) -> None:
        """A publisher matched or left: judged now (the per-message path then costs one test)."""
        count = self._count() if isinstance(self.sub, GraphCounted) else info.current_count
        self.input.poll(count, self.publishers, time.monotonic())
        self._report()

    def publishers(self) -> list[Publisher]:
        """The graph's publishers on the topic now."""
        infos = self.node.get_publishers_info_by_topic(self.input.topic)
        return [Publisher(node_of(e), bytes(e.endpoint_gid)) for e in infos]

    def poll(self) -> None:
        """A tick of the owner: a changed publisher count is judged now, not at the next message."""
        self.input.poll(self._count(), self.publishers, time.monotonic())
        self._report()

    def ready(self) -> bool:
        """Whether the one expected publisher is verified and alone (lockstep: sample 0 may go out)."""
        self.poll()
        return self.input.verified

    def _report(self) -> None:
        reason = self.input.violation
        if reason and reason != self.reported:
            self.reported = reason
            self.node.get_logger().error(reason)
            if self.on_violation is not None:
                self.on_violation(reason)

    def reset(self) -> None:
        """After the operator's reset: a violation still there is found (and reported) again."""
        self.input.reset()
        self.reported = ""
