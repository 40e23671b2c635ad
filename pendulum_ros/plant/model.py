"""Nonlinear model of both rigs, its energy, and its linearization.

Both rigs obey equations of the same form, (2.11)-(2.14), with p the cart
position x [m] (linear rig) or the arm angle theta [rad] (rotary rig):

    p'' + b p' + mu sgn p'              = K u - K1 phi'' cos(phi) + K1 phi'^2 sin(phi)
    phi'' + 2 delta phi' + mu_p sgn phi' + omega_n^2 sin(phi) = -K2 p'' cos(phi)

=========  ===========================  ======================================
state      x = [p', p, phi', phi]       m/s, m, rad/s, rad (rotary: rad/s, rad)
input      u in [-input_limit, limit]   normalized motor voltage
angle      phi = 0 hanging down, counter-clockwise positive, upright at phi = pi
outputs    y = [phi, p]                 as in (2.20)/(2.25)
=========  ===========================  ======================================

Solving the two equations for the accelerations gives, with c = cos(phi),
f1 = K u - b p' - mu sgn p' + K1 phi'^2 sin(phi) and
f2 = -2 delta phi' - mu_p sgn phi' - omega_n^2 sin(phi):

    p''   = (f1 - K1 c f2) / (1 - K1 K2 c^2)
    phi'' = (f2 - K2 c f1) / (1 - K1 K2 c^2)

The sign function is smoothed as tanh(v / eps) (eps = coulomb_velocity_epsilon)
so the fixed-step integrator does not chatter at rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from ..params import ModelCoefficients, RigParams

Array = npt.NDArray[np.float64]

#: Output matrix of (2.20)/(2.25): y = [phi, p].
C_OUT: Array = np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 0.0]])
C_OUT.setflags(write=False)


def accelerations(pd: float, phid: float, phi: float, u: float, c: ModelCoefficients) -> tuple[float, float]:
    """Cart/arm and pendulum accelerations (p'', phi'') of (2.11)-(2.14); scalar floats."""
    s, co = math.sin(phi), math.cos(phi)
    eps = c.coulomb_velocity_epsilon
    f1 = c.K * u - c.b * pd + c.K1 * phid * phid * s
    f2 = -2.0 * c.delta * phid - c.omega_n * c.omega_n * s
    if c.mu:
        f1 -= c.mu * math.tanh(pd / eps)
    if c.mu_p:
        f2 -= c.mu_p * math.tanh(phid / eps)
    det = 1.0 - c.K1 * c.K2 * co * co
    return (f1 - c.K1 * co * f2) / det, (f2 - c.K2 * co * f1) / det


def acceleration_function(c: ModelCoefficients):
    """``acc(pd, phid, phi, Ku) -> (p'', phi'')``: :func:`accelerations` with the coefficients bound.

    ``Ku = K u`` is passed in. The compiled :func:`~pendulum_ros.plant.kernels.accelerate`
    (the simulator's and the EKF's kernels call it inside their loops): every floating-point
    operation is the one of :func:`accelerations`, in the same order, so the results are
    identical bit for bit.
    """
    from .kernels import accelerate, coefficient_vector  # numba: only where it is used

    cv = coefficient_vector(c)

    def acc(pd: float, phid: float, phi: float, Ku: float) -> tuple[float, float]:
        return accelerate(pd, phid, phi, Ku, cv)

    return acc


def f(t: float, x: npt.ArrayLike, u: float, params: ModelCoefficients) -> Array:
    """State derivative x' = f(t, x, u) of (2.11)-(2.14) for x = [p', p, phi', phi]."""
    pd, _p, phid, phi = (float(v) for v in np.asarray(x, dtype=float))
    pdd, phidd = accelerations(pd, phid, phi, float(u), params)
    return np.array([pdd, pd, phidd, phid])


def frictionless(c: ModelCoefficients) -> ModelCoefficients:
    """The same rig with every friction term removed (for conservation checks)."""
    return replace(c, b=0.0, delta=0.0, mu=0.0, mu_p=0.0)


def pendulum_energy(phid: float, phi: float, omega_n: float) -> float:
    """Normalized pendulum energy (3.1) divided by J_p: E = phid^2/2 - omega_n^2 (1 + cos phi).

    Zero at the upright rest, -2 omega_n^2 hanging at rest; units (rad/s)^2.
    Its derivative along (2.12) is dE/dt = -K2 p'' phid cos(phi) - friction terms,
    the normalized (3.2).
    """
    return 0.5 * phid * phid - omega_n * omega_n * (1.0 + math.cos(phi))


def total_energy(x: npt.ArrayLike, c: ModelCoefficients) -> float:
    """Normalized total energy (kinetic + potential, divided by J_p) of cart/arm and pendulum.

    From the Lagrangian (2.5)/(2.6) with K1 = ml/(M+m) and K2 = ml/J_p:
    H = (K2/K1) p'^2/2 + K2 p' phi' cos(phi) + phi'^2/2 + omega_n^2 (1 - cos(phi)),
    zero hanging at rest and conserved without friction and input.
    """
    pd, _p, phid, phi = (float(v) for v in np.asarray(x, dtype=float))
    return (
        0.5 * (c.K2 / c.K1) * pd * pd
        + c.K2 * pd * phid * math.cos(phi)
        + 0.5 * phid * phid
        + c.omega_n**2 * (1.0 - math.cos(phi))
    )


def wrap_upright(phi: float) -> float:
    """phi - pi wrapped to [-pi, pi): the deviation from the nearest upright."""
    return (phi - math.pi + math.pi) % (2.0 * math.pi) - math.pi


def wrap_down(phi: float) -> float:
    """phi wrapped to [-pi, pi): the deviation from the nearest downward position."""
    return (phi + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class LinearModel:
    """x' = A x + B u, y = C x + D u about an equilibrium (Coulomb terms omitted, 2.4).

    Attributes
    ----------
    A : (4, 4), B : (4, 1), C : (2, 4), D : (2, 1)
    phi0 : the equilibrium angle [rad], 0 (down) or pi (upright)
    """

    A: Array
    B: Array
    C: Array
    D: Array
    phi0: float


def linearize(c: ModelCoefficients, phi0: float = math.pi) -> LinearModel:
    """Jacobian linearization of (2.11)-(2.14) at the equilibrium [0, p0, 0, phi0].

    With c0 = cos(phi0) = +-1 and d = 1 - K1 K2:

        A = 1/d [[-b,       0,  2 delta K1 c0,  K1 wn^2],
                 [ d,       0,  0,              0      ],
                 [K2 b c0,  0, -2 delta,       -wn^2 c0],
                 [ 0,       0,  d,              0      ]]
        B = 1/d [K, 0, -K2 K c0, 0]^T

    Coulomb friction cannot be linearized and is left out; use the design
    coefficients (``RigParams.design_model``), which absorb it (2.4).
    """
    c0 = math.cos(phi0)
    if abs(abs(c0) - 1.0) > 1e-9:
        raise ValueError(f"phi0={phi0} is not an equilibrium (must be a multiple of pi)")
    c0 = round(c0)
    d = 1.0 - c.K1 * c.K2
    wn2 = c.omega_n**2
    A = np.array(
        [
            [-c.b / d, 0.0, 2.0 * c.delta * c.K1 * c0 / d, c.K1 * wn2 / d],
            [1.0, 0.0, 0.0, 0.0],
            [c.K2 * c.b * c0 / d, 0.0, -2.0 * c.delta / d, -wn2 * c0 / d],
            [0.0, 0.0, 1.0, 0.0],
        ]
    )
    B = np.array([[c.K / d], [0.0], [-c.K2 * c.K * c0 / d], [0.0]])
    return LinearModel(A=A, B=B, C=C_OUT.copy(), D=np.zeros((2, 1)), phi0=float(phi0))


def numerical_jacobian(
    c: ModelCoefficients, x0: npt.ArrayLike, u0: float = 0.0, h: float = 1e-6
) -> tuple[Array, Array]:
    """Central-difference Jacobians (df/dx, df/du) of :func:`f`, for checking :func:`linearize`."""
    x0 = np.asarray(x0, dtype=float)
    A = np.zeros((4, 4))
    for i in range(4):
        e = np.zeros(4)
        e[i] = h
        A[:, i] = (f(0.0, x0 + e, u0, c) - f(0.0, x0 - e, u0, c)) / (2 * h)
    B = ((f(0.0, x0, u0 + h, c) - f(0.0, x0, u0 - h, c)) / (2 * h)).reshape(4, 1)
    return A, B


@dataclass(frozen=True)
class TransferFunction:
    """A SISO transfer function num(s)/den(s), coefficients highest power first, den monic."""

    num: tuple[float, ...]
    den: tuple[float, ...]

    def zeros(self) -> Array:
        return np.roots(self.num) if len(self.num) > 1 else np.array([])

    def poles(self) -> Array:
        return np.roots(self.den)


def _cancel_common_roots(num: Array, den: Array, tol: float = 1e-6) -> tuple[Array, Array]:
    """Cancel pole-zero pairs that coincide (e.g. the s of P_phi, 2.21)."""
    zeros = list(np.roots(num)) if len(num) > 1 else []
    poles = list(np.roots(den))
    gain = num[0] / den[0]
    kept_zeros = []
    for z in zeros:
        match = [i for i, p in enumerate(poles) if abs(p - z) <= tol * max(1.0, abs(z))]
        if match:
            poles.pop(match[0])
        else:
            kept_zeros.append(z)
    return gain * np.real(np.poly(kept_zeros)), np.real(np.poly(poles))


def transfer_functions(lin: LinearModel) -> tuple[TransferFunction, TransferFunction]:
    """Minimal P_phi = phi(s)/u(s) and P_x = p(s)/u(s), as (2.21)-(2.22) / (2.26)-(2.27)."""
    from scipy.signal import ss2tf

    out = []
    for row in range(2):
        num, den = ss2tf(lin.A, lin.B, lin.C[row : row + 1], lin.D[row : row + 1])
        num = np.trim_zeros(np.where(np.abs(num[0]) < 1e-9 * np.max(np.abs(num[0])), 0.0, num[0]), "f")
        num, den = _cancel_common_roots(num, den)
        out.append(
            TransferFunction(num=tuple(float(v) for v in num / den[0]), den=tuple(float(v) for v in den / den[0]))
        )
    return out[0], out[1]


def design_linearization(rig: RigParams, phi0: float = math.pi) -> LinearModel:
    """The linearization the controllers are designed on (design coefficients of the YAML)."""
    return linearize(rig.design_model, phi0)


def downward_resonance(rig: RigParams) -> float:
    """Frequency [rad/s] of the peak of |phi(jw)/u(jw)| at the downward position (3.7)."""
    from scipy.optimize import minimize_scalar

    p_phi, _ = transfer_functions(linearize(rig.model, 0.0))
    wn = rig.model.omega_n

    def neg_mag(w: float) -> float:
        s = 1j * w
        return -abs(np.polyval(p_phi.num, s) / np.polyval(p_phi.den, s))

    res = minimize_scalar(neg_mag, bounds=(0.3 * wn, 3.0 * wn), method="bounded", options={"xatol": 1e-6})
    return float(res.x)
