"""LQ state feedback with integral action (4.1.1).

Extended state x_e = [p', p, phi', phi - pi, x_I] with x_I' = r - p, the
integral of the position error. On the upright linearization (A, B):

    A_e = [[A, 0], [-e_p^T, 0]],  B_e = [B; 0],  e_p = [0, 1, 0, 0]^T

K minimizes J = int x_e^T Q x_e + u^T R u (continuous LQR, ``control.lqr``) and
the law is u = -K x_e. In the loop, the position enters as the error p - r
(the same optimal regulator about the shifted equilibrium), x_I is integrated
at the sample period (forward Euler) only while the supervisor says so
(balance mode), and r is rate limited (4.1.1, 14 rad/s on the rotary rig).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ..params import RigParams
from ..plant.model import design_linearization, wrap_upright
from .design_cache import cached_design

Array = npt.NDArray[np.float64]


def extended_system(A: Array, B: Array) -> tuple[Array, Array]:
    """A_e (5x5), B_e (5x1) of the plant with the position-error integrator x_I' = r - p."""
    Ae = np.zeros((5, 5))
    Ae[:4, :4] = A
    Ae[4, 1] = -1.0
    Be = np.vstack([B, [[0.0]]])
    return Ae, Be


@dataclass(frozen=True)
class LqrDesign:
    """Result of :func:`lqr_design`: gain K (1x5), Riccati solution S, closed-loop poles E."""

    K: Array
    S: Array
    E: Array
    weights: str


#: The LQ weight sets of the rig YAML (``lqr.Q, R`` and ``lqr.conservative_Q, conservative_R``).
WEIGHT_SETS = ("standard", "conservative")


@cached_design(LqrDesign)
def lqr_design(rig: RigParams, weights: str = "standard") -> LqrDesign:
    """LQ gain of 4.1.1 from the YAML's weights (``"standard"`` or ``"conservative"``).

    Returns K, S, E like ``control.lqr`` (u = -K x_e, E = eig(A_e - B_e K)).
    """
    import control

    if weights == "standard":
        Q, R = rig.lqr.Q, rig.lqr.R
    elif weights == "conservative":
        Q, R = rig.lqr.conservative_Q, rig.lqr.conservative_R
    else:
        raise ValueError(f"unknown weight set {weights!r}; expected one of {', '.join(WEIGHT_SETS)}")
    lin = design_linearization(rig)
    Ae, Be = extended_system(lin.A, lin.B)
    K, S, E = control.lqr(Ae, Be, np.asarray(Q, dtype=float), np.array([[R]]))
    return LqrDesign(K=np.asarray(K, dtype=float), S=np.asarray(S), E=np.asarray(E), weights=weights)


class RateLimiter:
    """y follows the input with |dy/dt| <= rate (4.1.1: 'limiting the rate of change of the reference')."""

    def __init__(self, rate: float, dt: float, y0: float = 0.0) -> None:
        self.max_step = rate * dt
        self.y = y0

    def reset(self, y0: float) -> None:
        self.y = y0

    def step(self, target: float) -> float:
        d = target - self.y
        if d > self.max_step:
            d = self.max_step
        elif d < -self.max_step:
            d = -self.max_step
        self.y += d
        return self.y


class LqController:
    """The discrete LQ+I law at the rig's sample period.

    ``compute(x_hat, r)`` returns u for the estimate x_hat = [p', p, phi', phi]
    (measured positions, estimated velocities). ``integrating`` turns the
    integrator on (balance) or freezes it (swing-up, catch); ``reset()`` clears
    it; ``track(u)`` sets it so this controller's output equals the applied u
    (so a swap to this controller is bumpless).
    """

    def __init__(self, rig: RigParams, weights: str = "standard") -> None:
        self.design = lqr_design(rig, weights)
        k = self.design.K[0]
        self.k = [float(v) for v in k]
        self.dt = rig.sample_period
        self.reference = RateLimiter(rig.lqr.reference_rate_limit, self.dt)
        self.x_i = 0.0
        self.integrating = False
        self._last_error = 0.0

    def reset(self, x_hat: npt.ArrayLike, r: float = 0.0, u: float = 0.0) -> None:
        """Clear the integrator; the rate-limited reference starts at the current position."""
        self.x_i = 0.0
        self.reference.reset(float(np.asarray(x_hat)[1]))

    def feedback(self, x_hat: npt.ArrayLike, r: float) -> float:
        """u = -K [p', p - r_lim, phi', phi - pi, x_I] without advancing the integrator."""
        pd, p, phid, phi = x_hat  # type: ignore[misc]
        k = self.k
        e = p - r
        self._last_error = e
        return -(k[0] * pd + k[1] * e + k[2] * phid + k[3] * wrap_upright(phi) + k[4] * self.x_i)

    def compute(self, x_hat: npt.ArrayLike, r: float) -> float:
        """One sample: rate-limit r, compute u, then integrate r - p if integrating."""
        r_lim = self.reference.step(r)
        u = self.feedback(x_hat, r_lim)
        if self.integrating:
            self.x_i -= self.dt * self._last_error
        return u

    def get_state(self) -> tuple[float, float]:
        """The controller's memory (integrator, rate-limited reference), for :class:`BalanceRunner`."""
        return (self.x_i, self.reference.y)

    def set_state(self, state: tuple[float, float]) -> None:
        self.x_i, self.reference.y = state

    def track(self, u_applied: float, x_hat: npt.ArrayLike, r: float) -> None:
        """Set x_I so that the law would have output ``u_applied`` now (bumpless transfer)."""
        r_lim = self.reference.step(r)
        k_i = self.k[4]
        if k_i == 0 or not math.isfinite(u_applied):
            return
        self.x_i = 0.0
        u0 = self.feedback(x_hat, r_lim)
        self.x_i = (u0 - u_applied) / k_i
