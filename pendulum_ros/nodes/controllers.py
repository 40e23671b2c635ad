"""lqr_controller and dynamic_controller: one balance controller each (core: BalanceRunner).

Per ``state_estimate`` the node runs its controller with the supervisor's last
``supervisor/mode`` and ``supervisor/reference`` (both latched, on change) and publishes
``<name>/command_stamped`` (sensor_msgs/JointState, ``effort = [u]``, stamped with the
estimate it answers, which the supervisor pairs with that sample) and, while someone
subscribes, its Float64 twin ``<name>/command`` (for people, plots and bags). Every
per-sample message travels serialized (``conversions``). Gains come from the rig YAML at
start-up; the lqr_controller's one parameter of its own (``weights``) is declared from
:data:`LQR_PARAMS` into :class:`LqrConfig`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Sequence

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String

from .. import topics
from ..loop.balance import BalanceRunner
from ..loop.dynamic import DynamicController
from ..loop.lqr import WEIGHT_SETS, LqController
from ..loop.supervisor import Mode
from .common import PUBLISH_QOS, SAMPLE_QOS, STATE_QOS, BadMessages, Health, run_nodes
from .conversions import (
    BadMessage,
    command_layout,
    encode_float64,
    estimate_from,
    estimate_layout,
    float_from,
    string_from,
)
from .exclusive import ExclusiveSubscription, report_only
from .outputs import OnDemand, sample_publisher, state_subscription
from .parameters import Param, declare
from .rig_parameters import declare_rig

MODES = {m.value: m for m in Mode}

#: The LQ weight sets of the rig YAML (``lqr.Q/R`` and ``lqr.conservative_Q/R``, 4.1.1).
LQR_PARAMS = (Param("weights", "standard", "LQ weight set of the rig YAML", choices=WEIGHT_SETS),)


@dataclass(frozen=True)
class LqrConfig:
    """The lqr_controller's own parameters (besides ``system``, ``config`` and the rig keys).

    Attributes
    ----------
    weights : which LQ weight set of the rig YAML the gain is designed from
    """

    weights: str


class ControllerNode(Node):
    def __init__(self, name: str, make: Callable, **kwargs) -> None:
        super().__init__(f"{name}_controller", **kwargs)
        self.rig = declare_rig(self)
        self.controller_name = name
        self.runner = BalanceRunner(make(self), self.rig.input_limit)
        self.mode = Mode.IDLE
        self.reference = 0.0
        self.bad = BadMessages(self)
        self.joint = [self.rig.joints[0]]
        # mode and reference first: when they and an estimate are ready together, they are taken first.
        # The reference is the supervisor's protocol topic (on change, latched), not its per-sample twin.
        state_subscription(self, String, topics.MODE, self._on_mode, STATE_QOS)
        state_subscription(self, Float64, topics.SETPOINT, self._on_reference, STATE_QOS)
        self.layout_in, self.layout_out = estimate_layout(self.rig.joints), command_layout(self.joint[0])
        self.pub = OnDemand(self, Float64, f"{name}/command", PUBLISH_QOS)  # convenience
        self.pub_stamped = sample_publisher(self, JointState, f"{name}/command_stamped", PUBLISH_QOS)
        # from the estimator alone: another publisher is logged as an ERROR (the supervisor faults on it)
        self.sub_est = ExclusiveSubscription(
            self, JointState, topics.STATE_ESTIMATE, self._on_estimate, SAMPLE_QOS, "estimator", flow=report_only
        ).sub
        self.health = Health(
            self,
            self.rig.sample_period,
            lambda: {
                "bad_messages": self.bad.count,
                "mode": self.mode.value,
                # publishers matched to its input: 0 means it cannot answer yet (a late DDS match)
                "matched_state_estimate": self.sub_est.get_publisher_count(),
            },
            lambda: (1, f"{self.bad.count} bad messages") if self.bad.count else (0, "ok"),
            hardware_id=self.rig.system,
        )

    def _on_mode(self, raw: bytes) -> None:
        try:
            words = string_from(raw).split(maxsplit=1)
        except BadMessage:
            return
        mode = MODES.get(words[0]) if words else None
        if mode is not None:
            self.mode = mode

    def _on_reference(self, raw: bytes) -> None:
        try:
            r = float_from(raw)
        except BadMessage as exc:
            self.bad(topics.SETPOINT, exc)
            return
        if abs(r) > 100.0 * self.rig.travel_limit:
            self.bad(topics.SETPOINT, f"{r:g} is beyond any rig's travel")  # a broken publisher
            return
        self.reference = r

    def _on_estimate(self, raw: bytes) -> None:
        self.health.stats.tick(time.monotonic())
        try:
            stamp, x, u_prev = estimate_from(raw, self.layout_in)
        except BadMessage as exc:
            self.bad(topics.STATE_ESTIMATE, exc)
            return
        u = float(self.runner.step(x, u_prev, self.mode, self.reference))
        self.pub_stamped.publish(self.layout_out.encode(stamp, (), (), (u,)))  # stamped with the estimate it answers
        if self.pub.wanted():
            self.pub.publish(encode_float64(u))
        self.health.stats.done(time.monotonic())


class LqrControllerNode(ControllerNode):
    def __init__(self, **kwargs) -> None:
        def make(node: Node) -> LqController:
            node.config = LqrConfig(**declare(node, LQR_PARAMS))
            return LqController(node.rig, node.config.weights)

        super().__init__("lqr", make, **kwargs)


class DynamicControllerNode(ControllerNode):
    def __init__(self, **kwargs) -> None:
        super().__init__("dynamic", lambda node: DynamicController(node.rig), **kwargs)


def main_lqr(argv: Sequence[str] | None = None) -> int:
    return run_nodes([LqrControllerNode], argv, realtime="lqr_controller")


def main_dynamic(argv: Sequence[str] | None = None) -> int:
    return run_nodes([DynamicControllerNode], argv, realtime="dynamic_controller")
