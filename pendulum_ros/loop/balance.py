"""What a balance-controller node runs per state estimate (the core of lqr/dynamic_controller).

A controller node only sees, per sample k: the estimate x_hat(k), the input u(k-1)
the driver applied over the previous sample (carried in the estimate), and the
supervisor's mode and reference as last published (those of sample k-1). From
that, :class:`BalanceRunner` decides what the controller does:

- mode not CATCH/BALANCE: restart the controller from the estimate (it is
  computed, its output ignored), so it is fresh at the catch;
- CATCH: run freely, integrator frozen;
- BALANCE and its own previous output was the applied u: run, integrator on;
- BALANCE and another u was applied (the other controller is active): re-run the
  previous sample in tracking mode (its state is set so its output would have
  been the applied u), then compute; a swap to it is then bumpless.

The closed-loop simulation (``closed_loop.py``) uses this same class, so a
lockstep graph run and a core run follow the same arithmetic.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy.typing as npt

from .saturation import saturate
from .supervisor import Mode

_CATCH, _BALANCE = Mode.CATCH, Mode.BALANCE  # compared by identity per sample


class BalanceController(Protocol):
    integrating: bool

    def reset(self, x_hat: npt.ArrayLike, r: float = 0.0, u: float = 0.0) -> None: ...

    def compute(self, x_hat: npt.ArrayLike, r: float) -> float: ...

    def track(self, u_applied: float, x_hat: npt.ArrayLike, r: float) -> None: ...

    def get_state(self) -> Any: ...

    def set_state(self, state: Any) -> None: ...


class BalanceRunner:
    """Runs one balance controller sample by sample (see the module docstring)."""

    def __init__(self, controller: BalanceController, input_limit: float) -> None:
        self.controller = controller
        self.limit = input_limit
        self._last_out: float | None = None
        self._snapshot: Any = None
        self._prev_x: npt.ArrayLike | None = None  # x_hat and r of the previous sample
        self._prev_r = 0.0

    def step(self, x_hat: npt.ArrayLike, u_applied_prev: float, mode_prev: Mode, r: float) -> float:
        c = self.controller
        if mode_prev is _BALANCE:
            last = self._last_out
            applied_mine = last is not None and saturate(last, self.limit) == u_applied_prev
            if not applied_mine and self._snapshot is not None and self._prev_x is not None:
                c.set_state(self._snapshot)
                c.track(u_applied_prev, self._prev_x, self._prev_r)
                c.integrating = False
            else:
                c.integrating = True
            self._snapshot = c.get_state()
        elif mode_prev is _CATCH:
            c.integrating = False
            self._snapshot = None
        else:
            c.reset(x_hat, r, u_applied_prev if math.isfinite(u_applied_prev) else 0.0)
            c.integrating = False
            self._snapshot = None
        out = c.compute(x_hat, r)
        self._last_out = out
        self._prev_x, self._prev_r = x_hat, r
        return out
