"""Compiled kernels of the loop's fast path: the model's accelerations, RK4, the EKF step.

The simulator (:class:`~pendulum_ros.plant.sim.RigSimulator`) and the estimator
(:class:`~pendulum_ros.loop.estimators.ExtendedKalmanFilter`, :class:`~pendulum_ros.loop.estimators.LinearObserver`)
call these; the core and the graph's nodes run the same classes, so the lockstep graph equals
the core bit for bit.

Arithmetic
    numba without ``fastmath``: IEEE double operations in the written order, no FMA contraction,
    ``sin``/``cos``/``tanh`` from the C library CPython's ``math`` calls. :func:`accelerate` and
    :func:`rk4` are therefore the operations of :func:`~pendulum_ros.plant.model.accelerations`
    and of the pure-Python RK4, bit for bit (``test_kernels.py`` checks it). The EKF's and the
    observer's matrix products are plain loops in index order and the 2x2 innovation covariance
    is inverted in closed form: numpy's OpenBLAS products use FMA in an order that depends on the
    CPU, so they are not reproduced; the difference is at the last bits (docs/model.md).

Coefficients
    One float64 vector (:func:`coefficient_vector`) in the order of ``COEFFICIENTS``.

Compilation and its cache
    Every kernel has one explicit signature, so this module compiles (or loads) them when it is
    imported, never in the first sample of a loop. ``cache=True`` keeps the machine code beside
    this file (``__pycache__/kernels.*.nbi/.nbc``), or under ``~/.cache/numba`` (``$NUMBA_CACHE_DIR``
    if set) when that folder is read-only; with neither writable they are compiled in memory in every
    process (seconds of start-up). The cache is keyed by the content of this file and the
    CPU, written atomically (several processes compiling at once each write a whole file), and
    every kernel lives in this one file because numba re-checks only the calling function's file.
    Import this module only where a kernel is used (it brings in numba, ~0.3 s).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from ..params import ModelCoefficients

Array = npt.NDArray[np.float64]

#: Layout of :func:`coefficient_vector`.
COEFFICIENTS = ("K", "b", "K1", "K2", "m2delta", "wn2", "k1k2", "mu", "mu_p", "eps")

_F8 = "float64"
_VEC = "float64[::1]"
_MAT = "float64[:, ::1]"


def compiled(signature: str):
    """``njit(signature, cache=True)``; without a writable cache folder anywhere, compiled in memory."""

    def decorate(fn):
        try:
            return njit(signature, cache=True)(fn)
        except RuntimeError:  # numba: "cannot cache function ...: no locator available"
            return njit(signature)(fn)

    return decorate


def entry(kernel):
    """The machine code of ``kernel``'s one signature as a plain callable, without the dispatcher.

    numba's dispatcher types every argument on every call to pick an overload; with one explicit
    signature there is nothing to pick. Arguments are then converted as the signature says and
    are not checked beyond that: a float64 array of another layout is read as if C-contiguous
    (another dtype raises TypeError). Every caller passes arrays it made itself, contiguous.
    """
    (result,) = kernel.overloads.values()
    return result.entry_point


def coefficient_vector(c: ModelCoefficients) -> Array:
    """The kernels' coefficients: ``[K, b, K1, K2, -2 delta, omega_n^2, K1 K2, mu, mu_p, eps]``.

    The derived entries are computed here exactly as :func:`~pendulum_ros.plant.model.accelerations`
    computes them (``-2.0 * delta``, ``omega_n * omega_n``, ``K1 * K2``).
    """
    return np.array(
        [
            c.K,
            c.b,
            c.K1,
            c.K2,
            -2.0 * c.delta,
            c.omega_n * c.omega_n,
            c.K1 * c.K2,
            c.mu,
            c.mu_p,
            c.coulomb_velocity_epsilon,
        ],
        dtype=np.float64,
    )


@compiled(f"UniTuple({_F8}, 2)({_F8}, {_F8}, {_F8}, {_F8}, {_VEC})")
def accelerate(pd: float, phid: float, phi: float, Ku: float, cv: Array) -> tuple[float, float]:
    """(p'', phi'') of (2.11)-(2.14) for ``Ku = K u``; the operations of ``accelerations``."""
    b, K1, K2, m2delta, wn2, k1k2, mu, mu_p, eps = cv[1], cv[2], cv[3], cv[4], cv[5], cv[6], cv[7], cv[8], cv[9]
    s, co = math.sin(phi), math.cos(phi)
    f1 = Ku - b * pd + K1 * phid * phid * s
    f2 = m2delta * phid - wn2 * s
    if mu != 0.0:
        f1 -= mu * math.tanh(pd / eps)
    if mu_p != 0.0:
        f2 -= mu_p * math.tanh(phid / eps)
    det = 1.0 - k1k2 * co * co
    return (f1 - K1 * co * f2) / det, (f2 - K2 * co * f1) / det


@compiled(f"UniTuple({_F8}, 4)({_F8}, {_F8}, {_F8}, {_F8}, {_F8}, {_F8}, int64, {_VEC})")
def rk4(pd: float, p: float, phid: float, phi: float, u: float, h: float, n: int, cv: Array) -> tuple:
    """``n`` classic RK4 steps of length ``h`` with u held: the new ``(p', p, phi', phi)``."""
    Ku = cv[0] * u
    hh = 0.5 * h
    h6 = h / 6.0
    for _ in range(n):
        a1, b1 = accelerate(pd, phid, phi, Ku, cv)
        pd2, phid2 = pd + hh * a1, phid + hh * b1
        a2, b2 = accelerate(pd2, phid2, phi + hh * phid, Ku, cv)
        pd3, phid3 = pd + hh * a2, phid + hh * b2
        a3, b3 = accelerate(pd3, phid3, phi + hh * phid2, Ku, cv)
        pd4, phid4 = pd + h * a3, phid + h * b3
        a4, b4 = accelerate(pd4, phid4, phi + h * phid3, Ku, cv)
        pd, p, phid, phi = (
            pd + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4),
            p + h6 * (pd + 2.0 * pd2 + 2.0 * pd3 + pd4),
            phid + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4),
            phi + h6 * (phid + 2.0 * phid2 + 2.0 * phid3 + phid4),
        )
    return pd, p, phid, phi


@compiled(f"void({_VEC}, {_F8}, {_VEC}, {_MAT})")
def model_jacobian(x: Array, Ku: float, cv: Array, J: Array) -> None:
    """df/dx of (2.11)-(2.14) at x by central differences (h = 1e-6) in p', phi', phi, into J."""
    pd, phid, phi = x[0], x[2], x[3]
    h = 1e-6
    h2 = 2.0 * h
    for i in range(4):
        for j in range(4):
            J[i, j] = 0.0
    J[1, 0] = 1.0
    J[3, 2] = 1.0
    a1, b1 = accelerate(pd + h, phid, phi, Ku, cv)
    a0, b0 = accelerate(pd - h, phid, phi, Ku, cv)
    J[0, 0], J[2, 0] = (a1 - a0) / h2, (b1 - b0) / h2
    a1, b1 = accelerate(pd, phid + h, phi, Ku, cv)
    a0, b0 = accelerate(pd, phid - h, phi, Ku, cv)
    J[0, 2], J[2, 2] = (a1 - a0) / h2, (b1 - b0) / h2
    a1, b1 = accelerate(pd, phid, phi + h, Ku, cv)
    a0, b0 = accelerate(pd, phid, phi - h, Ku, cv)
    J[0, 3], J[2, 3] = (a1 - a0) / h2, (b1 - b0) / h2


@compiled(f"void({_VEC}, {_MAT}, {_F8}, {_F8}, {_F8}, {_F8}, {_MAT}, {_MAT}, {_VEC})")
def ekf_step(
    x: Array, P: Array, u: float, y_phi: float, y_p: float, dt: float, Qd: Array, Rd: Array, cv: Array
) -> None:
    """One EKF sample in place: predict x, P over dt with u held, correct with y = [phi, p].

    F = I + dt J(x); x- = RK4(x, u, dt); P- = F P F^T + Qd; S = C P- C^T + Rd with C selecting
    (phi, p); K = P- C^T S^-1; x = x- + K (y - C x-); P = (I - K C) P-.
    """
    J = np.empty((4, 4))
    model_jacobian(x, cv[0] * u, cv, J)
    F = np.empty((4, 4))
    for i in range(4):
        for j in range(4):
            F[i, j] = (1.0 if i == j else 0.0) + dt * J[i, j]
    pd, p, phid, phi = rk4(x[0], x[1], x[2], x[3], u, dt, 1, cv)
    FP = np.empty((4, 4))
    for i in range(4):
        for j in range(4):
            s = F[i, 0] * P[0, j]
            for k in range(1, 4):
                s += F[i, k] * P[k, j]
            FP[i, j] = s
    Pm = np.empty((4, 4))
    for i in range(4):
        for j in range(4):
            s = FP[i, 0] * F[j, 0]
            for k in range(1, 4):
                s += FP[i, k] * F[j, k]
            Pm[i, j] = s + Qd[i, j]
    # C = [[0, 0, 0, 1], [0, 1, 0, 0]]: C P- C^T and P- C^T are entries of P-
    s00, s01 = Pm[3, 3] + Rd[0, 0], Pm[3, 1] + Rd[0, 1]
    s10, s11 = Pm[1, 3] + Rd[1, 0], Pm[1, 1] + Rd[1, 1]
    det = s00 * s11 - s01 * s10
    i00, i01, i10, i11 = s11 / det, -s01 / det, -s10 / det, s00 / det
    e_phi, e_p = y_phi - phi, y_p - p
    K = np.empty((4, 2))
    for i in range(4):
        K[i, 0] = Pm[i, 3] * i00 + Pm[i, 1] * i10
        K[i, 1] = Pm[i, 3] * i01 + Pm[i, 1] * i11
    x[0] = pd + (K[0, 0] * e_phi + K[0, 1] * e_p)
    x[1] = p + (K[1, 0] * e_phi + K[1, 1] * e_p)
    x[2] = phid + (K[2, 0] * e_phi + K[2, 1] * e_p)
    x[3] = phi + (K[3, 0] * e_phi + K[3, 1] * e_p)
    # I - K C: the identity with -K[:, 0] added in column 3 and -K[:, 1] in column 1
    for i in range(4):
        for j in range(4):
            s = 0.0
            for k in range(4):
                m = 1.0 if i == k else 0.0
                if k == 3:
                    m -= K[i, 0]
                elif k == 1:
                    m -= K[i, 1]
                s += m * Pm[k, j]
            P[i, j] = s


@compiled(f"void({_VEC}, {_MAT}, {_VEC}, {_MAT}, {_F8}, {_F8}, {_F8})")
def observer_step(x: Array, Phi: Array, gamma_u: Array, gamma_y: Array, u: float, y0: float, y1: float) -> None:
    """x = Phi x + gamma_u u + Gamma_y y in place (the discrete linear observer, 4x4, 4, 4x2)."""
    x0, x1, x2, x3 = x[0], x[1], x[2], x[3]
    for i in range(4):
        s = Phi[i, 0] * x0 + Phi[i, 1] * x1 + Phi[i, 2] * x2 + Phi[i, 3] * x3
        x[i] = s + gamma_u[i] * u + (gamma_y[i, 0] * y0 + gamma_y[i, 1] * y1)
