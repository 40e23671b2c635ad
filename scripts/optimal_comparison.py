#!/usr/bin/env python3
"""Plot the ``optimal`` swing-up against the fastest thesis law of each rig (docs/img/optimal_vs_thesis.png).

The fastest thesis rows of docs/control.md's swing-up table (time to BALANCE): linear sine
with LQ, rotary energy_target with the dynamic controller, both hard interception; the
optimal law with LQ, hard. The core loop of ``simulate`` (nonlinear model, quantized encoders,
the YAML's estimator). Prints the time to BALANCE of each run. Usage:

    .venv/bin/python scripts/optimal_comparison.py [--out docs/img/optimal_vs_thesis.png] [--duration 2.5]
"""

from __future__ import annotations

import argparse
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from pendulum_ros.loop.closed_loop import Experiment, run_experiment, summarize  # noqa: E402
from pendulum_ros.params import load_system  # noqa: E402
from pendulum_ros.plant.planner import plan_for_rig  # noqa: E402

BEST_THESIS = {"linear": ("sine", "lqr"), "rotary": ("energy_target", "dynamic")}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/img/optimal_vs_thesis.png")
    ap.add_argument("--duration", type=float, default=2.5)
    args = ap.parse_args()
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex="col")
    for col, system in enumerate(("linear", "rotary")):
        rig = load_system(system)
        T = plan_for_rig(rig).T
        unit = "m" if system == "linear" else "rad"
        law, ctrl = BEST_THESIS[system]
        for label, exp, style in (
            ("optimal/lqr", Experiment(law="optimal", controller="lqr", duration=args.duration), "-"),
            (f"{law}/{ctrl}", Experiment(law=law, controller=ctrl, duration=args.duration), "--"),
        ):
            run = run_experiment(rig, exp)
            s = summarize(run)
            print(f"{system} {label}: balance {s.balance_time:.3f} s = {s.balance_time / T:.2f} T* (T* {T:.4f} s)")
            text = f"{label} (BALANCE {s.balance_time:.2f} s)"
            axes[0, col].plot(run.t, run.x[:, 3], style, label=text)
            axes[1, col].plot(run.t, run.x[:, 1], style, label=text)
            axes[2, col].plot(run.t, run.u, style, label=text, linewidth=0.8)
            if math.isfinite(s.balance_time):
                for ax in axes[:, col]:
                    ax.axvline(s.balance_time, linestyle=style, color="grey", linewidth=0.6)
        axes[0, col].axhline(math.pi, color="k", linewidth=0.5)
        axes[0, col].axvline(T, color="r", linewidth=0.8, label=f"T* = {T:.3f} s (|u| <= 1)")
        axes[0, col].set_title(f"{system} rig")
        axes[0, col].set_ylabel("φ [rad]")
        axes[1, col].set_ylabel(f"p [{unit}]")
        axes[2, col].set_ylabel("u")
        axes[2, col].set_xlabel("t [s]")
        axes[0, col].legend(fontsize=8)
    fig.suptitle("Planned minimum-time swing-up (optimal) vs the fastest thesis law, simulate's core loop")
    fig.tight_layout()
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
