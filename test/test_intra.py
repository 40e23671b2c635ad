"""The in-process transport of the composed graph (nodes/intra.py, ``transport:=intra``): the bus's
delivery order and batches, a publisher that uses DDS only for readers outside its process, an
exclusive input that takes its process's publisher over the bus and refuses a foreign one, and a
lockstep graph over the bus that is the core simulation bit for bit."""

from __future__ import annotations

import time
from collections import deque

import numpy as np
from graph_helpers import Graph, ros_context, wait_for

from pendulum_ros.nodes.intra import Bus


class _Tasks:
    """An executor stand-in: the tasks the bus schedules, run by the test."""

    def __init__(self) -> None:
        self.tasks: list = []

    def create_task(self, fn) -> None:
        self.tasks.append(fn)

    def run(self) -> int:
        ran = 0
        while self.tasks:
            self.tasks.pop(0)()
            ran += 1
        return ran


def test_the_bus_delivers_in_publish_order_never_nested_and_in_batches() -> None:
    bus, ex = Bus(drive="task", batch=4), _Tasks()
    got: list[tuple[str, bytes]] = []
    a_readers, b_readers = bus.readers_of("/a"), bus.readers_of("/b")
    depth = [0]

    def on_a(raw: bytes) -> None:  # a hop of a chain: answers on /b from inside its callback
        depth[0] += 1
        got.append(("a", raw))
        bus.publish(b_readers, raw + b"'")
        assert depth[0] == 1, "a delivery inside a delivery"
        depth[0] -= 1

    bus.subscribe("/a", on_a)
    bus.subscribe("/b", lambda raw: got.append(("b", raw)))
    bus.publish(a_readers, b"0")  # before the executor: queued
    assert got == [] and ex.tasks == []
    bus.start(ex)
    bus.publish(a_readers, b"1")
    bus.publish(a_readers, b"2")
    assert len(ex.tasks) == 1  # one drain scheduled for all of them
    ex.run()
    assert got == [("a", b"0"), ("a", b"1"), ("a", b"2"), ("b", b"0'"), ("b", b"1'"), ("b", b"2'")]
    assert bus.tasks == 2 and bus.delivered == 6  # 4, then the 2 left over in a second drain
    # a timer tick (drive inline) drains what it published right after it, without a task
    inline = Bus(drive="inline")
    inline.start(ex)
    seen: list[bytes] = []
    inline.subscribe("/a", seen.append)
    tick = inline.after(lambda: inline.publish(inline.readers_of("/a"), b"t"))
    tick()
    assert seen == [b"t"] and ex.tasks == [] and inline.tasks == 0


def test_what_leaves_the_process_waits_until_the_chain_is_delivered_and_keeps_its_order() -> None:
    """``later`` (a DDS copy for a reader outside, a log line) runs at the end of the drain, after
    every in-process delivery of that drain, in the order asked; with no drain due it runs at once."""
    bus, ex = Bus(drive="inline"), _Tasks()
    bus.start(ex)
    events: list[str] = []
    js, cmd = bus.readers_of("/joint_states"), bus.readers_of("/command_stamped")

    def estimator_and_supervisor(raw: bytes) -> None:  # answers in the callback, as the chain does
        events.append(f"in:{raw.decode()}")
        bus.publish(cmd, raw + b"u")
        bus.later(events.append, f"out:{raw.decode()}u")
        bus.later(events.append, "log")

    bus.subscribe("/joint_states", estimator_and_supervisor)
    bus.subscribe("/command_stamped", lambda raw: events.append(f"driver:{raw.decode()}"))

    def tick() -> None:  # the driver's timer: the sample in process, its DDS copy put off
        bus.publish(js, b"k")
        bus.later(events.append, "out:k")

    bus.after(tick)()
    assert events == ["in:k", "driver:ku", "out:k", "out:ku", "log"]
    assert bus.outbox == deque() and ex.tasks == []
    bus.later(events.append, "now")  # no drain due (e.g. the u = 0 sent on the way out)
    assert events[-1] == "now"
    # a chain longer than a batch: each drain writes out what its deliveries put off
    small = Bus(drive="task", batch=2)
    small.start(ex)
    out: list[str] = []
    readers = small.readers_of("/a")
    small.subscribe("/a", lambda raw: (out.append(raw.decode()), small.later(out.append, "w" + raw.decode())))
    for k in "123":
        small.publish(readers, k.encode())
    assert ex.run() == 2
    assert out == ["1", "2", "w1", "w2", "3", "w3"]


def test_a_latched_topic_reaches_a_late_reader_and_a_count_excludes_in_process_readers() -> None:
    bus, ex = Bus(drive="task"), _Tasks()
    bus.start(ex)
    bus.latch("/mode", b"idle")
    seen: list[bytes] = []
    bus.subscribe("/mode", seen.append)
    ex.run()
    assert seen == [b"idle"]
    bus.subscribe("/mode", seen.append, dds=False)
    assert bus.outside("/mode", 1) == 0 and bus.outside("/mode", 3) == 2  # one in-process DDS reader


def _spin(executors, until, limit: float = 30.0) -> bool:
    end = time.monotonic() + limit
    while time.monotonic() < end:
        for ex in executors:
            ex.spin_once(timeout_sec=0.01)
        if until():
            return True
    return until()


def _sample(stamp: int) -> bytes:
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    m = JointState(name=["cart", "pendulum"], position=[0.0, float(stamp)])
    m.header.stamp.nanosec = stamp
    return serialize_message(m)


def test_an_in_process_reader_gets_each_message_once_dds_only_for_outside_readers_a_foreign_one_refused() -> None:
    import rclpy
    from rclpy.context import Context
    from rclpy.event_handler import SubscriptionEventCallbacks
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from pendulum_ros.nodes.common import PUBLISH_QOS, SAMPLE_QOS
    from pendulum_ros.nodes.exclusive import ExclusiveSubscription
    from pendulum_ros.nodes.intra import activate, rematch
    from pendulum_ros.nodes.outputs import BusPublisher, sample_publisher

    with ros_context() as ctx:
        bus = activate(ctx, "task")
        reader = Node("estimator", context=ctx)
        got: list[bytes] = []
        violations: list[str] = []
        # before the driver exists: the expected name's probe node (live_node_name) is gone by then
        sub = ExclusiveSubscription(
            reader, JointState, "joint_states", got.append, SAMPLE_QOS, "driver", on_violation=violations.append
        )
        driver = Node("driver", context=ctx)
        pub = sample_publisher(driver, JointState, "joint_states", PUBLISH_QOS)
        assert isinstance(pub, BusPublisher)
        ex = EventsExecutor(context=ctx)
        for n in (driver, reader):
            ex.add_node(n)
        bus.start(ex)
        outside = Context()
        rclpy.init(context=outside, domain_id=ctx.get_domain_id())
        try:
            # the driver's rematch before a run's first sample looks every input's publisher up (a
            # graph query that would otherwise fall in sample 0's chain); the executor delivers no
            # matched event meanwhile (ex does not spin)
            assert not sub.input.verified
            wait_for(lambda: rematch(bus) or sub.input.verified, 10, "the driver verified by the rematch")
            assert sub.ready(), "the driver verified as the input's one publisher"
            first = [_sample(k) for k in range(1, 6)]
            for raw in first:
                pub.publish(raw)
            assert _spin([ex], lambda: len(got) == 5) and got == first
            assert not pub.wanted()  # the in-process reader's DDS subscription is not a reader outside

            other = Node("plot", context=outside)
            theirs: list[bytes] = []
            matched: list[int] = []  # the reader's side of the match (else DDS drops what comes first)
            events = SubscriptionEventCallbacks(matched=lambda info: matched.append(info.current_count))
            other.create_subscription(
                JointState, "joint_states", theirs.append, SAMPLE_QOS, raw=True, event_callbacks=events
            )
            ox = SingleThreadedExecutor(context=outside)
            ox.add_node(other)
            # matched both ways, the publisher's matched event not delivered yet (ex does not spin):
            # between two polls it would send nothing to DDS, so the driver's rematch before a run's
            # first sample asks again, and the reader gets every message from there on
            assert _spin([ox], lambda: bool(matched) and pub.pub.get_subscription_count() > 0), "matched"
            pub.matched = 0  # as the publisher last knew it
            rematch(bus)
            second = [_sample(k) for k in range(6, 11)]
            for raw in second:
                pub.publish(raw)
            assert _spin([ex, ox], lambda: len(theirs) == 5) and theirs == second
            _spin([ex, ox], lambda: False, 0.3)  # the DDS copies of this process reach its own reader too
            assert got == first + second  # ... and are dropped: each message once, in order

            rogue = other.create_publisher(JointState, "joint_states", SAMPLE_QOS)
            assert _spin([ex, ox], lambda: sub.poll() or bool(violations)), "the second publisher seen"
            for _k in range(3):
                rogue.publish(JointState(name=["cart", "pendulum"], position=[0.0, 99.0]))
            pub.publish(_sample(11))
            _spin([ex, ox], lambda: False, 0.3)
            assert "2 publishers on /joint_states" in violations[0], violations
            assert got == first + second, "a message passed while the input had two publishers"
            assert sub.input.unused >= 1
        finally:
            ex.shutdown(timeout_sec=1.0)
            for n in (driver, reader):
                n.destroy_node()
            rclpy.shutdown(context=outside)


def test_a_lockstep_graph_over_the_bus_is_the_core_simulation_bit_for_bit(tmp_path) -> None:
    from test_graph import answers, composed

    from pendulum_ros.analysis.bag import read_bag
    from pendulum_ros.loop.closed_loop import Experiment, run_experiment
    from pendulum_ros.params import load_system

    bag_dir = tmp_path / "bag"
    with Graph(tmp_path) as g:
        g.env["PENDULUM_ROS_TRANSPORT"] = "intra"  # before rclpy.init: the process ignores its own DDS endpoints
        p = g.start("graph", *composed("rotary", 5.0, bag_dir))
        assert p.wait(timeout=180) == 0, p.output()
    u = answers(read_bag(bag_dir))
    core = run_experiment(load_system("rotary"), Experiment(law="energy", duration=5.0))
    assert len(u) == len(core.u) + 1  # the graph also answers the sample at t = 5.0
    np.testing.assert_array_equal(u[: len(core.u)], core.u)


def test_a_reader_that_raises_in_a_drain_task_is_raised_by_the_spin_loop_not_lost() -> None:
    bus, ex = Bus(drive="task"), _Tasks()
    got: list[bytes] = []

    def bad(raw: bytes) -> None:
        raise RuntimeError(f"a reader failed on {raw!r}")

    bus.subscribe("/a", bad, dds=False)
    bus.subscribe("/b", got.append, dds=False)
    bus.start(ex)
    bus.publish(bus.readers_of("/a"), b"1")
    ex.run()  # the executor's task returns: rclpy's EventsExecutor crashes on a task that raises
    bus.publish(bus.readers_of("/b"), b"2")
    ex.run()
    assert got == []  # nothing is delivered past a failure
    try:
        bus.raise_failure()
    except RuntimeError as exc:
        assert "a reader failed on b'1'" in str(exc)
    else:
        raise AssertionError("the reader's exception was lost")
    bus.raise_failure()  # raised once


_SPIN_A_FAILING_READER = """
import rclpy
from pendulum_ros.nodes import intra
from pendulum_ros.nodes.common import spin

rclpy.init()
bus = intra.activate(rclpy.get_default_context(), drive="task")
node = rclpy.create_node("failing_reader")


def bad(raw):
    raise RuntimeError("a reader failed")


bus.subscribe("/x", bad, dds=False)
bus.publish(bus.readers_of("/x"), b"1")  # queued: spin's executor runs the drain as a task
try:
    spin([node], lambda: False, lambda: False)
except RuntimeError as exc:
    print("spin raised:", exc, flush=True)
"""


def test_the_real_executor_raises_a_drain_tasks_exception_instead_of_crashing(tmp_path) -> None:
    import subprocess
    import sys

    from graph_helpers import new_domain, release_domain, ros_env

    domain = new_domain()
    try:
        run = subprocess.run(
            [sys.executable, "-c", _SPIN_A_FAILING_READER],
            env=ros_env(domain),
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        release_domain(domain)
    assert run.returncode == 0, (run.returncode, run.stderr[-2000:])  # before: -11 (SIGSEGV)
    assert "spin raised: a reader failed" in run.stdout


def test_a_convenience_without_readers_asks_the_middleware_every_poll_every_calls_and_sees_a_new_reader() -> None:
    """OnDemand (nodes/outputs.py): unwatched, the first call and every POLL_EVERY-th asks (not every
    sample: an ask costs about 2 us); a reader matched meanwhile is wanted within POLL_EVERY calls,
    and poll() (wait_matched, rematch) asks at once."""
    from rclpy.node import Node
    from std_msgs.msg import Float64

    from pendulum_ros.nodes.common import PUBLISH_QOS, SAMPLE_QOS
    from pendulum_ros.nodes.outputs import OnDemand

    with ros_context() as ctx:
        node = Node("supervisor", context=ctx)
        try:
            od = OnDemand(node, Float64, "command", PUBLISH_QOS)
            real, asks = od.pub, []

            class Counting:
                topic_name = real.topic_name

                def get_subscription_count(self) -> int:
                    asks.append(1)
                    return real.get_subscription_count()

            od.pub = Counting()
            every = OnDemand.POLL_EVERY
            assert not any(od.wanted() for _ in range(2 * every))
            assert len(asks) == 2, asks  # the first call and the (every + 1)-th
            assert not od.poll() and len(asks) == 3
            watcher = Node("watcher", context=ctx)
            try:
                watcher.create_subscription(Float64, "command", lambda _m: None, SAMPLE_QOS)
                wait_for(lambda: real.get_subscription_count() > 0, 10, "the watcher matched")
                calls = 0
                while not od.wanted():  # the executor does not spin: no matched event, only the asks
                    calls += 1
                    assert calls < every, "a matched reader not seen within POLL_EVERY calls"
                assert od.matched == 1
            finally:
                watcher.destroy_node()
        finally:
            node.destroy_node()


def test_publishers_ask_the_middleware_only_after_the_samples_chain() -> None:
    """With the in-process transport neither a protocol publisher (BusPublisher) nor a convenience
    (OnDemand) asks the middleware (its lock) between a sample and its command: the asks of a tick
    come after the drain that delivered the tick's messages."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from pendulum_ros.nodes.common import PUBLISH_QOS
    from pendulum_ros.nodes.intra import activate, deactivate
    from pendulum_ros.nodes.outputs import BusPublisher, OnDemand, sample_publisher

    with ros_context() as ctx:
        bus = activate(ctx, "task")
        node = Node("driver", context=ctx)
        try:
            pub = sample_publisher(node, JointState, "joint_states", PUBLISH_QOS)
            conv = OnDemand(node, Float64, "command", PUBLISH_QOS)
            assert isinstance(pub, BusPublisher)
            asks: list[str] = []

            def counting(name: str, real):
                class Counting:
                    topic_name = real.topic_name

                    def get_subscription_count(self) -> int:
                        asks.append(name)
                        return real.get_subscription_count()

                    def publish(self, raw) -> None:
                        real.publish(raw)

                return Counting()

            pub.pub, conv.pub = counting("js", pub.pub), counting("command", conv.pub)
            during: list[int] = []
            bus.subscribe(pub.full, lambda _raw: during.append(len(asks)), dds=False)
            n = 2 * OnDemand.POLL_EVERY

            def sample() -> None:
                pub.publish(_sample(1))
                conv.wanted()

            for k in range(n):
                before = len(asks)
                bus.after(sample)()
                assert during[-1] == before, f"tick {k}: asked the middleware before the reader had the sample"
            assert asks.count("js") == 2 and asks.count("command") == 2, asks  # every POLL_EVERY-th tick
        finally:
            node.destroy_node()
            deactivate(ctx)
