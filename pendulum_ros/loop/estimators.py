"""State estimators (4.1.2) and the combined estimator the graph runs.

Near the upright the thesis's full-order linear observer is used,

    xh' = A xh + B u + L (y - C xh),    y = [phi - pi, p],

with L by pole placement (:func:`place_gain`) or Kalman-Bucy (:func:`kalman_gain`),
discretized exactly (zero-order hold on u and y) at the sample period. Only
the unmeasured velocities are taken from it; the measured positions are fed
back directly (the separation principle still holds, 4.1.2).

The linear observer is wrong far from the upright, and the swing-up laws need
phi' everywhere, so :class:`ExtendedKalmanFilter` runs on the nonlinear model
over the whole phase space. :class:`StateEstimator` combines them: the EKF
always runs; inside the catch region (|phi - pi| < ``linear_region``) the
linear observer, re-initialized from the EKF on entry, provides the
velocities. ``estimator.kind: ekf`` (or ``kind="ekf"``) has no linear observer:
the EKF provides the velocities everywhere, near the upright too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.linalg import expm

from ..params import ESTIMATOR_KINDS, LINEAR_OBSERVERS, ModelCoefficients, RigParams
from ..plant.model import C_OUT, design_linearization, wrap_upright
from .design_cache import cached_design

Array = npt.NDArray[np.float64]


def place_gain(A: Array, C: Array, poles: npt.ArrayLike) -> Array:
    """Observer gain L (4x2) with eig(A - L C) = poles, by pole placement on the dual.

    For two outputs the gain is not unique (``scipy.signal.place_poles`` picks a
    robust one); only the poles are a specification, not the thesis's printed L.
    """
    from scipy.signal import place_poles

    res = place_poles(A.T, C.T, np.asarray(poles, dtype=float))
    return np.asarray(res.gain_matrix).T


def kalman_gain(A: Array, C: Array, Q: Array, R: Array) -> tuple[Array, Array, Array]:
    """Kalman-Bucy gain L, error covariance P and poles E (``control.lqe`` with G = I)."""
    import control

    L, P, E = control.lqe(A, np.eye(A.shape[0]), C, Q, R)
    return np.asarray(L), np.asarray(P), np.asarray(E)


@dataclass(frozen=True)
class ObserverDesign:
    """A linear observer: continuous gain L, its poles, and the ZOH-discretized matrices.

    xh[k+1] = Phi xh[k] + Gamma_u u[k] + Gamma_y y[k] with y in upright coordinates.
    """

    L: Array
    poles: Array
    Phi: Array
    Gamma_u: Array
    Gamma_y: Array
    kind: str


@cached_design(ObserverDesign)
def observer_design(rig: RigParams, kind: str | None = None) -> ObserverDesign:
    """The linear observer of 4.1.2 (``kind`` "place" or "kalman"; default from the YAML).

    Raises
    ------
    ValueError
        For any other kind ("ekf" has no linear observer).
    """
    kind = kind or rig.estimator.kind
    if kind not in LINEAR_OBSERVERS:
        raise ValueError(f"unknown observer kind {kind!r}; expected one of {', '.join(LINEAR_OBSERVERS)}")
    lin = design_linearization(rig)
    A, B, C = lin.A, lin.B, C_OUT
    if kind == "place":
        L = place_gain(A, C, rig.estimator.place_poles)
    else:
        L, _P, _E = kalman_gain(A, C, rig.estimator.kalman_Q, rig.estimator.kalman_R)
    Ao = A - L @ C
    n, dt = 4, rig.sample_period
    # exact ZOH of [Ao, [B L]] over one sample
    M = np.zeros((n + 3, n + 3))
    M[:n, :n] = Ao
    M[:n, n:] = np.hstack([B, L])
    Md = expm(M * dt)
    Phi, Gam = Md[:n, :n], Md[:n, n:]
    return ObserverDesign(L=L, poles=np.linalg.eigvals(Ao), Phi=Phi, Gamma_u=Gam[:, :1], Gamma_y=Gam[:, 1:], kind=kind)


class LinearObserver:
    """Discrete full-order observer about the upright; state in coordinates [p', p, phi', phi - pi].

    The update is the compiled :func:`~pendulum_ros.plant.kernels.observer_step`.
    """

    def __init__(self, design: ObserverDesign) -> None:
        from ..plant.kernels import entry, observer_step  # numba: only where an observer runs

        self.d = design
        self.x = np.zeros(4)
        self._step = entry(observer_step)  # x, the matrices: contiguous float64, made here
        self._Phi = np.ascontiguousarray(design.Phi, dtype=np.float64)
        self._gamma_u = np.ascontiguousarray(design.Gamma_u[:, 0], dtype=np.float64)
        self._Gamma_y = np.ascontiguousarray(design.Gamma_y, dtype=np.float64)

    def reset(self, x_upright: npt.ArrayLike) -> None:
        self.x = np.array(x_upright, dtype=np.float64).reshape(4)

    def update(self, u: float, y_upright: tuple[float, float]) -> Array:
        """Advance one sample with the input held over it and the measurement at its start."""
        x = self.x.copy()
        self._step(x, self._Phi, self._gamma_u, self._Gamma_y, u, y_upright[0], y_upright[1])
        self.x = x
        return x

    def advance(self, u: float, y0: float, y1: float) -> None:
        """:meth:`update` in place (``x`` is overwritten, no new array), for :class:`StateEstimator`."""
        self._step(self.x, self._Phi, self._gamma_u, self._Gamma_y, u, y0, y1)


class ExtendedKalmanFilter:
    """Discrete EKF on the nonlinear model (2.11)-(2.14), valid over the whole phase space.

    Prediction with one RK4 step of the model (u held), covariance with the
    Jacobian F = I + dt df/dx (central differences); update with y = [phi, p]. Q, R are
    the continuous densities of the YAML's Kalman-Bucy design, discretized as
    Q dt and R / dt. One sample is the compiled :func:`~pendulum_ros.plant.kernels.ekf_step`.
    """

    def __init__(self, rig: RigParams, coefficients: ModelCoefficients | None = None) -> None:
        from ..plant.kernels import coefficient_vector, ekf_step, entry  # numba: only where an EKF runs

        self.c = coefficients or rig.model
        self.dt = rig.sample_period
        self.Qd = np.ascontiguousarray(np.asarray(rig.estimator.kalman_Q, dtype=np.float64) * self.dt)
        self.Rd = np.ascontiguousarray(np.asarray(rig.estimator.kalman_R, dtype=np.float64) / self.dt)
        self.C = C_OUT
        self.x = np.zeros(4)
        self.P = np.diag([1.0, 1e-4, 1.0, 1e-4])
        self._step = entry(ekf_step)  # x, P, Qd, Rd, cv: contiguous float64, made here
        self._cv = coefficient_vector(self.c)

    def reset(self, x: npt.ArrayLike, P: npt.ArrayLike | None = None) -> None:
        self.x = np.array(x, dtype=np.float64).reshape(4)
        if P is not None:
            self.P = np.array(P, dtype=np.float64).reshape(4, 4)

    def update(self, u_prev: float, y: tuple[float, float]) -> Array:
        """Predict over the last sample (input u_prev held), correct with y = [phi, p] taken now."""
        x = self.x.copy()  # a fresh array per sample (callers may keep the last one); P in place
        self._step(x, self.P, u_prev, y[0], y[1], self.dt, self.Qd, self.Rd, self._cv)
        self.x = x
        return x

    def advance(self, u_prev: float, y_phi: float, y_p: float) -> None:
        """:meth:`update` in place (``x`` is overwritten, no new array), for :class:`StateEstimator`."""
        self._step(self.x, self.P, u_prev, y_phi, y_p, self.dt, self.Qd, self.Rd, self._cv)


class StateEstimator:
    """What the estimator node runs: EKF everywhere, the linear observer near the upright.

    ``kind`` (default ``rig.estimator.kind``) is the linear observer, "kalman" or "place";
    "ekf" runs none (the EKF's velocities everywhere). ``update(y, u_prev)`` takes the
    measurement y = (phi, p) of this sample and the input applied over the previous sample
    and returns x_hat = (p'_hat, p, phi'_hat, phi) (measured positions, estimated
    velocities; a tuple of floats, as every consumer of the graph sees it). ``using_linear`` tells
    which estimator produced the velocities.
    """

    def __init__(self, rig: RigParams, kind: str | None = None, linear_region: float | None = None) -> None:
        self.kind = kind or rig.estimator.kind
        if self.kind not in ESTIMATOR_KINDS:
            raise ValueError(f"unknown estimator kind {self.kind!r}; expected one of {', '.join(ESTIMATOR_KINDS)}")
        self.ekf = ExtendedKalmanFilter(rig)
        self.linear = LinearObserver(observer_design(rig, self.kind)) if self.kind in LINEAR_OBSERVERS else None
        self.linear_region = linear_region if linear_region is not None else rig.interception.soft_outer
        self.using_linear = False
        self._primed = False

    def reset(self, phi: float, p: float) -> None:
        """Start at rest at the measured positions."""
        self.ekf.reset([0.0, p, 0.0, phi])
        self.using_linear = False
        self._primed = True
        self._y_prev = (wrap_upright(phi), p)

    def update(self, phi: float, p: float, u_prev: float) -> tuple[float, float, float, float]:
        """x_hat = (p'_hat, p, phi'_hat, phi) of this sample: a tuple of floats, as the
        ``state_estimate`` message carries it (the filters advance in place, nothing is allocated
        but the tuple)."""
        ekf = self.ekf
        if self._primed:
            ekf.advance(u_prev, phi, p)
        else:
            self.reset(phi, p)
        d = wrap_upright(phi)
        lin = self.linear
        if lin is not None and abs(d) < self.linear_region:
            if self.using_linear:
                y0, y1 = self._y_prev
                lin.advance(u_prev, y0, y1)
            else:
                x = ekf.x
                lin.reset([x[0], x[1], x[2], wrap_upright(x[3])])
                self.using_linear = True
            pd, _p, phid, _phi = lin.x.tolist()
        else:
            self.using_linear = False
            pd, _p, phid, _phi = ekf.x.tolist()
        self._y_prev = (d, p)
        return (pd, p, phid, phi)
