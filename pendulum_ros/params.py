"""Rig parameters: validated, frozen dataclasses loaded from the rig YAML.

The YAML is a ROS 2 parameter file (``/**: ros__parameters: {...}``) so the same
file feeds the nodes; :func:`load_rig` reads it for the ROS-free core.
Validation lives here and nowhere else: every rule raises one
:class:`ConfigError` that names the file and the dotted key.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import yaml

SYSTEMS = ("linear", "rotary")
#: The positive scalars at the top level of the rig YAML.
SCALARS = ("sample_period", "input_limit", "travel_limit")
#: Plausible sample periods [s]: 0.1 ms (a composed sample takes 0.1-0.4 ms to cross the graph
#: here, so a faster loop cannot be served) to 0.1 s (about 6 samples per period of the
#: pendulum's 10.8 rad/s natural frequency: slower than that no catch or balance is possible).
SAMPLE_PERIOD_RANGE = (1e-4, 0.1)
#: Upper bounds of ``travel_limit`` either side of the start: 10 m of rail (ten times the
#: packaged 1 m, so only a unit slip or a typo is caught) and two turns of the arm (twice the
#: packaged turn: an arm wired to its base winds its cable up beyond that). A larger value is
#: not a rig but a switched-off travel e-stop.
TRAVEL_LIMIT_MAX = {"linear": 10.0, "rotary": 4 * math.pi}
#: Range of the LQ input weights R and of the eigenvalues of the weight and covariance matrices:
#: the Riccati solvers stay well conditioned for Q/R ratios within 1e12, and no thesis weight is
#: outside [1e-7, 60].
WEIGHT_RANGE = (1e-6, 1e6)
#: Smallest eigenvalue of ``estimator.kalman_R``, a measurement variance [m^2 or rad^2]: the packaged
#: ones are 1e-7 and 1e-6, the quantization of a 2e-5 m count alone is 3e-11; at 1e-15 the
#: Kalman gain's Riccati equation had no solution here (LinAlgError).
MIN_MEASUREMENT_VARIANCE = 1e-12
#: Names of the swing-up laws of chapter 3, and ``optimal`` (the planned minimum-time swing-up,
#: loop/optimal.py) (``loop.swingup.LAWS`` is this tuple; it lives here because the loader checks
#: ``supervisor.reswing_law`` against it and the core imports params).
SWINGUP_LAWS = ("energy", "energy_target", "zero_speed", "zero_angle", "sine", "optimal")
#: The laws that feed back the state, valid from any state (the sine is a feedforward; ``optimal``
#: tracks its plan from rest hanging and hands any other start to ``energy``).
FEEDBACK_LAWS = tuple(law for law in SWINGUP_LAWS if law != "sine")
#: The feedback laws of chapter 3 (each with its amplitude ``swingup.<law>_u_max`` in the YAML).
THESIS_FEEDBACK_LAWS = tuple(law for law in FEEDBACK_LAWS if law != "optimal")
#: ``estimator.kind``: a linear observer near the upright (4.1.2), or the EKF everywhere.
LINEAR_OBSERVERS = ("kalman", "place")
ESTIMATOR_KINDS = (*LINEAR_OBSERVERS, "ekf")


class ConfigError(ValueError):
    """A rig parameter file (or parameter set) is unusable; the message names file and key."""


@dataclass(frozen=True)
class ModelCoefficients:
    """Coefficients of the equations of motion (2.11)-(2.14).

    Attributes
    ----------
    K : motor constant [m/s^2 or rad/s^2 per unit u]
    K1 : pendulum-to-cart/arm interaction [m/rad or 1]
    K2 : cart/arm-to-pendulum interaction [rad/m or 1]
    b : cart/arm viscous friction (includes motor dynamics) [1/s]
    omega_n : pendulum natural frequency [rad/s]
    delta : pendulum viscous damping, the term is 2*delta*phidot [1/s]
    mu : cart/arm Coulomb friction [m/s^2 or rad/s^2]
    mu_p : pendulum Coulomb friction [rad/s^2]
    coulomb_velocity_epsilon : velocity scale of the smoothed sgn [m/s or rad/s]
    """

    K: float
    K1: float
    K2: float
    b: float
    omega_n: float
    delta: float
    mu: float = 0.0
    mu_p: float = 0.0
    coulomb_velocity_epsilon: float = 1e-3


@dataclass(frozen=True)
class EncoderParams:
    """Incremental encoders (2.1).

    Attributes
    ----------
    position_per_count : cart [m] or arm [rad] per count (k_theta for the rotary rig)
    angle_per_count : pendulum [rad] per count (k_phi); the sign sets the direction
    noise_std : extra white measurement noise on [position, angle] [m or rad, rad]
    """

    position_per_count: float
    angle_per_count: float
    noise_std: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class LqrParams:
    """LQ weights of 4.1.1 for the extended state [xdot, x, phidot, phi - pi, x_I].

    Attributes
    ----------
    Q : 5x5 positive semidefinite state weight
    R : input weight (> 0)
    conservative_Q, conservative_R : the repeated swing-up weight set
    reference_rate_limit : max rate of the position reference [m/s or rad/s]
    """

    Q: np.ndarray
    R: float
    conservative_Q: np.ndarray
    conservative_R: float
    reference_rate_limit: float


@dataclass(frozen=True)
class EstimatorParams:
    """State estimators of 4.1.2 (outputs y = [phi, x]).

    Attributes
    ----------
    kind : linear observer used near the upright, ``"kalman"`` or ``"place"``; or ``"ekf"``:
        no linear observer, the EKF's velocities everywhere
    place_poles : observer poles for pole placement [1/s]
    kalman_Q : 4x4 process noise covariance (noise enters every state)
    kalman_R : 2x2 measurement noise covariance of [phi, x]
    """

    kind: str
    place_poles: tuple[float, ...]
    kalman_Q: np.ndarray
    kalman_R: np.ndarray


@dataclass(frozen=True)
class DynamicParams:
    """Double-loop dynamic controller of 4.2, transfer functions highest power first.

    Attributes
    ----------
    C_phi_num, C_phi_den : inner (pendulum angle) controller
    C_x_num, C_x_den : outer (cart/arm position) controller
    F_corners : corner frequencies w_i of the prefilter F = prod 1/(s/w_i + 1) [rad/s]
    """

    C_phi_num: tuple[float, ...]
    C_phi_den: tuple[float, ...]
    C_x_num: tuple[float, ...]
    C_x_den: tuple[float, ...]
    F_corners: tuple[float, ...]


@dataclass(frozen=True)
class SwingupParams:
    """Swing-up laws of chapter 3; amplitudes in normalized input units.

    Attributes
    ----------
    energy_u_max : (3.3)
    energy_target_u_max : (3.4)
    energy_target_overshoot : target energy E0 above the upright, normalized [(rad/s)^2]
    energy_target_hysteresis : hysteresis band of (3.4) [(rad/s)^2]
    zero_speed_u_max : (3.5)
    zero_angle_u_max : (3.6)
    sine_amplitude, sine_frequency [rad/s], sine_phase [rad] : (3.7)
    sine_use_resonance : take the frequency from the model's downward resonance instead
    """

    energy_u_max: float
    energy_target_u_max: float
    energy_target_overshoot: float
    energy_target_hysteresis: float
    zero_speed_u_max: float
    zero_angle_u_max: float
    sine_amplitude: float
    sine_frequency: float
    sine_phase: float
    sine_use_resonance: bool = False


@dataclass(frozen=True)
class InterceptionParams:
    """Catch regions of 3.3 as distances |phi - pi| [rad].

    Attributes
    ----------
    hard_angle : hard switch to the balance controller inside this distance
    soft_outer, soft_inner : the soft switch blends (3.10) between these distances
    """

    hard_angle: float
    soft_outer: float
    soft_inner: float


@dataclass(frozen=True)
class SupervisorParams:
    """The supervisor's mode machine (thesis 3.3, 4.3.2).

    Attributes
    ----------
    fall_angle : balance is lost beyond this distance |phi - pi| [rad]
    catch_hold : time inside the full-control region before catch becomes balance [s]
    fallen_hold : u = 0 for this long after a fall before swinging up again [s]
    auto_reswing : swing up again by itself after a fall (repeated swing-up, 4.3.2)
    reswing_law : swing-up law used after a fall (one valid from any state)
    """

    fall_angle: float
    catch_hold: float
    fallen_hold: float
    auto_reswing: bool
    reswing_law: str


@dataclass(frozen=True)
class RigParams:
    """Everything the core knows about one rig.

    Attributes
    ----------
    system : ``"linear"`` or ``"rotary"``
    joints : names of the position joint and the pendulum joint
    sample_period : I/O sample period [s]
    input_limit : saturation of the normalized input u
    travel_limit : allowed cart [m] / arm [rad] travel either side of the start
    encoder, model, design_model, lqr, estimator, dynamic, swingup, interception, supervisor : sections
    design_model_source : where the design coefficients come from (documentation)
    source : the file the parameters were read from
    """

    system: str
    joints: tuple[str, str]
    sample_period: float
    input_limit: float
    travel_limit: float
    encoder: EncoderParams
    model: ModelCoefficients
    design_model: ModelCoefficients
    design_model_source: str
    lqr: LqrParams
    estimator: EstimatorParams
    dynamic: DynamicParams
    swingup: SwingupParams
    interception: InterceptionParams
    supervisor: SupervisorParams
    source: str = "<dict>"


# --------------------------------------------------------------------------- loading


class _Reader:
    """Reads typed values out of a nested mapping, raising ConfigError with file and key."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, why: str) -> ConfigError:
        return ConfigError(f"{self.source}: key '{key}': {why}")

    def get(self, data: Mapping[str, Any], key: str, prefix: str) -> Any:
        full = f"{prefix}{key}"
        if not isinstance(data, Mapping):
            raise self.fail(prefix.rstrip("."), f"must be a mapping, got {type(data).__name__}")
        if key not in data:
            raise self.fail(full, "missing")
        return data[key]

    def number(self, value: Any, key: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(key, f"must be a number, got {type(value).__name__} {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(key, f"must be finite, got {value}")
        return value

    def number_at(self, data: Mapping[str, Any], prefix: str, key: str) -> float:
        """The number at ``data[key]`` of the section ``prefix`` (e.g. ``"lqr."``)."""
        return self.number(self.get(data, key, prefix), prefix + key)

    def numbers(self, value: Any, key: str, length: int | None = None) -> tuple[float, ...]:
        if not isinstance(value, (list, tuple)):
            raise self.fail(key, f"must be a list of numbers, got {type(value).__name__} {value!r}")
        if length is not None and len(value) != length:
            raise self.fail(key, f"must have {length} entries, got {len(value)}")
        if len(value) == 0:
            raise self.fail(key, "must not be empty")
        return tuple(self.number(v, f"{key}[{i}]") for i, v in enumerate(value))

    def string(self, value: Any, key: str) -> str:
        if not isinstance(value, str):
            raise self.fail(key, f"must be a string, got {type(value).__name__} {value!r}")
        return value

    def matrix(self, value: Any, key: str, n: int) -> np.ndarray:
        """A weight matrix given as its diagonal (n numbers) or in full (n lists of n)."""
        if isinstance(value, (list, tuple)) and value and isinstance(value[0], (list, tuple)):
            if len(value) != n:
                raise self.fail(key, f"must be {n}x{n}, got {len(value)} rows")
            M = np.array([self.numbers(row, f"{key}[{i}]", n) for i, row in enumerate(value)])
            if not np.allclose(M, M.T, rtol=1e-9, atol=1e-12):
                raise self.fail(key, "must be symmetric")
        else:
            M = np.diag(self.numbers(value, key, n))
        return M

    def psd(self, M: np.ndarray, key: str, definite: bool = False) -> np.ndarray:
        eig = np.linalg.eigvalsh(M)
        tol = 1e-12 * max(1.0, float(np.max(np.abs(eig))))
        if definite and eig.min() <= 0:
            raise self.fail(key, f"must be positive definite, smallest eigenvalue {eig.min():g}")
        if eig.min() < -tol:
            raise self.fail(key, f"must be positive semidefinite, smallest eigenvalue {eig.min():g}")
        M.setflags(write=False)
        return M


def _coefficients(r: _Reader, data: Any, prefix: str, coulomb: bool) -> ModelCoefficients:
    vals: dict[str, float] = {}
    names = ["K", "K1", "K2", "b", "omega_n", "delta"]
    if coulomb:
        names += ["mu", "mu_p"]
    for name in names:
        vals[name] = r.number(r.get(data, name, prefix), prefix + name)
    for name in ("b", "delta", "mu", "mu_p"):
        if name in vals and vals[name] < 0:
            raise r.fail(prefix + name, f"friction must be >= 0, got {vals[name]}")
    if vals["omega_n"] <= 0:
        raise r.fail(prefix + "omega_n", f"must be > 0, got {vals['omega_n']}")
    if vals["K"] == 0:
        raise r.fail(prefix + "K", "must not be 0 (the input would do nothing)")
    if vals["K1"] * vals["K2"] >= 1:
        raise r.fail(prefix + "K1", f"K1*K2 must be < 1 for a solvable model, got {vals['K1'] * vals['K2']}")
    if coulomb and "coulomb_velocity_epsilon" in data:
        eps = r.number(data["coulomb_velocity_epsilon"], prefix + "coulomb_velocity_epsilon")
        if eps <= 0:
            raise r.fail(prefix + "coulomb_velocity_epsilon", f"must be > 0, got {eps}")
        vals["coulomb_velocity_epsilon"] = eps
    return ModelCoefficients(**vals)


def _positive(r: _Reader, value: float, key: str) -> float:
    if value <= 0:
        raise r.fail(key, f"must be > 0, got {value}")
    return value


def _section(r: _Reader, root: Mapping[str, Any], name: str) -> Mapping[str, Any]:
    sec = r.get(root, name, "")
    if not isinstance(sec, Mapping):
        raise r.fail(name, f"must be a mapping, got {type(sec).__name__}")
    return sec


def _system(r: _Reader, params: Mapping[str, Any]) -> str:
    system = r.string(r.get(params, "system", ""), "system")
    if system not in SYSTEMS:
        raise r.fail("system", f"unknown system {system!r}; expected one of {', '.join(SYSTEMS)}")
    return system


def _top_level(r: _Reader, params: Mapping[str, Any]) -> dict[str, Any]:
    """``joints`` and the positive scalars (:data:`SCALARS`)."""
    joints = r.get(params, "joints", "")
    if not (isinstance(joints, (list, tuple)) and len(joints) == 2 and all(isinstance(j, str) and j for j in joints)):
        raise r.fail("joints", f"must be two joint names, got {joints!r}")
    vals: dict[str, Any] = {"joints": (joints[0], joints[1])}
    for key in SCALARS:
        vals[key] = _positive(r, r.number(r.get(params, key, ""), key), key)
    low, high = SAMPLE_PERIOD_RANGE
    if not low <= vals["sample_period"] <= high:
        raise r.fail("sample_period", f"must be in [{low:g}, {high:g}] s, got {vals['sample_period']}")
    if vals["input_limit"] > 1:
        raise r.fail("input_limit", f"must be in (0, 1] (u is the normalized voltage), got {vals['input_limit']}")
    system = params["system"]  # checked by _system before
    most = TRAVEL_LIMIT_MAX[system]
    if vals["travel_limit"] > most:
        unit = "m" if system == "linear" else "rad"
        raise r.fail("travel_limit", f"must be <= {most:g} {unit} for the {system} rig, got {vals['travel_limit']}")
    return vals


def _weight(r: _Reader, value: float, key: str) -> float:
    """A scalar weight in :data:`WEIGHT_RANGE`."""
    low, high = WEIGHT_RANGE
    if not low <= value <= high:
        raise r.fail(key, f"must be in [{low:g}, {high:g}], got {value}")
    return value


def _bounded(r: _Reader, M: np.ndarray, key: str) -> np.ndarray:
    """A weight or covariance matrix whose largest eigenvalue is within :data:`WEIGHT_RANGE`."""
    top = float(np.max(np.abs(np.linalg.eigvalsh(M))))
    if top > WEIGHT_RANGE[1]:
        raise r.fail(key, f"eigenvalues must be <= {WEIGHT_RANGE[1]:g}, got {top:g}")
    return M


def _encoder(r: _Reader, enc: Mapping[str, Any], done: Mapping[str, Any]) -> dict[str, Any]:
    encoder = EncoderParams(
        position_per_count=r.number_at(enc, "encoder.", "position_per_count"),
        angle_per_count=r.number_at(enc, "encoder.", "angle_per_count"),
        noise_std=tuple(r.numbers(enc.get("noise_std", [0.0, 0.0]), "encoder.noise_std", 2)),  # type: ignore[arg-type]
    )
    for key in ("position_per_count", "angle_per_count"):
        if getattr(encoder, key) == 0:
            raise r.fail("encoder." + key, "must not be 0")
    if min(encoder.noise_std) < 0:
        raise r.fail("encoder.noise_std", f"must be >= 0, got {list(encoder.noise_std)}")
    return {"encoder": encoder}


def _model(r: _Reader, sec: Mapping[str, Any], done: Mapping[str, Any]) -> dict[str, Any]:
    return {"model": _coefficients(r, sec, "model.", coulomb=True)}


def _design_model(r: _Reader, dm: Mapping[str, Any], done: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "design_model": _coefficients(r, dm, "design_model.", coulomb=False),
        "design_model_source": r.string(r.get(dm, "source", "design_model."), "design_model.source"),
    }


def _lqr(r: _Reader, lq: Mapping[str, Any], done: Mapping[str, Any]) -> dict[str, Any]:
    def weight(key: str) -> np.ndarray:
        return _bounded(r, r.psd(r.matrix(r.get(lq, key, "lqr."), "lqr." + key, 5), "lqr." + key), "lqr." + key)

    def positive(key: str) -> float:
        return _positive(r, r.number_at(lq, "lqr.", key), "lqr." + key)

    def input_weight(key: str) -> float:
        return _weight(r, positive(key), "lqr." + key)

    return {
        "lqr": LqrParams(
            Q=weight("Q"),
            R=input_weight("R"),
            conservative_Q=weight("conservative_Q"),
            conservative_R=input_weight("conservative_R"),
            reference_rate_limit=positive("reference_rate_limit"),
        )
    }


def _estimator(r: _Reader, es: Mapping[str, Any], done: Mapping[str, Any]) -> dict[str, Any]:
    kind = r.string(r.get(es, "kind", "estimator."), "estimator.kind")
    if kind not in ESTIMATOR_KINDS:
        linear = " or ".join(f"'{k}'" for k in LINEAR_OBSERVERS)
        raise r.fail(
            "estimator.kind",
            f"must be {linear} (a linear observer near the upright) or 'ekf' (the EKF everywhere), got {kind!r}",
        )
    poles = r.numbers(r.get(es, "place_poles", "estimator."), "estimator.place_poles", 4)
    if max(poles) >= 0:
        raise r.fail("estimator.place_poles", f"must all be < 0 (a stable observer), got {list(poles)}")
    Q = r.psd(r.matrix(r.get(es, "kalman_Q", "estimator."), "estimator.kalman_Q", 4), "estimator.kalman_Q")
    Q = _bounded(r, Q, "estimator.kalman_Q")
    R = r.matrix(r.get(es, "kalman_R", "estimator."), "estimator.kalman_R", 2)
    R = _bounded(r, r.psd(R, "estimator.kalman_R", definite=True), "estimator.kalman_R")
    if np.linalg.eigvalsh(R).min() < MIN_MEASUREMENT_VARIANCE:
        low = np.linalg.eigvalsh(R).min()
        raise r.fail("estimator.kalman_R", f"smallest eigenvalue must be >= {MIN_MEASUREMENT_VARIANCE:g}, got {low:g}")
    return {"estimator": EstimatorParams(kind=kind, place_poles=poles, kalman_Q=Q, kalman_R=R)}


def _dynamic(r: _Reader, dy: Mapping[str, Any], done: Mapping[str, Any]) -> dict[str, Any]:
    dvals = {k: r.numbers(r.get(dy, k, "dynamic."), "dynamic." + k) for k in (f.name for f in fields(DynamicParams))}
    for k in ("C_phi", "C_x"):
        num, den = dvals[k + "_num"], dvals[k + "_den"]
        if den[0] == 0:
            raise r.fail(f"dynamic.{k}_den", "leading coefficient must not be 0")
        if len(num) > len(den):
            raise r.fail(f"dynamic.{k}_num", "controller must be proper (numerator degree <= denominator degree)")
    if min(dvals["F_corners"]) <= 0:
        raise r.fail("dynamic.F_corners", f"must all be > 0, got {list(dvals['F_corners'])}")
    return {"dynamic": DynamicParams(**dvals)}


#: The swing-up amplitudes, each in (0, input_limit]: one per law.
_AMPLITUDES = (*(f"{law}_u_max" for law in THESIS_FEEDBACK_LAWS), "sine_amplitude")


def _swingup(r: _Reader, sw: Mapping[str, Any], done: Mapping[str, Any]) -> dict[str, Any]:
    svals: dict[str, Any] = {
        f.name: r.number_at(sw, "swingup.", f.name) for f in fields(SwingupParams) if f.type != "bool"
    }
    res = r.get(sw, "sine_use_resonance", "swingup.")
    if not isinstance(res, bool):
        raise r.fail("swingup.sine_use_resonance", f"must be true or false, got {res!r}")
    svals["sine_use_resonance"] = res
    input_limit = done["input_limit"]
    for k in _AMPLITUDES:
        if not 0 < svals[k] <= input_limit:
            raise r.fail("swingup." + k, f"must be in (0, input_limit={input_limit}], got {svals[k]}")
    for k in ("energy_target_hysteresis", "sine_frequency"):
        _positive(r, svals[k], "swingup." + k)
    return {"swingup": SwingupParams(**svals)}


def _interception(r: _Reader, ic: Mapping[str, Any], done: Mapping[str, Any]) -> dict[str, Any]:
    ivals = {f.name: r.number_at(ic, "interception.", f.name) for f in fields(InterceptionParams)}
    for k, v in ivals.items():
        if not 0 < v < math.pi / 2:
            raise r.fail("interception." + k, f"must be in (0, pi/2), got {v}")
    if ivals["soft_inner"] >= ivals["soft_outer"]:
        raise r.fail(
            "interception.soft_inner", f"must be < soft_outer={ivals['soft_outer']}, got {ivals['soft_inner']}"
        )
    return {"interception": InterceptionParams(**ivals)}


def _supervisor(r: _Reader, sp: Mapping[str, Any], done: Mapping[str, Any]) -> dict[str, Any]:
    catch = max(getattr(done["interception"], f.name) for f in fields(InterceptionParams))
    fall = r.number_at(sp, "supervisor.", "fall_angle")
    if not catch < fall <= math.pi:
        raise r.fail("supervisor.fall_angle", f"must be in (catch region, pi], got {fall}")
    auto = r.get(sp, "auto_reswing", "supervisor.")
    if not isinstance(auto, bool):
        raise r.fail("supervisor.auto_reswing", f"must be true or false, got {auto!r}")
    reswing = r.string(r.get(sp, "reswing_law", "supervisor."), "supervisor.reswing_law")
    if reswing not in FEEDBACK_LAWS:
        raise r.fail(
            "supervisor.reswing_law",
            f"must be a feedback law ({', '.join(THESIS_FEEDBACK_LAWS)}) or optimal, got {reswing!r}",
        )
    supervisor = SupervisorParams(
        fall_angle=fall,
        catch_hold=r.number_at(sp, "supervisor.", "catch_hold"),
        fallen_hold=r.number_at(sp, "supervisor.", "fallen_hold"),
        auto_reswing=auto,
        reswing_law=reswing,
    )
    for k in ("catch_hold", "fallen_hold"):
        if getattr(supervisor, k) < 0:
            raise r.fail("supervisor." + k, f"must be >= 0, got {getattr(supervisor, k)}")
    return {"supervisor": supervisor}


#: The sections of the rig YAML in the order they are read, each with its step. A step gets
#: the section's mapping and what is already built (``swingup`` needs ``input_limit``,
#: ``supervisor`` the ``interception``) and returns its :class:`RigParams` fields.
_SECTION_STEPS: tuple[tuple[str, Callable[[_Reader, Mapping[str, Any], Mapping[str, Any]], dict[str, Any]]], ...] = (
    ("encoder", _encoder),
    ("model", _model),
    ("design_model", _design_model),
    ("lqr", _lqr),
    ("estimator", _estimator),
    ("dynamic", _dynamic),
    ("swingup", _swingup),
    ("interception", _interception),
    ("supervisor", _supervisor),
)
#: The sections (mappings) of the rig YAML, in the order the loader reads them.
SECTIONS = tuple(name for name, _step in _SECTION_STEPS)
#: Every top-level key of the rig YAML besides ``system``: what a node takes as rig parameters.
RIG_KEYS = ("joints", *SCALARS, *SECTIONS)


def rig_from_dict(params: Mapping[str, Any], source: str = "<dict>") -> RigParams:
    """Build validated :class:`RigParams` from the ``ros__parameters`` mapping.

    ``system``, then ``joints`` and :data:`SCALARS`, then each of :data:`SECTIONS` in turn.

    Raises
    ------
    ConfigError
        On the first missing key, wrong type, non-finite number or violated rule.
    """
    r = _Reader(source)
    if not isinstance(params, Mapping):
        raise ConfigError(f"{source}: parameters must be a mapping, got {type(params).__name__}")
    system = _system(r, params)
    built = _top_level(r, params)
    for name, step in _SECTION_STEPS:
        built.update(step(r, _section(r, params, name), built))
    return RigParams(system=system, **built, source=source)


def ros_parameters(document: Any, source: str) -> Mapping[str, Any]:
    """The ``ros__parameters`` mapping of a ROS 2 parameter file (first node entry)."""
    if not isinstance(document, Mapping) or not document:
        raise ConfigError(f"{source}: not a ROS 2 parameter file (expected '<node>: ros__parameters: ...')")
    for node, entry in document.items():
        if isinstance(entry, Mapping) and "ros__parameters" in entry:
            return entry["ros__parameters"]
        raise ConfigError(f"{source}: key '{node}': missing 'ros__parameters'")
    raise ConfigError(f"{source}: no node entry")  # pragma: no cover


def read_parameter_file(path: str | os.PathLike[str]) -> Mapping[str, Any]:
    """The ``ros__parameters`` mapping of the ROS 2 parameter file at ``path``, not yet validated.

    The one reader of a rig file (:func:`load_rig` and the nodes' ``declare_rig`` use it).

    Raises
    ------
    ConfigError
        If the file cannot be read, is not valid YAML (the message names line and column)
        or is not a ROS 2 parameter file.
    """
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read: {exc.strerror or exc}") from None
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError(f"{source}: malformed YAML{where}: {getattr(exc, 'problem', exc)}") from None
    return ros_parameters(document, source)


def load_rig(path: str | os.PathLike[str]) -> RigParams:
    """Load and validate a rig parameter file.

    Raises
    ------
    ConfigError
        If the file is missing, is not valid YAML, or breaks any rule of :func:`rig_from_dict`.
    """
    return rig_from_dict(read_parameter_file(path), str(path))


def config_dir() -> Path:
    """The folder holding the packaged rig files (source tree, pip or colcon install)."""
    here = Path(__file__).resolve().parent.parent / "config"
    if (here / "linear.yaml").is_file():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("pendulum_ros")) / "config"
    except Exception:  # noqa: BLE001 - no ament index: fall back to the prefix
        import sys

        return Path(sys.prefix) / "share" / "pendulum_ros" / "config"


def default_config(system: str) -> Path:
    """Path of the packaged YAML for ``system``; ConfigError for an unknown system."""
    if system not in SYSTEMS:
        raise ConfigError(f"unknown system {system!r}; expected one of {', '.join(SYSTEMS)}")
    return config_dir() / f"{system}.yaml"


def load_system(system: str, path: str | os.PathLike[str] | None = None) -> RigParams:
    """Load ``path`` (or the packaged file for ``system``) and check it is that system."""
    rig = load_rig(path if path is not None else default_config(system))
    if rig.system != system:
        raise ConfigError(f"{rig.source}: key 'system': file is for {rig.system!r}, but {system!r} was asked for")
    return rig
