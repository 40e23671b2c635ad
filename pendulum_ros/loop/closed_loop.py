"""Closed-loop experiments on the simulated rig, all in the core (no ROS).

One sample of the loop, in the order the graph runs it:

1. the rig reports y = (phi, p) (quantized, noisy as configured) and the u it held;
2. the estimator turns y and that u into x_hat;
3. both balance controllers run (:class:`~pendulum_ros.loop.balance.BalanceRunner`) on
   x_hat with the supervisor's mode and reference of the previous sample, as the
   controller nodes do;
4. the supervisor updates its mode (catch, balance, fall ...) and forms the
   applied u (swing-up law, blend, active controller);
5. the rig holds u for one sample.

:func:`run_experiment` returns every signal of the run (:class:`Run`) and
:func:`summarize` the figures of 4.3 (catch time, excursion, settle time, RMS).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import numpy.typing as npt

from ..params import ModelCoefficients, RigParams
from ..plant.model import downward_resonance, wrap_upright
from ..plant.sim import RigSimulator
from .balance import BalanceRunner
from .dynamic import DynamicController
from .estimators import StateEstimator
from .lqr import LqController
from .supervision import ReferenceSteps
from .supervisor import CONTROLLERS, Mode, Supervisor
from .swingup import make_law

Array = npt.NDArray[np.float64]

#: Time after the first entry into BALANCE that the catch transient may take [s];
#: ``Summary.max_dev_settled`` is measured from then on.
SETTLE_ALLOWANCE = 5.0


@dataclass
class Experiment:
    """What to run. Times in s; references in m (linear) or rad (rotary).

    steps : ``[(t, value)]``, the reference jumps to value at t (4.3 step response)
    sine : ``(amplitude, frequency [rad/s], t_start)`` reference r = A sin(w (t - t0)) after t0
    disturbances : ``[(t, impulse)]``, the pendulum speed jumps by impulse [rad/s] at t
    swaps : ``[(t, controller)]``, select another balance controller at t
    sine_frequency : a float, or ``"resonance"`` for the model's downward resonance (3.7)
    """

    law: str = "energy"
    interception: str = "hard"
    controller: str = "lqr"
    duration: float = 15.0
    steps: Sequence[tuple[float, float]] = ()
    sine: tuple[float, float, float] | None = None
    disturbances: Sequence[tuple[float, float]] = ()
    swaps: Sequence[tuple[float, str]] = ()
    seed: int = 0
    weights: str = "standard"
    estimator: str | None = None
    u_max: float | None = None
    sine_frequency: float | str | None = None
    x0: Sequence[float] | None = None
    quantized: bool = True
    noise: bool = True
    plant: ModelCoefficients | None = None  # simulate these instead of rig.model (a model error)


@dataclass
class Run:
    """Every signal of a run, one row per sample (the sample's start)."""

    rig: RigParams
    experiment: Experiment
    t: Array
    x: Array  # true state
    y: Array  # measured [phi, p]
    x_hat: Array
    u: Array
    r: Array
    mode: list[Mode]
    alpha: Array
    active: list[str]
    events: list[tuple[float, str]] = field(default_factory=list)


def reference_rule(exp: Experiment) -> Callable[[float], float]:
    """The reference as a function of t: the supervisor's rule for the steps
    (:class:`ReferenceSteps` of ``exp.steps``), plus the sine from its start on. Built once per
    run: the loop calls it every sample."""
    steps_at = ReferenceSteps(exp.steps).at
    if exp.sine is None:
        return lambda t: steps_at(t, 0.0)
    amp, freq, t0 = exp.sine

    def at(t: float) -> float:
        r = steps_at(t, 0.0)
        if t >= t0:
            r += amp * math.sin(freq * (t - t0))
        return r

    return at


def reference_at(exp: Experiment, t: float) -> float:
    """The reference at t (:func:`reference_rule`)."""
    return reference_rule(exp)(t)


def _loop_parts(rig: RigParams, exp: Experiment):
    """The run's simulator, estimator, two balance runners (lqr, dynamic) and supervisor."""
    if exp.controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {exp.controller!r}; expected one of {', '.join(CONTROLLERS)}")
    freq = exp.sine_frequency
    if freq == "resonance":
        freq = downward_resonance(rig)
    law = make_law(rig, exp.law, u_max=exp.u_max, frequency=freq if isinstance(freq, float) else None)
    sim = RigSimulator(rig, exp.x0, quantized=exp.quantized, noise=exp.noise, seed=exp.seed, coefficients=exp.plant)
    est = StateEstimator(rig, kind=exp.estimator)
    lqr = BalanceRunner(LqController(rig, exp.weights), rig.input_limit)
    dynamic = BalanceRunner(DynamicController(rig), rig.input_limit)
    sup = Supervisor(rig, law, exp.interception, active=exp.controller)
    return sim, est, lqr, dynamic, sup


def _rows(values: list, n: int, width: int | None = None) -> Array:
    """A signal's per-sample values (flat: ``width`` per sample) as an (n, width) array, or (n,)
    without ``width``."""
    return np.array(values, dtype=float).reshape((n, width) if width else (n,))


def run_experiment(rig: RigParams, exp: Experiment) -> Run:
    """Simulate ``exp`` on ``rig`` from the downward rest (or ``exp.x0``). The signals are
    collected as Python tuples and floats and made arrays once at the end: a numpy row store
    per signal and sample cost more than the plant's step."""
    sim, est, lqr, dynamic, sup = _loop_parts(rig, exp)
    outputs: dict[str, float | None] = {"lqr": None, "dynamic": None}  # refilled every sample
    n = int(round(exp.duration / rig.sample_period))
    dt = rig.sample_period
    X, Y, XH, U, R, AL = [], [], [], [], [], []
    modes: list[Mode] = []
    active: list[str] = []
    events: list[tuple[float, str]] = []
    swaps, kicks = sorted(exp.swaps), sorted(exp.disturbances)
    sup.start(0.0)
    u_prev = 0.0
    mode_prev, r_prev = sup.mode, 0.0
    meas = sim.measure()
    reference = reference_rule(exp)
    estimate, lqr_step, dynamic_step, update, command = est.update, lqr.step, dynamic.step, sup.update, sup.command
    for k in range(n):
        t = k * dt
        while swaps and swaps[0][0] <= t + 1e-12:
            sup.select(swaps.pop(0)[1])
        X += sim.state_values  # rows flat: one array of n * 4 at the end
        Y += (meas.angle, meas.position)
        xh = estimate(meas.angle, meas.position, u_prev)
        outputs["lqr"] = lqr_step(xh, u_prev, mode_prev, r_prev)
        outputs["dynamic"] = dynamic_step(xh, u_prev, mode_prev, r_prev)
        r = reference(t)
        for ev in update(t, xh).events:
            events.append((t, ev))
        u = command(t, xh, outputs)
        XH += xh
        U.append(u)
        R.append(r)
        AL.append(sup.alpha(xh[3]))
        modes.append(sup.mode)
        active.append(sup.active)
        while kicks and kicks[0][0] <= t + 1e-12:
            sim.kick(kicks.pop(0)[1])
        meas = sim.step(u)
        u_prev = sim.last_u
        mode_prev, r_prev = sup.mode, r
    T = np.arange(n) * dt
    x, y, x_hat = _rows(X, n, 4), _rows(Y, n, 2), _rows(XH, n, 4)
    return Run(rig, exp, T, x, y, x_hat, _rows(U, n), _rows(R, n), modes, _rows(AL, n), active, events)


@dataclass(frozen=True)
class Summary:
    """Figures of a run (NaN where they do not apply)."""

    catch_time: float  # first entry into CATCH [s]
    balance_time: float  # first entry into BALANCE [s]
    max_excursion: float  # max |p| over the run [m or rad]
    swingup_excursion: float  # max |p| before the first BALANCE
    settle_time: float  # after the last step: time to stay within 5 % of the step [s]
    rms_balance: float  # RMS of phi - pi over BALANCE samples [rad]
    max_dev_after_catch: float  # max |phi - pi| from first BALANCE to the end [rad]
    max_dev_settled: float  # max |phi - pi| from SETTLE_ALLOWANCE after first BALANCE to the end [rad]
    left_balance: bool  # the mode left BALANCE after first reaching it
    swingups: int  # number of swing-ups started
    falls: int
    steady_state_error: float  # mean of r - p over the last second, if balancing [m or rad]

    def line(self, label: str, unit: str) -> str:
        def f(v: float, fmt: str = ".2f") -> str:
            return "-" if not math.isfinite(v) else format(v, fmt)

        return (
            f"{label}: catch {f(self.catch_time)} s, balance {f(self.balance_time)} s, "
            f"max excursion {f(self.max_excursion, '.3f')} {unit} (swing-up {f(self.swingup_excursion, '.3f')}), "
            f"settle {f(self.settle_time)} s, RMS(phi-pi) in balance {f(self.rms_balance, '.4f')} rad, "
            f"swing-ups {self.swingups}, falls {self.falls}"
        )


def summarize(run: Run) -> Summary:
    modes = run.mode
    t = run.t
    dev = np.array([abs(wrap_upright(v)) for v in run.x[:, 3]])
    catch_idx = next((i for i, m in enumerate(modes) if m == Mode.CATCH), None)
    bal_idx = next((i for i, m in enumerate(modes) if m == Mode.BALANCE), None)
    in_bal = np.array([m == Mode.BALANCE for m in modes])
    p = run.x[:, 1]
    settle = math.nan
    if run.experiment.steps and bal_idx is not None:
        ts, value = sorted(run.experiment.steps)[-1]
        before = reference_at(run.experiment, ts - 1e-6)
        size = abs(value - before)
        after = t >= ts
        if size > 0 and after.any():
            err = np.abs(p[after] - value)
            outside = np.where(err > 0.05 * size)[0]
            if len(outside) == 0:
                settle = 0.0
            elif outside[-1] < len(err) - 1:
                settle = float(t[after][outside[-1] + 1] - ts)
    settled = math.nan
    if bal_idx is not None:
        window = t >= t[bal_idx] + SETTLE_ALLOWANCE
        if window.any():
            settled = float(np.max(dev[window]))
    last = t >= t[-1] - 1.0
    sse = float(np.mean(run.r[last] - p[last])) if in_bal[last].all() else math.nan
    swingups = sum(
        1 for i in range(len(modes)) if modes[i] == Mode.SWINGUP and (i == 0 or modes[i - 1] != Mode.SWINGUP)
    )
    falls = sum(1 for _t, e in run.events if e == "fallen")
    return Summary(
        catch_time=float(t[catch_idx]) if catch_idx is not None else math.nan,
        balance_time=float(t[bal_idx]) if bal_idx is not None else math.nan,
        max_excursion=float(np.max(np.abs(p))),
        swingup_excursion=float(np.max(np.abs(p[: bal_idx or len(p)]))),
        settle_time=settle,
        rms_balance=float(np.sqrt(np.mean(dev[in_bal] ** 2))) if in_bal.any() else math.nan,
        max_dev_after_catch=float(np.max(dev[bal_idx:])) if bal_idx is not None else math.nan,
        max_dev_settled=settled,
        left_balance=bal_idx is not None and not all(m == Mode.BALANCE for m in modes[bal_idx:]),
        swingups=swingups,
        falls=falls,
        steady_state_error=sse,
    )
