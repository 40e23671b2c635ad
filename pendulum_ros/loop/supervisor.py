"""The swing-up supervisor as a pure state machine (no ROS, no clocks of its own).

Modes::

    IDLE --start--> SWINGUP --|phi-pi| < catch--> CATCH --held in full region--> BALANCE
                                                 (or a planned law's arrival)
                      ^  ^                          |  (missed: |phi-pi| > fall)     |
                      |  +--------------------------+                               |
                      +---- fallen_hold, auto_reswing ---- FALLEN <--|phi-pi| > fall-+
    any --travel limit / no balance controller alive / fault()--> FAULT --rearm--> IDLE

The travel limit faults before the limit: as soon as the cart/arm would not stop inside
``travel_limit`` under full braking (:meth:`Supervisor.stop_point`); that fault brakes at full
input until the estimated speed reverses, then u = 0 as in every FAULT.

Per sample the caller runs :meth:`Supervisor.update` (mode transitions from
the estimate; the returned flags hold the mode and what happened), then
:meth:`Supervisor.command` (the applied u from the swing-up law, the
interception blend and the active controller's output).
The balance controllers themselves follow the published mode through
:class:`~pendulum_ros.loop.balance.BalanceRunner` (restarted outside CATCH/BALANCE,
integrating only in BALANCE, 4.1.1).

u is 0 in IDLE, FALLEN and FAULT (after a travel-limit fault's braking). The active balance controller can be changed
at any time (:meth:`select`); the inactive one tracks the applied u, so the
swap is bumpless; if the active controller's output is missing the other one
takes over, and with none alive the supervisor goes to FAULT.

After a fault or a fallback the supervisor needs a :meth:`rearm` before it
swings up again: :meth:`start` is refused and a fall ends in IDLE, not in an
automatic re-swing (``needs_rearm``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Mapping

from ..params import RigParams
from ..plant.model import wrap_upright
from .driver import coast_distance
from .saturation import saturate
from .swingup import Interception, SwingUpLaw, make_law

CONTROLLERS = ("lqr", "dynamic")


class Mode(str, Enum):
    IDLE = "idle"
    SWINGUP = "swingup"
    CATCH = "catch"
    BALANCE = "balance"
    FALLEN = "fallen"
    FAULT = "fault"


#: Modes in which a balance controller's output reaches the rig.
CONTROLLED = (Mode.CATCH, Mode.BALANCE)

# the members as module constants: the per-sample code compares by identity (``Mode.X`` is an
# attribute lookup through the enum's metaclass, ~0.2 us each)
_IDLE, _SWINGUP, _CATCH, _BALANCE, _FALLEN, _FAULT = (
    Mode.IDLE,
    Mode.SWINGUP,
    Mode.CATCH,
    Mode.BALANCE,
    Mode.FALLEN,
    Mode.FAULT,
)


@dataclass(slots=True)
class Flags:
    """What :meth:`Supervisor.update` reports this sample: the mode after it and the events
    (mode changes, swaps, fallbacks, faults) for the log."""

    mode: Mode
    events: list[str] = field(default_factory=list)


class Supervisor:
    """Mode machine of the swing-up supervisor.

    Parameters
    ----------
    rig : rig parameters (interception regions, supervisor section, travel limit)
    law : the swing-up law for the first swing-up (a name or a law object)
    interception : ``"hard"`` or ``"soft"``
    active : the balance controller in charge, ``"lqr"`` or ``"dynamic"``
    """

    def __init__(self, rig: RigParams, law: str | SwingUpLaw, interception: str = "hard", active: str = "lqr") -> None:
        self.rig = rig
        self.cfg = rig.supervisor
        self.first_law = make_law(rig, law) if isinstance(law, str) else law
        self.reswing_law = make_law(rig, self.cfg.reswing_law)
        self.law = self.first_law
        self.interception = Interception.from_rig(rig, interception)
        if active not in CONTROLLERS:
            raise ValueError(f"unknown controller {active!r}; expected one of {', '.join(CONTROLLERS)}")
        self.active = active
        self.mode = Mode.IDLE
        self.fault_reason = ""
        self.swingups = 0
        self._since = 0.0  # time the current mode (or hold) started
        self._held_since: float | None = None
        self._full_authority = False  # the balance controller has had alpha = 1 since CATCH began
        self._pending: list[str] = []
        self.needs_rearm = ""  # why a re-arm is needed before the next swing-up ("" = armed)
        # the thresholds of the per-sample rules, fixed at construction (rig, cfg, interception are frozen)
        i, cfg = self.interception, self.cfg
        self._catch_angle, self._full_angle, self._fall_angle = i.catch_angle, i.full_angle, cfg.fall_angle
        self._catch_hold, self._fallen_hold = cfg.catch_hold - 1e-12, cfg.fallen_hold - 1e-12
        self._travel_limit, self._input_limit = rig.travel_limit, rig.input_limit
        m = rig.model
        # full braking: p'' = -b p' - (K u_max + mu - push) sgn(p'), the coasting formula with K u_max
        # added to mu and the pendulum's largest push taken off (:meth:`stop_point`)
        self._brake_b, self._brake_a = m.b, m.mu + m.K * rig.input_limit
        self._K1, self._wn2 = m.K1, m.omega_n * m.omega_n
        self._brake_lead = 2.0 * rig.sample_period * m.K * rig.input_limit  # two samples of full input
        self._brake = 0.0  # sign of the velocity a travel-limit fault is braking (0: not braking)

    # ----------------------------------------------------------------- commands
    def start(self, t: float) -> bool:
        """Begin a swing-up (from IDLE only, and only when armed); True if started."""
        if self.mode == Mode.IDLE and not self.needs_rearm:
            self._enter(Mode.SWINGUP, t)
            return True
        return False

    def request_start(self, t: float) -> str:
        """:meth:`start` for an operator: "" when started, else why it was refused."""
        if self.start(t):
            return ""
        if self.needs_rearm:
            return f"refused: re-arm first ({self.needs_rearm})"
        return f"refused: start needs mode idle, not {self.mode.value}"

    def request_rearm(self, t: float, driver_status: str) -> str:
        """:meth:`rearm` for an operator: refused while the driver reports anything but ``ok``
        (``""``: no status yet); "" when re-armed, else why it was refused."""
        if driver_status and driver_status != "ok":
            return f"refused: the driver reports '{driver_status}' (driver/reset or driver/home first)"
        self.rearm(t)
        return ""

    @property
    def mode_text(self) -> str:
        """The mode as published on ``supervisor/mode``: "MODE ACTIVE" (and "(REASON)" in FAULT)."""
        text = f"{self.mode.value} {self.active}"
        if self.mode == Mode.FAULT and self.fault_reason:
            text += f" ({self.fault_reason})"
        return text

    def stop(self, t: float) -> None:
        """Back to IDLE (u = 0) from anywhere but FAULT."""
        if self.mode != Mode.FAULT:
            self._enter(Mode.IDLE, t)

    def fault(self, t: float, reason: str) -> None:
        """Latch FAULT (u = 0) until :meth:`rearm`."""
        if self.mode != Mode.FAULT:
            self.fault_reason = reason
            self.needs_rearm = reason
            self._brake = 0.0
            self._enter(Mode.FAULT, t)
            self._pending.append(f"fault: {reason}")

    def rearm(self, t: float) -> None:
        """Clear a FAULT (to IDLE, waiting for the next start) and the need for a re-arm."""
        self.needs_rearm = ""
        if self.mode == Mode.FAULT:
            self.fault_reason = ""
            self._enter(Mode.IDLE, t)

    def select(self, name: str) -> None:
        """Make ``name`` the active balance controller (any time, any mode)."""
        if name not in CONTROLLERS:
            raise ValueError(f"unknown controller {name!r}; expected one of {', '.join(CONTROLLERS)}")
        if name != self.active:
            self._pending.append(f"swap: {self.active} -> {name}")
            self.active = name

    # ----------------------------------------------------------------- per sample
    def _enter(self, mode: Mode, t: float) -> None:
        self.mode = mode
        self._since = t
        self._held_since = None
        self._full_authority = False
        if mode == Mode.SWINGUP:
            self.law = self.first_law if self.swingups == 0 else self.reswing_law
            self.law.reset(t)
            self.swingups += 1

    def update(self, t: float, x_hat: tuple[float, float, float, float]) -> Flags:
        """Mode transitions from the estimate at time t [s]."""
        events, self._pending = self._pending, []
        before = self.mode
        pd, p, phid, phi = x_hat
        isfinite = math.isfinite
        finite = isfinite(pd) and isfinite(p) and isfinite(phid) and isfinite(phi)
        if before is not _IDLE and before is not _FAULT:
            if not finite:
                self.fault(t, "non-finite state estimate")
            elif abs(p) > self._travel_limit:
                self.fault(t, f"travel limit: |p| = {abs(p):.3f} > {self.rig.travel_limit}")
            else:
                self._travel_guard(t, x_hat)
            if self._pending:
                events.extend(self._pending)
                self._pending = []
        d = abs(wrap_upright(phi)) if finite else math.inf
        m = self.mode
        if m is _BALANCE:
            if d > self._fall_angle:
                self._enter(_FALLEN, t)
                events.append("fallen")
        elif m is _SWINGUP:
            if d < self._catch_angle:
                self._enter(_CATCH, t)
        elif m is _CATCH:
            self._catch(t, d, events)
        elif m is _FALLEN:
            if t - self._since >= self._fallen_hold:
                self._enter(_SWINGUP if self.cfg.auto_reswing and not self.needs_rearm else _IDLE, t)
        if self.mode is not before:
            events.append(f"mode: {before.value} -> {self.mode.value}")
        return Flags(self.mode, events)

    def stop_point(self, x_hat: tuple[float, float, float, float]) -> float:
        """Where the cart/arm of the estimate ``x_hat`` stops under full braking (u = -u_max sgn p').

        The coasting distance of :func:`~pendulum_ros.loop.driver.coast_distance` with a constant
        deceleration a = K u_max + mu - K1 (w_max^2 + omega_n^2): the input's and the Coulomb
        friction's, less the largest push of the pendulum on the cart/arm in (2.11)/(2.13)
        (K1 phi'^2 sin phi and K1 cos phi times the gravity term, |.| <= K1 omega_n^2), w_max^2 =
        phi'^2 + 2 omega_n^2 (1 - cos phi) the pendulum's largest speed at its present energy; from the
        speed two samples of full input could add before the braking acts."""
        pd, p, phid, phi = x_hat
        if pd == 0.0:
            return p
        push = self._K1 * (phid * phid + self._wn2 * (3.0 - 2.0 * math.cos(phi)))
        a = max(self._brake_a - push, 0.1 * self._brake_a)
        return p + coast_distance(math.copysign(abs(pd) + self._brake_lead, pd), self._brake_b, a)

    def _travel_guard(self, t: float, x_hat: tuple[float, float, float, float]) -> None:
        """Travel-limit fault *before* the limit: once the stop point under full braking leaves
        ``travel_limit``, FAULT, braking at full input until the cart/arm stops (:meth:`command`)."""
        pd, p = x_hat[0], x_hat[1]
        if p * pd > 0.0:
            stop = self.stop_point(x_hat)
            if abs(stop) > self._travel_limit:
                self.fault(
                    t,
                    f"travel limit: |p| = {abs(p):.3f} at {abs(pd):.2f}/s would stop at "
                    f"{abs(stop):.3f} > {self.rig.travel_limit}; braking",
                )
                self._brake = 1.0 if pd > 0 else -1.0

    def _catch(self, t: float, d: float, events: list[str]) -> None:
        """CATCH: back to swing-up beyond the fall angle, to BALANCE once held in the full region."""
        if d < self._full_angle:
            self._full_authority = True
        if d > self._fall_angle:
            self._enter(_SWINGUP, t)
            events.append("missed catch")
        elif d < self._full_angle:
            if self._held_since is None:
                self._held_since = t
            if t - self._held_since >= self._catch_hold or self._arrived(t):
                self._enter(_BALANCE, t)
        else:
            self._held_since = None

    def _arrived(self, t: float) -> bool:
        """A planned swing-up's handover: the law tracks a plan that arrives upright at rest at a known
        sample (``law.arrival()``, rig time; None when it does not, e.g. every thesis law), that sample
        has come, and the pendulum has been inside the full-control region since it or before: the
        plan's arrival takes the place of ``catch_hold``. A pendulum that enters the region only after
        the plan's arrival is late, off the plan: the thesis hold decides. Only with LQ balancing: the
        plan ends in the state-feedback design's region (its TVLQR's terminal gain is an LQ gain of the
        upright); the dynamic controller's catch of that fast arrival is confirmed by the thesis hold
        (docs/control.md, "Handover of a planned swing-up")."""
        if self.active != "lqr":
            return False
        arrival = getattr(self.law, "arrival", None)
        when = arrival() if arrival is not None else None
        held = self._held_since
        return when is not None and held is not None and held <= when + 1e-9 <= t + 2e-9

    def command(self, t: float, x_hat: tuple[float, float, float, float], outputs: Mapping[str, float | None]) -> float:
        """The u to apply now. ``outputs`` holds each balance controller's u, or None if not alive."""
        m = self.mode
        if m is _SWINGUP:
            return self._limit(self.law(t, x_hat))
        if m is not _BALANCE and m is not _CATCH:
            if m is _FAULT and self._brake:
                return self._braking(x_hat[0])
            return 0.0  # IDLE, FALLEN, FAULT
        u_ctrl = outputs.get(self.active)
        if u_ctrl is None or not math.isfinite(u_ctrl):
            u_ctrl = self._fall_back(t, outputs)
            if u_ctrl is None:
                return 0.0
        if m is _BALANCE or self._full_authority:
            return self._limit(u_ctrl)
        # CATCH before full authority: alpha is the interception's own
        phi = x_hat[3]
        if self.interception.alpha(phi) >= 1.0:
            return self._limit(u_ctrl)
        return self._limit(self.interception.blend(phi, self.law(t, x_hat), u_ctrl))

    def _braking(self, pd: float) -> float:
        """A travel-limit fault's u: full input against the motion until the estimated speed has
        reversed or stopped, then 0 (latched, as every FAULT)."""
        if pd * self._brake <= 0.0:
            self._brake = 0.0
            return 0.0
        return -self._brake * self._input_limit

    def _fall_back(self, t: float, outputs: Mapping[str, float | None]) -> float | None:
        """The other controller's u when the active one's is missing (it becomes active, a re-arm is
        needed after the run); None after a FAULT when none is alive."""
        other = next(
            (c for c in CONTROLLERS if c != self.active and outputs.get(c) is not None and math.isfinite(outputs[c])),  # type: ignore[arg-type]
            None,
        )
        if other is None:
            self.fault(t, f"no balance controller alive (active {self.active})")
            return None
        self._pending.append(f"fallback: {self.active} -> {other}")
        self.needs_rearm = f"fallback: {self.active} -> {other}"
        self.active = other
        return outputs[other]

    def alpha(self, phi: float) -> float:
        """Weight of the balance controller in the applied u.

        0 in swing-up; in CATCH the interception's alpha(phi) (3.10) until the
        pendulum first reaches the full-control region, 1 from then on (and in
        BALANCE): a controller that has caught the pendulum keeps it until a
        fall is detected, rather than handing a pendulum that overshoots the
        region's edge back to the swing-up law.
        """
        m = self.mode
        if m is _BALANCE or (m is _CATCH and self._full_authority):
            return 1.0
        if m is _CATCH:
            return self.interception.alpha(phi)
        return 0.0

    def _limit(self, u: float) -> float:
        if u != u:  # NaN (from an absurd estimate): nothing sensible to apply
            return 0.0
        return saturate(u, self._input_limit)
