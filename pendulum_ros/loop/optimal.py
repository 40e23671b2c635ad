"""The ``optimal`` swing-up law: the planned minimum-time input plus time-varying LQR.

The plan (:mod:`pendulum_ros.plant.planner`) gives T*, the node states and the input.
At construction (:func:`tracking_design`, before any sample runs) it is resampled at
the rig's sample period dt: x_ref[k] the planned state at k dt (integrated from the
plan's node with the plan's own input, so no drift), u_ref[k] the plan's input averaged
over [k dt, (k+1) dt) (what the rig's zero-order hold applies). The error dynamics
e = x - x_ref are linearized along the reference, e[k+1] = A_k e[k] + B_k du[k] (the
Jacobians of one RK4 step of the planner's smoothed model), and the finite-horizon
discrete Riccati recursion from the upright's own infinite-horizon LQ cost gives
the gains K_k. Per sample the law is

    u = u_ref[k] - K_k (x_hat - x_ref[k]),   phi error wrapped to [-pi, pi),

with k counted from the start of the swing-up; after T* it holds the upright with the
terminal gain. The supervisor's interception (hard or soft, 3.3) hands over to the balance
controller inside |phi - pi| < catch_angle, before T* on both rigs, and goes to BALANCE at the
plan's arrival (:meth:`OptimalSwingUp.arrival`, the first sample at or after T*) instead of
``catch_hold`` after the entry (``Supervisor._arrived``, docs/control.md).

Not at rest hanging (a re-swing after a fall, or tracking lost): the plan starts at
rest hanging and would be wrong from anywhere else, so the law hands the swing-up to
the thesis's ``energy`` law (3.3) (:data:`FALLBACK_LAW`). It decides at the first
sample of each swing-up, and again whenever the tracking error in phi exceeds
``LOST_ANGLE`` (the rest of that swing-up is the thesis law's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ..params import RigParams
from ..plant.model import wrap_down
from ..plant.planner import PLAN_SMOOTHING, Plan, PlanOptions, plan_for_rig, rk4_step_function

Array = npt.NDArray[np.float64]

#: Tracking weights on the error [p', p, phi', phi] and the input, per rig. Chosen by running
#: 80 closed-loop runs with +-10 % coefficient errors per candidate (the errors of
#: scripts/optimal_robustness.py, seeds 0-79): linear first-try successes 79/80 at these values,
#: 77/80 tracking a plan at |u| <= 0.95 instead (more feedback authority did not help), 76/80 with
#: Q = diag(1, 100, 1, 1000), R = 0.1 at 0.95; rotary 79/80.
TRACK_WEIGHTS = {
    "linear": ((1.0, 30.0, 1.0, 100.0), 1.0),
    "rotary": ((0.1, 1.0, 0.1, 10.0), 1.0),
}
#: Rest hanging, for the decision at the start: |p'|, |p| (share of the travel range), |phi'|, |phi|.
REST = (0.05, 0.05, 0.3, 0.05)
#: The thesis law that swings up from a start not at rest hanging, or once the plan is lost: (3.3)
#: with the YAML's amplitude. energy_target (3.4) stops pumping at the *model's* upright energy,
#: short of what a plant with a larger omega_n needs (linear, plan at |u| <= 0.95: 71/80 against
#: 77/80 with energy).
FALLBACK_LAW = "energy"
#: Tracking given up (the thesis law takes over) beyond this phi error [rad].
LOST_ANGLE = 1.0


@dataclass(frozen=True)
class Tracking:
    """The resampled reference and the time-varying gains (all at the rig's sample period)."""

    T: float  # T* of the plan [s]
    dt: float
    x_ref: tuple[tuple[float, float, float, float], ...]  # M+1 states, the last the final (upright) one
    u_ref: tuple[float, ...]  # M inputs
    K: tuple[tuple[float, float, float, float], ...]  # M gains, K[k] acts on x_hat - x_ref[k]
    K_final: tuple[float, float, float, float]  # the upright's infinite-horizon gain (after T*)


def _reference(plan: Plan, dt: float, F) -> tuple[Array, Array]:
    M = int(math.ceil(plan.T / dt - 1e-9))
    t = np.minimum(np.arange(M + 1) * dt, plan.T)
    i = np.minimum((t / plan.h).astype(int), plan.N - 1)
    # from the plan's node before each sample, with the node's input, for the time since the node
    X = np.asarray(F.map(M + 1)(plan.x[i].T, plan.u[i][None, :], (t - i * plan.h)[None, :])).T.copy()
    U = np.array([plan.mean_input(k * dt, min((k + 1) * dt, plan.T)) for k in range(M)])
    return X, U


def tracking_design(rig: RigParams, plan: Plan, weights: tuple[tuple[float, ...], float] | None = None) -> Tracking:
    """Reference and TVLQR gains of ``plan`` on ``rig`` (see the module text)."""
    import casadi as ca
    from scipy.linalg import solve_discrete_are

    q, r = weights or TRACK_WEIGHTS[rig.system]
    Q, R = np.diag(q), np.array([[r]])
    dt = rig.sample_period
    F = rk4_step_function(plan.coefficients, PLAN_SMOOTHING, max(1, math.ceil(dt / 1e-3 - 1e-9)))
    x, u = ca.MX.sym("x", 4), ca.MX.sym("u")
    xn = F(x, u, dt)
    J = ca.Function("J", [x, u], [ca.jacobian(xn, x), ca.jacobian(xn, u)])
    X, U = _reference(plan, dt, F)
    M = len(U)
    X[M] = (0.0, X[M][1], 0.0, math.pi)  # the plan's end, exactly upright at rest
    Af, Bf = (np.asarray(m) for m in J(X[M], 0.0))
    P = solve_discrete_are(Af, Bf, Q, R)
    K_final = np.linalg.solve(R + Bf.T @ P @ Bf, Bf.T @ P @ Af).reshape(-1)
    K = np.empty((M, 4))
    As, Bs = (np.asarray(m) for m in J.map(M)(X[:M].T, U[None, :]))  # (4, 4M), (4, M)
    for k in range(M - 1, -1, -1):
        A, B = As[:, 4 * k : 4 * k + 4], Bs[:, k : k + 1]
        Kk = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ Kk)
        P = 0.5 * (P + P.T)
        K[k] = Kk.reshape(-1)
    return Tracking(
        T=plan.T,
        dt=dt,
        x_ref=tuple(tuple(float(v) for v in row) for row in X),
        u_ref=tuple(float(v) for v in U),
        K=tuple(tuple(float(v) for v in row) for row in K),
        K_final=tuple(float(v) for v in K_final),
    )


class OptimalSwingUp:
    """Feedforward of the planned input plus TVLQR (the ``optimal`` law); see the module text.

    Parameters
    ----------
    tracking : from :func:`tracking_design`
    fallback : the law for a swing-up that does not start at rest hanging (or loses the plan)
    travel : the plan's travel range (what "p near 0" is measured against)
    """

    name = "optimal"

    def __init__(self, tracking: Tracking, fallback, travel: float) -> None:
        self.tracking = tracking
        self.fallback = fallback
        self.travel = travel
        self.t0 = 0.0
        self.state = "start"  # "start" (first sample pending), "track" or "fallback"
        self._M = len(tracking.u_ref)

    def reset(self, t: float) -> None:
        self.t0 = t
        self.state = "start"

    def arrival(self) -> float | None:
        """The sample at which the tracked plan arrives upright at rest (the first at or after
        t0 + T*, rig time), None unless tracking:
        the supervisor's handover to BALANCE (``Supervisor._arrived``) instead of ``catch_hold``."""
        return self.t0 + self._M * self.tracking.dt if self.state == "track" else None

    def at_rest_hanging(self, x_hat) -> bool:
        pd, p, phid, phi = x_hat
        return (
            abs(pd) < REST[0]
            and abs(p) < REST[1] * self.travel
            and abs(phid) < REST[2]
            and abs(wrap_down(phi)) < REST[3]
        )

    def _give_up(self, t: float, x_hat) -> float:
        self.state = "fallback"
        self.fallback.reset(t)
        return self.fallback(t, x_hat)

    def __call__(self, t: float, x_hat) -> float:
        if self.state == "start":
            if not self.at_rest_hanging(x_hat):
                return self._give_up(t, x_hat)
            self.state = "track"
        elif self.state == "fallback":
            return self.fallback(t, x_hat)
        tr = self.tracking
        k = int(round((t - self.t0) / tr.dt))
        if k < self._M:
            xr, K, u = tr.x_ref[k], tr.K[k], tr.u_ref[k]
        else:
            xr, K, u = tr.x_ref[self._M], tr.K_final, 0.0
        pd, p, phid, phi = x_hat
        e_phi = (phi - xr[3] + math.pi) % (2.0 * math.pi) - math.pi
        if abs(e_phi) > LOST_ANGLE:
            return self._give_up(t, x_hat)
        return u - (K[0] * (pd - xr[0]) + K[1] * (p - xr[1]) + K[2] * (phid - xr[2]) + K[3] * e_phi)


def make_optimal(
    rig: RigParams, fallback, u_max: float | None = None, options: PlanOptions | None = None
) -> OptimalSwingUp:
    """The ``optimal`` law of ``rig``: the cached (or freshly planned) swing-up and its tracking design;
    ``fallback`` the law for a swing-up that does not start at rest hanging (:data:`FALLBACK_LAW`);
    the plan's input bound ``u_max``, default 1 (the plan of T*)."""
    from ..plant.planner import resolve_travel

    opts = options or PlanOptions()
    if u_max is not None:
        opts = PlanOptions(**{**opts.__dict__, "u_max": u_max})
    plan = plan_for_rig(rig, opts)
    return OptimalSwingUp(tracking_design(rig, plan), fallback, resolve_travel(rig, opts))
