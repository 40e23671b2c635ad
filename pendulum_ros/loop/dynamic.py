"""Double-loop dynamic output controller (4.2).

    r --F--> r_f --(+)--> C_x --> w --(+)--> C_phi --> u --> plant --> phi, p
                  (-) p               (-) phi - pi

The inner loop C_phi controls the pendulum angle about the upright (it is
unstable by necessity: P_phi is not strongly stabilizable, 4.2), the outer
loop C_x the cart/arm position through the inner loop, and the prefilter
F = prod 1/(s/w_i + 1) shapes the reference. Each block is realized as a
discrete state-space difference equation, discretized with the bilinear
(Tustin) transform at the sample period, which keeps the biproper C_phi
biproper and maps the stable/unstable poles to inside/outside the unit circle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ..params import RigParams
from ..plant.model import design_linearization, wrap_upright

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class DiscreteSS:
    """z[k+1] = A z[k] + B e[k], y[k] = C z[k] + D e[k] (SISO)."""

    A: Array
    B: Array
    C: Array
    D: float


def tf_to_discrete(num: npt.ArrayLike, den: npt.ArrayLike, dt: float) -> DiscreteSS:
    """Tustin discretization of num(s)/den(s) as a state-space difference equation."""
    from scipy.signal import cont2discrete, tf2ss

    A, B, C, D = tf2ss(np.asarray(num, float), np.asarray(den, float))
    Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, D), dt, method="bilinear")
    return DiscreteSS(A=np.asarray(Ad), B=np.asarray(Bd)[:, 0], C=np.asarray(Cd)[0], D=float(np.asarray(Dd)[0, 0]))


def prefilter_tf(corners: npt.ArrayLike) -> tuple[Array, Array]:
    """F(s) = prod 1/(s/w_i + 1) as (num, den), highest power first."""
    den = np.array([1.0])
    for w in corners:
        den = np.polymul(den, [1.0 / w, 1.0])
    return np.array([1.0 / den[0]]), den / den[0]


class _Block:
    """A running discrete SISO block."""

    def __init__(self, ss: DiscreteSS) -> None:
        self.ss = ss
        self.z = np.zeros(len(ss.B))

    def output(self, e: float) -> float:
        return float(self.ss.C @ self.z) + self.ss.D * e

    def advance(self, e: float) -> None:
        self.z = self.ss.A @ self.z + self.ss.B * e

    def set_output(self, y: float, e: float) -> None:
        """Least-norm state whose output is y for input e (bumpless initialization)."""
        C = self.ss.C
        nrm = float(C @ C)
        self.z = C * ((y - self.ss.D * e) / nrm) if nrm > 0 else np.zeros_like(self.z)

    def set_steady(self, e: float) -> None:
        """The equilibrium state for a constant input e (z = A z + B e); keeps z if singular."""
        n = len(self.z)
        try:
            self.z = np.linalg.solve(np.eye(n) - self.ss.A, self.ss.B * e)
        except np.linalg.LinAlgError:
            pass


@dataclass(frozen=True)
class DynamicDesign:
    """Discrete blocks, the continuous closed-loop poles, and the catch initialization.

    ``init_gain`` (3x4) maps the plant state [p', p - r_f, phi', phi - pi] at the
    catch to the controller states [z_x, z_phi] that minimize the closed loop's
    quadratic Lyapunov function V = [x; z]^T P [x; z] (P from the discrete
    closed loop on the design model): the controller starts as if it had been
    in the loop all along, instead of from rest with a kick.
    """

    C_phi: DiscreteSS
    C_x: DiscreteSS
    F: DiscreteSS
    closed_loop_poles: Array
    init_gain: Array


def _catch_initialization(rig: RigParams, c_phi: DiscreteSS, c_x: DiscreteSS) -> Array:
    from scipy.linalg import solve_discrete_lyapunov

    lin = design_linearization(rig)
    dt = rig.sample_period
    n = 4
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = lin.A
    M[:n, n:] = lin.B
    from scipy.linalg import expm

    Md = expm(M * dt)
    Phi, Gam = Md[:n, :n], Md[:n, n]
    nx, nphi = len(c_x.B), len(c_phi.B)
    N = n + nx + nphi

    def step(v: Array) -> Array:
        x, zx, zp = v[:n], v[n : n + nx], v[n + nx :]
        e_x = -x[1]
        w = float(c_x.C @ zx) + c_x.D * e_x
        e_phi = w - x[3]
        u = float(c_phi.C @ zp) + c_phi.D * e_phi
        return np.concatenate([Phi @ x + Gam * u, c_x.A @ zx + c_x.B * e_x, c_phi.A @ zp + c_phi.B * e_phi])

    Acl = np.column_stack([step(e) for e in np.eye(N)])
    if np.max(np.abs(np.linalg.eigvals(Acl))) >= 1.0:
        return np.zeros((nx + nphi, n))
    W = np.diag([1.0, 1.0, 1.0, 1.0] + [0.0] * (nx + nphi))
    P = solve_discrete_lyapunov(Acl.T, W + 1e-9 * np.eye(N))
    Pzz, Pzx = P[n:, n:], P[n:, :n]
    return -np.linalg.solve(Pzz, Pzx)


def dynamic_design(rig: RigParams) -> DynamicDesign:
    """Discretize C_phi, C_x, F from the YAML and compute the closed-loop poles on the design model."""
    import control

    d, dt = rig.dynamic, rig.sample_period
    lin = design_linearization(rig)
    plant = control.ss(lin.A, lin.B, lin.C, lin.D, inputs="u", outputs=["phi", "p"], name="plant")
    cphi = control.tf2ss(d.C_phi_num, d.C_phi_den, inputs="e_phi", outputs="u", name="C_phi")
    cx = control.tf2ss(d.C_x_num, d.C_x_den, inputs="e_x", outputs="w", name="C_x")
    loop = control.interconnect(
        [
            plant,
            cphi,
            cx,
            control.summing_junction(["w", "-phi"], "e_phi", name="sum_phi"),
            control.summing_junction(["r", "-p"], "e_x", name="sum_x"),
        ],
        inputs="r",
        outputs=["p", "phi", "u"],
    )
    f_num, f_den = prefilter_tf(d.F_corners)
    c_phi = tf_to_discrete(d.C_phi_num, d.C_phi_den, dt)
    c_x = tf_to_discrete(d.C_x_num, d.C_x_den, dt)
    return DynamicDesign(
        C_phi=c_phi,
        C_x=c_x,
        F=tf_to_discrete(f_num, f_den, dt),
        closed_loop_poles=np.asarray(loop.poles()),
        init_gain=_catch_initialization(rig, c_phi, c_x),
    )


class DynamicController:
    """The double loop at the sample period, with bumpless start and tracking.

    ``compute(x_hat, r)`` uses only the measured positions of x_hat; when u
    would exceed the input limit, C_phi's state is re-conditioned on the limit
    (anti-windup: the inner controller is unstable and would otherwise wind up).
    ``reset(x_hat, r, u)`` starts the loop at the catch (see ``init_gain``); ``track(u, x_hat, r)`` keeps
    it ready to take over from another controller without a jump.
    """

    def __init__(self, rig: RigParams) -> None:
        self.design = dynamic_design(rig)
        self.c_phi = _Block(self.design.C_phi)
        self.c_x = _Block(self.design.C_x)
        self.f = _Block(self.design.F)
        self.integrating = True  # no integrator to freeze; kept for a uniform interface
        self.limit = rig.input_limit

    def _errors(self, x_hat: npt.ArrayLike, r: float) -> tuple[float, float, float]:
        _pd, p, _phid, phi = x_hat  # type: ignore[misc]
        r_f = self.f.output(r)
        e_x = r_f - p
        w = self.c_x.output(e_x)
        return e_x, w, wrap_upright(phi)

    def compute(self, x_hat: npt.ArrayLike, r: float) -> float:
        e_x, w, dphi = self._errors(x_hat, r)
        e_phi = w - dphi
        u = self.c_phi.output(e_phi)
        if abs(u) > self.limit:
            # anti-windup (conditioning): the unstable C_phi must not integrate
            # what saturation never applied; re-condition its state on the limit
            u = self.limit if u > 0 else -self.limit
            self.c_phi.set_output(u, e_phi)
        self.f.advance(r)
        self.c_x.advance(e_x)
        self.c_phi.advance(e_phi)
        return u

    def reset(self, x_hat: npt.ArrayLike, r: float = 0.0, u: float = 0.0) -> None:
        """Start at the catch: prefilter settled at the current position, loop states
        from the estimated plant state (``DynamicDesign.init_gain``)."""
        p = float(np.asarray(x_hat)[1])
        self.f.set_steady(p)
        self._initialize(x_hat, p)

    def get_state(self) -> tuple[Array, Array, Array]:
        """The three blocks' states, for :class:`BalanceRunner`."""
        return (self.f.z.copy(), self.c_x.z.copy(), self.c_phi.z.copy())

    def set_state(self, state: tuple[Array, Array, Array]) -> None:
        self.f.z, self.c_x.z, self.c_phi.z = (z.copy() for z in state)

    def _initialize(self, x_hat: npt.ArrayLike, r_f: float) -> None:
        pd, p, phid, phi = (float(v) for v in x_hat)  # type: ignore[union-attr]
        z = self.design.init_gain @ np.array([pd, p - r_f, phid, wrap_upright(phi)])
        nx = len(self.c_x.z)
        self.c_x.z = z[:nx].copy()
        self.c_phi.z = z[nx:].copy()

    def track(self, u_applied: float, x_hat: npt.ArrayLike, r: float) -> None:
        """Follow the applied u while another controller is active, then advance one sample.

        The loop states are set as at a catch (``init_gain``: as if this controller had
        been in the loop), then C_phi's state is corrected by the least-norm amount
        that makes its output the applied u exactly.
        """
        _pd, p, _phid, phi = x_hat  # type: ignore[misc]
        r_f = self.f.output(r)
        e_x = r_f - p
        self._initialize(x_hat, r_f)
        w = self.c_x.output(e_x)
        e_phi = w - wrap_upright(phi)
        C = self.c_phi.ss.C
        miss = u_applied - self.c_phi.output(e_phi)
        self.c_phi.z = self.c_phi.z + C * (miss / float(C @ C))
        self.f.advance(r)
        self.c_x.advance(e_x)
        self.c_phi.advance(e_phi)
