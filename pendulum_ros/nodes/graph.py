"""The composed graph: which nodes one process runs, built from node factories.

``python -m pendulum_ros supervisor [--ros-args ...]`` runs the whole graph in one process::

    estimator, lqr_controller, dynamic_controller, supervisor, driver

or, with ``standalone:=true``, the supervisor alone against nodes started as separate processes.
With ``record:=DIR`` a recorder records the run: by default in a process of its own
(:mod:`~pendulum_ros.nodes.recorder_process`: same ROS arguments, lower priority), started
before the nodes and discovered before the driver is created (and, before the first sample,
matched to every convenience publisher on the writer's side too), and stopped (SIGINT, SIGKILL
after a grace) once the graph has ended, before the graph's publishers go (so it drains all
they sent, the closing u = 0 too); its exit
status is the graph's when the graph itself succeeded. A recording that fails during the run
(the recorder process exits, or the in-process recorder cannot write) stops the run
(``on_record_failure:=stop``, the default: the driver stops the motor, the supervisor sends
u = 0, exit 1) or lets it go on unrecorded (``continue``; exit 1 at the end all the same).
A lockstep driver waits for its recorder (``record_gate``, recorder_gate.py), so the graph
never outruns its recorder. With ``record_in_process:=true`` the recorder is the first node
of this process instead (on a side executor; it shares the loop's GIL). ``visualize:=true``
starts the Foxglove visualizer beside the graph, a process of its own (msg_docs/visualizer.md).
The choice comes from the supervisor's own parameters, read by rclpy from the same
arguments (``-p``, ``--params-file``, node-scoped or ``/**`` sections alike): a short-lived
node named ``supervisor`` reads ``standalone`` and ``record`` before the graph is built.

Every factory is a plain callable returning a node, so a caller can put its own in a role:
the bench runs the graph with a measuring driver (``run_graph(args, driver=...)``), the
tests run it as users do. The run ends when the supervisor's run ends or the driver's
``duration`` is over (then the supervisor ends its run too); on the way out the driver
stops the motor and both print their reports, and the supervisor sends u = 0.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from typing import Callable, Sequence

from rclpy.node import Node

from ..analysis.bag import start_problem
from ..analysis.recording import RECORDED
from .common import local_endpoints_ignored, ordinary_profile_for_children, run_process
from .feed import ACK_TIMEOUT, RecordFeed
from .intra import bus_of
from .outputs import wait_matched
from .parameters import COMPOSITION, declare
from .recorder_process import RecorderProcess, RecorderRefused

NodeFactory = Callable[[], Node]

#: Wall seconds the graph waits before the first sample for its recorder to be matched on every convenience topic
MATCH_LIMIT = 10.0
#: Wall seconds the graph waits at the end of a run for a recorder (its own or any in the
#: namespace that reports ``recorder/progress``) to write the last sample
DRAIN_LIMIT = 10.0


@dataclass(frozen=True)
class Composition:
    """What the supervisor's parameters ask this process to run."""

    standalone: bool = False
    record: str = ""
    record_in_process: bool = False
    on_record_failure: str = "stop"  # stop | continue (msg_docs/recorder.md)
    visualize: bool = False  # a visualizer process beside the graph (msg_docs/visualizer.md)
    visualize_port: int = 8765
    transport: str = "intra"  # intra | dds: the composed nodes' messages in process (nodes/intra.py) or over DDS

    @property
    def recorder_process(self) -> bool:
        """Whether a recorder process goes with this process's graph."""
        return bool(self.record) and not self.standalone and not self.record_in_process


def read_composition(context=None) -> Composition:
    """``standalone`` and ``record`` as the supervisor will see them (after rclpy.init)."""
    probe = Node("supervisor", context=context, start_parameter_services=False, enable_rosout=False)
    try:
        return Composition(**declare(probe, COMPOSITION))
    finally:
        probe.destroy_node()


def refuse_one_name_for_all(context=None) -> None:
    """Every role's live name (nodes/common.py ``live_node_name``), and ValueError for a node-name
    remap that applies to every node (``-r __node:=rig``): the composed nodes would all have one
    name. A rule for one node (``-r driver:__node:=rig_driver``) renames that node only (rcl),
    and its inputs expect it under that name (nodes/exclusive.py)."""
    from .common import live_node_name

    roles = ("estimator", "lqr_controller", "dynamic_controller", "supervisor", "driver")
    names = {live_node_name(context, role) for role in roles}  # asked now, before any node of the graph exists
    if len(names) == 1:
        (name,) = names
        raise ValueError(
            f"-r __node:={name} would give every node of the composed graph the name {name!r}; "
            "rename one node with -r ROLE:__node:=NAME (e.g. -r driver:__node:=rig_driver)"
        )


def factories(composition: Composition, driver: NodeFactory | None = None) -> list[tuple[str, NodeFactory]]:
    """(role, factory) in creation order for ``composition``; ``driver`` replaces the driver's."""
    from .supervisor import SupervisorNode

    if composition.standalone:
        return [("supervisor", SupervisorNode)]
    from .controllers import DynamicControllerNode, LqrControllerNode
    from .driver import DriverNode
    from .estimator import EstimatorNode

    roles: list[tuple[str, NodeFactory]] = []
    if composition.record and composition.record_in_process:
        from .recorder import RecorderNode

        roles.append(("recorder", RecorderNode))
    roles += [
        ("estimator", EstimatorNode),
        ("lqr_controller", LqrControllerNode),
        ("dynamic_controller", DynamicControllerNode),
        ("supervisor", SupervisorNode),
        ("driver", _gated(driver or DriverNode) if composition.record else driver or DriverNode),
    ]
    return roles


def _gated(make: Callable[..., Node]) -> NodeFactory:
    """The driver's factory with ``record_gate`` set: in lockstep it waits for the recorder."""
    from rclpy.parameter import Parameter

    from .recorder_gate import COMPOSED_GATE

    return lambda: make(parameter_overrides=[Parameter("record_gate", value=COMPOSED_GATE)])


#: The environment variable that, set, chooses the composed graph's transport over the parameter (tests, bench)
TRANSPORT_VARIABLE = "PENDULUM_ROS_TRANSPORT"
#: The environment variable that chooses how the in-process transport's drains run (nodes/intra.py DRIVES)
DRIVE_VARIABLE = "PENDULUM_ROS_INTRA_DRIVE"
#: ... and how many messages one drain delivers at most (nodes/intra.py BATCH)
BATCH_VARIABLE = "PENDULUM_ROS_INTRA_BATCH"


def transport(comp: Composition) -> str:
    """``dds`` or ``intra``: $PENDULUM_ROS_TRANSPORT when set, else the ``transport`` parameter."""
    chosen = os.environ.get(TRANSPORT_VARIABLE) or comp.transport
    if chosen not in ("dds", "intra"):
        raise ValueError(f"{TRANSPORT_VARIABLE} must be dds or intra, got {chosen!r}")
    return chosen


def _profile_fits(comp: Composition) -> bool:
    """Whether ``comp`` runs on the in-process transport with every node of the loop in this
    process and no recorder in it: the case for config/fastdds_intra.xml (its own endpoints ignored)."""
    return transport(comp) == "intra" and not comp.standalone and not (comp.record and comp.record_in_process)


def in_process_profile(args: Sequence[str]) -> bool:
    """Whether this process's participant should ignore its own endpoints (config/fastdds_intra.xml),
    read from its ROS arguments before ``rclpy.init`` creates it (nodes/preparse.py): the composed
    graph on the in-process transport (the default). Otherwise the ordinary profile; a graph on
    the in-process transport then drops the DDS copies of its own messages instead."""
    from .preparse import parameters_before_init

    names = ("transport", "standalone", "record", "record_in_process")
    given = {**vars(Composition()), **parameters_before_init(args, "supervisor", names)}
    try:
        return _profile_fits(Composition(**{k: given[k] for k in names}))
    except ValueError:  # a bad transport: the node says so in one line
        return False


def open_feed(context=None) -> RecordFeed:
    """The recorder feed of this process's bus, on a node of its own created before the others
    (their publishers register with it as they are made)."""
    import rclpy

    from .intra import bus_of

    node = Node("recorder_feed", context=context, start_parameter_services=False, enable_rosout=False)
    feed = RecordFeed(node)
    bus_of(context or rclpy.get_default_context()).feed = feed
    return feed


def use_bus(context=None, off: bool = False) -> None:
    """``transport:=intra``: the nodes created from now on in this process's context talk over
    its bus (nodes/intra.py), told whether the process's own DDS endpoints are ignored
    (config/fastdds_intra.xml; never with a recorder in the process: :func:`in_process_profile`)."""
    import rclpy

    from .common import local_endpoints_ignored
    from .intra import activate, deactivate

    if off:
        deactivate(context or rclpy.get_default_context())
        return
    batch = int(os.environ.get(BATCH_VARIABLE, "0") or 0) or None
    ignored = local_endpoints_ignored()
    activate(context or rclpy.get_default_context(), os.environ.get(DRIVE_VARIABLE, "inline"), batch, ignored)


class Graph:
    """The nodes of this process by role, and the end-of-run rules between them."""

    def __init__(self, driver: NodeFactory | None = None, ros_args: Sequence[str] = ()) -> None:
        self.driver_factory = driver
        self.ros_args = list(ros_args)
        self.nodes: dict[str, Node] = {}
        self.recorder: RecorderProcess | None = None
        self.feed: RecordFeed | None = None  # with a recorder process and the in-process transport
        self.visualizer = None  # VisualizerProcess with visualize:=true
        self.composition = Composition()
        self.failure = ""  # why the run stopped early
        self.record_failure = ""  # why the recording stopped early (the run too, unless on_record_failure:=continue)
        self._drain_deadline: float | None = None
        self._drain_given_up = False
        self.recorder_rc: int | None = None  # once on_exit stopped the recorder process

    def build(self, built: list[Node]) -> None:
        """Create every node of the composition (``built`` collects them for clean-up); with a
        recorder process, start it first and create the driver once it is discovered."""
        self.composition = comp = read_composition()  # its node created this process's participant
        ordinary_profile_for_children()
        if not comp.standalone:
            refuse_one_name_for_all()
        if comp.recorder_process:
            # what the recorder would refuse (exists, read-only), said before anything runs; its
            # free-space minimum (min_free_mb) is its own: it refuses in one line, before the driver
            problem = start_problem(comp.record, 0.0)
            if problem:
                raise ValueError(problem)
            self.recorder = RecorderProcess(self.ros_args, comp.record, feed=transport(comp) == "intra")
        if comp.visualize and not comp.standalone:
            from .visualizer import VisualizerProcess

            self.visualizer = VisualizerProcess(self.ros_args, comp.visualize_port)
        if local_endpoints_ignored() and not _profile_fits(comp):
            raise ValueError(
                "this process's middleware profile (chosen before rclpy.init from the arguments: the in-process "
                "transport's) does not fit the supervisor's transport, standalone and record_in_process as read "
                f"by its node; say which with {TRANSPORT_VARIABLE}=dds or =intra in the environment"
            )
        if transport(comp) == "intra" and not comp.standalone:
            use_bus()
            if self.recorder is not None:  # its recorder takes the messages in batches (nodes/feed.py)
                self.feed = open_feed()
                built.append(self.feed.node)
        else:
            use_bus(off=True)  # a context reused (rclpy's default one) keeps no bus of an earlier graph
        for role, make in factories(comp, self.driver_factory):
            if role == "driver" and self.recorder is not None:
                self._wait_for_recorder()
            node = make()
            built.append(node)
            self.nodes[role] = node
        if comp.record and not comp.standalone and self.feed is None:
            # before the first sample: every convenience topic the recorder takes has it matched
            # on the writer's side too (else its first samples would not be published at all)
            missing = wait_matched(self.nodes.values(), RECORDED, MATCH_LIMIT)
            if missing:
                print(f"warning: no recorder matched on {', '.join(missing)} after {MATCH_LIMIT:g} s", file=sys.stderr)

    def _wait_for_recorder(self) -> None:
        """Before the driver: the recorder process is discovered and, with a feed, has
        acknowledged the feed's publisher table (RuntimeError when not)."""
        try:
            self.recorder.wait_discovered(self.nodes["supervisor"])
        except RecorderRefused:
            self.nodes.clear()  # no run: no reports on the way out
            raise
        problem = self.feed.handshake() if self.feed is not None else ""
        if problem:
            raise RuntimeError(f"{problem} within {ACK_TIMEOUT:g} s")

    def finished(self) -> bool:
        if not self.record_failure:
            self._react_to_record_failure()
        if self.failure:
            return True
        sup, drv = self.nodes.get("supervisor"), self.nodes.get("driver")
        if sup is not None and drv is not None and drv.finished:
            sup.end_run()
        done = bool(sup is not None and sup.finished)
        return done and self._recorder_caught_up(drv)

    def _record_failed(self) -> str:
        """Why this graph's recording stopped during the run ("" while it goes on): its recorder
        process exited, or the in-process recorder failed to write."""
        if self.recorder is not None and self.recorder.exited() is not None:
            return f"the recorder exited with status {self.recorder.exited()} during the run"
        in_process = self.nodes.get("recorder")
        return "the recorder failed during the run (its ERROR line)" if getattr(in_process, "failure", "") else ""

    def _react_to_record_failure(self) -> None:
        """``on_record_failure``: stop (the run ends now; on the way out the driver stops the
        motor and the supervisor sends u = 0) or continue unrecorded; one line either way."""
        why = self._record_failed()
        if not why:
            return
        self.record_failure = why
        if self.composition.on_record_failure == "continue":
            print(f"warning: {why}: the run goes on unrecorded (on_record_failure:=continue)", file=sys.stderr)
            gate = getattr(self.nodes.get("driver"), "record_gate", None)
            if gate is not None:  # a lockstep driver waits for that recorder no more
                gate.gate.gave_up = True
            return
        self.failure = why
        print(f"error: {why}: the run stops, u = 0 (on_record_failure:=stop)", file=sys.stderr)

    def _recorder_caught_up(self, drv: Node | None) -> bool:
        """At the end of a run: True once the recorder (this graph's process, or any other that
        reports progress in the namespace, gate or none) has written the run's last sample, at
        most ``DRAIN_LIMIT`` s; a recorder still behind then is named with how far it got."""
        gate = getattr(drv, "record_gate", None)
        if gate is None or self._drain_given_up or self.record_failure or gate.drained():
            return True
        now = time.monotonic()
        if self._drain_deadline is None:
            self._drain_deadline = now + DRAIN_LIMIT
            print(f"run over; waiting for the recorder to write the last sample ({gate.behind()})", file=sys.stderr)
        if now < self._drain_deadline:
            return False
        self._drain_given_up = True
        print(
            f"warning: the recorder had not written the last sample {DRAIN_LIMIT:g} s after the run "
            f"({gate.behind()}): its bag misses the rest",
            file=sys.stderr,
        )
        return True

    def on_exit(self) -> None:
        if self.visualizer is not None:
            self.visualizer.stop()
        drv, sup = self.nodes.get("driver"), self.nodes.get("supervisor")
        if drv is not None:
            drv.stop_motor()
            print(drv.report())
        if sup is not None:
            print(sup.report())
            sup.zero_command()
            bus = bus_of(sup.context)
            if bus is not None:  # what a drain that will not run any more put off (nodes/intra.py)
                bus.flush()
            if self.feed is not None:
                self.feed.send()
        if self.recorder is not None and sup is not None:  # the graph ran (not refused while built)
            # while this process's publishers still exist: the recorder drains what they sent
            # (the last answers, the u = 0 just sent) before they go; once they are destroyed,
            # what a loaded recorder had not fetched would be lost without a sequence gap to count
            self.recorder_rc = self.recorder.stop(quiet=bool(self.record_failure))


def run_graph(argv: Sequence[str] | None = None, *, driver: NodeFactory | None = None) -> int:
    """Run the supervisor's graph in this process (exit 0 at the end of the run, 2 on bad input,
    also a bag its recorder refused to start, 1 when the recording failed during the run)."""
    args = list(sys.argv[1:] if argv is None else argv)
    graph = Graph(driver, args)
    rc = 1
    try:
        # the middleware profile is chosen before rclpy.init creates the participant, from the
        # arguments as rcl will read them; the node checks its own reading against it
        intra = in_process_profile(args)
        rc = run_process(
            graph.build, args, until=graph.finished, on_exit=graph.on_exit, realtime="supervisor", intra=intra
        )
    except RecorderRefused as exc:  # it said why in one line; nothing ran
        rc = exc.status
    except RuntimeError as exc:  # the recorder process did not come up
        print(f"error: {exc}", file=sys.stderr)
        rc = 1
    finally:
        recorder_rc = graph.recorder_rc
        if recorder_rc is None:
            # a status the graph has reported already (or the recorder's own refusal) is not repeated
            quiet = bool(graph.record_failure) or rc != 0
            recorder_rc = graph.recorder.stop(quiet=quiet) if graph.recorder is not None else 0
    if rc:
        return rc
    failed = recorder_rc or graph.failure or graph.record_failure
    return recorder_rc if recorder_rc > 0 else (1 if failed else 0)
