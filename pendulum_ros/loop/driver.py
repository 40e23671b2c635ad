"""The driver's safety layer: the last line before the motor (pure logic, no ROS, no clocks).

One :class:`DriverSafety` per driver. Per sample the driver calls
:meth:`DriverSafety.output` for the u to apply, and :meth:`DriverSafety.observe`
with the measured position afterwards. Commands go through
:meth:`DriverSafety.accept`. The rules, in order of precedence:

1. **E-stop latch.** While latched, u = 0. It latches on a call of
   :meth:`estop` (the driver's ``driver/estop`` service, an exception, a backend
   error) and when the cart/arm is about to leave its travel range
   (:meth:`observe`); only :meth:`reset` clears it, and only when the rig is
   back inside the range.
2. **Homing.** With ``require_homing`` (the linear rig on hardware: the cart's
   zero is wherever it was when the encoder powered up), u = 0 until
   :meth:`home` marks the current position as zero.
3. **Command watchdog.** u = 0 when no valid command arrived for
   ``watchdog_periods`` samples.
4. **Validation.** A non-finite command or one outside the input limit is
   rejected and counted (it never reaches the motor, and does not feed the
   watchdog).

Travel range: the e-stop latches when ``|p|`` or the point where the cart/arm
would coast to with u = 0 leaves ``travel_limit - margin``. The coasting
distance under u = 0 of ``p'' = -b p' - mu sgn(p')`` from speed v is
``v/b - mu/b^2 ln(1 + b v / mu)`` (v/b without Coulomb friction), taken from
the speed the cart/arm may reach before u = 0 acts (two samples of full input
on top of the estimate); the pendulum's push on the cart/arm (K1 terms) is
what ``margin`` is for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..params import RigParams


def coast_distance(v: float, b: float, mu: float) -> float:
    """How far a cart/arm moving at v travels with u = 0 (signed like v)."""
    s = abs(v)
    if b <= 0:
        return math.copysign(math.inf, v) if s > 0 else 0.0
    d = s / b
    if mu > 0:
        d -= mu / (b * b) * math.log1p(b * s / mu)
    return math.copysign(d, v)


@dataclass
class SafetyCounters:
    commands: int = 0
    rejected_nonfinite: int = 0
    rejected_range: int = 0
    rejected_stale: int = 0
    rejected_malformed: int = 0
    watchdog_trips: int = 0
    watchdog_samples: int = 0
    estops: int = 0
    resets: int = 0
    resets_refused: int = 0
    max_abs_u: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


@dataclass
class DriverSafety:
    """Safety rules of the driver for one rig.

    Parameters
    ----------
    rig : rig parameters (input and travel limits, the model's b and mu for the coasting distance)
    watchdog_periods : u = 0 after this many samples without a valid command (>= 1)
    margin : distance inside ``travel_limit`` at which the e-stop latches [m or rad]
    require_homing : hold u = 0 until :meth:`home`
    """

    rig: RigParams
    watchdog_periods: int = 3
    margin: float = 0.0
    require_homing: bool = False
    counters: SafetyCounters = field(default_factory=SafetyCounters)

    def __post_init__(self) -> None:
        if self.watchdog_periods < 1:
            raise ValueError(f"watchdog_periods must be >= 1, got {self.watchdog_periods}")
        if not (0.0 <= self.margin < self.rig.travel_limit):
            raise ValueError(f"travel margin must be in [0, {self.rig.travel_limit}), got {self.margin}")
        self.estop_reason = ""
        self.homed = not self.require_homing
        self.u_cmd = 0.0
        self._age = self.watchdog_periods  # no command yet: starved
        self._starved = True
        self._p_hist: list[float] = []
        self.position = 0.0
        self.velocity = 0.0
        self._dt = self.rig.sample_period

    # ------------------------------------------------------------------ inputs
    @property
    def soft_limit(self) -> float:
        return self.rig.travel_limit - self.margin

    @property
    def latched(self) -> bool:
        return bool(self.estop_reason)

    def accept(self, u: float, fresh: bool = True) -> bool:
        """A command from the graph; False (and counted) when rejected.

        ``fresh=False``: the caller found that the command answers a sample too old to act on (the
        driver: not among its recent samples, or published longer ago than the watchdog allows);
        a stale command never replaces the held one, even when it is 0, which the watchdog gives anyway.
        """
        self.counters.commands += 1
        if not isinstance(u, (int, float)) or not math.isfinite(u):
            self.counters.rejected_nonfinite += 1
            return False
        if abs(u) > self.rig.input_limit:
            self.counters.rejected_range += 1
            return False
        if not fresh:
            self.counters.rejected_stale += 1
            return False
        self.u_cmd = float(u)
        self._age = 0
        return True

    def malformed(self) -> None:
        """A command message that holds no single u (counted, never applied)."""
        self.counters.commands += 1
        self.counters.rejected_malformed += 1

    def estop(self, reason: str, counted: bool = True) -> None:
        """Latch the e-stop (u = 0 until :meth:`reset`); the first reason is kept.

        ``counted=False`` for the planned stop at the end of a run, which is not an incident.
        """
        if not self.estop_reason:
            self.estop_reason = reason
            self.counters.estops += 1 if counted else 0

    def reset(self) -> tuple[bool, str]:
        """Clear the e-stop if the rig is inside its travel range again."""
        if not self.estop_reason:
            return True, "not latched"
        if not self._inside():
            self.counters.resets_refused += 1
            return False, (
                f"still outside the travel range: position {self.position:.3f}, "
                f"coasting to {self.position + self._coast():.3f}, soft limit +-{self.soft_limit:.3f}; "
                "move it back by hand"
            )
        cleared, self.estop_reason = self.estop_reason, ""
        self.counters.resets += 1
        self.u_cmd = 0.0
        self._age = self.watchdog_periods  # a fresh command is needed before the motor moves
        return True, f"cleared ({cleared})"

    def home(self) -> tuple[bool, str]:
        """Mark the current position as zero (the caller offsets its positions); u must be 0."""
        if self.u_cmd != 0.0 and not self._starved and not self.latched:
            return False, "the motor is driven; stop it (u = 0 or e-stop) before homing"
        self.homed = True
        self._p_hist.clear()
        self.position = 0.0
        self.velocity = 0.0
        return True, "homed: this position is now 0"

    # ------------------------------------------------------------------ per sample
    def output(self, expired: bool = False) -> float:
        """The u to hold over the next sample; ``expired``: the caller's clock says the last
        command is too old (a driver that was itself frozen must not resume with it)."""
        if expired:
            self._age = max(self._age, self.watchdog_periods)
        if self._age >= self.watchdog_periods:
            if not self._starved:
                self.counters.watchdog_trips += 1
                self._starved = True
            self.counters.watchdog_samples += 1
            u = 0.0
        else:
            self._starved = False
            u = self.u_cmd
        self._age += 1
        if self.estop_reason or not self.homed:
            u = 0.0
        lim = self.rig.input_limit
        u = lim if u > lim else -lim if u < -lim else u
        if abs(u) > self.counters.max_abs_u:
            self.counters.max_abs_u = abs(u)
        return u

    def observe(self, position: float, dt: float) -> None:
        """The measured cart/arm position at the end of a sample; may latch the e-stop."""
        if not math.isfinite(position):
            self.estop("non-finite position measurement")
            return
        h = self._p_hist
        h.append(position)
        if len(h) > 3:
            del h[0]
        self.position = position
        self._dt = dt
        self.velocity = (h[-1] - h[0]) / (dt * (len(h) - 1)) if len(h) > 1 else 0.0
        if self.homed and not self._inside():
            self.estop(
                f"travel limit: position {position:.3f}, coasting to {position + self._coast():.3f}, "
                f"soft limit +-{self.soft_limit:.3f}"
            )

    def _coast(self) -> float:
        """Where the cart/arm may still get to: the coasting distance from the current speed,
        plus what the estimate's lag (one sample) and the u already held (one more sample,
        at most full input) may add."""
        m = self.rig.model
        v = self.velocity
        if v == 0.0:
            return 0.0
        dt = self._dt
        v_worst = v + math.copysign(2.0 * m.K * self.rig.input_limit * dt, v)
        return v * dt + coast_distance(v_worst, m.b, m.mu)

    def _inside(self) -> bool:
        lim = self.soft_limit
        return abs(self.position) <= lim and abs(self.position + self._coast()) <= lim
