"""A node's ROS parameters, declared once from a table (ros2/demos style).

Each node lists its parameters as :class:`Param` rows (name, default, description with the
unit, range or choices, read-only or not) and reads them with :func:`declare` into a frozen
config dataclass. :func:`watch` installs the two callbacks rclpy offers for runtime changes:
an on-set callback that validates (a refused change keeps the old value and names the reason)
and a post-set callback that applies the accepted values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node


@dataclass(frozen=True)
class Param:
    """One ROS parameter of a node.

    ``low``/``high`` bound a number (inclusive); ``choices`` list the values a string may take;
    ``check`` is an extra rule (value -> reason, "" when fine). Read-only unless ``writable``.
    """

    name: str
    default: Any
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    writable: bool = False
    check: Callable[[Any], str] | None = None

    def descriptor(self) -> ParameterDescriptor:
        text = self.description + (f" [{self.unit}]" if self.unit else "")
        d = ParameterDescriptor(
            description=text,
            read_only=not self.writable,
            additional_constraints=("one of: " + ", ".join(self.choices)) if self.choices else "",
        )
        if self.low is not None and self.high is not None:
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                d.integer_range = [IntegerRange(from_value=int(self.low), to_value=int(self.high), step=1)]
            elif isinstance(self.default, float):
                d.floating_point_range = [
                    FloatingPointRange(from_value=float(self.low), to_value=float(self.high), step=0.0)
                ]
        return d

    def reason(self, value: Any) -> str:
        """Why ``value`` is not valid for this parameter ("" when it is)."""
        if isinstance(self.default, float) and isinstance(value, float) and not math.isfinite(value):
            return f"parameter '{self.name}': must be a finite number, got {value!r}"
        if self.choices and value not in self.choices:
            return f"parameter '{self.name}': must be one of {', '.join(self.choices)}, got {value!r}"
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if (self.low is not None and value < self.low) or (self.high is not None and value > self.high):
                return f"parameter '{self.name}': must be in [{self.low:g}, {self.high:g}], got {value!r}"
        if self.check is not None:
            extra = self.check(value)
            if extra:
                return f"parameter '{self.name}': {extra}"
        return ""


def declare(node: Node, params: Sequence[Param]) -> dict[str, Any]:
    """Declare every row on ``node``; their values by name. ValueError (one line naming the
    parameter) for a value of the wrong type, out of range or refused by ``check``."""
    values: dict[str, Any] = {}
    for p in params:
        try:
            value = node.declare_parameter(p.name, p.default, p.descriptor()).value
        except InvalidParameterTypeException as exc:
            got = type(getattr(exc, "parameter", None) or "").__name__
            raise ValueError(
                f"parameter '{p.name}': must be of type {type(p.default).__name__}"
                f"{f', got {got}' if got and got != 'str' else ''}"
            ) from None
        except InvalidParameterValueException:
            raise ValueError(f"parameter '{p.name}': must be in [{p.low:g}, {p.high:g}]") from None
        reason = p.reason(value)
        if reason:
            raise ValueError(reason)
        values[p.name] = value
    return values


def watch(
    node: Node,
    params: Sequence[Param],
    apply: Callable[[Mapping[str, Any]], None],
    validate: Callable[[Mapping[str, Any]], str] | None = None,
) -> None:
    """Runtime changes of the writable rows: each value checked on set (plus ``validate`` of
    the whole change, e.g. a rule between two parameters), then ``apply`` with the accepted ones."""
    rows = {p.name: p for p in params}

    def on_set(changes) -> SetParametersResult:
        mine = {c.name: c.value for c in changes if c.name in rows}
        for name, value in mine.items():
            reason = rows[name].reason(value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        reason = validate(mine) if validate is not None and mine else ""
        return SetParametersResult(successful=not reason, reason=reason)

    def post_set(changes) -> None:
        mine = {c.name: c.value for c in changes if c.name in rows}
        if mine:
            apply(mine)

    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(post_set)


#: The supervisor's composition parameters: the supervisor node declares them (so they show
#: with its other parameters) and the composition (nodes/graph.py) reads them to choose the nodes.
COMPOSITION = (
    Param("standalone", False, "run the supervisor alone (the other nodes as separate processes)"),
    Param("record", "", "record the run to this bag folder (composed graph only); empty: no recording"),
    Param(
        "record_in_process",
        False,
        "with record: run the recorder in the graph's process (shares the loop's GIL) instead of its own",
    ),
    Param(
        "on_record_failure",
        "stop",
        "with record, when the recording fails during the run: stop (the run ends, u = 0) or continue unrecorded",
        choices=("stop", "continue"),
    ),
    Param(
        "transport",
        "intra",
        "the composed graph's nodes hand each other their messages in process (intra: DDS only for "
        "readers outside the process, msg_docs/graph.md) or over DDS",
        choices=("intra", "dds"),
    ),
    Param("visualize", False, "serve the run to Foxglove from a visualizer process (msg_docs/visualizer.md)"),
    Param(
        "visualize_port", 8765, "with visualize: the port of its Foxglove WebSocket server", unit="1", low=0, high=65535
    ),
)


def _cpus_reason(value: Any) -> str:
    from ..realtime import cpus_reason

    return cpus_reason(value)


#: The real-time settings of a process's loop thread (ros2_control_node's names; opt-in here):
#: the process entry (nodes/common.py, ``run_process(..., realtime=NODE)``) reads them from the
#: parameters of the node NODE and applies them on the executor thread before it spins.
#: msg_docs/realtime.md has the details and the figures.
REALTIME = (
    Param(
        "thread_priority",
        0,
        "SCHED_FIFO priority of the loop's executor thread (DDS threads and a recorder stay "
        "SCHED_OTHER below it); 0: off, SCHED_OTHER. Refused by the OS: one warning, the loop runs as without",
        unit="1",
        low=0,
        high=99,
    ),
    Param(
        "cpu_affinity",
        [-1],
        "CPUs (0-based) the loop's executor thread may run on, e.g. [1]; [-1]: every CPU",
        unit="CPU numbers",
        check=_cpus_reason,
    ),
    Param(
        "lock_memory",
        False,
        "lock the process's memory in RAM (mlockall MCL_CURRENT | MCL_FUTURE) before the loop starts: "
        "no page faults in the loop; costs resident memory",
    ),
)
