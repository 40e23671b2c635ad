"""driver: the rig's I/O at its sample period, the last line before the motor.

Publishes ``joint_states`` (measured positions; ``effort[0]`` is the u held over
the sample that ended at this measurement), ``driver/status`` and ``diagnostics``,
and, while someone subscribes, ``sim/ground_truth`` (sim backend) and, in lockstep,
``clock``; every message as serialized bytes (``conversions``). Applies the
latest valid ``command_stamped`` (the supervisor's u, stamped with the sample it
answers) through the safety layer (core: ``DriverSafety``): non-finite,
out-of-range and stale commands are rejected and counted, u = 0 when no
valid command came for ``watchdog_periods`` samples, while the e-stop is
latched (``driver/estop`` service, travel limit, backend error, exception)
and, with ``require_homing``, until ``driver/home``. ``driver/reset`` clears
the e-stop once the rig is back inside its travel range.

Two ways to run (parameter ``lockstep``):
- real time: a wall-clock timer at the sample period;
- lockstep: publishes sample k, waits until the graph's command for it arrives
  (or ``lockstep_timeout`` wall seconds pass: counted, u = 0), then steps the
  backend: deterministic and faster than real time. Sample 0 goes out once the
  graph can answer: ``start_readers`` readers of ``joint_states``, an estimator up
  and a command publisher matched to our subscription (not merely seen in the
  graph: a first command sent before the match completes is lost, and lockstep
  would then wait ``lockstep_timeout`` for it), and a recorder in the graph, if any,
  reported that it is ready (nodes/recorder_gate.py).

Stale commands (core: ``CommandLedger``): the stamp names the sample a command
answers, and the driver remembers when (wall clock) it published each recent
sample. In real time a command is applied only if that sample went out at most
twice the watchdog ago, and a held command expires by the same rule: a driver
that was itself frozen (or a graph that answers from a backlog) never resumes
with an answer to a sample from before the freeze, in whatever order the backlog
arrives. In lockstep only the answer to the sample now pending advances the rig:
a late answer to a sample that already timed out is dropped, not paired with the next.

Every rule lives in ``pendulum_ros.loop.driver``; this node converts, calls and
publishes. A :class:`DriverProbe` (the bench's) may watch it from inside.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any, Callable, Protocol, Sequence

from builtin_interfaces.msg import Time
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from .. import topics
from ..loop.driver import (
    CommandLedger,
    DriverSafety,
    GuardedRig,
    diagnostic_values,
    report_text,
    run_over,
    status_level,
    status_text,
)
from ..loop.inputs import UNNAMED
from ..params import RigParams
from ..rig_io.backends import BACKENDS, make_backend
from .common import PUBLISH_QOS, SAMPLE_QOS, STATE_QOS, Health, create_timer, run_node
from .conversions import (
    BadMessage,
    command_layout,
    command_stamped_from_cdr,
    encode_string,
    encode_time,
    measurement_layout,
    truth_layout,
)
from .exclusive import ExclusiveSubscription
from .intra import bus_of, rematch
from .outputs import OnDemand, sample_publisher
from .parameters import Param, declare, watch
from .recorder_gate import DriverRecorderGate
from .rig_parameters import declare_rig

#: Declared first: the default of ``require_homing`` depends on it.
BACKEND = Param("backend", "sim", "rig I/O backend", choices=BACKENDS)


COMMANDER = Param(
    "commander",
    "supervisor",
    "the one node in this namespace whose command_stamped is applied; any other publisher on it "
    "latches the e-stop (msg_docs/graph.md, exclusive inputs)",
)


def _at_least_one(value: Any) -> str:
    return "" if value >= 1 else f"must be an integer >= 1, got {value!r}"


def driver_params(rig: RigParams, backend: str) -> tuple[Param, ...]:
    """The driver's parameters after :data:`BACKEND` (defaults from the rig and the backend)."""
    dt = rig.sample_period
    return (
        Param("device", "/dev/ttyACM0", "serial: the bridge's device file"),
        Param("baud", 1_000_000, "serial: baud rate", unit="bit/s"),
        Param(
            "serial_timeout",
            0.0,
            "serial: wall time to wait for the bridge's reply; 0: one period + 2 ms",
            "s",
            0.0,
            1.0,
        ),
        Param("lockstep", False, "step the backend only when the graph answered"),
        Param(
            "lockstep_timeout",
            10.0,
            "wall time to wait for an answer in lockstep (more than the supervisor's controller_timeout)",
            "s",
            0.001,
            60.0,
            writable=True,
        ),
        Param(
            "watchdog_periods",
            max(3, math.ceil(0.01 / dt - 1e-9)),
            "u = 0 after this many samples without a valid command (>= 1; default: 10 ms, at least 3 samples)",
            unit="samples",
            check=_at_least_one,
        ),
        Param(
            "travel_margin",
            0.1 * rig.travel_limit,
            "the e-stop latches this far inside travel_limit",
            "m" if rig.system == "linear" else "rad",
            0.0,
            1e3,
        ),
        Param(
            "require_homing",
            rig.system == "linear" and backend != "sim",
            "hold u = 0 until driver/home (default: linear rig on hardware)",
        ),
        Param("initial_angle", 0.0, "sim: initial pendulum angle", "rad", -10.0, 10.0),
        Param("seed", 0, "sim: noise seed (an integer; dimensionless)", unit="1"),
        Param(
            "start_readers",
            1,
            "lockstep: sample 0 waits until this many joint_states readers are matched (the estimator is one; "
            "the supervisor, a recorder and a test observer are others)",
            unit="readers",
            low=1,
            high=100,
        ),
        Param("duration", 0.0, "stop after this much rig time; 0: run until stopped", "s", 0.0, 1e6),
        COMMANDER,
    )


@dataclass(frozen=True)
class DriverConfig:
    """The driver's parameters (table: :func:`driver_params`; msg_docs/driver.md).

    Only ``lockstep_timeout`` changes at run time (the node replaces its config).
    """

    backend: str  #: sim or serial
    device: str  #: serial: device file
    baud: int  #: serial: baud rate
    serial_timeout: float  #: serial: reply timeout [s]; 0: one period + 2 ms
    lockstep: bool  #: step only when the graph answered (sim only)
    lockstep_timeout: float  #: wall time to wait for an answer in lockstep [s]
    watchdog_periods: int  #: u = 0 after this many samples without a valid command
    travel_margin: float  #: e-stop this far inside travel_limit [m or rad]
    require_homing: bool  #: u = 0 until driver/home
    initial_angle: float  #: sim: initial pendulum angle [rad]
    seed: int  #: sim: noise seed
    start_readers: int  #: lockstep: joint_states readers to wait for before sample 0
    duration: float  #: run length in rig time [s]; 0: until stopped
    commander: str  #: the node (in this namespace) whose commands alone are applied

    def __post_init__(self) -> None:
        if self.lockstep and self.backend != "sim":
            raise ValueError(
                f"parameter 'lockstep': needs backend sim (a real rig runs in real time), got backend {self.backend!r}"
            )

    def safety_options(self) -> dict[str, Any]:
        """What :class:`~pendulum_ros.loop.driver.DriverSafety` takes besides the rig."""
        return dict(
            watchdog_periods=self.watchdog_periods, margin=float(self.travel_margin), require_homing=self.require_homing
        )

    def describe(self, rig: RigParams, soft_limit: float) -> str:
        """The driver's start-up line."""
        return (
            f"{rig.system} rig, backend {self.backend}, {'lockstep' if self.lockstep else 'real time'}, "
            f"sample period {rig.sample_period * 1e3:g} ms, watchdog {self.watchdog_periods} samples, "
            f"soft travel limit +-{soft_limit:g}" + (", waiting for driver/home" if self.require_homing else "")
        )

    def backend_options(self) -> dict[str, Any]:
        """What :func:`~pendulum_ros.rig_io.backends.make_backend` takes besides the name."""
        return dict(
            initial_angle=self.initial_angle,
            seed=self.seed,
            device=self.device,
            baud=self.baud,
            timeout=self.serial_timeout,
        )


class DriverProbe(Protocol):
    """Hooks that watch a :class:`DriverNode` from inside (the bench's ``BenchProbe``).

    Each runs inside the driver's callback, so it must be cheap; without a probe each hook
    costs the driver one ``is None`` test.
    """

    def attach(self, node: DriverNode) -> None:
        """Once, at the end of the driver's construction (it may declare parameters on ``node``)."""

    def on_publish(self) -> None:
        """Sample ``node.k`` is about to go out."""

    def on_command(self) -> None:
        """A ``command_stamped`` message arrived (before it is parsed or judged)."""

    def allow_tick(self) -> bool:
        """Real time, each tick of a running driver: False skips it (the probe may set ``node.finished``)."""
        ...

    def on_start(self) -> None:
        """Lockstep: sample 0 went out (the graph is matched)."""

    def on_advance(self) -> None:
        """A step is over: its sample published, or the run finished (or the backend failed)."""

    def on_report(self) -> None:
        """The driver's exit report is being made."""


def _trigger(request: Callable[[], tuple[bool, str]], then: Callable[[], None]) -> Callable:
    """A std_srvs/Trigger service callback: ``request()`` gives (success, message); then ``then()``."""

    def serve(_req, resp):
        resp.success, resp.message = request()
        then()
        return resp

    return serve


def _command_input(node: DriverNode) -> ExclusiveSubscription:
    """``command_stamped`` from the commander alone: any other publisher on it latches the
    e-stop, with a reason naming it, before any of its commands is applied (``loop.inputs``)."""

    def violation(reason: str) -> None:
        if UNNAMED in node.safety.estop_reason and topics.COMMAND_STAMPED in node.safety.estop_reason:
            node.safety.refine(reason)  # the graph has named the second publisher since
        node.safety.estop(reason)
        node._update_status()

    return ExclusiveSubscription(
        node,
        JointState,
        topics.COMMAND_STAMPED,
        node._on_command,
        SAMPLE_QOS,
        expected=node.config.commander,
        on_violation=violation,
        on_unused=node.safety.foreign,
        flow=lambda: node.safety.latched,  # e-stopped: u = 0 whatever it says, lockstep keeps stepping
    )


def _health(node: DriverNode) -> Health:
    """Diagnostics: the safety's level and status, WARN in a second with watchdog trips or late answers."""
    return Health(
        node,
        node.dt,
        lambda: diagnostic_values(
            node.io, node.out.status, node.lockstep_timeouts, node.out.js.get_subscription_count()
        ),
        lambda: (status_level(node.io), node.out.status),
        hardware_id=f"{node.rig.system}/{node.config.backend}",  # the rig and what drives it
        trips=lambda: _trips(node),
    )


def _trips(node: DriverNode) -> dict:
    """Trouble counters that put the diagnostics at WARN while they grow (late answers only in real time)."""
    late = {} if node.config.lockstep else {"late_answers": node.health.stats.late}
    return {"watchdog_trips": node.safety.counters.watchdog_trips, "lockstep_timeouts": node.lockstep_timeouts, **late}


def _reset_then(node: DriverNode) -> Callable[[], tuple[bool, str]]:
    """driver/reset: the command input is looked at afresh, then the e-stop clears (travel permitting)."""

    def request() -> tuple[bool, str]:
        node.cmd_in.reset()
        return node.io.reset()

    return request


class DriverOutputs:
    """The driver's publishers: one sample out (``joint_states``; ``sim/ground_truth`` and, in
    lockstep, ``clock`` while someone subscribes), serialized by fixed layouts, and
    ``driver/status`` when its text changes."""

    def __init__(self, node: Node, names: list[str], lockstep: bool) -> None:
        self.names = names
        self.js_layout, self.truth_layout = measurement_layout(names), truth_layout(names)
        self.js = sample_publisher(node, JointState, topics.JOINT_STATES, PUBLISH_QOS)
        self.truth = OnDemand(node, JointState, topics.GROUND_TRUTH, PUBLISH_QOS)
        self.clock = OnDemand(node, Clock, "clock", PUBLISH_QOS) if lockstep else None
        self.status_pub = sample_publisher(node, String, topics.DRIVER_STATUS, STATE_QOS, latched=True)
        self.epoch_pub = sample_publisher(node, Time, topics.DRIVER_EPOCH, STATE_QOS, latched=True)
        self.status = ""

    def epoch(self, stamp: int) -> None:
        """``driver/epoch`` (latched): the stamp of the run's start [ns] (0 in lockstep)."""
        self.epoch_pub.publish(encode_time(stamp))

    def sample(self, stamp: int, measured: tuple[float, float], u_held: float, truth) -> None:
        """Sample stamped ``stamp`` [ns]: the positions, the u held over it, the true state if known."""
        if self.clock is not None and self.clock.wanted():
            self.clock.publish(encode_time(stamp))
        self.js.publish(self.js_layout.encode(stamp, measured, (), (u_held, 0.0)))
        if truth is not None and self.truth.wanted():
            self.truth.publish(self.truth_layout.encode(stamp, (truth[1], truth[3]), (truth[0], truth[2])))

    def set_status(self, text: str) -> None:
        if text != self.status:
            self.status = text
            self.status_pub.publish(encode_string(text))


class DriverNode(Node):
    """The ``driver`` node: backend I/O and messages around the core rules of ``loop.driver``."""

    def __init__(self, probe: DriverProbe | None = None, **kwargs) -> None:
        super().__init__("driver", **kwargs)
        self.probe = probe
        self._declare()
        self._make_core()
        self._make_interface()
        self.io.read_initial()
        self._update_status()
        self._start_timers()
        if probe is not None:
            probe.attach(self)

    def _declare(self) -> None:
        self.rig = declare_rig(self)
        values = declare(self, (BACKEND,))
        rows = driver_params(self.rig, values["backend"])
        self.config = DriverConfig(**values, **declare(self, rows))
        watch(self, [p for p in rows if p.writable], lambda changes: self._set_config(**changes))

    def _set_config(self, **changes: Any) -> None:
        self.config = replace(self.config, **changes)

    def _make_core(self) -> None:
        c, rig = self.config, self.rig
        self.safety = DriverSafety(rig, **c.safety_options())
        self.backend = make_backend(c.backend, rig, **c.backend_options())
        self.dt = dt = rig.sample_period
        self.io = GuardedRig(self.backend, self.safety, dt, self.get_logger(), self._update_status)
        self.lag, self.record_gate = self.io.lag, DriverRecorderGate.of(self)  # lockstep: waits for a recorder
        # twice the watchdog: a late tick alone does not trip it
        self.ledger = CommandLedger(dt, self.lag, 2 * c.watchdog_periods * dt, c.lockstep)
        self.lockstep_timeouts, self.finished, self._ready = 0, False, False

    def _make_interface(self) -> None:
        self.out = DriverOutputs(self, list(self.rig.joints), self.config.lockstep)
        self.cmd_layout = command_layout(self.rig.joints[0])  # its input serialized (raw), parsed by this layout
        self.cmd_in = _command_input(self)
        for name, request in (("estop", self.io.estop), ("reset", _reset_then(self)), ("home", self.io.home)):
            self.create_service(Trigger, f"driver/{name}", _trigger(request, then=self._update_status))
        self.health = _health(self)
        if self.config.lockstep:
            self.out.epoch(0)  # simulation time from 0

    def _start_timers(self) -> None:
        c = self.config
        if c.lockstep:
            create_timer(self, min(0.05, c.lockstep_timeout / 4), self._lockstep_watchdog)
            create_timer(self, 0.05, self._start_when_connected)
        else:
            create_timer(self, self.dt, self._realtime_tick)
        self.get_logger().info(c.describe(self.rig, self.safety.soft_limit))

    @property
    def k(self) -> int:  # samples stepped so far (sample k is the one published last)
        return self.io.k

    def _update_status(self) -> None:
        self.out.set_status(status_text(self.io))

    def _publish(self) -> None:
        if self.probe is not None:
            self.probe.on_publish()
        self.out.sample(self.ledger.stamp_ns(self.k), self.io.measured(), self.io.u_held, self.backend.ground_truth())
        self.ledger.published(self.k, time.monotonic())
        self.health.stats.sent()  # the thread's CPU and preemptions from here say why an answer is late

    def _on_command(self, raw: bytes) -> None:
        if self.probe is not None:
            self.probe.on_command()
        try:
            stamp, u = command_stamped_from_cdr(raw, self.cmd_layout)
        except BadMessage:
            self.safety.malformed()
            return
        now = time.monotonic()
        if not self.ledger.take(stamp, u, now, self.safety):
            return
        self.health.stats.answered(now - self.ledger.published_at)
        if self.config.lockstep and not self.finished and self.io.connected:
            self._advance(self.safety.output())

    def _advance(self, u: float) -> None:
        self.health.stats.tick(time.monotonic())
        if self.io.step(u):
            self._update_status()
            if run_over(self.k * self.dt, self.config.duration):
                self._finish()
            else:
                self.record_gate.publish_or_hold()
        self.health.stats.done(time.monotonic())
        if self.probe is not None:
            self.probe.on_advance()

    def _finish(self) -> None:
        """The end of the run, on purpose: ``finished`` tells a supervisor in another process to
        end its run too (rather than fault on a silent driver)."""
        self.finished = True
        self.ledger.settle()
        self.stop_motor()
        self.out.set_status("finished")

    def _start_when_connected(self) -> None:
        if self._ready or not self.io.connected:
            return
        if (  # the graph can answer (see the module docstring)
            self.out.js.get_subscription_count() >= self.config.start_readers
            and self.count_publishers(topics.STATE_ESTIMATE) > 0
            and self.cmd_in.ready()
            and self.record_gate.may_start()
        ):
            self._ready = True
            _before_sample_0(self)
            self.record_gate.publish_or_hold()
            if self.probe is not None:
                self.probe.on_start()

    def _lockstep_watchdog(self) -> None:
        self.cmd_in.poll()
        timeout, now = self.config.lockstep_timeout, time.monotonic()
        if not self.io.available(now) or not self.ledger.timed_out(now, timeout):
            return
        self.lockstep_timeouts += 1
        self.get_logger().warning(f"lockstep: no command for sample {self.k} within {timeout} s; u = 0")
        self.ledger.settle()
        self.safety.output()
        self._advance(0.0)

    def _realtime_tick(self) -> None:
        if self.finished or (self.probe is not None and not self.probe.allow_tick()):
            return
        self.cmd_in.poll()  # a second publisher on the command input e-stops before its first message
        if not self.io.available(time.monotonic()):  # a failed backend: reconnecting
            return
        if not self.ledger.started:  # the run starts now: stamps carry the ROS clock from here on
            _before_sample_0(self)
            self.out.epoch(self.ledger.start(self.get_clock().now().nanoseconds, self.k + 1))
        # wall clock too: after a freeze of this process the held command is stale however few ticks ran
        self._advance(self.safety.output(self.ledger.expired(time.monotonic())))

    def stop_motor(self) -> None:
        """u = 0 at the rig (exit, end of run); best effort when the backend is gone."""
        self.io.stop()

    def report(self) -> str:
        if self.probe is not None:
            self.probe.on_report()
        return report_text(self.io, self.lockstep_timeouts, self.out.status)


def _before_sample_0(node: DriverNode) -> None:
    """In-process transport: readers outside matched since the last poll get sample 0 on, and
    every input of the graph knows its publisher before sample 0's chain (intra.rematch)."""
    bus = bus_of(node.context)
    if bus is not None:
        rematch(bus)


def _exit(node: DriverNode) -> None:
    node.stop_motor()
    print(node.report())


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(DriverNode, argv, until=lambda n: n.finished, on_exit=_exit, realtime="driver")


if __name__ == "__main__":
    raise SystemExit(main())
