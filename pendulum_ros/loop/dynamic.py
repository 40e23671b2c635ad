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
from ..plant.model import design_linearization
from .design_cache import cached_design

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


@cached_design(DynamicDesign)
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


def steady_state_map(ss: DiscreteSS) -> Array | None:
    """(I - A)^-1 B: the equilibrium state per unit constant input (z = A z + B e); None if singular."""
    try:
        return np.linalg.solve(np.eye(len(ss.B)) - ss.A, ss.B)
    except np.linalg.LinAlgError:
        return None


class DynamicController:
    """The double loop at the sample period, with bumpless start and tracking.

    ``compute(x_hat, r)`` uses only the measured positions of x_hat; when u
    would exceed the input limit, C_phi's state is re-conditioned on the limit
    (anti-windup: the inner controller is unstable and would otherwise wind up).
    ``reset(x_hat, r, u)`` starts the loop at the catch (see ``init_gain``); ``track(u, x_hat, r)`` keeps
    it ready to take over from another controller without a jump.

    The three blocks' states live in one vector ``z = [z_F, z_x, z_phi]``; what a sample needs
    (the blocks, the prefilter's steady-state map, ``init_gain``, C_phi's norm) is packed once at
    construction, and each call is one compiled kernel (:mod:`pendulum_ros.loop.kernels`).
    """

    def __init__(self, rig: RigParams) -> None:
        from ..plant.kernels import entry
        from . import kernels  # numba: only where a dynamic controller runs

        self.design = d = dynamic_design(rig)
        self.integrating = True  # no integrator to freeze; kept for a uniform interface
        self.limit = rig.input_limit
        self.sizes = (len(d.F.B), len(d.C_x.B), len(d.C_phi.B))
        self.z = np.zeros(sum(self.sizes))
        self._cv = kernels.dynamic_vector((d.F, d.C_x, d.C_phi), steady_state_map(d.F), d.init_gain, self.limit)
        self._compute = entry(kernels.dynamic_compute)  # z, cv: contiguous float64, made here
        self._reset = entry(kernels.dynamic_reset)
        self._track = entry(kernels.dynamic_track)

    def compute(self, x_hat: npt.ArrayLike, r: float) -> float:
        """u for this sample: r_f = F r, w = C_x (r_f - p), u = C_phi (w - (phi - pi)); the blocks advance."""
        _pd, p, _phid, phi = x_hat  # type: ignore[misc]
        return self._compute(self.z, self._cv, p, phi, r)

    def reset(self, x_hat: npt.ArrayLike, r: float = 0.0, u: float = 0.0) -> None:
        """Start at the catch: prefilter settled at the current position, loop states
        from the estimated plant state (``DynamicDesign.init_gain``)."""
        pd, p, phid, phi = x_hat  # type: ignore[misc]
        self._reset(self.z, self._cv, pd, p, phid, phi)

    def get_state(self) -> Array:
        """The blocks' states ``[z_F, z_x, z_phi]`` (a copy), for :class:`BalanceRunner`."""
        return self.z.copy()

    def set_state(self, state: Array) -> None:
        self.z[:] = state

    def track(self, u_applied: float, x_hat: npt.ArrayLike, r: float) -> None:
        """Follow the applied u while another controller is active, then advance one sample.

        The loop states are set as at a catch (``init_gain``: as if this controller had
        been in the loop), then C_phi's state is corrected by the least-norm amount
        that makes its output the applied u exactly.
        """
        pd, p, phid, phi = x_hat  # type: ignore[misc]
        self._track(self.z, self._cv, u_applied, pd, p, phid, phi, r)
