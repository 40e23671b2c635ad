"""driver: the rig's I/O at its sample period, the last line before the motor.

Publishes ``joint_states`` (measured positions; ``effort[0]`` is the u held over
the sample that ended at this measurement), ``sim/ground_truth`` (sim backend)
and, in lockstep, ``clock``. Applies the latest ``command``, saturated to the
input limit; non-finite commands are ignored and counted; a command older than
``command_timeout`` is replaced by u = 0.

Two ways to run (parameter ``lockstep``):
- real time: a wall-clock timer at the sample period;
- lockstep: publishes sample k, waits until the graph's command for it arrives
  (or ``lockstep_timeout`` wall seconds pass: counted, u = 0), then steps the
  simulation: deterministic and faster than real time.
"""

from __future__ import annotations

import math
import time
from typing import Sequence

from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from .. import topics
from ..backends import BACKENDS, make_backend
from .common import PUBLISH_QOS, SAMPLE_QOS, descriptor, run_nodes
from .conversions import joint_state, to_time
from .rig_parameters import declare_rig


class DriverNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("driver", **kwargs)
        self.rig = declare_rig(self)
        dp = self.declare_parameter
        self.backend_name = dp("backend", "sim", descriptor("rig I/O backend", read_only=True, constraints=", ".join(BACKENDS))).value
        self.lockstep = dp("lockstep", False, descriptor("step the simulation only when the graph answered", read_only=True)).value
        self.lockstep_timeout = dp("lockstep_timeout", 1.0, descriptor("wall seconds to wait for an answer in lockstep", low=0.001, high=60.0)).value
        self.command_timeout = dp("command_timeout", 0.05, descriptor("u = 0 when the command is older than this [s]", low=0.0, high=10.0)).value
        initial_angle = dp("initial_angle", 0.0, descriptor("sim: initial pendulum angle [rad]", read_only=True, low=-10.0, high=10.0)).value
        seed = dp("seed", 0, descriptor("sim: noise seed", read_only=True)).value
        self.duration = dp("duration", 0.0, descriptor("stop after this much rig time [s]; 0: run until stopped", read_only=True, low=0.0, high=1e6)).value
        self.add_on_set_parameters_callback(self._check)
        self.backend = make_backend(self.backend_name, self.rig, initial_angle=initial_angle, seed=seed)
        self.dt = self.rig.sample_period
        self.names = list(self.rig.joints)
        self.pub_js = self.create_publisher(JointState, topics.JOINT_STATES, PUBLISH_QOS)
        self.pub_truth = self.create_publisher(JointState, topics.GROUND_TRUTH, PUBLISH_QOS)
        self.pub_clock = self.create_publisher(Clock, "clock", PUBLISH_QOS) if self.lockstep else None
        self.create_subscription(Float64, topics.COMMAND, self._on_command, SAMPLE_QOS)
        self.k = 0
        self.u_held = 0.0
        self.u_cmd = 0.0
        self.cmd_time = -math.inf  # wall time of the last valid command
        self.answered = False
        self.rejected = 0
        self.lockstep_timeouts = 0
        self.finished = False
        self._published_at = time.monotonic()
        self._ready = False
        self._meas = self.backend.initial()
        if self.lockstep:
            self.create_timer(min(0.05, self.lockstep_timeout / 4), self._lockstep_watchdog)
            self.create_timer(0.05, self._start_when_connected)
        else:
            self.create_timer(self.dt, self._realtime_tick)
        self.get_logger().info(
            f"{self.rig.system} rig, backend {self.backend_name}, {'lockstep' if self.lockstep else 'real time'}, "
            f"sample period {self.dt * 1e3:g} ms"
        )

    def _check(self, params):
        from rcl_interfaces.msg import SetParametersResult

        for p in params:
            if p.name in ("lockstep_timeout", "command_timeout") and not (isinstance(p.value, float) and math.isfinite(p.value) and p.value >= 0):
                return SetParametersResult(successful=False, reason=f"{p.name} must be a finite number >= 0")
        for p in params:
            if p.name == "lockstep_timeout":
                self.lockstep_timeout = p.value
            elif p.name == "command_timeout":
                self.command_timeout = p.value
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ I/O
    @property
    def t(self) -> float:
        return self.k * self.dt

    def _publish(self) -> None:
        stamp_t = self.t
        if self.pub_clock is not None:
            c = Clock()
            c.clock = to_time(stamp_t)
            self.pub_clock.publish(c)
        m = self._meas
        self.pub_js.publish(joint_state(stamp_t, self.names, (m.position, m.angle), (), (self.u_held, 0.0)))
        truth = self.backend.ground_truth()
        if truth is not None:
            self.pub_truth.publish(joint_state(stamp_t, self.names, (truth[1], truth[3]), (truth[0], truth[2])))
        self._published_at = time.monotonic()
        self.answered = False

    def _on_command(self, msg: Float64) -> None:
        u = float(msg.data)
        if not math.isfinite(u):
            self.rejected += 1
            return
        self.u_cmd = u
        self.cmd_time = time.monotonic()
        if self.lockstep and self._ready and not self.answered and not self.finished:
            self.answered = True
            self._advance(self.u_cmd)

    def _advance(self, u: float) -> None:
        lim = self.rig.input_limit
        u = lim if u > lim else -lim if u < -lim else u
        self._meas = self.backend.sample(u)
        self.u_held = u
        self.k += 1
        if self.duration and self.t > self.duration + 1e-9:
            self.finished = True
            self.backend.close()
            return
        self._publish()

    # ------------------------------------------------------------------ modes
    def _start_when_connected(self) -> None:
        if self._ready:
            return
        # start once the graph can answer: an estimator and a supervisor are up
        if (self.pub_js.get_subscription_count() > 0 and self.count_publishers(topics.STATE_ESTIMATE) > 0
                and self.count_publishers(topics.COMMAND) > 0):
            self._ready = True
            self._publish()

    def _lockstep_watchdog(self) -> None:
        if not self._ready or self.answered or self.finished:
            return
        if time.monotonic() - self._published_at > self.lockstep_timeout:
            self.lockstep_timeouts += 1
            self.get_logger().warning(f"lockstep: no command for sample {self.k} within {self.lockstep_timeout} s; u = 0")
            self.answered = True
            self._advance(0.0)

    def _realtime_tick(self) -> None:
        if self.finished:
            return
        fresh = time.monotonic() - self.cmd_time <= self.command_timeout
        self._advance(self.u_cmd if fresh else 0.0)

    def stop_motor(self) -> None:
        self.u_cmd = 0.0
        self.backend.close()

    def report(self) -> str:
        return (f"driver: {self.k} samples, {self.lockstep_timeouts} lockstep timeouts, "
                f"{self.rejected} non-finite commands rejected")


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
