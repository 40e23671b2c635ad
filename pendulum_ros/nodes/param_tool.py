"""param: a node's parameters over its standard parameter services (``ros2 param`` for machines without the ros2 CLI).

    python -m pendulum_ros param list /supervisor
    python -m pendulum_ros param get /supervisor active_controller      # String value is: lqr
    python -m pendulum_ros param set /supervisor active_controller dynamic
    python -m pendulum_ros param describe /supervisor reference

VALUE is read as ``ros2 param set`` reads it (a YAML scalar or list: true, 3, 0.05, text, [1.0, 2.0]).
Exit 0 done; 1 the node refused the value (its reason is printed) or has no such parameter;
2 the node did not answer within --timeout, or a usage error (one line).
"""

from __future__ import annotations

import sys
from typing import Any, Sequence

from ..cli.common import number
from .tool_session import OneLineParser, absolute_name, call_service, parse, run_guarded, tool_node

#: rcl_interfaces/msg/ParameterType: number -> (the name ros2 param prints, the label of ``get``)
TYPES = {
    0: ("not set", "Parameter not set."),
    1: ("boolean", "Boolean value is:"),
    2: ("integer", "Integer value is:"),
    3: ("double", "Double value is:"),
    4: ("string", "String value is:"),
    5: ("byte array", "Byte values are:"),
    6: ("boolean array", "Boolean values are:"),
    7: ("integer array", "Integer values are:"),
    8: ("double array", "Double values are:"),
    9: ("string array", "String values are:"),
}


def _parser() -> OneLineParser:
    common = OneLineParser(add_help=False)
    common.add_argument("--namespace", default="/", help="namespace for a relative node name (default /)")
    common.add_argument(
        "--timeout",
        type=number("--timeout", 0, low_open=True),
        default=5.0,
        help="seconds to wait for the node's answer (default 5)",
    )
    ap = OneLineParser(prog="pendulum_ros param", description=__doc__.splitlines()[0])
    verbs = ap.add_subparsers(dest="verb", required=True, metavar="{list,get,set,describe}")
    v = verbs.add_parser("list", parents=[common], help="the names of the node's parameters")
    v.add_argument("node")
    v = verbs.add_parser("get", parents=[common], help="one parameter's value")
    v.add_argument("node")
    v.add_argument("name")
    v.add_argument("--hide-type", action="store_true", help="print the value only")
    v = verbs.add_parser("set", parents=[common], help="set one parameter (the node's validators may refuse it)")
    v.add_argument("node")
    v.add_argument("name")
    v.add_argument("value", help="a YAML value, read like ros2 param set: true, 3, 0.05, dynamic, [1.0, 2.0]")
    v = verbs.add_parser("describe", parents=[common], help="type, description and constraints of parameters")
    v.add_argument("node")
    v.add_argument("names", nargs="+")
    return ap


def parameter_value(text: str):
    """``text`` as an rcl_interfaces/ParameterValue, typed as ``ros2 param set`` types it
    (rclpy's YAML reading); text YAML cannot read at all is a string."""
    import yaml
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rclpy.parameter import get_parameter_value

    try:
        return get_parameter_value(text)
    except yaml.YAMLError:
        return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=text)


def value_text(value: Any) -> tuple[str, Any]:
    """(label, python value) of a ParameterValue, as ``ros2 param get`` prints it."""
    from rclpy.parameter import parameter_value_to_python

    label = TYPES.get(value.type, (f"type {value.type}", f"Type {value.type} value is:"))[1]
    return label, parameter_value_to_python(value)


def refusal_text(reason: str, name: str, target: str) -> str:
    """The node's refusal of ``name``, with rclpy's type numbers named ("expected '3' got '2'" ->
    double, integer) and its "undeclared parameter(s): []" naming the parameter."""
    import re

    if reason.startswith("Invalid access to undeclared parameter"):
        return f"{target} has no parameter {name} (the names: param list {target})"
    m = re.search(r"expected '(\d+)' got '(\d+)'", reason)
    if m:
        want, got = (TYPES.get(int(g), (g,))[0] for g in m.groups())
        reason = f"{reason} (the parameter is {want}, the value {got}"
        reason += "; write a double with a decimal point, e.g. 1.0)" if want == "double" and got == "integer" else ")"
    return reason


def _list(node, executor, target: str, args) -> int:
    from rcl_interfaces.srv import ListParameters

    res = call_service(
        node, executor, ListParameters, f"{target}/list_parameters", ListParameters.Request(), args.timeout
    )
    if isinstance(res, str):
        return _no_answer(target, res)
    for name in sorted(res.result.names):
        print(f"  {name}")
    return 0


def _get(node, executor, target: str, args) -> int:
    from rcl_interfaces.srv import GetParameters

    req = GetParameters.Request(names=[args.name])
    res = call_service(node, executor, GetParameters, f"{target}/get_parameters", req, args.timeout)
    if isinstance(res, str):
        return _no_answer(target, res)
    if not res.values or res.values[0].type == 0:
        print(f"error: {target} has no parameter {args.name}", file=sys.stderr)
        return 1
    label, value = value_text(res.values[0])
    print(value if args.hide_type else f"{label} {value}")
    return 0


def _set(node, executor, target: str, args) -> int:
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import SetParameters

    req = SetParameters.Request(parameters=[Parameter(name=args.name, value=parameter_value(args.value))])
    res = call_service(node, executor, SetParameters, f"{target}/set_parameters", req, args.timeout)
    if isinstance(res, str):
        return _no_answer(target, res)
    result = res.results[0]
    if result.successful:
        print("Set parameter successful" + (f": {result.reason}" if result.reason else ""))
        return 0
    print(f"Setting parameter failed: {refusal_text(result.reason, args.name, target) or 'refused'}", file=sys.stderr)
    return 1


def _describe(node, executor, target: str, args) -> int:
    from rcl_interfaces.srv import DescribeParameters

    req = DescribeParameters.Request(names=list(args.names))
    res = call_service(node, executor, DescribeParameters, f"{target}/describe_parameters", req, args.timeout)
    if isinstance(res, str):
        return _no_answer(target, res)
    if len(res.descriptors) != len(args.names):
        print(f"error: {target} has no parameter among {', '.join(args.names)}", file=sys.stderr)
        return 1
    for d in res.descriptors:
        print("\n".join(describe_lines(d)))
    return 0


def describe_lines(d) -> list[str]:
    """A ParameterDescriptor as ``ros2 param describe`` prints it."""
    lines = [f"Parameter name: {d.name}", f"  Type: {TYPES.get(d.type, (str(d.type),))[0]}"]
    if d.description:
        lines.append(f"  Description: {d.description}")
    lines.append("  Constraints:")
    if d.read_only:
        lines.append("    Read only: true")
    ranges = list(d.floating_point_range) + list(d.integer_range)
    if ranges:
        lines += [f"    Min value: {ranges[0].from_value}", f"    Max value: {ranges[0].to_value}"]
        if ranges[0].step:
            lines.append(f"    Step: {ranges[0].step}")
    if d.additional_constraints:
        lines.append(f"    Additional constraints: {d.additional_constraints}")
    return lines


def _no_answer(target: str, why: str) -> int:
    print(f"error: node {target} did not answer: {why}", file=sys.stderr)
    return 2


VERBS = {"list": _list, "get": _get, "set": _set, "describe": _describe}


def main(argv: Sequence[str] | None = None) -> int:
    args = parse(_parser(), None if argv is None else list(argv))
    if isinstance(args, int):
        return args
    target = absolute_name(args.node, args.namespace)

    def body() -> int:
        with tool_node("param", args.namespace) as (node, executor):
            return VERBS[args.verb](node, executor, target, args)

    return run_guarded("pendulum_ros param", body)


if __name__ == "__main__":
    raise SystemExit(main())
