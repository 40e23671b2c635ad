"""Identification of the model coefficients (2.3) from recorded experiments.

Two stages, as the thesis describes and then refined:

1. **Equation error.** Positions are differentiated with a Savitzky-Golay
   filter; (2.11)/(2.13) is linear in (K, b, mu, K1) and (2.12)/(2.14) in
   (2 delta, mu_p, omega_n^2, K2) given p', p'', phi', phi'', so each is one
   linear least-squares problem (samples near zero velocity are left out of
   the sgn terms' equations).
2. **Output error, multiple shooting.** The records are cut into windows; each
   window is simulated from its initial state with the recorded input (RK4,
   zero-order hold, all windows at once); the eight coefficients and each
   window's initial velocities are fitted to the measured positions
   (``scipy.optimize.least_squares`` with the Jacobian's sparsity). The
   covariance from the final Jacobian gives a standard error per coefficient;
   the normalized RMS error (NRMSE) per output measures the fit.

A record is what the driver publishes: measured positions and the u held over
each sample (``joint_states.effort[0]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from ..params import ModelCoefficients, RigParams

Array = npt.NDArray[np.float64]
NAMES = ("K", "K1", "K2", "b", "mu", "omega_n", "delta", "mu_p")


class IdentificationError(ValueError):
    """The records cannot identify the model (too short, motionless, saturated ...)."""


@dataclass(frozen=True)
class Record:
    """One experiment: sample times [s], u held over each sample, measured p and phi."""

    t: Array
    u: Array
    p: Array
    phi: Array
    label: str = ""


@dataclass(frozen=True)
class Identification:
    """Result: the coefficients, their standard errors and the fit per output."""

    model: ModelCoefficients
    stderr: dict[str, float]
    nrmse: dict[str, float]
    first_stage: ModelCoefficients
    windows: int
    cost: float


def check_record(rec: Record, rig: RigParams) -> None:
    """IdentificationError naming what is wrong with a record."""
    dt = rig.sample_period
    name = rec.label or "record"
    if len(rec.t) < int(2.0 / dt):
        raise IdentificationError(
            f"{name}: too short ({len(rec.t)} samples, {len(rec.t) * dt:.2f} s); need at least 2 s"
        )
    if not all(np.all(np.isfinite(a)) for a in (rec.u, rec.p, rec.phi)):
        raise IdentificationError(f"{name}: holds non-finite samples")
    if np.ptp(rec.phi) < 20 * abs(rig.encoder.angle_per_count) and np.ptp(rec.p) < 20 * abs(
        rig.encoder.position_per_count
    ):
        raise IdentificationError(
            f"{name}: motionless (pendulum and {rig.joints[0]} moved by less than 20 encoder counts)"
        )
    sat = np.mean(np.abs(rec.u) >= 0.999 * rig.input_limit)
    if sat > 0.2:
        raise IdentificationError(
            f"{name}: input saturated in {100 * sat:.0f} % of the samples; use a smaller amplitude"
        )
    gaps = np.diff(rec.t)
    if np.any(np.abs(gaps - dt) > 0.25 * dt):
        raise IdentificationError(f"{name}: samples are not evenly spaced at the sample period {dt} s (lost samples?)")


def _derivatives(y: Array, dt: float, win: int) -> tuple[Array, Array, Array]:
    from scipy.signal import savgol_filter

    return (
        savgol_filter(y, win, 3, deriv=0),
        savgol_filter(y, win, 3, deriv=1, delta=dt),
        savgol_filter(y, win, 3, deriv=2, delta=dt),
    )


def _window(rig: RigParams) -> int:
    n = max(7, int(round(0.04 / rig.sample_period)))
    return n if n % 2 else n + 1


def equation_error(records: list[Record], rig: RigParams) -> ModelCoefficients:
    """Stage 1: two linear least-squares problems on Savitzky-Golay derivatives."""
    from scipy.signal import savgol_filter

    dt = rig.sample_period
    win = _window(rig)
    A1, y1, A2, y2 = [], [], [], []
    for rec in records:
        p, pd, pdd = _derivatives(rec.p, dt, win)
        phi, phid, phidd = _derivatives(rec.phi, dt, win)
        # u[k] is held over [t_k, t_k+1): the filtered acceleration at t_k sees the mid-sample input
        u_mid = np.concatenate([[rec.u[0]], 0.5 * (rec.u[:-1] + rec.u[1:])])
        u = savgol_filter(u_mid, win, 3)
        s = slice(win, len(p) - win)
        vp = np.quantile(np.abs(pd[s]), 0.2) if len(pd[s]) else 0.0
        vphi = np.quantile(np.abs(phid[s]), 0.2) if len(phid[s]) else 0.0
        m1 = np.abs(pd[s]) > vp
        m2 = np.abs(phid[s]) > vphi
        A1.append(
            np.column_stack(
                [u[s], -pd[s], -np.sign(pd[s]), -(phidd[s] * np.cos(phi[s]) - phid[s] ** 2 * np.sin(phi[s]))]
            )[m1]
        )
        y1.append(pdd[s][m1])
        A2.append(np.column_stack([-phid[s], -np.sign(phid[s]), -np.sin(phi[s]), -pdd[s] * np.cos(phi[s])])[m2])
        y2.append(phidd[s][m2])
    th1 = np.linalg.lstsq(np.vstack(A1), np.concatenate(y1), rcond=None)[0]
    th2 = np.linalg.lstsq(np.vstack(A2), np.concatenate(y2), rcond=None)[0]
    if th2[2] <= 0:
        raise IdentificationError("the records do not excite the pendulum enough to estimate omega_n")
    return replace(
        rig.model,
        K=float(th1[0]),
        b=max(0.0, float(th1[1])),
        mu=max(0.0, float(th1[2])),
        K1=float(th1[3]),
        delta=max(0.0, float(th2[0]) / 2),
        mu_p=max(0.0, float(th2[1])),
        omega_n=math.sqrt(float(th2[2])),
        K2=float(th2[3]),
    )


def _accel(pd, phid, phi, u, th, eps):
    K, K1, K2, b, mu, wn, delta, mu_p = th
    s, c = np.sin(phi), np.cos(phi)
    f1 = K * u - b * pd - mu * np.tanh(pd / eps) + K1 * phid * phid * s
    f2 = -2.0 * delta * phid - mu_p * np.tanh(phid / eps) - wn * wn * s
    det = 1.0 - K1 * K2 * c * c
    return (f1 - K1 * c * f2) / det, (f2 - K2 * c * f1) / det


def _simulate_windows(x0: Array, U: Array, th: Array, dt: float, substeps: int, eps: float) -> tuple[Array, Array]:
    """All windows at once: x0 (W, 4), U (W, N) -> p, phi (W, N) at the window's samples."""
    W, N = U.shape
    pd, p, phid, phi = (x0[:, i].copy() for i in range(4))
    P, PH = np.empty((W, N)), np.empty((W, N))
    h = dt / substeps
    for k in range(N):
        P[:, k], PH[:, k] = p, phi
        u = U[:, k]
        for _ in range(substeps):
            a1, b1 = _accel(pd, phid, phi, u, th, eps)
            pd2, phid2 = pd + 0.5 * h * a1, phid + 0.5 * h * b1
            a2, b2 = _accel(pd2, phid2, phi + 0.5 * h * phid, u, th, eps)
            pd3, phid3 = pd + 0.5 * h * a2, phid + 0.5 * h * b2
            a3, b3 = _accel(pd3, phid3, phi + 0.5 * h * phid2, u, th, eps)
            pd4, phid4 = pd + h * a3, phid + h * b3
            a4, b4 = _accel(pd4, phid4, phi + h * phid3, u, th, eps)
            p = p + h / 6.0 * (pd + 2 * pd2 + 2 * pd3 + pd4)
            phi = phi + h / 6.0 * (phid + 2 * phid2 + 2 * phid3 + phid4)
            pd = pd + h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)
            phid = phid + h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4)
    return P, PH


def _shooting_windows(records: list[Record], rig: RigParams, N: int) -> tuple[Array, Array, Array, Array]:
    """Windows of ``N`` samples: initial states (W, 4) from the smoothed records, inputs and
    measured p, phi (W, N)."""
    dt = rig.sample_period
    win = _window(rig)
    X0, U, YP, YPH = [], [], [], []
    for rec in records:
        p, pd, _ = _derivatives(rec.p, dt, win)
        phi, phid, _ = _derivatives(rec.phi, dt, win)
        for start in range(win, len(rec.t) - N - win, N):
            X0.append([pd[start], p[start], phid[start], phi[start]])
            U.append(rec.u[start : start + N])
            YP.append(rec.p[start : start + N])
            YPH.append(rec.phi[start : start + N])
    return tuple(np.array(a) for a in (X0, U, YP, YPH))  # type: ignore[return-value]


class _MultipleShooting:
    """Stage 2's least-squares problem: unknowns are the 8 coefficients (scaled), then each
    window's initial velocities; residuals are the simulated minus measured positions."""

    def __init__(self, X0: Array, U: Array, YP: Array, YPH: Array, first: ModelCoefficients, rig: RigParams) -> None:
        self.X0, self.U, self.YP, self.YPH = X0, U, YP, YPH
        self.dt = rig.sample_period
        self.substeps = max(1, math.ceil(self.dt / 1e-3 - 1e-9))
        self.eps = rig.model.coulomb_velocity_epsilon
        self.sp, self.sphi = max(np.std(YP), 1e-9), max(np.std(YPH), 1e-9)
        self.W = len(U)
        theta0 = np.array([getattr(first, n) for n in NAMES])
        self.scale = np.maximum(np.abs(theta0), 1e-3)
        self.vscale = np.array([max(np.std(X0[:, 0]), 1e-3), max(np.std(X0[:, 2]), 1e-3)])
        self.z0 = np.concatenate([theta0 / self.scale, (X0[:, 0] / self.vscale[0]), (X0[:, 2] / self.vscale[1])])

    def unpack(self, z: Array) -> tuple[Array, Array]:
        th = z[:8] * self.scale
        x0 = self.X0.copy()
        x0[:, 0] = z[8 : 8 + self.W] * self.vscale[0]
        x0[:, 2] = z[8 + self.W :] * self.vscale[1]
        return th, x0

    def simulate(self, z: Array) -> tuple[Array, Array]:
        th, x0 = self.unpack(z)
        return _simulate_windows(x0, self.U, th, self.dt, self.substeps, self.eps)

    def residuals(self, z: Array) -> Array:
        P, PH = self.simulate(z)
        return np.concatenate([((P - self.YP) / self.sp).ravel(), ((PH - self.YPH) / self.sphi).ravel()])

    def sparsity(self):
        """Each window's residuals depend on the coefficients and its own two initial velocities."""
        from scipy.sparse import lil_matrix

        W, N = self.U.shape
        sparsity = lil_matrix((2 * W * N, 8 + 2 * W), dtype=int)
        sparsity[:, :8] = 1
        for w in range(W):
            for half in (0, 1):
                rows = slice(half * W * N + w * N, half * W * N + (w + 1) * N)
                sparsity[rows, 8 + w] = 1
                sparsity[rows, 8 + W + w] = 1
        return sparsity

    def lower(self) -> Array:
        """b, mu, omega_n, delta, mu_p >= 0; the rest free."""
        return np.concatenate([np.array([-np.inf, -np.inf, -np.inf, 0, 0, 0, 0, 0]), np.full(2 * self.W, -np.inf)])

    def stderr(self, sol) -> dict[str, float]:
        """Standard error per coefficient from the final Jacobian (covariance (J'J)^+ r'r / dof)."""
        r = sol.fun
        dof = max(1, len(r) - len(sol.x))
        try:
            J = sol.jac.toarray() if hasattr(sol.jac, "toarray") else sol.jac
            cov = np.linalg.pinv(J.T @ J) * (r @ r / dof)
            return {n: float(math.sqrt(max(cov[i, i], 0.0)) * self.scale[i]) for i, n in enumerate(NAMES)}
        except np.linalg.LinAlgError:
            return {n: math.nan for n in NAMES}

    def nrmse(self, z: Array) -> dict[str, float]:
        """RMS error of each simulated output over its measured range."""
        P, PH = self.simulate(z)
        return {
            "p": float(np.sqrt(np.mean((P - self.YP) ** 2)) / max(np.ptp(self.YP), 1e-12)),
            "phi": float(np.sqrt(np.mean((PH - self.YPH) ** 2)) / max(np.ptp(self.YPH), 1e-12)),
        }


def identify(records: list[Record], rig: RigParams, window_seconds: float = 0.5, max_nfev: int = 60) -> Identification:
    """Identify K, K1, K2, b, mu, omega_n, delta, mu_p from ``records`` (``rig`` gives the sample
    period, encoders and the sgn smoothing). Raises IdentificationError on unusable records."""
    from scipy.optimize import least_squares

    if not records:
        raise IdentificationError("no records")
    for rec in records:
        check_record(rec, rig)
    first = equation_error(records, rig)
    N = max(20, int(round(window_seconds / rig.sample_period)))
    X0, U, YP, YPH = _shooting_windows(records, rig, N)
    if len(U) < 4:
        raise IdentificationError(f"records too short for {window_seconds} s windows")
    problem = _MultipleShooting(X0, U, YP, YPH, first, rig)
    sol = least_squares(
        problem.residuals,
        problem.z0,
        bounds=(problem.lower(), np.inf),
        max_nfev=max_nfev,
        method="trf",
        diff_step=1e-4,
        jac_sparsity=problem.sparsity(),
        x_scale="jac",
    )
    th, _x0 = problem.unpack(sol.x)
    model = replace(rig.model, **{n: float(v) for n, v in zip(NAMES, th)})
    return Identification(
        model=model,
        stderr=problem.stderr(sol),
        nrmse=problem.nrmse(sol.x),
        first_stage=first,
        windows=len(U),
        cost=float(sol.cost),
    )
