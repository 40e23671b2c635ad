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

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.node import Node

from ..params import (
    RIG_KEYS,
    SAMPLE_PERIOD_RANGE,
    SYSTEMS,
    WEIGHT_RANGE,
    ConfigError,
    RigParams,
    default_config,
    read_parameter_file,
    rig_from_dict,
)


def read_only(description: str, constraints: str = "") -> ParameterDescriptor:
    return ParameterDescriptor(description=description, read_only=True, additional_constraints=constraints)


#: Every rig key of the YAML as a parameter: (description, unit, range text). In the unit and the
#: text, ``{p}`` is the position unit (m: linear, rad: rotary) and ``{j}`` the position joint (cart,
#: arm); unit ``1``: dimensionless (u is the normalized motor voltage, |u| <= 1). The ranges are the
#: core loader's checks (``params.rig_from_dict``), which refuse anything outside them.
RIG_DESCRIPTIONS: dict[str, tuple[str, str, str]] = {
    "joints": ("joint names [position joint, pendulum joint], as in joint_states", "", ""),
    "sample_period": ("the loop's sample period", "s", "[1e-4, 0.1]"),
    "input_limit": ("largest |u|, the normalized motor voltage", "1", "(0, 1]"),
    "travel_limit": ("{j} travel either side of the start before the driver e-stops", "{p}", "> 0"),
    "encoder.position_per_count": ("{j} encoder resolution", "{p}/count", "!= 0"),
    "encoder.angle_per_count": ("pendulum encoder resolution (its sign: the counting direction)", "rad/count", "!= 0"),
    "encoder.noise_std": ("extra white measurement noise of the simulator on [position, angle]", "{p}, rad", ">= 0"),
    "model.K": ("motor constant of the nonlinear model (2.11)-(2.12)", "{p}/s^2", ""),
    "model.K1": ("pendulum -> {j} interaction of the model", "{p}/rad", "K1*K2 < 1"),
    "model.K2": ("{j} -> pendulum interaction of the model", "rad/{p}", "K1*K2 < 1"),
    "model.b": ("{j} viscous friction (and motor dynamics)", "1/s", ">= 0"),
    "model.mu": ("{j} Coulomb friction", "{p}/s^2", ">= 0"),
    "model.omega_n": ("pendulum natural frequency", "rad/s", "> 0"),
    "model.delta": ("pendulum viscous damping", "1/s", ">= 0"),
    "model.mu_p": ("pendulum Coulomb friction", "rad/s^2", ">= 0"),
    "model.coulomb_velocity_epsilon": ("width of the smoothed sgn of the Coulomb terms", "{p}/s or rad/s", "> 0"),
    "design_model.source": ("where the Coulomb-free design model (2.15)-(2.16) comes from", "", ""),
    "design_model.K": ("motor constant of the design model", "{p}/s^2", ""),
    "design_model.K1": ("pendulum -> {j} interaction of the design model", "{p}/rad", "K1*K2 < 1"),
    "design_model.K2": ("{j} -> pendulum interaction of the design model", "rad/{p}", "K1*K2 < 1"),
    "design_model.b": ("{j} viscous friction of the design model", "1/s", ">= 0"),
    "design_model.omega_n": ("pendulum natural frequency of the design model", "rad/s", "> 0"),
    "design_model.delta": ("pendulum damping of the design model", "1/s", ">= 0"),
    "lqr.Q": ("LQ state weight, diagonal of [{j} velocity, {j}, pendulum velocity, phi - pi, integral]", "1", ""),
    "lqr.R": ("LQ input weight", "1", "[1e-6, 1e6]"),
    "lqr.conservative_Q": ("LQ state weight of the repeated swing-up set (4.1.1), diagonal", "1", ""),
    "lqr.conservative_R": ("LQ input weight of the repeated swing-up set", "1", "[1e-6, 1e6]"),
    "lqr.reference_rate_limit": ("largest rate of the reference the LQ controller follows", "{p}/s", "> 0"),
    "estimator.kind": ("kalman or place (the linear observer near the upright) or ekf (the EKF everywhere)", "", ""),
    "estimator.place_poles": ("observer poles for pole placement", "1/s", "< 0"),
    "estimator.kalman_Q": ("Kalman process noise covariance, diagonal", "1", ">= 0"),
    "estimator.kalman_R": ("Kalman measurement noise covariance of [phi, position], diagonal", "rad^2, {p}^2", "> 0"),
    "dynamic.C_phi_num": ("inner (pendulum angle) controller numerator, highest power of s first", "1", ""),
    "dynamic.C_phi_den": ("inner controller denominator, highest power of s first", "1", ""),
    "dynamic.C_x_num": ("outer ({j} position) controller numerator, highest power of s first", "1", ""),
    "dynamic.C_x_den": ("outer controller denominator, highest power of s first", "1", ""),
    "dynamic.F_corners": ("corner frequencies of the prefilter F = prod 1/(s/w + 1)", "rad/s", "> 0"),
    "swingup.energy_u_max": ("amplitude of the energy law (3.3)", "1", "(0, input_limit]"),
    "swingup.energy_target_u_max": ("amplitude of the energy-target law (3.4)", "1", "(0, input_limit]"),
    "swingup.energy_target_overshoot": ("target energy E0 above the upright, normalized", "(rad/s)^2", "> 0"),
    "swingup.energy_target_hysteresis": ("hysteresis of the energy-target law", "(rad/s)^2", "> 0"),
    "swingup.zero_speed_u_max": ("amplitude of the zero-speed law (3.5)", "1", "(0, input_limit]"),
    "swingup.zero_angle_u_max": ("amplitude of the zero-angle law (3.6)", "1", "(0, input_limit]"),
    "swingup.sine_amplitude": ("amplitude of the sine law (3.8)-(3.9)", "1", "(0, input_limit]"),
    "swingup.sine_frequency": ("frequency of the sine law when sine_use_resonance is false", "rad/s", "> 0"),
    "swingup.sine_phase": ("phase of the sine law", "rad", ""),
    "swingup.sine_use_resonance": ("the sine law's frequency from the model's downward resonance (3.7)", "", ""),
    "interception.hard_angle": ("hard switch to the balance controller inside this |phi - pi|", "rad", "(0, pi/2)"),
    "interception.soft_outer": ("the soft blend (3.10) starts at this |phi - pi|", "rad", "(0, pi/2)"),
    "interception.soft_inner": ("the soft blend is full control inside this |phi - pi|", "rad", "(0, soft_outer)"),
    "supervisor.fall_angle": ("balance is lost beyond this |phi - pi|", "rad", "(catch region, pi]"),
    "supervisor.catch_hold": ("time inside the full-control region before catch becomes balance", "s", ">= 0"),
    "supervisor.fallen_hold": ("time of u = 0 after a fall before the next swing-up", "s", ">= 0"),
    "supervisor.auto_reswing": ("swing up again by itself after a fall", "", ""),
    "supervisor.reswing_law": ("the swing-up law after a fall (a feedback law)", "", ""),
}


def rig_descriptor(name: str, system: str, value: Any) -> ParameterDescriptor:
    """The read-only descriptor of rig key ``name``: its description with the rig's unit (``[1]``:
    dimensionless) and its range (``additional_constraints``; a float range where it is an interval)."""
    text, unit, limits = RIG_DESCRIPTIONS.get(name, ("rig parameter (see msg_docs/conventions.md)", "", ""))
    words = {"p": "m" if system == "linear" else "rad", "j": "cart" if system == "linear" else "arm"}
    text, unit = text.format(**words), unit.format(**words)
    d = read_only(text + (f" [{unit}]" if unit else ""), f"range {limits}" if limits else "")
    interval = _INTERVALS.get(name)
    if interval is not None and isinstance(value, float):
        d.floating_point_range = [FloatingPointRange(from_value=interval[0], to_value=interval[1], step=0.0)]
    return d


#: The closed intervals among the ranges (a descriptor's floating_point_range is inclusive)
_INTERVALS = {"sample_period": SAMPLE_PERIOD_RANGE, "lqr.R": WEIGHT_RANGE, "lqr.conservative_R": WEIGHT_RANGE}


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
    system = node.declare_parameter(
        "system", "linear", read_only("which rig: linear (cart-and-pole) or rotary", "one of: " + ", ".join(SYSTEMS))
    ).value
    config = node.declare_parameter(
        "config", "", read_only("rig YAML file (a path); empty: the packaged config/<system>.yaml")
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
                node.declare_parameter(name, value, rig_descriptor(name, system, value))
            except Exception:  # noqa: BLE001 - a value ROS parameters cannot hold (e.g. a full matrix)
                pass
    return rig
