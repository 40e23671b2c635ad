"""estimator: turns each ``joint_states`` sample into a ``state_estimate`` (core: StateEstimator).

The EKF runs everywhere; near the upright the linear observer (``estimator.kind``
of the rig YAML, or the ``kind`` parameter, declared from :data:`PARAMS` into
:class:`EstimatorConfig`) provides the velocities, unless the kind is ``ekf``
(the EKF's velocities everywhere). The estimate carries the measured positions,
the estimated velocities and, in ``effort[0]``, the u held over the sample
(forwarded from the driver).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.node import Node
from sensor_msgs.msg import JointState

from .. import topics
from ..cdr import CdrError, stamp_ns
from ..loop.estimators import StateEstimator
from ..params import ESTIMATOR_KINDS
from .common import PUBLISH_QOS, SAMPLE_QOS, STATE_QOS, BadMessages, Health, run_nodes
from .conversions import BadMessage, estimate_layout, measurement_from, measurement_layout, t_from_ns
from .exclusive import ExclusiveSubscription, report_only
from .outputs import sample_publisher, state_subscription
from .parameters import Param, declare
from .rig_parameters import declare_rig

#: ``yaml``: the rig file's ``estimator.kind``; else one of the loader's estimator kinds.
KINDS = ("yaml", *ESTIMATOR_KINDS)
PARAMS = (
    Param(
        "kind",
        "yaml",
        "linear observer near upright: yaml (the rig file's), kalman, place, or ekf everywhere",
        choices=KINDS,
    ),
)


@dataclass(frozen=True)
class EstimatorConfig:
    """The estimator's own parameters (besides ``system``, ``config`` and the rig keys).

    Attributes
    ----------
    kind : one of :data:`KINDS`
    """

    kind: str

    @property
    def estimator_kind(self) -> str | None:
        """What :class:`StateEstimator` takes: None for the rig file's kind."""
        return None if self.kind == "yaml" else self.kind


class EstimatorNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("estimator", **kwargs)
        self.rig = declare_rig(self)
        self.config = EstimatorConfig(**declare(self, PARAMS))
        self.kind = self.config.estimator_kind
        self.core = StateEstimator(self.rig, kind=self.kind)
        self.names = list(self.rig.joints)
        self.bad = BadMessages(self)
        self.restarts = 0
        #: measurements beyond this are not a rig's (fuzz, a broken bridge): dropped like non-finite ones
        self.plausible = (10.0 * self.rig.travel_limit, 1e4)
        # serialized both ways, by the loop's fixed layouts (conversions)
        self.layout_in, self.layout_out = measurement_layout(self.names), estimate_layout(self.names)
        self.pub = sample_publisher(self, JointState, topics.STATE_ESTIMATE, PUBLISH_QOS)
        self.epoch_ns = 0  # the driver's run start (driver/epoch, latched) [ns]: log lines give run time
        state_subscription(self, Time, topics.DRIVER_EPOCH, self._on_epoch, STATE_QOS)
        # from the driver alone: another publisher is logged as an ERROR (the supervisor faults on it)
        dt = self.rig.sample_period
        self.js_in = ExclusiveSubscription(
            self,
            JointState,
            topics.JOINT_STATES,
            self._on_joint_states,
            SAMPLE_QOS,
            "driver",
            sample_period=dt,
            flow=report_only,
        )
        self.health = Health(
            self,
            self.rig.sample_period,
            lambda: {"bad_messages": self.bad.count, "restarts": self.restarts},
            lambda: (1, f"{self.bad.count} bad messages") if self.bad.count else (0, "ok"),
            hardware_id=self.rig.system,
        )

    def _on_joint_states(self, raw: bytes) -> None:
        self.health.stats.tick(time.monotonic())
        try:
            stamp, p, phi, u = measurement_from(raw, self.layout_in)
            if abs(p) > self.plausible[0] or abs(phi) > self.plausible[1] or abs(u) > self.rig.input_limit + 1e-9:
                raise BadMessage(f"joint_states out of any rig's range: p {p:g}, phi {phi:g}, u {u:g}")
            if not self.js_in.in_order(stamp):
                raise BadMessage(f"stamp {stamp * 1e-9:.9f} s does not follow the driver's samples")
        except BadMessage as exc:
            self.bad(topics.JOINT_STATES, exc)
            return
        try:
            x = self.core.update(phi, p, u)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError):
            x = (math.nan,) * 4  # diverged inside the filter (sin of inf ...)
        if not all(math.isfinite(v) for v in x):
            # the filter diverged: start it afresh from this measurement rather than publish garbage
            self.restarts += 1
            t = t_from_ns(stamp - self.epoch_ns)
            self.get_logger().error(f"estimate diverged at t={t:.3f}; estimator restarted ({self.restarts} so far)")
            self.core = StateEstimator(self.rig, kind=self.kind)
            x = self.core.update(phi, p, u)
        # the estimate carries the sample's own stamp
        self.pub.publish(self.layout_out.encode(stamp, (x[1], x[3]), (x[0], x[2]), (u, 0.0)))
        self.health.stats.done(time.monotonic())

    def _on_epoch(self, raw: bytes) -> None:
        try:
            self.epoch_ns = stamp_ns(raw)
        except CdrError:  # a malformed epoch: the texts keep the last one
            return


def main(argv: Sequence[str] | None = None) -> int:
    return run_nodes([EstimatorNode], argv, realtime="estimator")


if __name__ == "__main__":
    raise SystemExit(main())
