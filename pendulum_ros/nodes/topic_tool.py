"""topic: the graph's topics (``ros2 topic list|echo|hz`` for machines without the ros2 CLI).

    python -m pendulum_ros topic list -t                      # names [types] seen in the graph
    python -m pendulum_ros topic echo driver/status --once    # messages as YAML, then ---
    python -m pendulum_ros topic hz joint_states --duration 5 # average rate, min/max/std dev of intervals

The type of TOPIC is the one its publishers offer in the graph, and so is the QoS subscribed with
(reliable if every publisher is, transient local, so the last message of a latched topic arrives, if
every publisher is). Exit 0 done (or Ctrl-C); 1 no message came (``hz --duration``); 2 no publisher
(or, with --once/--count, no message) within --timeout, or a usage error (one line).
"""

from __future__ import annotations

import array
import collections
import importlib
import math
import sys
import time
from typing import Any, Sequence

from ..cli.common import number
from .tool_session import OneLineParser, parse, run_guarded, spin_until, tool_node


def _parser() -> OneLineParser:
    common = OneLineParser(add_help=False)
    common.add_argument("--namespace", default="/", help="namespace for a relative topic name (default /)")
    waits = OneLineParser(add_help=False)
    waits.add_argument("topic")
    waits.add_argument(
        "--timeout", type=number("--timeout", 0, low_open=True), default=5.0, help="seconds to wait for a publisher (5)"
    )
    ap = OneLineParser(prog="pendulum_ros topic", description=__doc__.splitlines()[0])
    verbs = ap.add_subparsers(dest="verb", required=True, metavar="{list,echo,hz}")
    v = verbs.add_parser("list", parents=[common], help="the topics seen in the graph")
    v.add_argument("-t", "--show-types", action="store_true", help="each topic's type too")
    v.add_argument(
        "--spin-time",
        type=number("--spin-time", 0, low_open=True),
        default=0.5,
        help="seconds without a new topic (0.5)",
    )
    v.add_argument(
        "--timeout", type=number("--timeout", 0, low_open=True), default=5.0, help="seconds to wait for the graph (5)"
    )
    v = verbs.add_parser("echo", parents=[common, waits], help="print the messages of a topic as YAML")
    v.add_argument("--once", action="store_true", help="one message, then exit")
    v.add_argument("--count", type=number("--count", 1, integer=True), default=None, help="N messages, then exit")
    v = verbs.add_parser("hz", parents=[common, waits], help="the rate of a topic, reported once a second")
    v.add_argument(
        "--window",
        type=number("--window", 1, integer=True),
        default=10000,
        help="intervals averaged over (default 10000)",
    )
    v.add_argument(
        "--duration",
        type=number("--duration", 0, low_open=True),
        default=None,
        help="stop after S seconds (default: Ctrl-C)",
    )
    return ap


def message_class(type_name: str) -> Any:
    """The Python class of ``pkg/msg/Name`` (rosidl_runtime_py when installed, else ``pkg.msg``)."""
    try:
        from rosidl_runtime_py.utilities import get_message  # type: ignore[import-not-found]

        return get_message(type_name)
    except ImportError:
        pass
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def message_to_plain(value: Any) -> Any:
    """A message as dicts, lists and scalars, field by field in declaration order."""
    if hasattr(value, "get_fields_and_field_types"):
        return {f: message_to_plain(getattr(value, f)) for f in value.get_fields_and_field_types()}
    if isinstance(value, bytes):  # a byte field (e.g. DiagnosticStatus.level) is a number, as ros2 echo shows it
        return value[0] if len(value) == 1 else list(value)
    if isinstance(value, (list, tuple, array.array)) or type(value).__module__ == "numpy":
        items = value.tolist() if hasattr(value, "tolist") else list(value)
        return [message_to_plain(v) for v in items] if isinstance(items, list) else items
    return value


def message_yaml(msg: Any) -> str:
    """The message as ``ros2 topic echo`` prints it: block YAML, then ``---``."""
    import yaml

    return yaml.safe_dump(message_to_plain(msg), default_flow_style=False, sort_keys=False, width=1 << 30) + "---"


def subscription_qos(offered: Sequence[Any], history: bool = True) -> Any:
    """A QoS every offered publisher QoS matches: reliable and transient local only where all are
    (and ``history``: ``hz`` counts only live messages, not the last one a latched topic keeps)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = history and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(
        depth=10,
        history=HistoryPolicy.KEEP_LAST,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _subscribe(node, executor, args, callback, *, raw: bool = False, history: bool = True):
    """A subscription to args.topic with the type and a QoS its publishers offer; a str (why not) if
    the name is not valid, there is no publisher within args.timeout, or they disagree on the type."""
    try:
        topic = node.resolve_topic_name(args.topic)
    except RuntimeError as exc:  # rclpy's RCLError: not a valid topic name
        return " ".join(str(exc).split(", at ")[0].split())
    infos: list = []

    def found() -> bool:
        infos[:] = node.get_publishers_info_by_topic(topic)
        return bool(infos)

    if not spin_until(executor, found, args.timeout):
        return f"no publisher on {topic} within {args.timeout:g} s"
    types = sorted({i.topic_type for i in infos})
    if len(types) > 1:
        return f"the publishers of {topic} disagree on its type: {', '.join(types)}"
    try:
        cls = message_class(types[0])
    except (ImportError, AttributeError, ValueError) as exc:
        return f"cannot import the type {types[0]} of {topic}: {exc}"
    qos = subscription_qos([i.qos_profile for i in infos], history)
    return node.create_subscription(cls, topic, callback, qos, raw=raw)


def _discover(node, executor, settle: float, timeout: float) -> list | None:
    """The topics (name, types) of the graph once another node is seen and the list has not changed
    for ``settle`` seconds (discovery of a participant can take from 0.1 s to over 1 s on one
    machine); None if no other node was seen within ``timeout``."""
    own = node.get_name()
    if not spin_until(executor, lambda: any(n != own for n in node.get_node_names()), timeout):
        return None
    seen, stable_since = sorted(node.get_topic_names_and_types()), time.monotonic()

    def settled() -> bool:
        nonlocal seen, stable_since
        now = sorted(node.get_topic_names_and_types())
        if now != seen:
            seen, stable_since = now, time.monotonic()
        return time.monotonic() - stable_since >= settle

    spin_until(executor, settled, timeout)
    return seen


def _list(node, executor, args) -> int:
    topics = _discover(node, executor, args.spin_time, args.timeout)
    if topics is None:
        return _fail(f"no node seen in the graph within {args.timeout:g} s")
    for name, types in topics:
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def _echo(node, executor, args) -> int:
    count = 1 if args.once else args.count
    seen = [0]

    def show(msg) -> None:
        if count is None or seen[0] < count:
            print(message_yaml(msg), flush=True)
        seen[0] += 1

    sub = _subscribe(node, executor, args, show)
    if isinstance(sub, str):
        return _fail(sub)
    if count is None:
        spin_until(executor, lambda: False, math.inf)
        return 0
    if not spin_until(executor, lambda: seen[0] > 0, args.timeout):
        return _fail(f"no message on {sub.topic_name} within {args.timeout:g} s")
    spin_until(executor, lambda: seen[0] >= count, math.inf)
    return 0


def hz_report(intervals: Sequence[float]) -> str:
    """``ros2 topic hz``'s report of the receive intervals [s] in the window."""
    n = len(intervals)
    mean = sum(intervals) / n
    std = math.sqrt(sum((d - mean) ** 2 for d in intervals) / n)
    return (
        f"average rate: {1.0 / mean:.3f}\n"
        f"\tmin: {min(intervals):.3f}s max: {max(intervals):.3f}s std dev: {std:.5f}s window: {n + 1}"
    )


def _hz(node, executor, args) -> int:
    intervals: collections.deque[float] = collections.deque(maxlen=args.window)
    last = [None, 0]  # receive time of the latest message, messages since the last report

    def arrived(_raw: bytes) -> None:
        now = time.monotonic()
        if last[0] is not None:
            intervals.append(now - last[0])
        last[0] = now
        last[1] += 1

    sub = _subscribe(node, executor, args, arrived, raw=True, history=False)
    if isinstance(sub, str):
        return _fail(sub)
    end = time.monotonic() + (args.duration if args.duration is not None else math.inf)
    while time.monotonic() < end:
        spin_until(executor, lambda: False, min(1.0, end - time.monotonic()))
        print(hz_report(intervals) if last[1] and intervals else "no new messages", flush=True)
        last[1] = 0
    return 0 if intervals else 1


def _fail(why: str) -> int:
    print(f"error: {why}", file=sys.stderr)
    return 2


VERBS = {"list": _list, "echo": _echo, "hz": _hz}


def main(argv: Sequence[str] | None = None) -> int:
    args = parse(_parser(), None if argv is None else list(argv))
    if isinstance(args, int):
        return args

    def body() -> int:
        from rclpy.executors import ExternalShutdownException

        with tool_node("topic", args.namespace) as (node, executor):
            try:
                return VERBS[args.verb](node, executor, args)
            except (KeyboardInterrupt, ExternalShutdownException):
                return 0

    return run_guarded("pendulum_ros topic", body)


if __name__ == "__main__":
    raise SystemExit(main())
