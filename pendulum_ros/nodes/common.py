"""Shared node plumbing: QoS, parameter descriptors, validation callbacks, process entry points."""

from __future__ import annotations

import contextlib
import inspect
import os
import signal
import sys
import time
from typing import Callable, Sequence

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future

from ..params import ConfigError, config_dir
from ..realtime import RealtimeConfig, batch_other_threads, batch_threads_since, thread_ids

#: Per-sample data, subscribers: reliable (lockstep must not lose a sample), shallow.
SAMPLE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
#: Per-sample data, publishers: a deep history, so a reliable reader that falls behind for a
#: while (a recorder in another process) is caught up instead of losing samples.
PUBLISH_DEPTH = 1000
PUBLISH_QOS = QoSProfile(depth=PUBLISH_DEPTH, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
#: Mode and other state topics: the last value reaches late joiners.
STATE_QOS = QoSProfile(
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


#: Diagnostics (and heartbeat): one DiagnosticArray per node per second.
DIAGNOSTICS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
DIAGNOSTICS_PERIOD = 1.0
#: How often :func:`spin` checks for the end of the run (and a drain's failure) [s]; a run's end
#: is seen at most this much later. Each check wakes the process's threads: an idle controller
#: node made 432 context switches a second and took 3.3 % of a core with 10 ms (and its spin
#: returning every 50 ms), 112 and 1.3 % with 50 ms, 94 and 0.8-1.0 % with the spin returning every 0.5 s
END_CHECK_PERIOD = 0.05

_PROCESS_CLOCK = None
#: The real-time config :func:`spin` applied in this process (None: none asked for).
_REALTIME: RealtimeConfig | None = None


def create_timer(node: Node, period: float, callback: Callable[[], None]):
    """A timer of ``node`` on the one steady clock that every timer of this process shares.

    The EventsExecutor runs one timer manager, with its own wake-up thread, per clock. With
    each node on its own clock, a loaded machine delayed the driver's 1 kHz timer by up to
    300 ms while the supervisor's 5 ms watchdog, on another clock, kept running (and so saw a
    silent driver). On one clock, the timers of the process are due and run together.
    Steady time also ignores jumps of the wall clock.
    """
    global _PROCESS_CLOCK
    if _PROCESS_CLOCK is None:
        from rclpy.clock import Clock, ClockType

        _PROCESS_CLOCK = Clock(clock_type=ClockType.STEADY_TIME)
    from .intra import bus_of

    bus = bus_of(node.context)
    if bus is not None and bus.drive == "inline":  # in-process transport: the tick's messages delivered after it
        callback = bus.after(callback)
    return node.create_timer(period, _known_signature(callback), clock=_PROCESS_CLOCK)


#: What ``inspect.signature`` says of a timer callback without arguments
_NO_ARGUMENTS = inspect.Signature()


def _known_signature(callback: Callable[[], None]) -> Callable[[], None]:
    """``callback`` as a function that carries its signature. The EventsExecutor asks
    ``inspect.signature`` of a timer's callback on every tick (whether it wants a TimerInfo):
    13 us for a bound method here, 1.7 us with ``__signature__`` set; at 1 kHz that was 7 % of
    the composed loop's CPU (py-spy)."""

    def tick() -> None:
        callback()

    tick.__signature__ = _NO_ARGUMENTS  # type: ignore[attr-defined]
    return tick


class Health:
    """A node's liveness and loop figures on ``diagnostics`` (diagnostic_msgs/DiagnosticArray).

    Once a second (wall time) the node publishes one status named after itself:
    level OK, WARN or ERROR from ``level()``, raised to WARN in a second in which one of the
    running counters of ``trips()`` grew (watchdog trips, late answers: ``perf.health.TripWatch``),
    ``hardware_id`` (the rig and, for the driver, its backend), the ``LoopStats`` window of its
    per-sample callback and whatever ``values()`` adds; a value not known yet reads ``n/a``.
    A status that stops arriving is a dead or frozen node: the diagnostics double as a heartbeat.
    """

    def __init__(
        self,
        node: Node,
        period: float | None,
        values: Callable[[], dict] | None = None,
        level: Callable[[], tuple[int, str]] | None = None,
        hardware_id: str = "",
        trips: Callable[[], dict] | None = None,
    ) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        from ..perf.health import TripWatch
        from ..perf.loopstats import LoopStats

        self.node = node
        self.stats = LoopStats(period)
        self.values = values or (lambda: {})
        self.level = level or (lambda: (0, "ok"))
        self.hardware_id = hardware_id
        self.trips = TripWatch(trips or (lambda: {}))
        self._msg_type = DiagnosticArray
        self.pub = node.create_publisher(DiagnosticArray, "diagnostics", DIAGNOSTICS_QOS)
        self.timer = create_timer(node, DIAGNOSTICS_PERIOD, self.publish)

    def publish(self) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        from ..perf.health import diagnostic_text

        level, message = self.trips.level(*self.level())
        st = DiagnosticStatus(
            level=bytes([level]),
            name=self.node.get_fully_qualified_name(),
            message=message,
            hardware_id=self.hardware_id,
        )
        items = {**self.stats.window(), **self.values(), **realtime_values()}
        st.values = [KeyValue(key=k, value=diagnostic_text(v)) for k, v in items.items()]
        arr = self._msg_type()
        arr.header.stamp = self.node.get_clock().now().to_msg()
        arr.status = [st]
        self.pub.publish(arr)


#: The remap rules that rename a node (``-r [NODE:]__node:=NAME``, ``__name`` its older spelling)
_NODE_RENAME_RULES = ("__node:=", "__name:=")
#: Whether the ROS arguments init_ros gave the default context rename a node (None: init_ros did not init it)
_RENAMES_NODES: bool | None = None


def live_node_name(context, name: str) -> str:
    """The name a node created as ``name`` in ``context`` (None: the default) gets: the process's
    node-name remaps applied (``-r driver:__node:=rig_driver`` renames only the driver,
    ``-r __node:=rig`` every node). rcl applies the rules at node creation, so a probe node (no
    parameter services, no rosout, no endpoints) is made and destroyed, once per name and
    context. The composition asks for every role before it creates a node: a probe destroyed
    beside a real node of the same name takes that node's entry out of the graph (its
    publishers then have no node name, and no exclusive input is ever verified). Where init_ros
    saw the arguments and no rule renames a node, the name is ``name`` and no probe is made (in
    a graph of processes, a probe named after a peer that is already discovered may do the same
    to that peer's entry)."""
    ctx = context or rclpy.get_default_context()
    if _RENAMES_NODES is False and ctx is rclpy.get_default_context():
        return name  # init_ros saw this context's arguments: no rule renames a node, no probe needed
    known = ctx.__dict__.setdefault("_pendulum_ros_live_names", {})  # the answers live with the context
    if name not in known:
        probe = Node(name, context=context, start_parameter_services=False, enable_rosout=False)
        try:
            known[name] = probe.get_name()
        finally:
            probe.destroy_node()
    return known[name]


def realtime_values() -> dict[str, object]:
    """The scheduling of the calling thread (a node's diagnostics run on its callbacks' thread)
    and the locked memory, once a real-time config is in use in this process; else nothing."""
    if _REALTIME is None:
        return {}
    from ..realtime import in_force

    now = in_force()
    return {
        "thread_sched": f"{now.policy} {now.priority}" if now.priority else now.policy,
        "thread_cpus": ",".join(map(str, now.cpus)),
        "memory_locked_kB": now.locked_kb,
    }


class BadMessages:
    """Counts a node's unusable input messages and logs the first one and every 1000th
    (one warning per burst, not one per sample)."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.count = 0

    def __call__(self, topic: str, reason: object) -> None:
        self.count += 1
        if self.count == 1 or self.count % 1000 == 0:
            self.node.get_logger().warning(f"ignored {topic} ({self.count} so far): {reason}")


def _main_executor():
    """``rclpy.experimental.EventsExecutor`` (several times cheaper per callback than the
    SingleThreadedExecutor here); ``PENDULUM_ROS_EXECUTOR=single`` selects the latter."""
    import os

    if os.environ.get("PENDULUM_ROS_EXECUTOR", "events") == "events":
        try:
            from rclpy.experimental import EventsExecutor

            return EventsExecutor()
        except ImportError:  # pragma: no cover - older rclpy
            pass
    return SingleThreadedExecutor()


def _one_diagnostics_timer(nodes: Sequence[Node]) -> None:
    """Composed graph: one 1 Hz timer publishes every node's diagnostics instead of one timer per
    node (fewer timers for the executor to scan and wake up for; it warns from 8 on)."""
    healths = [n.health for n in nodes if isinstance(getattr(n, "health", None), Health)]
    if len(healths) < 2:
        return
    for h in healths:
        h.node.destroy_timer(h.timer)

    def publish_all() -> None:
        for h in healths:
            h.publish()

    create_timer(healths[0].node, DIAGNOSTICS_PERIOD, publish_all)


#: The OS name of the side executor's thread (below the loop whatever its priority: SCHED_BATCH).
SIDE_THREAD_NAME = "pr-side-exec"


class _SideExecutor:
    """Nodes whose callbacks take MessageInfo (the recorder's loss accounting), which the
    EventsExecutor cannot deliver, spin in a SingleThreadedExecutor on a thread of their own.
    Stopped by a flag from the main thread; shutdown is never called from here."""

    def __init__(self, nodes) -> None:
        import threading

        self.executor = SingleThreadedExecutor()
        for n in nodes:
            self.executor.add_node(n)
        self._run = True
        self.thread = threading.Thread(target=self._spin, name="pendulum_ros-side-executor", daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        from ..realtime import name_thread

        name_thread(SIDE_THREAD_NAME)
        while self._run and rclpy.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except (ExternalShutdownException, KeyboardInterrupt):
                return

    def drain(self, quiet: float = 0.2, limit: float = 3.0) -> None:
        """Keep spinning until the nodes stop receiving (a recorder catching up with what the
        graph already published) for ``quiet`` s, at most ``limit`` s."""
        nodes = [n for n in self.executor.get_nodes() if hasattr(n, "received")]
        end = time.monotonic() + limit
        last, still = None, time.monotonic()
        while time.monotonic() < end and self.thread.is_alive():
            now_count = sum(n.received for n in nodes)
            if now_count != last:
                last, still = now_count, time.monotonic()
            elif time.monotonic() - still >= quiet:
                return
            time.sleep(0.02)

    def stop(self) -> None:
        self._run = False
        self.thread.join(timeout=5.0)


def parameter_error(exc: Exception) -> str:
    """One line naming the parameter of rclpy's exception at declare (wrong type, refused value)."""
    import re

    text = " ".join(str(exc).split())
    typed = re.match(r"Trying to set parameter '(.+?)' to '(.*)' of type '(\w+)', expecting type '(\w+)'", text)
    if typed:
        name, value, got, want = typed.groups()
        return f"parameter '{name}': must be of type {want.lower()}, got {got.lower()} {value}"
    valued = re.match(r"Invalid parameter value \((.*)\) for parameter\. Reason: (.*): (\S+)$", text)
    if valued:
        value, reason, name = valued.groups()
        return f"parameter '{name}': {reason} (got {value})"
    return f"parameter error: {text}"


def setup_error(exc: Exception) -> str:
    """The one line of a failure while the nodes are built: a bad configuration or parameter,
    or a design that has no solution for it (LinAlgError)."""
    from rclpy.exceptions import ParameterException

    if isinstance(exc, ParameterException):
        return parameter_error(exc)
    text = " ".join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, (ConfigError, ValueError)) and not isinstance(exc, np.linalg.LinAlgError):
        return text
    return f"numerical failure ({type(exc).__name__}): {text}"


def _setup_errors() -> tuple[type[Exception], ...]:
    """What :func:`run_process` turns into one line and exit 2 when the nodes are built."""
    from rclpy.exceptions import ParameterException

    return (ConfigError, ValueError, ParameterException, np.linalg.LinAlgError, ArithmeticError)


def _print_help_if_asked(args: Sequence[str] | None, name: str | None) -> bool:
    """``node_help.print_help_if_asked``. Looked up by name at run time, like ``__main__``'s
    executables: node_help reads the Param tables of the node modules, which import this one."""
    import importlib

    return importlib.import_module(f"{__package__}.node_help").print_help_if_asked(args, name)


#: The environment variables Fast DDS reads its XML profile file from (the first is the current name)
PROFILE_VARIABLES = ("FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")


#: Whether this process's participant ignores its own endpoints (config/fastdds_intra.xml)
_LOCAL_IGNORED = False


def local_endpoints_ignored() -> bool:
    """Whether :func:`middleware_profile` gave this process the in-process transport's profile:
    its DDS endpoints do not match each other (every in-process message goes over the bus)."""
    return _LOCAL_IGNORED


def ordinary_profile_for_children() -> None:
    """Once this process's participant exists (its first node): the processes it starts (the
    recorder, the visualizer) get the ordinary profile, not the in-process transport's (a
    recorder that ignored its own endpoints would never see its own ``diagnostics`` publisher
    matched, and never report itself ready)."""
    if _LOCAL_IGNORED:
        os.environ[PROFILE_VARIABLES[0]] = str(config_dir() / "fastdds.xml")


def middleware_profile(intra: bool = False) -> str:
    """The package's Fast DDS profile (config/fastdds.xml: reliable writers' heartbeat period;
    with ``intra``, config/fastdds_intra.xml: the same and a participant that ignores its own
    endpoints, for a composed graph with ``transport:=intra``) for this process, unless the user
    names a profile file of their own; the file in effect ("" when none). Called before
    ``rclpy.init`` (Fast DDS reads the file once, when the process's first node creates its participant)."""
    global _LOCAL_IGNORED
    for var in PROFILE_VARIABLES:
        if os.environ.get(var):
            return os.environ[var]
    path = config_dir() / ("fastdds_intra.xml" if intra else "fastdds.xml")
    if not path.is_file():
        return ""
    os.environ[PROFILE_VARIABLES[0]] = str(path)
    _LOCAL_IGNORED = intra
    return str(path)


def init_ros(args: Sequence[str] | None, name: str | None = None, intra: bool = False) -> bool:
    """rclpy.init with our own SIGINT/SIGTERM handling (the context stays up until the command
    is zeroed); False, with one line on stderr, for malformed ROS arguments or parameter file.
    ``-h``/``--help`` before ``--ros-args`` prints the parameters of the node ``name`` (default:
    the executable's) and exits 0 (SystemExit) before anything of ROS is created."""
    from rclpy.signals import SignalHandlerOptions

    if _print_help_if_asked(args, name):
        raise SystemExit(0)

    global _RENAMES_NODES
    from ..__main__ import enable_stack_dumps

    enable_stack_dumps()
    middleware_profile(intra)
    argv = ["pendulum_ros", *args] if args is not None else sys.argv
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - rcl's own error type: a malformed --params-file or --ros-args
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"error: bad ROS arguments or parameter file: {first}", file=sys.stderr)
        return False
    _RENAMES_NODES = any(rule in a for a in argv for rule in _NODE_RENAME_RULES)
    return True


def spin(
    nodes: Sequence[Node],
    stop: Callable[[], bool],
    until: Callable[[], bool] | None,
    realtime: RealtimeConfig | None = None,
) -> None:
    """Spin ``nodes`` until ``stop()`` (a signal) or ``until()``; nodes that need MessageInfo
    (the recorder) on a side executor, drained before returning. ``realtime`` is applied to
    this (the executor's) thread after the side executor's thread started, so that one stays
    below it like the DDS threads (rclpy.init and the nodes created them already); those other
    threads go to SCHED_BATCH first, in every process: their wake-ups (a DDS message, an
    acknowledgement, a heartbeat) then never preempt the executor's thread in the middle of a
    callback (msg_docs/realtime.md has the measurement)."""
    from .intra import bus_of

    executor = _main_executor()
    bus = bus_of(nodes[0].context) if nodes else None
    if bus is not None:
        bus.start(executor)  # the in-process transport's drains run on this executor from now on
    side = [n for n in nodes if getattr(n, "needs_message_info", False)]
    main_nodes = [n for n in nodes if n not in side]
    _one_diagnostics_timer(main_nodes)
    for n in main_nodes:
        executor.add_node(n)
    side_loop = _SideExecutor(side) if side else None
    batch_other_threads()  # this thread carries the process's callbacks, the others run below it
    if realtime is not None and realtime.enabled:
        enter_realtime(realtime)
    done = Future()
    later_below = _LaterThreadsBelow(bus is not None)
    _freeze_heap()

    def check() -> None:
        if bus is not None:
            bus.raise_failure()  # a node callback's exception in a drain task (nodes/intra.py)
        later_below.poll()
        if not done.done() and (stop() or (until is not None and until())):
            done.set_result(True)

    # the end of the run is checked by a timer, not after every callback: the executor stays in
    # its C++ loop between callbacks (about 15 % less CPU per lockstep sample, bench)
    watcher = create_timer(main_nodes[0], END_CHECK_PERIOD, check) if main_nodes else None
    try:
        executor.spin_until_future_complete(done, timeout_sec=0.005)  # starts the executor's timer thread
        later_below.poll()
        while rclpy.ok() and not done.done():
            executor.spin_until_future_complete(done, timeout_sec=0.5)  # the check's timer ends it sooner
            check()
        if watcher is not None:
            main_nodes[0].destroy_timer(watcher)
        if until is not None and until() and not stop():
            _deliver_in_flight(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if side_loop is not None:
            side_loop.drain()
            side_loop.stop()
        # the executor lets go of the nodes (and stops its timer threads) before they are destroyed
        executor.shutdown(timeout_sec=1.0)


def _deliver_in_flight(executor, limit: float = 0.3) -> None:
    """End of run: deliver what is still in flight (e.g. to the recorder) before closing."""
    end = time.monotonic() + limit
    while rclpy.ok() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)


def _freeze_heap() -> None:
    """Before the loop: one full collection, then what survives (the imports, the nodes, the
    designs) moved out of the collector's reach (``gc.freeze``), so a full collection during the
    run walks only what the run allocated. Measured on the recorded linear graph: the full
    collection that came at the end of the run took 59 ms without, 0.06 ms with it."""
    import gc

    gc.collect()
    gc.freeze()


class _LaterThreadsBelow:
    """Composed graph (``composed``): the threads the executor starts when it first spins (its timer
    thread) to SCHED_BATCH, like the process's other threads, while the loop's thread runs
    SCHED_OTHER (realtime.batch_threads_since): asked after a 5 ms first spin, then from the end-of-run
    check until they are found, at most 2 s. On SCHED_FIFO they keep the loop's priority, which
    they inherited: a woken thread of equal FIFO priority waits for a free CPU, it does not
    preempt the loop. A process of one node (the graph in 5 processes) keeps its timer thread at
    its loop's policy: there the CPUs are busy with the other processes' threads, which a batch
    timer thread cannot preempt at its deadline (rotary in 5 processes, ``bench --only multiproc``,
    4 alternating pairs of runs: fewer periods on time with it in each pair, by 0.05-0.10 %)."""

    def __init__(self, composed: bool) -> None:
        from ..realtime import in_force

        # built after enter_realtime: the loop's policy is final here
        fair = composed and in_force().policy == "OTHER"
        self.known: set[int] | None = thread_ids() if fair else None
        self.until = time.monotonic() + 2.0

    def poll(self) -> None:
        if self.known is not None and (time.monotonic() > self.until or batch_threads_since(self.known)):
            self.known = None


def enter_realtime(config: RealtimeConfig) -> None:
    """Apply ``config`` to the calling thread; one warning (logger ``realtime``) for what the OS
    refused (the run goes on), else one line saying what is in force."""
    global _REALTIME
    from rclpy.logging import get_logger

    from ..realtime import apply, in_force

    _REALTIME = config
    warnings = apply(config)
    logger = get_logger("realtime")
    if warnings:
        logger.warning("real time: " + " / ".join(warnings))
    else:
        logger.info(f"real time: loop thread {in_force().describe()}")


#: Where :func:`run_process` takes its real-time settings: a config, the name of the node whose
#: parameters (``REALTIME`` of nodes/parameters.py) give it, or None (off).
RealtimeSource = RealtimeConfig | str | None


def read_realtime(source: RealtimeSource, context=None) -> RealtimeConfig | None:
    """The config of ``source``; a node name is read (after rclpy.init) by a short-lived node of
    that name, as the node itself will see its parameters. ValueError naming a bad parameter."""
    if source is None or isinstance(source, RealtimeConfig):
        return source
    from .parameters import REALTIME, declare

    probe = Node(source, context=context, start_parameter_services=False, enable_rosout=False)
    try:
        return RealtimeConfig.from_parameters(declare(probe, REALTIME))
    finally:
        probe.destroy_node()


def run_process(
    build: Callable[[list[Node]], None],
    args: Sequence[str] | None = None,
    until: Callable[[], bool] | None = None,
    on_exit: Callable[[], None] | None = None,
    realtime: RealtimeSource = None,
    intra: bool = False,
) -> int:
    """rclpy.init with ``args`` (``intra``: the in-process transport's middleware profile,
    :func:`middleware_profile`), ``build(nodes)`` (appends the process's nodes as it creates
    them), spin them until Ctrl-C / SIGTERM or ``until()``, ``on_exit()``, destroy, shut down.

    ``realtime`` (:func:`read_realtime`, before ``build``): the loop thread's SCHED_FIFO
    priority, CPUs and memory locking, applied by :func:`spin`.
    Exits 0 at the end of the run (and after ``--help``: the parameters of the node ``realtime``
    names, nothing of ROS created), 2 on a bad configuration: a ConfigError, ValueError, rclpy
    ParameterException (a ``-p`` of the wrong type or out of its range) or LinAlgError (no
    design for these parameters) from ``build`` (or a bad real-time parameter) is one line on
    stderr, and the nodes built so far are destroyed before anything is published per sample.
    """
    if _print_help_if_asked(args, realtime if isinstance(realtime, str) else None):
        return 0
    if not init_ros(args, intra=intra):
        return 2
    nodes: list[Node] = []
    stopped = [False]

    def on_term(_sig, _frame):
        stopped[0] = True

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, on_term)
    rc = 0
    try:
        try:
            config = read_realtime(realtime)
            build(nodes)
        except _setup_errors() as exc:
            print(f"error: {setup_error(exc)}", file=sys.stderr)
            rc = 2
            return rc
        spin(nodes, lambda: stopped[0], until, config)
        return rc
    finally:
        if on_exit is not None:
            try:
                on_exit()
            except Exception:  # noqa: BLE001 - best effort on the way out
                pass
        with teardown_deadline(rc):
            wait_for_acks(nodes)
            for n in nodes:
                n.destroy_node()
            if rclpy.ok():
                rclpy.shutdown()


#: Seconds the ROS teardown of a process (acks, node destruction, rclpy.shutdown) may take
#: before the process exits without it; a C watchdog ends it ``TEARDOWN_HARD`` s later still
TEARDOWN_DEADLINE = 10.0
TEARDOWN_HARD = 5.0


@contextlib.contextmanager
def teardown_deadline(rc: int, deadline: float = TEARDOWN_DEADLINE, hard: float = TEARDOWN_HARD):
    """Bound the middleware's teardown, which comes after the motor is at u = 0, the report is
    printed and a bag is closed: past ``deadline`` s, one warning and every thread's stack on
    stderr, then exit ``rc`` (the run's own result). A teardown stuck while holding the GIL
    (which that Python timer needs) is ended ``hard`` s later by faulthandler's C thread:
    stacks, exit 1."""
    import faulthandler
    import threading

    def give_up() -> None:
        print(f"warning: the ROS teardown did not end within {deadline:g} s; exiting without it", file=sys.stderr)
        faulthandler.dump_traceback(all_threads=True)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)

    timer = threading.Timer(deadline, give_up)
    timer.daemon = True
    timer.start()
    faulthandler.dump_traceback_later(deadline + hard, exit=True)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()
        timer.cancel()


def wait_for_acks(nodes: Sequence[Node], budget: float = 1.0) -> None:
    """Before the nodes go: wait (at most ``budget`` s in all) until every reliable reader has
    acknowledged what they published, so the last messages of a run (the supervisor's u = 0,
    the driver's "finished") reach a recorder in another process that is a little behind,
    instead of dying with the writer."""
    from rclpy.duration import Duration

    end = time.monotonic() + budget
    for n in nodes:
        for pub in list(n.publishers):
            left = end - time.monotonic()
            if left <= 0:
                return
            try:
                pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
            except Exception:  # noqa: BLE001 - best effort on the way out (a destroyed context)
                return


def run_nodes(
    factories: Sequence[Callable[[], Node]],
    args: Sequence[str] | None = None,
    until: Callable[[], bool] | None = None,
    on_exit: Callable[[], None] | None = None,
    realtime: RealtimeSource = None,
) -> int:
    """Create the nodes of ``factories`` in one process and spin them (:func:`run_process`)."""

    def build(nodes: list[Node]) -> None:
        for make in factories:
            nodes.append(make())

    return run_process(build, args, until, on_exit, realtime)


def run_node(
    factory: Callable[[], Node],
    args: Sequence[str] | None = None,
    until: Callable[[Node], bool] | None = None,
    on_exit: Callable[[Node], None] | None = None,
    realtime: RealtimeSource = None,
) -> int:
    """One node in its own process (:func:`run_nodes`); ``until`` and ``on_exit`` get the node."""
    built: list[Node] = []

    def make() -> Node:
        built.append(factory())
        return built[0]

    return run_nodes(
        [make],
        args,
        until=(lambda: bool(built) and until(built[0])) if until is not None else None,
        on_exit=(lambda: built and on_exit(built[0])) if on_exit is not None else None,
        realtime=realtime,
    )
