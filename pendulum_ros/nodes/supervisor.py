"""supervisor: swing-up laws, interception, mode machine, routing of the active balance controller.

Per ``state_estimate`` sample it updates the mode machine (core: ``Supervisor``),
waits for the active controller's answer to that sample (``*/command_stamped``;
at most ``controller_timeout`` wall seconds), and publishes ``reference``,
``supervisor/mode`` (on change and once a second of rig time) and ``command``.
If the active controller has not answered, the other one takes over when it is
alive (answered one of the last 2 samples), else the supervisor goes to fault
(u = 0). ``active_controller`` may be set at any time; services ``start``,
``stop``, ``rearm`` (std_srvs/Trigger).

Health: the supervisor also watches ``joint_states`` and ``driver/status``. It
goes to fault (u = 0, published at once) when the estimator falls 3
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
started as separate processes.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Sequence

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger

from .. import topics
from ..loop.supervisor import CONTROLLED, CONTROLLERS, Mode, Supervisor
from ..loop.swingup import INTERCEPTIONS, LAWS
from .common import PUBLISH_QOS, SAMPLE_QOS, STATE_QOS, Health, create_timer, descriptor, run_nodes
from .conversions import (
    BadMessage,
    JointStateOut,
    command_stamped_from_cdr,
    estimate_from,
    float64,
    measurement_from,
    stamp_ns,
    string,
)
from .rig_parameters import declare_rig

#: Default of ``stale_samples``: a controller or the estimator that has not answered for this
#: many samples counts as gone (a missing answer is bridged for at most STALE_SAMPLES - 1 samples).
STALE_SAMPLES = 3

#: Period of the supervisor's watchdog timer [s]. Driver silence is counted in watchdog ticks,
#: each worth at most 2 periods, so a stall of the supervisor's own process (descheduled on a
#: loaded machine, with the driver's samples queued behind it) is not taken for a silent driver.
WATCH_PERIOD = 0.005


def parse_steps(items: Sequence[str]) -> list[tuple[float, float]]:
    """["VALUE@T", ...] -> [(T, VALUE)]; ValueError naming the bad item."""
    steps = []
    for item in items:
        try:
            value, t = item.split("@")
            steps.append((float(t), float(value)))
        except ValueError:
            raise ValueError(f"parameter 'reference_steps': {item!r} is not VALUE@T") from None
        if not all(math.isfinite(v) for v in steps[-1]):
            raise ValueError(f"parameter 'reference_steps': {item!r} is not finite")
    return sorted(steps)


class SupervisorNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("supervisor", **kwargs)
        self.rig = declare_rig(self)
        dp = self.declare_parameter
        law = dp(
            "swingup_law", "energy", descriptor("swing-up law (chapter 3)", read_only=True, constraints=", ".join(LAWS))
        ).value
        interception = dp(
            "interception", "hard", descriptor("hard or soft switch (3.3)", read_only=True, constraints="hard, soft")
        ).value
        active = dp(
            "active_controller",
            "lqr",
            descriptor("balance controller in charge; may change at any time", constraints="lqr, dynamic"),
        ).value
        self.reference = dp(
            "reference", 0.0, descriptor("cart [m] / arm [rad] position reference", low=-1e3, high=1e3)
        ).value
        steps = dp(
            "reference_steps",
            [""],
            descriptor("scripted reference steps VALUE@T (T in rig seconds from the start)", read_only=True),
        ).value
        self.autostart = dp("autostart", True, descriptor("start the swing-up by itself", read_only=True)).value
        self.duration = dp(
            "duration",
            0.0,
            descriptor(
                "end the run after this much rig time [s]; 0: run until Ctrl-C", read_only=True, low=0.0, high=1e6
            ),
        ).value
        dp(
            "standalone",
            False,
            descriptor("run the supervisor alone (other nodes as separate processes)", read_only=True),
        )
        dp("record", "", descriptor("record the run to this bag folder (composed graph only)", read_only=True))
        self.lockstep = dp("lockstep", False, descriptor("the driver runs in lockstep", read_only=True)).value
        # lockstep: generous, so a machine that stalls a process for a while does not change the run
        default_wait = 5.0 if self.lockstep else 0.8 * self.rig.sample_period
        self.controller_timeout = dp(
            "controller_timeout",
            default_wait,
            descriptor("wall seconds to wait for the active controller's answer to a sample", low=0.0, high=60.0),
        ).value
        self.stale = dp(
            "stale_samples",
            STALE_SAMPLES,
            descriptor("a controller or the estimator this many samples behind counts as gone", read_only=True),
        ).value
        if not isinstance(self.stale, int) or self.stale < 1:
            raise ValueError(f"parameter 'stale_samples': must be an integer >= 1, got {self.stale!r}")
        self.driver_timeout = dp(
            "driver_timeout",
            30.0 if self.lockstep else 0.1,
            descriptor(
                "fault when no joint_states came for this many seconds of the supervisor's own run time",
                low=0.001,
                high=600.0,
            ),
        ).value
        if law not in LAWS:
            raise ValueError(f"parameter 'swingup_law': must be one of {', '.join(LAWS)}, got {law!r}")
        if interception not in INTERCEPTIONS:
            raise ValueError(f"parameter 'interception': must be hard or soft, got {interception!r}")
        if active not in CONTROLLERS:
            raise ValueError(f"parameter 'active_controller': must be lqr or dynamic, got {active!r}")
        self.steps = parse_steps([s for s in steps if s])
        self.core = Supervisor(self.rig, law, interception, active=active)
        self.add_on_set_parameters_callback(self._on_set)
        self.pub_cmd = self.create_publisher(Float64, topics.COMMAND, PUBLISH_QOS)
        # the driver's input: the same u, stamped with the sample it answers, so the driver can
        # drop an answer to a sample that is too old (std_msgs/Float64 has no stamp)
        self.pub_cmd_stamped = self.create_publisher(JointState, topics.COMMAND_STAMPED, PUBLISH_QOS)
        self.out_cmd = JointStateOut([self.rig.joints[0]], 0, 0, 1)
        self.out_plain = Float64()
        self.pub_ref = self.create_publisher(Float64, topics.REFERENCE, PUBLISH_QOS)
        self.pub_mode = self.create_publisher(String, topics.MODE, STATE_QOS)
        self.latest: dict[str, tuple[int, float]] = {}
        # the controllers' answers serialized (raw), parsed like the driver parses this node's
        self.inputs = {
            name: self.create_subscription(
                JointState,
                f"{name}/command_stamped",
                lambda raw, n=name: self._on_controller(n, raw),
                SAMPLE_QOS,
                raw=True,
            )
            for name in CONTROLLERS
        }
        self.inputs["state_estimate"] = self.create_subscription(
            JointState, topics.STATE_ESTIMATE, self._on_estimate, SAMPLE_QOS
        )
        self.create_subscription(JointState, topics.JOINT_STATES, self._on_joint_states, SAMPLE_QOS)
        self.create_subscription(String, topics.DRIVER_STATUS, self._on_driver_status, STATE_QOS)
        self.create_service(Trigger, "start", self._srv(self._start, "swing-up started"))
        self.create_service(Trigger, "stop", self._srv(lambda t: self.core.stop(t), "stopped (u = 0)"))
        self.create_service(Trigger, "rearm", self._srv(self._rearm, "re-armed; idle"))
        create_timer(self, WATCH_PERIOD, self._watchdog)
        self.health = Health(
            self, self.rig.sample_period, self._diag_values, self._diag_level, hardware_id=self.rig.system
        )
        self.dt_ns = int(round(self.rig.sample_period * 1e9))
        self.est_stamp: int | None = None
        self.js_stamp: int | None = None
        self.js_wall: float | None = None
        self.silent = 0.0  # seconds the supervisor was awake since the last driver data
        self.est_suspect = False  # the estimator looked stale_samples behind; the watchdog confirms
        self.last_watch: float | None = None
        self.driver_status = ""
        self.t0: float | None = None
        self.t_rel = 0.0
        self.pending: tuple | None = None
        self.last_mode_text = ""
        self.last_mode_t = -math.inf
        self.samples = 0
        self.late_answers = 0
        self.bad = 0
        self.finished = False
        self._setting_active = False
        self._publish_mode(force=True)

    # ------------------------------------------------------------ parameters & services
    def _on_set(self, params) -> SetParametersResult:
        for p in params:
            if p.name == "active_controller" and p.value not in CONTROLLERS:
                return SetParametersResult(
                    successful=False, reason=f"active_controller must be lqr or dynamic, got {p.value!r}"
                )
            if p.name == "reference" and not (isinstance(p.value, float) and math.isfinite(p.value)):
                return SetParametersResult(
                    successful=False, reason=f"reference must be a finite number, got {p.value!r}"
                )
            if p.name == "controller_timeout" and not (isinstance(p.value, float) and p.value >= 0):
                return SetParametersResult(successful=False, reason="controller_timeout must be >= 0")
            if p.name == "driver_timeout" and not (
                isinstance(p.value, float) and math.isfinite(p.value) and p.value > 0
            ):
                return SetParametersResult(successful=False, reason="driver_timeout must be a finite number > 0")
        for p in params:
            if p.name == "active_controller" and not self._setting_active:
                self.core.select(p.value)
                self.get_logger().info(f"active controller: {p.value}")
            elif p.name == "reference":
                self.reference = p.value
            elif p.name == "controller_timeout":
                self.controller_timeout = p.value
            elif p.name == "driver_timeout":
                self.driver_timeout = p.value
        return SetParametersResult(successful=True)

    def _srv(self, action, text):
        def handle(_req, resp):
            refused = action(self.t_rel)
            resp.success = not refused
            resp.message = f"{refused or text}; mode {self.core.mode.value}"
            self._publish_mode(force=True)
            return resp

        return handle

    def _start(self, t: float) -> str:
        if self.core.start(t):
            return ""
        if self.core.needs_rearm:
            return f"refused: re-arm first ({self.core.needs_rearm})"
        return f"refused: start needs mode idle, not {self.core.mode.value}"

    def _rearm(self, t: float) -> str:
        if self.driver_status and self.driver_status != "ok":
            return f"refused: the driver reports '{self.driver_status}' (driver/reset or driver/home first)"
        self.core.rearm(t)
        return ""

    # ------------------------------------------------------------ health
    def _health_fault(self, reason: str) -> None:
        """Fault from a health check: u = 0 to the driver now, not at the next estimate."""
        if self.core.mode == Mode.FAULT or self.finished:
            return
        self.core.fault(self.t_rel, reason)
        self.get_logger().error(f"t={self.t_rel:.3f}: fault: {reason}")
        self.pending = None
        self._publish_mode(force=True)
        self._send(0.0)

    def _on_joint_states(self, msg: JointState) -> None:
        try:
            measurement_from(msg)
        except BadMessage:
            return  # the estimator counts and reports these
        self.js_stamp = stamp_ns(msg.header.stamp)
        self.js_wall = time.monotonic()
        self.silent = 0.0
        if self.est_stamp is not None and self.js_stamp - self.est_stamp >= self.stale * self.dt_ns:
            # confirmed at the next on-time watchdog tick (at most WATCH_PERIOD later): samples can
            # reach this node in a burst, ahead of the estimates already on their way (a reader that
            # matched late at start-up, DDS threads descheduled), and that is not a stalled estimator
            self.est_suspect = True

    def _on_driver_status(self, msg: String) -> None:
        self.driver_status = msg.data
        if msg.data == "finished":
            self.end_run()
        elif msg.data != "ok":
            self._health_fault(f"driver {msg.data}")

    # ------------------------------------------------------------ per sample
    def _on_controller(self, name: str, raw: bytes) -> None:
        try:
            stamp, u = command_stamped_from_cdr(raw)
        except BadMessage:
            self.bad += 1
            return
        if not math.isfinite(u):
            self.bad += 1
            return
        self.latest[name] = (stamp, u)
        if self.pending is not None and stamp == self.pending[0]:
            self._try_finish()

    def _on_estimate(self, msg: JointState) -> None:
        try:
            t, x, _u = estimate_from(msg)
        except BadMessage as exc:
            self.bad += 1
            if self.bad == 1 or self.bad % 1000 == 0:
                self.get_logger().warning(f"ignored state_estimate ({self.bad} so far): {exc}")
            return
        if self.pending is not None:
            self._try_finish(force=True)
        self.health.stats.tick(time.monotonic())
        self.est_stamp = stamp_ns(msg.header.stamp)
        self.js_wall = time.monotonic()  # an estimate is a sample the driver published, too
        self.silent = 0.0
        if self.t0 is None:
            self.t0 = t
            if self.autostart:
                self.core.start(0.0)
        self.t_rel = t - self.t0
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        flags = self.core.update(self.t_rel, x)
        for ev in flags.events:
            self.get_logger().info(f"t={self.t_rel:.3f}: {ev}")
        r = self.reference
        for ts, value in self.steps:
            if self.t_rel >= ts - 1e-9:
                r = value
        self.pending = (stamp, self.t_rel, x, r, time.monotonic() + self.controller_timeout)
        self._try_finish()
        self.health.stats.done(time.monotonic())

    def _try_finish(self, force: bool = False) -> None:
        stamp, t, x, r, deadline = self.pending  # type: ignore[misc]
        active = self.core.active
        dt_ns = int(round(self.rig.sample_period * 1e9))

        def answered(name: str) -> bool:
            return self.latest.get(name, (None,))[0] == stamp

        def alive(name: str) -> bool:
            s_u = self.latest.get(name)
            return s_u is not None and stamp - s_u[0] < self.stale * dt_ns

        # lockstep: wait for every live controller (their state must not depend on
        # scheduling); real time: only for the active one, and only when it acts
        if self.lockstep:
            waiting = [
                n for n in CONTROLLERS if (alive(n) or n == active and self.core.mode in CONTROLLED) and not answered(n)
            ]
        else:
            waiting = [active] if self.core.mode in CONTROLLED and not answered(active) else []
        if waiting and not force and time.monotonic() < deadline:
            return
        # a late answer is bridged with the controller's latest u for up to stale_samples - 1
        # samples; after that it counts as gone and the supervisor falls back
        outputs: dict[str, float | None] = {n: (self.latest[n][1] if alive(n) else None) for n in CONTROLLERS}
        self.late_answers += 0 if not waiting else 1
        before = (self.core.mode, self.core.active)
        u = self.core.command(t, x, outputs)  # may fall back or fault
        if (self.core.mode, self.core.active) != before:
            if self.core.active != before[1]:
                gone = self.latest.get(before[1])
                note = f"fallback: {before[1]} -> {self.core.active} (last answer from {before[1]}: " + (
                    f"sample t={gone[0] * 1e-9:.4f} s)" if gone else "none)"
                )
            else:
                note = self.core.fault_reason
            self.get_logger().warning(f"t={t:.3f}: {note}")
            if self.core.active != before[1]:
                self._setting_active = True
                self.set_parameters([Parameter("active_controller", Parameter.Type.STRING, self.core.active)])
                self._setting_active = False
        self.pending = None
        self.samples += 1
        self.pub_ref.publish(float64(r))
        self._publish_mode()
        self._send(u, stamp)
        if self.duration and t >= self.duration - 1e-9:
            self.finished = True

    def _send(self, u: float, stamp: int | None = None) -> None:
        """u to the driver (``command_stamped``) and to people and bags (``command``); ``stamp``:
        the sample it answers [ns], by default the newest this node has seen."""
        if stamp is None:
            stamp = max((s for s in (self.js_stamp, self.est_stamp) if s is not None), default=0)
        out = self.out_cmd
        out.stamp.sec, out.stamp.nanosec = divmod(stamp, 1_000_000_000)
        out.effort[0] = u
        self.pub_cmd_stamped.publish(out.msg)
        self.out_plain.data = float(u)
        self.pub_cmd.publish(self.out_plain)

    def _publish_mode(self, force: bool = False) -> None:
        text = f"{self.core.mode.value} {self.core.active}"
        if self.core.mode == Mode.FAULT and self.core.fault_reason:
            text += f" ({self.core.fault_reason})"
        if force or text != self.last_mode_text or self.t_rel - self.last_mode_t >= topics.MODE_REPEAT_PERIOD - 1e-9:
            self.pub_mode.publish(string(text))
            self.last_mode_text, self.last_mode_t = text, self.t_rel

    def _watchdog(self) -> None:
        now = time.monotonic()
        if self.pending is not None and now >= self.pending[4]:
            self._try_finish(force=True)
        on_time = self.last_watch is not None and now - self.last_watch <= 2 * WATCH_PERIOD
        if self.last_watch is not None and self.js_wall is not None:
            # a tick later than 2 periods means this process itself was not running: the
            # driver's samples may be queued behind it, so that time does not count as silence
            self.silent += min(now - self.last_watch, 2 * WATCH_PERIOD)
        self.last_watch = now
        if self.est_suspect and self.js_stamp is not None and self.est_stamp is not None:
            behind = self.js_stamp - self.est_stamp
            if behind < self.stale * self.dt_ns:
                self.est_suspect = False  # the estimates caught up
            elif on_time:
                self._health_fault(
                    f"estimator stalled: last state_estimate at t={self.est_stamp * 1e-9:.4f} s, "
                    f"{behind / self.dt_ns:.0f} samples behind joint_states"
                )
        if self.js_wall is not None and self.silent > self.driver_timeout:
            last = self.js_stamp if self.js_stamp is not None else self.est_stamp
            self._health_fault(
                f"driver silent: no joint_states or state_estimate for {self.silent:.3f} s of "
                f"supervisor run time ({now - self.js_wall:.3f} s wall) after the one at "
                f"t={(last or 0) * 1e-9:.4f} s"
            )

    def _diag_values(self) -> dict:
        return {
            "mode": self.core.mode.value,
            "active_controller": self.core.active,
            "fault_reason": self.core.fault_reason,
            "needs_rearm": self.core.needs_rearm,
            "driver_status": self.driver_status,
            "swingups": self.core.swingups,
            "late_controller_answers": self.late_answers,
            "bad_messages": self.bad,
            # publishers matched to each input: is the graph connected yet?
            **{f"matched_{name}": sub.get_publisher_count() for name, sub in self.inputs.items()},
        }

    def _diag_level(self) -> tuple[int, str]:
        if self.core.mode == Mode.FAULT:
            return 2, f"fault: {self.core.fault_reason}"
        return 0, self.core.mode.value

    def report(self) -> str:
        """What happened, for the person who started the run."""
        return (
            f"supervisor: {self.samples} samples ({self.t_rel:.2f} s rig time), swing-ups {self.core.swingups}, "
            f"mode {self.core.mode.value}, active {self.core.active}, late controller answers {self.late_answers}"
        )

    def end_run(self) -> None:
        """The driver ended its run (its ``duration``): u = 0, no more health checks."""
        if self.finished:
            return
        self.finished = True
        self.pending = None
        self._send(0.0)

    def zero_command(self) -> None:
        """Ctrl-C / end of run: u = 0 to the driver before the process exits."""
        self.core.stop(self.t_rel)
        for _ in range(3):
            self._send(0.0)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    # decide composition from the parameters the supervisor will see
    standalone = _flag(args, "standalone")
    record = _value(args, "record")
    holder: dict[str, Node] = {}

    def make_supervisor() -> Node:
        holder["sup"] = SupervisorNode()
        return holder["sup"]

    factories = [make_supervisor]
    if not standalone:
        from .controllers import DynamicControllerNode, LqrControllerNode
        from .driver import DriverNode
        from .estimator import EstimatorNode

        def make_driver() -> Node:
            holder["drv"] = DriverNode()
            return holder["drv"]

        factories = [EstimatorNode, LqrControllerNode, DynamicControllerNode, make_supervisor, make_driver]
        if record:
            from .recorder import RecorderNode

            factories.insert(0, RecorderNode)

    def finished() -> bool:
        sup = holder.get("sup")
        drv = holder.get("drv")
        if sup is not None and drv is not None and drv.finished:
            sup.end_run()  # type: ignore[attr-defined]
        return bool(sup is not None and sup.finished)

    def on_exit() -> None:
        if "drv" in holder:
            holder["drv"].stop_motor()  # type: ignore[attr-defined]
            print(holder["drv"].report())  # type: ignore[attr-defined]
        sup = holder.get("sup")
        if sup is not None:
            print(sup.report())  # type: ignore[attr-defined]
            sup.zero_command()  # type: ignore[attr-defined]

    return run_nodes(factories, args, until=finished, on_exit=on_exit)


def _value(args: Sequence[str], name: str) -> str:
    for a in args:
        if a.startswith(f"{name}:="):
            return a.split(":=", 1)[1]
    return ""


def _flag(args: Sequence[str], name: str) -> bool:
    return _value(args, name).lower() in ("true", "1", "yes")


if __name__ == "__main__":
    raise SystemExit(main())
