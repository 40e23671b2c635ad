"""The composed graph: which nodes one process runs, built from node factories.

``python -m pendulum_ros supervisor [--ros-args ...]`` runs the whole graph in one process::

    recorder (with record:=DIR), estimator, lqr_controller, dynamic_controller, supervisor, driver

in that order (the recorder subscribes before anything is published), or, with
``standalone:=true``, the supervisor alone against nodes started as separate processes.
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

import sys
from dataclasses import dataclass
from typing import Callable, Sequence

from rclpy.node import Node

from .common import run_process
from .parameters import COMPOSITION, declare

NodeFactory = Callable[[], Node]


@dataclass(frozen=True)
class Composition:
    """What the supervisor's parameters ask this process to run."""

    standalone: bool = False
    record: str = ""


def read_composition(context=None) -> Composition:
    """``standalone`` and ``record`` as the supervisor will see them (after rclpy.init)."""
    probe = Node("supervisor", context=context, start_parameter_services=False, enable_rosout=False)
    try:
        return Composition(**declare(probe, COMPOSITION))
    finally:
        probe.destroy_node()


def factories(composition: Composition, driver: NodeFactory | None = None) -> list[tuple[str, NodeFactory]]:
    """(role, factory) in creation order for ``composition``; ``driver`` replaces the driver's."""
    from .supervisor import SupervisorNode

    if composition.standalone:
        return [("supervisor", SupervisorNode)]
    from .controllers import DynamicControllerNode, LqrControllerNode
    from .driver import DriverNode
    from .estimator import EstimatorNode

    roles: list[tuple[str, NodeFactory]] = []
    if composition.record:
        from .recorder import RecorderNode

        roles.append(("recorder", RecorderNode))
    roles += [
        ("estimator", EstimatorNode),
        ("lqr_controller", LqrControllerNode),
        ("dynamic_controller", DynamicControllerNode),
        ("supervisor", SupervisorNode),
        ("driver", driver or DriverNode),
    ]
    return roles


class Graph:
    """The nodes of this process by role, and the end-of-run rules between them."""

    def __init__(self, driver: NodeFactory | None = None) -> None:
        self.driver_factory = driver
        self.nodes: dict[str, Node] = {}

    def build(self, built: list[Node]) -> None:
        """Create every node of the composition (``built`` collects them for clean-up)."""
        for role, make in factories(read_composition(), self.driver_factory):
            node = make()
            built.append(node)
            self.nodes[role] = node

    def finished(self) -> bool:
        sup, drv = self.nodes.get("supervisor"), self.nodes.get("driver")
        if sup is not None and drv is not None and drv.finished:
            sup.end_run()
        return bool(sup is not None and sup.finished)

    def on_exit(self) -> None:
        drv, sup = self.nodes.get("driver"), self.nodes.get("supervisor")
        if drv is not None:
            drv.stop_motor()
            print(drv.report())
        if sup is not None:
            print(sup.report())
            sup.zero_command()


def run_graph(argv: Sequence[str] | None = None, *, driver: NodeFactory | None = None) -> int:
    """Run the supervisor's graph in this process (exit 0 at the end of the run, 2 on bad input)."""
    args = list(sys.argv[1:] if argv is None else argv)
    graph = Graph(driver)
    return run_process(graph.build, args, until=graph.finished, on_exit=graph.on_exit)
