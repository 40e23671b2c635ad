"""A node's parameters as its ROS arguments give them, read before ``rclpy.init``.

The composed graph chooses its process's middleware profile (nodes/common.py,
``middleware_profile``) from the supervisor's ``transport``, ``standalone``, ``record`` and
``record_in_process``, and Fast DDS reads that profile when the process's participant is created:
before any node could declare a parameter. :func:`parameters_before_init` reads them from the same
``--ros-args`` as rcl does: ``-p``/``--param`` rules (``name:=value``, ``node:name:=value``) and
``--params-file`` YAML (``node`` / ``/ns/node`` / ``/**`` sections, nested namespaces too), later
ones winning, values parsed as YAML. The graph checks the node's own reading against it once the
node exists (nodes/graph.py), so a form this misses is one clear error, never a wrong profile.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterator, Sequence

import yaml

_PARAM_FLAGS = ("-p", "--param")
_FILE_FLAG = "--params-file"
_WILDCARDS = ("*", "**")


def _ros_sections(args: Sequence[str]) -> Iterator[tuple[str, str]]:
    """(flag, value) of every ``-p`` and ``--params-file`` inside ``--ros-args`` ... ``--``."""
    inside, i = False, 0
    while i < len(args):
        a = args[i]
        if a == "--ros-args":
            inside = True
        elif a == "--":
            inside = False
        elif inside and a in (*_PARAM_FLAGS, _FILE_FLAG) and i + 1 < len(args):
            yield a, args[i + 1]
            i += 1
        i += 1


def _for_node(path: str, node: str) -> bool:
    """Whether the node key ``path`` (``supervisor``, ``/rig_a/supervisor``, ``/**``) names ``node``."""
    last = path.strip("/").split("/")[-1] if path.strip("/") else ""
    return last == node or last in _WILDCARDS


def _file_values(path: str, node: str) -> dict[str, Any]:
    """The ``ros__parameters`` of ``node`` in a parameter file ({} when it cannot be read: rcl says why)."""
    try:
        doc = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError):
        return {}
    found: dict[str, Any] = {}

    def walk(tree: Any, keys: list[str]) -> None:
        if not isinstance(tree, dict):
            return
        for key, value in tree.items():
            if key == "ros__parameters":
                if isinstance(value, dict) and _for_node("/".join(keys), node):
                    found.update(value)
            else:
                walk(value, [*keys, str(key)])

    walk(doc, [])
    return found


def parameters_before_init(args: Sequence[str], node: str, names: Sequence[str]) -> dict[str, Any]:
    """The values of ``names`` the ROS arguments ``args`` give the node ``node`` (absent: not given)."""
    values: dict[str, Any] = {}
    for flag, value in _ros_sections(args):
        if flag == _FILE_FLAG:
            values.update({k: v for k, v in _file_values(value, node).items() if k in names})
            continue
        rule, sep, text = value.partition(":=")
        if not sep:
            continue
        target, _, name = rule.rpartition(":")
        if name in names and (not target or _for_node(target, node)):
            try:
                values[name] = yaml.safe_load(text) if text else ""
            except yaml.YAMLError:
                values[name] = text
    return values
