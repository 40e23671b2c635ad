"""Swing-up laws (chapter 3) and interception (3.3).

Every law maps (t, x_hat) to u. Signs follow from the energy derivative: with
the normalized pendulum energy E = phi'^2/2 - omega_n^2 (1 + cos phi) (3.1),
(2.12) gives

    dE/dt = -K2 p'' phi' cos(phi) - (friction terms)                    (3.2)

and p'' follows K u, so energy is pumped in when u has the sign of
-phi' cos(phi). That is (3.3) as printed. The printed (3.4),
u = -u_max sgn((E - E0) phi' cos phi), has the opposite sign: below the target
(E < E0) it would *remove* energy. The law implemented is the one the text
describes (pump below E0, stop at E0, remove above), i.e.
u = +u_max sgn((E - E0) phi' cos phi), with a hysteresis band (3.1.2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from ..params import SWINGUP_LAWS, RigParams
from ..plant.model import pendulum_energy, wrap_down, wrap_upright

#: The laws by name (what :func:`make_law` takes). The tuple is the loader's
#: (``params.SWINGUP_LAWS``), which checks ``supervisor.reswing_law`` against it: params
#: cannot import the loop (the loop imports params).
LAWS = SWINGUP_LAWS


def sgn_start(v: float) -> float:
    """sgn for the pumping term, with sgn(0) = +1.

    At the downward rest phi' = phi = 0 and every feedback law of 3.1 would
    output 0 forever; taking +1 there gives the first push (the real rig gets
    it from sensor noise).
    """
    return -1.0 if v < 0 else 1.0


class SwingUpLaw(Protocol):
    name: str

    def reset(self, t: float) -> None: ...

    def __call__(self, t: float, x_hat: tuple[float, float, float, float]) -> float: ...


@dataclass
class EnergySwingUp:
    """(3.3) u = -u_max sgn(phi' cos phi): the maximal energy pump."""

    u_max: float
    name: str = "energy"

    def reset(self, t: float) -> None:
        pass

    def __call__(self, t: float, x_hat) -> float:
        _pd, _p, phid, phi = x_hat
        return -self.u_max * sgn_start(phid * math.cos(phi))


@dataclass
class EnergyTargetSwingUp:
    """(3.4) with the sign derived from (3.2), an energy overshoot E0 > 0 and hysteresis.

    direction s = +1 (pump) below E0 - h, -1 (remove) above E0 + h; inside the
    band the last direction holds until E0 is crossed, then s = 0 (coast).
    u = -u_max s sgn(phi' cos phi).
    """

    u_max: float
    omega_n: float
    E0: float
    hysteresis: float
    name: str = "energy_target"
    direction: float = 1.0

    def reset(self, t: float) -> None:
        self.direction = 1.0

    def __call__(self, t: float, x_hat) -> float:
        _pd, _p, phid, phi = x_hat
        E = pendulum_energy(phid, phi, self.omega_n)
        if E < self.E0 - self.hysteresis:
            self.direction = 1.0
        elif E > self.E0 + self.hysteresis:
            self.direction = -1.0
        elif (self.direction > 0 and E >= self.E0) or (self.direction < 0 and E <= self.E0):
            self.direction = 0.0
        return -self.u_max * self.direction * sgn_start(phid * math.cos(phi))


@dataclass
class ZeroSpeedSwingUp:
    """(3.5) u = -u_max sgn(phi'): switch at zero pendulum speed."""

    u_max: float
    name: str = "zero_speed"

    def reset(self, t: float) -> None:
        pass

    def __call__(self, t: float, x_hat) -> float:
        return -self.u_max * sgn_start(x_hat[2])


@dataclass
class ZeroAngleSwingUp:
    """(3.6) u = -u_max sgn(phi): switch at the downward position (phi wrapped to [-pi, pi))."""

    u_max: float
    name: str = "zero_angle"

    def reset(self, t: float) -> None:
        pass

    def __call__(self, t: float, x_hat) -> float:
        return -self.u_max * sgn_start(wrap_down(x_hat[3]))


@dataclass
class SineSwingUp:
    """(3.7) feedforward u = A sin(omega (t - t0) + psi), t0 the start of the swing-up."""

    amplitude: float
    frequency: float
    phase: float
    name: str = "sine"
    t0: float = 0.0

    def reset(self, t: float) -> None:
        self.t0 = t

    def __call__(self, t: float, x_hat) -> float:
        return self.amplitude * math.sin(self.frequency * (t - self.t0) + self.phase)


def make_law(rig: RigParams, name: str, *, u_max: float | None = None, frequency: float | None = None) -> SwingUpLaw:
    """The law ``name`` with the YAML's amplitudes (``u_max``/``frequency`` override them).

    ``optimal`` is the planned minimum-time swing-up (:mod:`.optimal`; ``u_max`` is the plan's
    input bound, default 1), planned on first use and cached (:mod:`~pendulum_ros.plant.planner`).
    The sine's frequency is ``frequency``, else the model's downward resonance if
    ``swingup.sine_use_resonance``, else ``swingup.sine_frequency``.
    """
    s = rig.swingup
    if name == "energy":
        return EnergySwingUp(u_max if u_max is not None else s.energy_u_max)
    if name == "energy_target":
        return EnergyTargetSwingUp(
            u_max if u_max is not None else s.energy_target_u_max,
            rig.model.omega_n,
            s.energy_target_overshoot,
            s.energy_target_hysteresis,
        )
    if name == "zero_speed":
        return ZeroSpeedSwingUp(u_max if u_max is not None else s.zero_speed_u_max)
    if name == "zero_angle":
        return ZeroAngleSwingUp(u_max if u_max is not None else s.zero_angle_u_max)
    if name == "sine":
        if frequency is None:
            from ..plant.model import downward_resonance

            frequency = downward_resonance(rig) if s.sine_use_resonance else s.sine_frequency
        return SineSwingUp(u_max if u_max is not None else s.sine_amplitude, frequency, s.sine_phase)
    if name == "optimal":
        from .optimal import FALLBACK_LAW, make_optimal  # CasADi: only where the law is used

        return make_optimal(rig, make_law(rig, FALLBACK_LAW), u_max)
    raise ValueError(f"unknown swing-up law {name!r}; expected one of {', '.join(LAWS)}")


INTERCEPTIONS = ("hard", "soft")


@dataclass(frozen=True)
class Interception:
    """Blend weight alpha of the balance controller (1 - alpha of the swing-up), 3.3.

    hard: alpha = 1 inside |phi - pi| < hard_angle, else 0.
    soft: (3.10) alpha = (outer - d)/(outer - inner) clipped to [0, 1], d = |phi - pi|;
    with outer = pi/6, inner = pi/12 this is alpha = 2 - 12 d / pi.
    """

    kind: str
    hard_angle: float
    soft_outer: float
    soft_inner: float

    @classmethod
    def from_rig(cls, rig: RigParams, kind: str) -> Interception:
        if kind not in INTERCEPTIONS:
            raise ValueError(f"unknown interception {kind!r}; expected {' or '.join(map(repr, INTERCEPTIONS))}")
        i = rig.interception
        return cls(kind, i.hard_angle, i.soft_outer, i.soft_inner)

    @property
    def catch_angle(self) -> float:
        """Outer edge of the region where the balance controller acts at all."""
        return self.hard_angle if self.kind == "hard" else self.soft_outer

    @property
    def full_angle(self) -> float:
        """Inside this distance the balance controller acts alone."""
        return self.hard_angle if self.kind == "hard" else self.soft_inner

    def alpha(self, phi: float) -> float:
        d = abs(wrap_upright(phi))
        if self.kind == "hard":
            return 1.0 if d < self.hard_angle else 0.0
        a = (self.soft_outer - d) / (self.soft_outer - self.soft_inner)
        return 0.0 if a < 0 else 1.0 if a > 1 else a

    def blend(self, phi: float, u_swing: float, u_control: float) -> float:
        """The applied input of the interception, (1 - alpha) u_swing + alpha u_control (3.10)."""
        a = self.alpha(phi)
        return (1.0 - a) * u_swing + a * u_control
