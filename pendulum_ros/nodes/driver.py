"""driver: the rig's I/O at its sample period, the last line before the motor.

Publishes ``joint_states`` (measured positions; ``effort[0]`` is the u held over
the sample that ended at this measurement), ``sim/ground_truth`` (sim backend),
``driver/status`` and ``diagnostics``, and, in lockstep, ``clock``. Applies the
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
  backend: deterministic and faster than real time.

Stale commands: the stamp names the sample a command answers, and the driver
remembers when (wall clock) it published each recent sample. In real time a
command is applied only if that sample went out at most twice the watchdog
ago, and a held command expires by the same rule: a driver that was itself
frozen (or a graph that answers from a backlog) never resumes with an answer
to a sample from before the freeze, in whatever order the backlog arrives. In
lockstep only the answer to the sample now pending advances the rig: a late
answer to a sample that already timed out is dropped, not paired with the next.
"""

from __future__ import annotations

import math
import time
from typing import Sequence

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from .. import topics
from ..loop.driver import DriverSafety
from ..rig_io.backends import BACKENDS, make_backend
from ..rig_io.base import BackendError
from .common import PUBLISH_QOS, SAMPLE_QOS, STATE_QOS, Health, create_timer, descriptor, run_nodes
from .conversions import BadMessage, command_stamped_from_cdr, joint_state, to_time
from .rig_parameters import declare_rig

#: Wall seconds between reconnection attempts of a failed backend.
RECONNECT_PERIOD = 0.2
#: How many of its latest samples the driver remembers (sample index and wall time published),
#: to tell what a command answers.
RECENT = 256


class DriverNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("driver", **kwargs)
        self.rig = declare_rig(self)
        dt = self.rig.sample_period
        dp = self.declare_parameter
        self.backend_name = dp(
            "backend", "sim", descriptor("rig I/O backend", read_only=True, constraints=", ".join(BACKENDS))
        ).value
        device = dp("device", "/dev/ttyACM0", descriptor("serial: the bridge's device file", read_only=True)).value
        baud = dp("baud", 1_000_000, descriptor("serial: baud rate", read_only=True)).value
        serial_timeout = dp(
            "serial_timeout",
            0.0,
            descriptor(
                "serial: wall seconds to wait for the bridge's reply; 0: one sample period + 2 ms",
                read_only=True,
                low=0.0,
                high=1.0,
            ),
        ).value
        self.lockstep = dp(
            "lockstep", False, descriptor("step the backend only when the graph answered", read_only=True)
        ).value
        self.lockstep_timeout = dp(
            "lockstep_timeout",
            10.0,
            descriptor(
                "wall seconds to wait for an answer in lockstep (more than the supervisor's controller_timeout)",
                low=0.001,
                high=60.0,
            ),
        ).value
        watchdog = dp(
            "watchdog_periods",
            max(3, math.ceil(0.01 / dt - 1e-9)),
            descriptor(
                "u = 0 after this many samples without a valid command (default: 10 ms, at least 3 samples)",
                read_only=True,
            ),
        ).value
        margin = dp(
            "travel_margin",
            0.1 * self.rig.travel_limit,
            descriptor("the e-stop latches this far inside travel_limit [m or rad]", read_only=True, low=0.0, high=1e3),
        ).value
        homing = dp(
            "require_homing",
            self.rig.system == "linear" and self.backend_name != "sim",
            descriptor("hold u = 0 until driver/home (default: linear rig on hardware)", read_only=True),
        ).value
        initial_angle = dp(
            "initial_angle", 0.0, descriptor("sim: initial pendulum angle [rad]", read_only=True, low=-10.0, high=10.0)
        ).value
        seed = dp("seed", 0, descriptor("sim: noise seed", read_only=True)).value
        self.start_readers = dp(
            "start_readers",
            1,
            descriptor(
                "lockstep: sample 0 waits until this many joint_states readers are matched (the estimator "
                "is one; the supervisor, a recorder and a test observer are others)",
                read_only=True,
            ),
        ).value
        self.duration = dp(
            "duration",
            0.0,
            descriptor("stop after this much rig time [s]; 0: run until stopped", read_only=True, low=0.0, high=1e6),
        ).value
        if not isinstance(watchdog, int) or watchdog < 1:
            raise ValueError(f"parameter 'watchdog_periods': must be an integer >= 1, got {watchdog!r}")
        if not isinstance(self.start_readers, int) or not 1 <= self.start_readers <= 100:
            raise ValueError(f"parameter 'start_readers': must be an integer in [1, 100], got {self.start_readers!r}")
        if self.lockstep and self.backend_name != "sim":
            raise ValueError(
                "parameter 'lockstep': needs backend sim (a real rig runs in real time), "
                f"got backend {self.backend_name!r}"
            )
        self.add_on_set_parameters_callback(self._check)
        self.safety = DriverSafety(
            self.rig, watchdog_periods=watchdog, margin=float(margin), require_homing=bool(homing)
        )
        self.backend = make_backend(
            self.backend_name,
            self.rig,
            initial_angle=initial_angle,
            seed=seed,
            device=device,
            baud=baud,
            timeout=serial_timeout,
        )
        self.dt = dt
        self.names = list(self.rig.joints)
        self.pub_js = self.create_publisher(JointState, topics.JOINT_STATES, PUBLISH_QOS)
        self.pub_truth = self.create_publisher(JointState, topics.GROUND_TRUTH, PUBLISH_QOS)
        self.pub_clock = self.create_publisher(Clock, "clock", PUBLISH_QOS) if self.lockstep else None
        self.pub_status = self.create_publisher(String, topics.DRIVER_STATUS, STATE_QOS)
        # serialized (raw): the driver parses the stamp and u itself (conversions.command_stamped_from_cdr)
        self.sub_cmd = self.create_subscription(
            JointState, topics.COMMAND_STAMPED, self._on_command, SAMPLE_QOS, raw=True
        )
        self.create_service(Trigger, "driver/estop", self._srv_estop)
        self.create_service(Trigger, "driver/reset", self._srv_reset)
        self.create_service(Trigger, "driver/home", self._srv_home)
        self.health = Health(
            self, dt, self._diag_values, self._diag_level, hardware_id=f"{self.rig.system}/{self.backend_name}"
        )
        self.k = 0
        self.u_held = 0.0
        self._u_last = 0.0
        self.lag = int(getattr(self.backend, "measurement_lag", 0))
        self.offset = 0.0  # homing: raw position that reads 0
        self.answered = False
        self.lockstep_timeouts = 0
        self.backend_errors = 0
        self.finished = False
        self.connected = True
        self._status = ""
        self._last_reconnect = -math.inf
        self._published_at = time.monotonic()
        # what the recent samples were: index and wall time published (ring of RECENT)
        self.dt_ns = int(round(dt * 1e9))
        self._sent_k = [-1] * RECENT
        self._sent_wall = [-math.inf] * RECENT
        self.max_answer_age = 2 * watchdog * dt  # twice the watchdog: a late tick alone does not trip it
        self._held_k = -1  # the sample the held command answers
        self._held_wall = -math.inf  # ... and when that sample went out
        self._ready = False
        self._meas = None
        self._guard(self._read_initial)
        self._update_status()
        if self.lockstep:
            create_timer(self, min(0.05, self.lockstep_timeout / 4), self._lockstep_watchdog)
            create_timer(self, 0.05, self._start_when_connected)
        else:
            create_timer(self, dt, self._realtime_tick)
        self.get_logger().info(
            f"{self.rig.system} rig, backend {self.backend_name}, {'lockstep' if self.lockstep else 'real time'}, "
            f"sample period {dt * 1e3:g} ms, watchdog {watchdog} samples, "
            f"soft travel limit +-{self.safety.soft_limit:g}" + (", waiting for driver/home" if homing else "")
        )

    def _check(self, params):
        for p in params:
            if p.name == "lockstep_timeout" and not (
                isinstance(p.value, float) and math.isfinite(p.value) and p.value > 0
            ):
                return SetParametersResult(
                    successful=False, reason=f"{p.name} must be a finite number > 0, got {p.value!r}"
                )
        for p in params:
            if p.name == "lockstep_timeout":
                self.lockstep_timeout = p.value
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ safety
    def _guard(self, fn, *args) -> bool:
        """Run a backend step; any failure latches the e-stop with u = 0 (never raises)."""
        try:
            fn(*args)
            return True
        except BackendError as exc:
            self.backend_errors += 1
            self.connected = False
            self.safety.estop(f"backend: {exc}")
            self.get_logger().error(f"backend error: {exc}; u = 0, e-stop latched, reconnecting")
        except Exception as exc:  # noqa: BLE001 - the motor must stop whatever went wrong
            self.safety.estop(f"exception: {type(exc).__name__}: {exc}")
            self.get_logger().error(f"exception in the driver: {exc!r}; u = 0, e-stop latched")
            try:
                self.backend.sample(0.0)
            except Exception:  # noqa: BLE001
                self.connected = False
        self._update_status()
        return False

    def _read_initial(self) -> None:
        self._meas = self.backend.initial()
        self.safety.observe(self._meas.position - self.offset, self.dt)

    def _try_reconnect(self) -> None:
        now = time.monotonic()
        if now - self._last_reconnect < RECONNECT_PERIOD:
            return
        self._last_reconnect = now
        try:
            ok = self.backend.reconnect()
        except Exception as exc:  # noqa: BLE001
            ok = False
            self.get_logger().warning(f"reconnect failed: {exc}")
        if ok:
            self.connected = True
            if self._guard(self._read_initial):
                self.get_logger().info("backend reconnected; e-stop stays latched until driver/reset")

    def _update_status(self) -> None:
        if not self.connected:
            text = f"disconnected: {self.safety.estop_reason}"
        elif self.safety.latched:
            text = f"estop: {self.safety.estop_reason}"
        elif not self.safety.homed:
            text = "not homed"
        else:
            text = "ok"
        if text != self._status:
            self._status = text
            self.pub_status.publish(String(data=text))

    def _srv_estop(self, _req, resp):
        self.safety.estop("driver/estop service")
        self._update_status()
        resp.success, resp.message = True, f"e-stop latched ({self.safety.estop_reason}); u = 0 until driver/reset"
        return resp

    def _srv_reset(self, _req, resp):
        if not self.connected:
            resp.success, resp.message = False, "the backend is disconnected; reconnect first"
            return resp
        resp.success, resp.message = self.safety.reset()
        self._update_status()
        return resp

    def _srv_home(self, _req, resp):
        ok, text = self.safety.home()
        if ok and hasattr(self.backend, "home"):
            # the bridge zeroes its counter: the zero survives a driver restart
            self._guard(self.backend.home)
            self.offset = 0.0
        elif ok and self._meas is not None:
            self.offset = self._meas.position
        resp.success, resp.message = ok, text
        self._update_status()
        return resp

    # ------------------------------------------------------------------ I/O
    @property
    def t(self) -> float:
        return self.k * self.dt

    def _publish(self) -> None:
        stamp_t = (self.k - self.lag) * self.dt if self.k >= self.lag else 0.0
        if self.pub_clock is not None:
            c = Clock()
            c.clock = to_time(stamp_t)
            self.pub_clock.publish(c)
        m = self._meas
        self.pub_js.publish(
            joint_state(stamp_t, self.names, (m.position - self.offset, m.angle), (), (self.u_held, 0.0))
        )
        truth = self.backend.ground_truth()
        if truth is not None:
            self.pub_truth.publish(joint_state(stamp_t, self.names, (truth[1], truth[3]), (truth[0], truth[2])))
        self._published_at = time.monotonic()
        i = self.k % RECENT
        self._sent_k[i] = self.k
        self._sent_wall[i] = self._published_at
        self.answered = False

    def answered_sample(self, stamp: int) -> int | None:
        """The sample index a command stamped ``stamp`` [ns] answers, if it is one of the last
        RECENT samples this driver published; None otherwise (a stale or made-up stamp)."""
        k = round(stamp / self.dt_ns) + self.lag
        if abs(stamp - (k - self.lag) * self.dt_ns) > self.dt_ns // 4:
            return None
        if stamp == 0 and k > self.k:
            k = self.k  # measurement_lag: the first samples all carry stamp 0
        if k < 0 or k > self.k or self._sent_k[k % RECENT] != k:
            return None
        return k

    def _on_command(self, raw: bytes) -> None:
        try:
            stamp, u = command_stamped_from_cdr(raw)
        except BadMessage:
            self.safety.malformed()
            return
        now = time.monotonic()
        k = self.answered_sample(stamp)
        if self.lockstep:
            # only the answer to the sample now pending advances the rig
            fresh = k == self.k and not self.answered and self._ready
        else:
            fresh = k is not None and k >= self._held_k and now - self._sent_wall[k % RECENT] <= self.max_answer_age
        if not self.safety.accept(u, fresh):
            return
        self._held_k, self._held_wall = k, self._sent_wall[k % RECENT]
        if k != self.k or self.answered:
            return
        self.health.stats.answered(now - self._published_at)
        self.answered = True
        if self.lockstep and not self.finished and self.connected:
            self._advance(self.safety.output())

    def _advance(self, u: float) -> None:
        self.health.stats.tick(time.monotonic())
        if self._guard(self._step, u):
            self._update_status()
            if self.duration and self.t > self.duration + 1e-9:
                self.finished = True
                self.stop_motor()
                # the end of the run, on purpose: a supervisor in another process ends its run too
                # rather than faulting on a silent driver
                self._status = "finished"
                self.pub_status.publish(String(data="finished"))
            else:
                self._publish()
        self.health.stats.done(time.monotonic())

    def _step(self, u: float) -> None:
        self._meas = self.backend.sample(u)
        # the u held over the sample that ended at this measurement: u itself, or the one
        # before when the backend measures as u starts (serial bridge: measurement_lag 1)
        self.u_held = self._u_last if self.lag else u
        self._u_last = u
        self.k += 1
        self.safety.observe(self._meas.position - self.offset, self.dt)

    # ------------------------------------------------------------------ modes
    def _start_when_connected(self) -> None:
        if self._ready or not self.connected:
            return
        # start once the graph can answer: an estimator is up and a command publisher is matched to
        # our subscription (not merely seen in the graph: a first command sent before the match
        # completes is lost, and lockstep would then wait lockstep_timeout for it)
        if (
            self.pub_js.get_subscription_count() >= self.start_readers
            and self.count_publishers(topics.STATE_ESTIMATE) > 0
            and self.sub_cmd.get_publisher_count() > 0
        ):
            self._ready = True
            self._publish()

    def _lockstep_watchdog(self) -> None:
        if not self.connected:
            self._try_reconnect()
            return
        if not self._ready or self.answered or self.finished:
            return
        if time.monotonic() - self._published_at > self.lockstep_timeout:
            self.lockstep_timeouts += 1
            self.get_logger().warning(
                f"lockstep: no command for sample {self.k} within {self.lockstep_timeout} s; u = 0"
            )
            self.answered = True
            self.safety.output()
            self._advance(0.0)

    def _realtime_tick(self) -> None:
        if self.finished:
            return
        if not self.connected:
            self._try_reconnect()
            return
        # wall clock too: after a freeze of this process the held command answers a sample from
        # before it, however few ticks ran since
        expired = time.monotonic() - self._held_wall > self.max_answer_age
        self._advance(self.safety.output(expired))

    def stop_motor(self) -> None:
        """u = 0 at the rig (exit, end of run); best effort when the backend is gone."""
        self.safety.estop("driver stopped", counted=False)
        try:
            self.backend.close()
        except Exception as exc:  # noqa: BLE001
            self.get_logger().error(f"backend close failed: {exc}")

    # ------------------------------------------------------------------ reports
    def _diag_values(self) -> dict:
        c = self.safety.counters
        return {
            "status": self._status,
            "estop": self.safety.latched,
            "estop_reason": self.safety.estop_reason,
            "homed": self.safety.homed,
            "connected": self.connected,
            "commands": c.commands,
            "rejected_nonfinite": c.rejected_nonfinite,
            "rejected_range": c.rejected_range,
            "rejected_stale": c.rejected_stale,
            "rejected_malformed": c.rejected_malformed,
            "watchdog_trips": c.watchdog_trips,
            "lockstep_timeouts": self.lockstep_timeouts,
            "backend_errors": self.backend_errors,
            "position": self.safety.position,
            "joint_states_subscribers": self.pub_js.get_subscription_count(),
            **{f"backend_{k}": v for k, v in self.backend.counters().items()},
        }

    def _diag_level(self) -> tuple[int, str]:
        if not self.connected or self.safety.latched:
            return 2, self._status
        if not self.safety.homed:
            return 1, self._status
        return 0, self._status

    def report(self) -> str:
        c = self.safety.counters
        backend = ", ".join(f"{k} {v}" for k, v in self.backend.counters().items())
        return (
            f"driver: {self.k} samples, {self.lockstep_timeouts} lockstep timeouts, "
            f"commands rejected: {c.rejected_nonfinite} non-finite, {c.rejected_range} out of range, "
            f"{c.rejected_stale} stale, {c.rejected_malformed} malformed; "
            f"{c.watchdog_trips} watchdog trips, {c.estops} e-stops, {self.backend_errors} backend errors"
            + (f", backend: {backend}" if backend else "")
            + (f"; status {self._status}" if self._status != "ok" else "")
        )


def main(argv: Sequence[str] | None = None) -> int:
    holder: dict[str, DriverNode] = {}

    def make() -> DriverNode:
        holder["n"] = DriverNode()
        return holder["n"]

    def on_exit() -> None:
        if "n" in holder:
            holder["n"].stop_motor()
            print(holder["n"].report())

    return run_nodes([make], argv, until=lambda: "n" in holder and holder["n"].finished, on_exit=on_exit)


if __name__ == "__main__":
    raise SystemExit(main())
