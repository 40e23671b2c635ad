"""``python -m pendulum_ros NODE --help``: a node's parameters from its ``Param`` tables.

Printed without rclpy.init, without a ROS context and without creating a node: name, type,
default, range or choices, whether it may change at run time, and the description with its
unit. Rows whose default or range depends on the rig (or on ``lockstep`` / ``backend``) are
evaluated for each packaged rig and variant, and every distinct value is shown with where it
applies, e.g. ``0.0008 (linear) | 0.004 (rotary) | 5 (lockstep)``.
"""

from __future__ import annotations

import sys
from typing import Any, Callable, Sequence

from ..params import SYSTEMS, load_system
from .parameters import REALTIME, Param

#: ``(variant label, rows)`` for every rig / variant of one node.
Variants = list[tuple[str, Sequence[Param]]]

#: The rig's own parameters, declared by ``rig_parameters.declare_rig`` on every node but the recorder.
RIG_ROWS = (
    Param("system", "linear", "which rig", choices=SYSTEMS),
    Param("config", "", "rig YAML file; empty: the packaged config/<system>.yaml"),
)
RIG_NOTE = (
    "Rig keys (sample_period, input_limit, travel_limit, model.K, lqr.R, ...; msg_docs/conventions.md) given "
    "as -p or --params-file override the rig YAML; they are validated like the YAML."
)


def _supervisor() -> Variants:
    from .supervisor import PARAMS, autostart_param, rig_dependent_params

    rigs = [load_system(system) for system in SYSTEMS]
    return [
        (
            f"{rig.system} {'lockstep' if lockstep else 'real-time'} {backend}",
            (*PARAMS, *rig_dependent_params(lockstep, rig), autostart_param(backend)),
        )
        for lockstep in (False, True)
        for rig in rigs
        for backend in ("sim", "serial")
    ]


def _driver() -> Variants:
    from .driver import BACKEND, driver_params
    from .recorder_gate import GATE_PARAMS

    rigs = [load_system(system) for system in SYSTEMS]
    return [
        (f"{rig.system} {backend}", (BACKEND, *driver_params(rig, backend), *GATE_PARAMS, *REALTIME))
        for backend in ("sim", "serial")
        for rig in rigs
    ]


def _estimator() -> Variants:
    from .estimator import PARAMS

    return [("", (*PARAMS, *REALTIME))]


def _lqr() -> Variants:
    from .controllers import LQR_PARAMS

    return [("", (*LQR_PARAMS, *REALTIME))]


def _recorder() -> Variants:
    from .recorder import PARAMS

    return [("", PARAMS)]


def _visualizer() -> Variants:
    from .visualizer import PARAMS

    return [("", PARAMS)]


#: executable -> (summary, its rows, whether it declares the rig's parameters)
NODES: dict[str, tuple[str, Callable[[], Variants], bool]] = {
    "supervisor": (
        "the composed graph (driver, estimator, both controllers, supervisor; a recorder with record:=DIR); "
        "the supervisor's parameters below, the other nodes take theirs from the same arguments",
        _supervisor,
        True,
    ),
    "driver": ("the rig's I/O at its sample period, the last line before the motor", _driver, True),
    "estimator": ("the state estimate from the measured positions", _estimator, True),
    "lqr_controller": ("the LQ balance controller (4.1)", _lqr, True),
    "dynamic_controller": ("the double-loop dynamic balance controller (4.2)", lambda: [("", REALTIME)], True),
    "recorder": ("writes the graph's topics to a rosbag2 bag", _recorder, False),
    "visualizer": ("serves the running rig to Foxglove over its WebSocket protocol", _visualizer, True),
}


def wants_help(args: Sequence[str] | None) -> bool:
    """``-h`` / ``--help`` among the arguments before ``--ros-args``."""
    args = list(sys.argv[1:] if args is None else args)
    head = args[: args.index("--ros-args")] if "--ros-args" in args else args
    return "-h" in head or "--help" in head


def executable_name(argv0: str | None = None) -> str:
    """The executable's name from ``sys.argv[0]`` ("pendulum_ros NAME" or a console script's path)."""
    text = sys.argv[0] if argv0 is None else argv0
    return text.replace("\\", "/").split("/")[-1].split()[-1] if text.strip() else ""


def _type_name(default: Any) -> str:
    if isinstance(default, bool):
        return "bool"
    if isinstance(default, int):
        return "integer"
    if isinstance(default, float):
        return "double"
    if isinstance(default, (list, tuple)):
        inner = _type_name(default[0]) if default else "string"
        return f"{inner}[]"
    return "string"


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_show(v) for v in value if v != "") + "]"
    return repr(value) if value == "" else str(value)


def _range(p: Param) -> str:
    if p.choices:
        return "one of: " + ", ".join(p.choices)
    if p.low is not None and p.high is not None and not isinstance(p.default, bool):
        return f"[{_show(p.low)}, {_show(p.high)}]"
    return "-"


def _where(labels: list[str], every: list[str]) -> str:
    """The shortest text for the variants ``labels`` among ``every``: one word all of them and only
    they share (e.g. ``lockstep``), else the labels themselves."""
    for word in dict.fromkeys(w for label in labels for w in label.split()):
        if [label for label in every if word in label.split()] == labels:
            return word
    return ", ".join(labels)


def _merged(values: list[tuple[str, str]]) -> str:
    """One text, or each distinct value with the variants it applies to."""
    distinct: dict[str, list[str]] = {}
    for label, text in values:
        distinct.setdefault(text, []).append(label)
    if len(distinct) == 1:
        return next(iter(distinct))
    every = [label for label, _text in values]
    return " | ".join(f"{text} ({_where(labels, every)})" for text, labels in distinct.items())


def rows_table(variants: Variants) -> list[list[str]]:
    """``[name, type, default, range, runtime, description]`` per parameter, variants merged."""
    names: list[str] = []
    by_name: dict[str, list[tuple[str, Param]]] = {}
    for label, rows in variants:
        for p in rows:
            if p.name not in by_name:
                names.append(p.name)
            by_name.setdefault(p.name, []).append((label, p))
    table = []
    for name in names:
        seen = by_name[name]
        first = seen[0][1]
        default = _merged([(label, _show(p.default)) for label, p in seen])
        span = _merged([(label, _range(p)) for label, p in seen])
        unit = f" [{first.unit}]" if first.unit else ""
        runtime = "yes" if first.writable else "no"
        table.append([name, _type_name(first.default), default, span, runtime, first.description + unit])
    return table


def node_help(name: str) -> str:
    """The help text of the node executable ``name`` (a KeyError for an unknown one)."""
    summary, variants, rig = NODES[name]
    table = rows_table([("", RIG_ROWS)] + variants() if rig else variants())
    lines = [
        f"usage: pendulum_ros {name} [-h] [--ros-args -p NAME:=VALUE ... --params-file FILE ...]",
        "",
        f"{name}: {summary}.",
        "",
        "parameters (name, type, runtime change; default; range or choices; description):",
    ]
    for pname, kind, default, span, runtime, description in table:
        change = "writable at run time" if runtime == "yes" else "read-only"
        lines.append(f"  {pname} ({kind}, {change}); default {default}; range {span}")
        lines.append(f"      {description}")
    if rig:
        lines += ["", RIG_NOTE]
    lines += ["", "A bad value is one line naming the parameter, exit 2; a refused runtime change names its reason."]
    return "\n".join(lines)


def print_help_if_asked(args: Sequence[str] | None, name: str | None = None) -> bool:
    """Print the help of ``name`` (default: from ``sys.argv[0]``) if ``args`` ask for it; True if printed."""
    if not wants_help(args):
        return False
    name = name or executable_name()
    if name not in NODES:
        print(f"usage: pendulum_ros {name} [--ros-args ...] (parameters: see msg_docs/)")
        return True
    print(node_help(name))
    return True
