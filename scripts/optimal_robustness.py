#!/usr/bin/env python3
"""Print the robustness table of the ``optimal`` swing-up (docs/control.md): model errors of +-10 %.

Per rig, ``--runs`` closed-loop runs of the core loop (as ``simulate --swingup optimal``: the
nonlinear model, quantized encoders, the YAML's estimator, LQ balance, hard interception). In
run i the simulated plant has each of the eight coefficients (K, K1, K2, b, mu, omega_n, delta,
mu_p) multiplied by its own factor drawn uniformly from [1 - spread, 1 + spread] (seed i);
the plan, its tracking gains, the estimator and the balance controller keep the YAML's model.
A run counts as up when it reaches BALANCE and stays there for ``--hold`` s; "past
travel_limit" counts the runs whose true cart/arm position went beyond the YAML's travel_limit
(the supervisor faults, braking at full input, once the estimate could no longer stop inside
it; u = 0 once stopped). Usage:

    .venv/bin/python scripts/optimal_robustness.py [--runs 200] [--spread 0.1] [--hold 5]
"""

from __future__ import annotations

import argparse
import math
import random
from dataclasses import replace
from multiprocessing import Pool

import numpy as np

from pendulum_ros.loop.closed_loop import Experiment, run_experiment, summarize
from pendulum_ros.loop.supervisor import Mode
from pendulum_ros.params import load_system
from pendulum_ros.plant.planner import plan_for_rig

COEFFICIENTS = ("K", "K1", "K2", "b", "mu", "omega_n", "delta", "mu_p")


def perturbed(model, seed: int, spread: float):
    rnd = random.Random(seed)
    return replace(model, **{k: getattr(model, k) * rnd.uniform(1 - spread, 1 + spread) for k in COEFFICIENTS})


def one(job):
    system, seed, spread, hold, interception = job
    rig = load_system(system)
    exp = Experiment(
        law="optimal",
        interception=interception,
        duration=2.0 + hold,
        seed=seed,
        plant=perturbed(rig.model, seed, spread),
    )
    run = run_experiment(rig, exp)
    s = summarize(run)
    bal = next((i for i, m in enumerate(run.mode) if m == Mode.BALANCE), None)
    up = bal is not None and all(m == Mode.BALANCE for m in run.mode[bal:]) and run.t[-1] - run.t[bal] >= hold - 1e-9
    return {
        "system": system,
        "up": up,
        "first_try": up and s.swingups == 1,
        "fault": Mode.FAULT in run.mode,
        "balance": s.balance_time,
        "excursion": float(np.max(np.abs(run.x[:, 1]))),
        "umax": float(np.max(np.abs(run.u))),
        "travel_limit": rig.travel_limit,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--spread", type=float, default=0.1)
    ap.add_argument("--hold", type=float, default=5.0)
    ap.add_argument("--interception", choices=("hard", "soft"), default="hard")
    args = ap.parse_args()
    systems = ("linear", "rotary")
    T = {s: plan_for_rig(load_system(s)).T for s in systems}  # plan once (cached) before the pool
    jobs = [(s, i, args.spread, args.hold, args.interception) for s in systems for i in range(args.runs)]
    with Pool(2) as pool:
        results = pool.map(one, jobs, chunksize=4)
    print(
        f"| rig | T* [s] | runs | up {args.hold:g} s | first swing-up | re-swing, then up | not up | faults "
        "| balance [s] median / 95 % / max (first swing-up) | max excursion | past travel_limit | max abs(u) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for s in systems:
        rs = [r for r in results if r["system"] == s]
        n = len(rs)
        up = sum(r["up"] for r in rs)
        first = [r["balance"] for r in rs if r["first_try"]]
        q = np.percentile(first, [50, 95, 100]) if first else [math.nan] * 3
        unit = "m" if s == "linear" else "rad"
        print(
            f"| {s} | {T[s]:.3f} | {n} | {up} ({100 * up / n:.1f} %) | {len(first)} | {up - len(first)} | {n - up} "
            f"| {sum(r['fault'] for r in rs)} | {q[0]:.3f} / {q[1]:.3f} / {q[2]:.3f} "
            f"| {max(r['excursion'] for r in rs):.3f} {unit} (limit {rs[0]['travel_limit']:.3g}) "
            f"| {sum(r['excursion'] > r['travel_limit'] for r in rs)} | {max(r['umax'] for r in rs):.3f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
