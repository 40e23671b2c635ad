"""Rig parameters for a node: ``system`` + ``config`` (or ``--params-file`` keys) -> RigParams.

Every node declares ``system`` (linear | rotary) and ``config`` (a rig YAML; empty:
the packaged ``config/<system>.yaml``), both read-only. Rig keys given as ROS
parameters (``--params-file config/rotary.yaml`` or ``-p model.K:=100.0``)
override the file's values. The file is read and the result validated by the
core loader (:func:`pendulum_ros.params.read_parameter_file`, :func:`~pendulum_ros.params.rig_from_dict`;
the rig keys are its :data:`~pendulum_ros.params.RIG_KEYS`), so a bad value is one clear error
naming the file and key, and then re-declared read-only so ``ros2 param get``
shows what the node runs with.
"""

from __future__ import annotations

from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from ..params import RIG_KEYS, SYSTEMS, ConfigError, RigParams, default_config, read_parameter_file, rig_from_dict


def read_only(description: str, constraints: str = "") -> ParameterDescriptor:
    return ParameterDescriptor(description=description, read_only=True, additional_constraints=constraints)


def _overrides(node: Node) -> dict[str, Any]:
    """Parameter overrides given to this node (params files, -p), by name."""
    raw = getattr(node, "_parameter_overrides", {}) or {}
    return {name: p.value for name, p in raw.items()}


def _set_nested(d: dict[str, Any], dotted: str, value: Any) -> None:
    *path, last = dotted.split(".")
    for key in path:
        d = d.setdefault(key, {})
        if not isinstance(d, dict):
            raise ConfigError(f"parameter '{dotted}': '{key}' is not a section")
    d[last] = list(value) if isinstance(value, (list, tuple)) else value


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def declare_rig(node: Node) -> RigParams:
    """Declare ``system``, ``config`` and the rig keys; return the validated rig (ConfigError if bad)."""
    system = node.declare_parameter("system", "linear", read_only("which rig", "one of: " + ", ".join(SYSTEMS))).value
    config = node.declare_parameter(
        "config", "", read_only("rig YAML file; empty: packaged config/<system>.yaml")
    ).value
    if system not in SYSTEMS:
        raise ConfigError(f"parameter 'system': unknown system {system!r}; expected one of {', '.join(SYSTEMS)}")
    path = config or str(default_config(system))
    params = dict(read_parameter_file(path))  # the core's reader: its errors name line and column
    overridden = {k: v for k, v in _overrides(node).items() if k.split(".")[0] in RIG_KEYS}
    for name, value in overridden.items():
        _set_nested(params, name, value)
    params["system"] = system
    source = path + (" + parameters" if overridden else "")
    rig = rig_from_dict(params, source)
    if rig.system != system:  # pragma: no cover - system is forced above
        raise ConfigError(f"{path}: key 'system': file is for {rig.system!r}, not {system!r}")
    for name, value in _flatten({k: v for k, v in params.items() if k in RIG_KEYS}).items():
        if not node.has_parameter(name):
            try:
                node.declare_parameter(name, value, read_only("rig parameter (see msg_docs/conventions.md)"))
            except Exception:  # noqa: BLE001 - a value ROS parameters cannot hold (e.g. a full matrix)
                pass
    return rig
