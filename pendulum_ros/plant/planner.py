"""Minimum-time swing-up of (2.11)-(2.14), planned with CasADi + IPOPT (no ROS).

The problem, for a rig's identified model (``RigParams.model``)::

    min  T  (+ a small penalty on input jumps, so the tracking law gets a trackable u)
    s.t. x' = f(x, u)                 the model, Coulomb sgn smoothed as tanh(v / smoothing)
         x(0) = [0, 0, 0, 0]          at rest hanging
         x(T) = [0, p(T), 0, pi]      at rest upright (p(T) free within the travel range)
         |u| <= u_max, |p| <= travel  (defaults 1, 0.3 m linear / 3 pi rad rotary)

by direct multiple shooting: N intervals of length T/N, u constant on each, the
state integrated over each interval by ``substeps`` RK4 steps, continuity as
equality constraints. Both rigs are upright at phi = +pi (the model's convention,
model.py; the interception measures |phi - pi| wrapped); going to -pi is the mirror
image (u, p, phi -> -u, -p, -phi) and takes the same time.

A plan is cached per rig: ``$XDG_CACHE_HOME/pendulum_ros`` (else
``~/.cache/pendulum_ros``), one ``.npz`` per key, the key a hash of the model section
and the planning options (:func:`plan_key`). :func:`plan_for_rig` returns the cached
plan or plans and stores it.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import numpy.typing as npt

from ..cache import cache_dir, content_key, load_arrays, save_arrays
from ..params import ModelCoefficients, RigParams

Array = npt.NDArray[np.float64]

#: Bumped when the problem or the stored arrays change: old cache files are not read.
PLANNER_VERSION = 1
#: Default travel range either side of the start [m or rad].
DEFAULT_TRAVEL = {"linear": 0.3, "rotary": 3.0 * math.pi}
#: Width of the smoothed Coulomb sgn in the optimizer [m/s or rad/s]: the model's 1e-3 makes
#: the NLP stiff; at this width friction is fully on above ~0.05 m/s (rad/s).
PLAN_SMOOTHING = 0.02


class PlanningError(ValueError):
    """The NLP did not converge (a ValueError: the tools report it as a numerical failure)."""


@dataclass(frozen=True)
class PlanOptions:
    """What is planned (part of the cache key)."""

    u_max: float = 1.0
    travel: float | None = None  # None: DEFAULT_TRAVEL of the rig
    intervals: int = 80
    substeps: int = 3
    smoothing: float = PLAN_SMOOTHING
    input_jump_weight: float = 1e-4


@dataclass
class Plan:
    """A planned swing-up: T* [s], N+1 node states (rows [p', p, phi', phi]) and N inputs."""

    T: float
    x: Array  # (N+1, 4) states at the nodes t_i = i T / N
    u: Array  # (N,) input held on [t_i, t_{i+1})
    coefficients: ModelCoefficients
    options: PlanOptions
    solve_time: float = 0.0  # wall time of the NLP solve [s] (0 when read from the cache)
    from_cache: bool = False
    status: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def N(self) -> int:
        return len(self.u)

    @property
    def h(self) -> float:
        return self.T / self.N

    def input_at(self, t: float) -> float:
        """The planned input at time t [s] from the start (0 after T)."""
        if t < 0 or t >= self.T:
            return 0.0
        return float(self.u[min(int(t / self.h), self.N - 1)])

    def mean_input(self, t0: float, t1: float) -> float:
        """The average planned input over [t0, t1] (what a ZOH sample of that span should hold)."""
        if t1 <= t0:
            return self.input_at(t0)
        edges = np.clip(np.arange(self.N + 1) * self.h, t0, t1)
        return float(np.sum(np.diff(edges) * self.u) / (t1 - t0))


def _casadi_dynamics(c: ModelCoefficients, smoothing: float):
    """CasADi ``f(x, u) -> x'`` of (2.11)-(2.14) with sgn(v) = tanh(v / smoothing)."""
    import casadi as ca

    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u")
    pd, phid, phi = x[0], x[2], x[3]
    s, co = ca.sin(phi), ca.cos(phi)
    f1 = c.K * u - c.b * pd + c.K1 * phid * phid * s - c.mu * ca.tanh(pd / smoothing)
    f2 = -2.0 * c.delta * phid - c.omega_n * c.omega_n * s - c.mu_p * ca.tanh(phid / smoothing)
    det = 1.0 - c.K1 * c.K2 * co * co
    pdd = (f1 - c.K1 * co * f2) / det
    phidd = (f2 - c.K2 * co * f1) / det
    return ca.Function("f", [x, u], [ca.vertcat(pdd, pd, phidd, phid)])


def rk4_step_function(c: ModelCoefficients, smoothing: float, substeps: int):
    """CasADi ``F(x, u, h) -> x``: ``substeps`` RK4 steps over h with u held."""
    import casadi as ca

    f = _casadi_dynamics(c, smoothing)
    x = ca.MX.sym("x", 4)
    u = ca.MX.sym("u")
    h = ca.MX.sym("h")
    dt = h / substeps
    xk = x
    for _ in range(substeps):
        k1 = f(xk, u)
        k2 = f(xk + dt / 2 * k1, u)
        k3 = f(xk + dt / 2 * k2, u)
        k4 = f(xk + dt * k3, u)
        xk = xk + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("F", [x, u, h], [xk])


def _initial_guess(c: ModelCoefficients, n: int, T0: float) -> tuple[Array, Array]:
    s = np.linspace(0.0, 1.0, n + 1)
    X = np.zeros((n + 1, 4))
    X[:, 3] = math.pi * s
    X[:, 2] = math.pi / T0 * np.sin(math.pi * s) * 1.5
    return X, np.zeros(n)


def _solve(c: ModelCoefficients, opt: PlanOptions, travel: float, T0: float):
    import casadi as ca

    N = opt.intervals
    F = rk4_step_function(c, opt.smoothing, opt.substeps)
    ocp = ca.Opti()
    X = ocp.variable(4, N + 1)
    U = ocp.variable(1, N)
    T = ocp.variable()
    h = T / N
    for i in range(N):
        ocp.subject_to(X[:, i + 1] == F(X[:, i], U[0, i], h))
    ocp.subject_to(X[:, 0] == 0)
    ocp.subject_to(X[0, N] == 0)
    ocp.subject_to(X[2, N] == 0)
    ocp.subject_to(X[3, N] == math.pi)
    ocp.subject_to(ocp.bounded(-opt.u_max, U, opt.u_max))
    ocp.subject_to(ocp.bounded(-travel, X[1, :], travel))
    ocp.subject_to(ocp.bounded(0.05, T, 20.0))
    ocp.minimize(T + opt.input_jump_weight * ca.sumsqr(U[0, 1:] - U[0, :-1]))
    xg, ug = _initial_guess(c, N, T0)
    ocp.set_initial(X, xg.T)
    ocp.set_initial(U, ug[None, :])
    ocp.set_initial(T, T0)
    ocp.solver("ipopt", {"print_time": False}, {"print_level": 0, "max_iter": 3000, "tol": 1e-8, "sb": "yes"})
    try:
        sol = ocp.solve()
    except RuntimeError:
        return None
    return (
        float(sol.value(T)),
        np.asarray(sol.value(X)).T.copy(),
        np.asarray(sol.value(U)).reshape(-1),
        ocp.stats()["return_status"],
    )


def plan_swingup(c: ModelCoefficients, options: PlanOptions, travel: float) -> Plan:
    """Solve the minimum-time problem; :class:`PlanningError` when it does not converge.

    The NLP is not convex. IPOPT starts from T0 = one half period of the pendulum (and from
    two half periods if that fails); on the packaged rigs starts at 1, 1.5, 2 and 3 half periods
    all ended in the same T* (linear 0.6337 s, rotary 0.3557 s at 80 intervals).
    """
    t_start = time.perf_counter()
    half = math.pi / c.omega_n
    best = None
    for T0 in (1.0 * half, 2.0 * half):
        best = _solve(c, options, travel, T0)
        if best is not None:
            break
    if best is None:
        raise PlanningError("the minimum-time swing-up did not converge from any initial guess")
    T, X, U, status = best
    return Plan(T, X, U, c, options, solve_time=time.perf_counter() - t_start, status=status)


# ----------------------------------------------------------------------------- cache
def plan_key(c: ModelCoefficients, options: PlanOptions, travel: float) -> str:
    """Hash of the model section and the planning options (the cache file's name)."""
    return content_key({"v": PLANNER_VERSION, "model": asdict(c), "options": asdict(options), "travel": travel})


def resolve_travel(rig: RigParams, options: PlanOptions) -> float:
    """The travel range of the plan: the option, else DEFAULT_TRAVEL capped at the rig's travel_limit."""
    travel = options.travel if options.travel is not None else min(DEFAULT_TRAVEL[rig.system], rig.travel_limit)
    if not (0.0 < travel <= rig.travel_limit):
        raise ValueError(f"planning travel must be in (0, travel_limit={rig.travel_limit:g}], got {travel!r}")
    return travel


def plan_for_rig(rig: RigParams, options: PlanOptions | None = None, *, use_cache: bool = True) -> Plan:
    """The minimum-time swing-up of ``rig.model``: from the cache, else planned (and stored).

    A cached plan keeps the ``solve_time`` of the solve that made it (what a cold cache costs).
    ``use_cache=False`` plans again and neither reads nor writes the cache.
    """
    options = options or PlanOptions()
    if not (0.0 < options.u_max <= rig.input_limit):
        raise ValueError(f"planning u_max must be in (0, input_limit={rig.input_limit:g}], got {options.u_max!r}")
    travel = resolve_travel(rig, options)
    path = cache_dir() / f"plan_{rig.system}_{plan_key(rig.model, options, travel)}.npz"
    z = load_arrays(path) if use_cache else None
    if z is not None and {"T", "x", "u", "solve_time", "status"} <= z.keys():
        return Plan(
            float(z["T"]),
            z["x"],
            z["u"],
            rig.model,
            options,
            solve_time=float(z["solve_time"]),
            from_cache=True,
            status=str(z["status"]),
        )
    plan = plan_swingup(rig.model, options, travel)  # no file, or an unreadable one: plan and overwrite
    if use_cache:
        save_arrays(path, T=plan.T, x=plan.x, u=plan.u, solve_time=plan.solve_time, status=plan.status)
    return plan
