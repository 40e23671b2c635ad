"""supervisor: swing-up laws, interception, mode machine, routing of the active balance controller.

Per ``state_estimate`` sample it updates the mode machine (core: ``Supervisor``),
waits for the active controller's answer to that sample (``*/command_stamped``;
at most ``controller_timeout`` wall seconds; core: ``ControllerAnswers``), and publishes
``supervisor/reference`` and ``supervisor/mode`` (each on change and once a second of rig time;
what the controllers read; the mode also as a number on ``supervisor/mode_id``) and ``command_stamped``
(the driver's input), and, while someone
subscribes, the per-sample conveniences ``reference`` and ``command`` (:class:`SupervisorOutputs`;
every per-sample message serialized).
If the active controller has not answered, the other one takes over when it is
alive (answered one of the last 2 samples), else the supervisor goes to fault
(u = 0). ``active_controller`` may be set at any time; services ``start``,
``stop``, ``rearm`` (std_srvs/Trigger).

Health (core: ``LivenessMonitor``): the supervisor also watches ``joint_states`` and
``driver/status``. It goes to fault (u = 0, published at once) when the estimator falls 3
samples behind the driver and is still behind at the next on-time 5 ms watchdog
tick (dead or frozen estimator), when no ``joint_states``
came for ``driver_timeout`` seconds of the supervisor's own run time (dead or
frozen driver; a stall of the supervisor's process does not count), and when the
driver reports anything but ``ok`` (e-stop, disconnected, not homed). A driver
status ``finished`` (its ``duration`` is over) ends the supervisor's run. After a
fault or a controller fallback it swings up only after ``rearm``, which is
refused while the driver is not ``ok``.

``python -m pendulum_ros supervisor`` runs the whole graph in one process
(driver, estimator, both controllers, supervisor, and a recorder with
``record:=DIR``); ``standalone:=true`` runs the supervisor alone against nodes
started as separate processes. That entry point is the composition,
:func:`pendulum_ros.nodes.graph.run_graph`.
"""

from __future__ import annotations

import math
import time
from functools import partial
from typing import Any, Callable, Mapping, Sequence

from builtin_interfaces.msg import Time
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String, UInt8
from std_srvs.srv import Trigger

from .. import topics
from ..cdr import CdrError, stamp_ns
from ..loop.supervision import (
    MIN_TIMEOUT_SAMPLES,
    REFERENCE_SHARE,
    WATCH_PERIOD,
    ModeRepeat,
    SupervisorConfig,
    SupervisorLoop,
    parse_steps,
    reference_limit,
    reference_reason,
)
from ..loop.supervisor import CONTROLLERS, Mode
from ..loop.swingup import INTERCEPTIONS, LAWS
from ..params import RigParams
from ..rig_io.backends import BACKENDS
from .common import PUBLISH_QOS, SAMPLE_QOS, STATE_QOS, BadMessages, Health, create_timer
from .conversions import (
    BadMessage,
    command_layout,
    command_stamped_from_cdr,
    encode_float64,
    encode_string,
    estimate_from,
    estimate_layout,
    measurement_from,
    measurement_layout,
    t_from_ns,
)
from .exclusive import ExclusiveSubscription
from .intra import after_sample
from .outputs import OnDemand, sample_publisher, state_subscription
from .parameters import COMPOSITION, REALTIME, Param, declare, watch
from .rig_parameters import declare_rig

__all__ = ["WATCH_PERIOD", "SupervisorConfig", "SupervisorNode", "parse_steps"]

#: Default of ``stale_samples``: a controller or the estimator that has not answered for this
#: many samples counts as gone (a missing answer is bridged for at most STALE_SAMPLES - 1 samples).
STALE_SAMPLES = 3


def _integer_at_least_1(value: Any) -> str:
    return "" if isinstance(value, int) and value >= 1 else f"must be an integer >= 1, got {value!r}"


def _one_of(names: Sequence[str]) -> Callable[[Any], str]:
    """The check of a choice between two names, worded "must be A or B" (operators and tests know it)."""
    return lambda value: "" if value in names else f"must be {' or '.join(names)}, got {value!r}"


PARAMS = (
    Param(
        "swingup_law",
        "energy",
        "swing-up law (chapter 3, or optimal: the planned minimum-time swing-up; msg_docs/supervisor.md)",
        choices=LAWS,
    ),
    Param("interception", "hard", "hard or soft switch (3.3)", check=_one_of(INTERCEPTIONS)),
    Param(
        "active_controller",
        "lqr",
        "balance controller in charge, lqr or dynamic; may change at any time",
        writable=True,
        check=_one_of(CONTROLLERS),
    ),
    Param("backend", "sim", "the driver's backend: sim autostarts by default, hardware does not", choices=BACKENDS),
    Param("duration", 0.0, "end the run after this much rig time; 0: run until Ctrl-C", unit="s", low=0.0, high=1e6),
    *COMPOSITION,
    *REALTIME,
    Param("lockstep", False, "the driver runs in lockstep"),
)


def _steps_reason(rig: RigParams) -> Callable[[Any], str]:
    """The check of ``reference_steps``: each VALUE@T parses, T >= 0, VALUE within the reference limit."""

    def reason(items: Any) -> str:
        try:
            steps = parse_steps([s for s in items if s])
        except ValueError as exc:
            return str(exc).removeprefix("parameter 'reference_steps': ")
        return SupervisorConfig(reference_steps=tuple(steps)).problem(rig).removeprefix("parameter 'reference_steps': ")

    return reason


def rig_dependent_params(lockstep: bool, rig: RigParams) -> tuple[Param, ...]:
    """The rows whose ranges depend on the rig (the reference within REFERENCE_SHARE of the
    travel, ``controller_timeout`` at least MIN_TIMEOUT_SAMPLES periods) and whose defaults depend
    on ``lockstep``: generous there, so a machine that stalls a process for a while does not
    change the run."""
    sample_period, lim = rig.sample_period, reference_limit(rig)
    return (
        Param(
            "reference",
            0.0,
            f"{'cart' if rig.system == 'linear' else 'arm'} position reference, "
            f"within {REFERENCE_SHARE:g} x travel_limit",
            unit="m" if rig.system == "linear" else "rad",
            low=-lim,
            high=lim,
            writable=True,
            check=lambda v: reference_reason(v, rig),
        ),
        Param(
            "reference_steps",
            [""],
            "scripted reference steps VALUE@T (T in rig seconds from the start; VALUE as for reference)",
            check=_steps_reason(rig),
        ),
        Param(
            "controller_timeout",
            5.0 if lockstep else 0.8 * sample_period,
            f"wall time to wait for the active controller's answer to a sample (>= {MIN_TIMEOUT_SAMPLES:g} periods)",
            unit="s",
            low=MIN_TIMEOUT_SAMPLES * sample_period,
            high=60.0,
            writable=True,
        ),
        Param(
            "stale_samples",
            STALE_SAMPLES,
            "a controller or the estimator this many samples behind counts as gone (>= 1)",
            unit="samples",
            check=_integer_at_least_1,
        ),
        Param(
            "driver_timeout",
            30.0 if lockstep else 0.1,
            "fault when no joint_states came for this long of the supervisor's own run time",
            unit="s",
            low=0.001,
            high=600.0,
            writable=True,
        ),
    )


def autostart_param(backend: str) -> Param:
    """``autostart``: its default depends on the backend (hardware never moves before ``start``)."""
    return Param("autostart", SupervisorConfig.autostart_default(backend), "start the swing-up by itself")


def declare_config(node: Node, rig: RigParams, apply: Callable[[Mapping[str, Any]], None]) -> SupervisorConfig:
    """Declare every parameter on ``node`` (ValueError if one is bad); runtime changes of the
    writable ones are checked on set and passed to ``apply`` after."""
    values = declare(node, PARAMS)
    rows = PARAMS + rig_dependent_params(values["lockstep"], rig) + (autostart_param(values["backend"]),)
    values |= declare(node, rows[len(PARAMS) :])
    values["reference_steps"] = tuple(parse_steps([s for s in values["reference_steps"] if s]))
    watch(node, [p for p in rows if p.writable], apply)
    # the composition's and the loop thread's rows are declared here to show with the others;
    # the process entry reads them (nodes/graph.py, nodes/common.py)
    return SupervisorConfig(**{k: v for k, v in values.items() if k in SupervisorConfig.__dataclass_fields__})


class SupervisorOutputs:
    """The supervisor's publishers, every message serialized.

    Protocol: ``command_stamped`` (the driver's input: u stamped with the sample it answers, so it
    can drop a stale one) each sample; ``supervisor/mode`` and ``supervisor/reference`` (what the
    controllers read; latched) on change and once a second of rig time. Conveniences, each sample
    while someone subscribes: ``command`` and ``reference`` (for people, plots and bags).
    """

    def __init__(self, node: Node, joint: str) -> None:
        pub = node.create_publisher
        self.cmd_stamped = sample_publisher(node, JointState, topics.COMMAND_STAMPED, PUBLISH_QOS)
        self.setpoint = sample_publisher(node, Float64, topics.SETPOINT, STATE_QOS, latched=True)
        self.mode_pub = sample_publisher(node, String, topics.MODE, STATE_QOS, latched=True)
        self.mode_id_pub = pub(UInt8, topics.MODE_ID, STATE_QOS)
        self.later = after_sample(node.context)
        self.cmd, self.ref = (
            OnDemand(node, Float64, topics.COMMAND, PUBLISH_QOS),
            OnDemand(node, Float64, topics.REFERENCE, PUBLISH_QOS),
        )
        self.layout = command_layout(joint)
        self.mode_repeat, self.ref_repeat = ModeRepeat(topics.MODE_REPEAT_PERIOD), ModeRepeat(topics.MODE_REPEAT_PERIOD)

    def command(self, u: float, stamp: int) -> None:
        """u answering the sample of ``stamp`` [ns]."""
        self.cmd_stamped.publish(self.layout.encode(stamp, (), (), (u,)))
        if self.cmd.wanted():
            self.cmd.publish(encode_float64(u))

    def reference(self, r: float, t: float) -> None:
        """The reference of the sample at rig time ``t``, sent before its command (that lets the driver
        step): the controllers have it before the next estimate, as the core simulation's do."""
        if self.ref_repeat.due(repr(r), t):  # repr: exact (0.0 and -0.0 differ)
            self.setpoint.publish(encode_float64(r))
        if self.ref.wanted():
            self.ref.publish(encode_float64(r))

    def log(self, logger: Any, warning: bool, *lines: str) -> None:
        """``lines`` logged once the sample's chain is delivered (nodes/intra.py): an INFO line costs
        about a millisecond, which the command must not wait for."""
        for line in lines:
            self.later(_write_line, logger, warning, line)

    def mode(self, text: str, t: float, force: bool = False) -> None:
        if self.mode_repeat.due(text, t, force):
            self.mode_pub.publish(encode_string(text))
            self.later(self.mode_id_pub.publish, UInt8(data=topics.mode_id(text)))  # the same, as a number


def _write_line(logger: Any, warning: bool, line: str) -> None:
    """One call site per severity: rclpy's logger refuses another severity from the same one."""
    if warning:
        logger.warning(line)
    else:
        logger.info(line)


def _health(node: SupervisorNode) -> Health:
    """Diagnostics: the loop's level, WARN in a second with late controller answers; the rig as hardware_id."""
    trips = lambda: {"late_controller_answers": node.loop.answers.late}  # noqa: E731
    return Health(node, node.rig.sample_period, node._diag_values, node.loop.level, node.rig.system, trips=trips)


def _exclusive_inputs(node: SupervisorNode) -> dict[str, ExclusiveSubscription]:
    """Every per-sample input, serialized (conversions parses it), from its one publisher only, the
    node of that role in this namespace: any other publisher faults the supervisor with a reason
    naming it (``loop.inputs``)."""
    inputs = {f"{n}/command_stamped": (f"{n}_controller", partial(node._on_controller, n)) for n in CONTROLLERS}
    inputs[topics.STATE_ESTIMATE] = ("estimator", node._on_estimate)
    inputs[topics.JOINT_STATES] = ("driver", node._on_joint_states)
    dt = node.rig.sample_period
    return {
        topic: ExclusiveSubscription(
            node,
            JointState,
            topic,
            cb,
            SAMPLE_QOS,
            expected,
            on_violation=node._health_fault,
            sample_period=dt,
            flow=node.faulted,  # in FAULT it answers u = 0 whatever the input says
        )
        for topic, (expected, cb) in inputs.items()
    }


def _epoch_input(node: SupervisorNode) -> None:
    """``driver/epoch`` (latched): the driver's run start; run time (``t=``, reference steps)
    counts from it, however late this supervisor saw its first sample."""

    def on_epoch(raw: bytes) -> None:
        try:
            epoch = stamp_ns(raw)
        except CdrError:
            return
        if epoch != node.loop.epoch_ns or not node.loop.epoch_known:
            node.loop.set_epoch(epoch)

    state_subscription(node, Time, topics.DRIVER_EPOCH, on_epoch, STATE_QOS)


def _estimate_events(loop: SupervisorLoop, stamp: int, x: Any, now: float) -> list[str]:
    """The estimate of the sample ``stamp`` [ns] at run time stamp - epoch: its events for the log,
    with a change of mode named when the mode machine's update did not (autostart's swing-up
    starts before it)."""
    before = loop.core.mode
    events = loop.estimate(t_from_ns(stamp - loop.epoch_ns), stamp, x, now)
    after = loop.core.mode
    if after is not before and not any(e.startswith("mode:") for e in events):
        return [f"mode: {before.value} -> {after.value}", *events]
    return events


class SupervisorNode(Node):
    """The supervisor node: converts, calls :class:`~pendulum_ros.loop.supervision.SupervisorLoop`, publishes."""

    def __init__(self, **kwargs) -> None:
        super().__init__("supervisor", **kwargs)
        self.rig = declare_rig(self)
        self._setting_active = False  # the node itself sets active_controller after a fallback
        self.cfg = declare_config(self, self.rig, self._apply)
        self.loop = SupervisorLoop(self.rig, self.cfg, WATCH_PERIOD)
        self.core, self.answers, self.liveness = self.loop.core, self.loop.answers, self.loop.liveness
        self.bad, self.out = BadMessages(self), SupervisorOutputs(self, self.rig.joints[0])
        self.layouts = {"js": measurement_layout(self.rig.joints), "est": estimate_layout(self.rig.joints)}
        self.exclusive = _exclusive_inputs(self)
        self.inputs = {n: self.exclusive[f"{n}/command_stamped"].sub for n in CONTROLLERS}
        self.inputs["state_estimate"] = self.exclusive[topics.STATE_ESTIMATE].sub
        state_subscription(self, String, topics.DRIVER_STATUS, self._on_driver_status, STATE_QOS, raw=False)
        _epoch_input(self)
        self.create_service(Trigger, "start", partial(self._srv, self.core.request_start, "swing-up started"))
        self.create_service(Trigger, "stop", partial(self._srv, self.core.stop, "stopped (u = 0)"))
        self.create_service(Trigger, "rearm", partial(self._srv, self._rearm, "re-armed; idle"))
        create_timer(self, WATCH_PERIOD, self._watchdog)
        self.health = _health(self)
        self._publish_mode(force=True)

    @property
    def finished(self) -> bool:
        return self.loop.finished

    def faulted(self) -> bool:
        return self.core.mode == Mode.FAULT

    def _apply(self, changes: Mapping[str, Any]) -> None:
        """Post-set: accepted runtime changes take effect."""
        if "active_controller" in changes and not self._setting_active:
            self.core.select(changes["active_controller"])
            self.get_logger().info(f"active controller: {changes['active_controller']}")
        self.loop.apply(changes)

    def _srv(self, action: Callable[[float], str | None], text: str, _req, resp):
        """A Trigger service: ``action(t)`` returns why it refused ("" or None: done, ``text``)."""
        refused = action(self.loop.t_rel)
        resp.success = not refused
        resp.message = f"{refused or text}; mode {self.core.mode.value}"
        self._publish_mode(force=True)
        return resp

    def _rearm(self, t: float) -> str | None:
        """An operator's re-arm: the inputs are looked at afresh (a second publisher still there faults again)."""
        refused = self.loop.request_rearm(t)
        if not refused:
            for sub in self.exclusive.values():
                sub.reset()
        return refused

    def _health_fault(self, reason: str | None) -> None:
        if reason is not None and self.loop.health_fault(reason):
            self.get_logger().error(f"t={self.loop.t_rel:.3f}: fault: {reason}")
            self._publish_mode(force=True)
            self._send(0.0)

    def _on_joint_states(self, raw: bytes) -> None:
        try:
            stamp = measurement_from(raw, self.layouts["js"])[0]
        except BadMessage:
            return  # the estimator counts and reports these
        self.liveness.joint_states(stamp, time.monotonic())

    def _on_driver_status(self, msg: String) -> None:
        self.loop.driver_status = msg.data
        if msg.data == "finished":
            self.end_run()
        elif msg.data != "ok":
            self._health_fault(f"driver {msg.data}")

    def _watchdog(self) -> None:
        for sub in self.exclusive.values():
            sub.poll()
        now = time.monotonic()
        if self.answers.overdue(now):
            self._try_finish(force=True)
        self._health_fault(self.liveness.tick(now))

    def _on_controller(self, name: str, raw: bytes) -> None:
        try:
            stamp, u = command_stamped_from_cdr(raw, self.out.layout)
        except BadMessage:
            stamp, u = 0, math.nan
        if not math.isfinite(u):
            self.bad.count += 1  # counted on diagnostics, not logged
        elif self.answers.answer(name, stamp, u):
            self._try_finish()

    def _on_estimate(self, raw: bytes) -> None:
        try:
            stamp, x, _u = estimate_from(raw, self.layouts["est"])
            if not self.exclusive[topics.STATE_ESTIMATE].in_order(stamp):
                raise BadMessage(f"stamp {stamp * 1e-9:.9f} s does not follow the samples")
        except BadMessage as exc:
            self.bad("state_estimate", exc)
            return
        self._try_finish(force=True)  # the previous sample, if it still waits
        now = time.monotonic()
        self.health.stats.tick(now)
        lines = [f"t={self.loop.t_rel:.3f}: {ev}" for ev in _estimate_events(self.loop, stamp, x, now)]
        self.loop.wait(time.monotonic())
        self._try_finish()
        self.out.log(self.get_logger(), False, *lines)  # after the command
        self.health.stats.done(time.monotonic())

    def _try_finish(self, force: bool = False) -> None:
        u = self.loop.finish(time.monotonic(), force)
        if u is None:
            return  # nothing waiting, or still waiting for an answer
        stamp, t, _x, r = self.loop.sample
        self.out.reference(r, t)
        self._publish_mode()
        self._send(u, stamp)
        if self.loop.note:  # after the command, as the parameter event below
            self.out.log(self.get_logger(), True, f"t={t:.3f}: {self.loop.note}")
        if self.loop.fallback:
            self._setting_active = True
            self.set_parameters([Parameter("active_controller", Parameter.Type.STRING, self.core.active)])
            self._setting_active = False

    def _send(self, u: float, stamp: int | None = None) -> None:
        """u to the driver and to people and bags; ``stamp``: the sample it answers [ns] (the newest seen)."""
        self.out.command(float(u), self.liveness.newest if stamp is None else stamp)

    def _publish_mode(self, force: bool = False) -> None:
        self.out.mode(self.core.mode_text, self.loop.t_rel, force)

    def _diag_values(self) -> dict:
        # publishers matched to each input: is the graph connected yet?
        matched = {f"matched_{name}": sub.get_publisher_count() for name, sub in self.inputs.items()}
        return {**self.loop.diagnostics(), "bad_messages": self.bad.count, **matched}

    def report(self) -> str:
        """What happened, for the person who started the run."""
        return self.loop.report()

    def end_run(self) -> None:
        """The driver ended its run (its ``duration``): u = 0, no more health checks."""
        if self.loop.end_run():
            self._send(0.0)

    def zero_command(self) -> None:
        """Ctrl-C / end of run: u = 0 to the driver before the process exits."""
        self.core.stop(self.loop.t_rel)
        for _ in range(3):
            self._send(0.0)
