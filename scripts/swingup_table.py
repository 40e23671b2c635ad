#!/usr/bin/env python3
"""Print the swing-up table of docs/control.md: every law x rig x controller x interception.

Each row is one `python -m pendulum_ros simulate` experiment (15 s from the
downward rest, the YAML's amplitudes, quantized encoders, no step), run
through the same core loop. Usage:

    .venv/bin/python scripts/swingup_table.py [--duration 15]
"""

from __future__ import annotations

import argparse
import math
from multiprocessing import Pool

from pendulum_ros.loop.closed_loop import Experiment, run_experiment, summarize
from pendulum_ros.loop.swingup import INTERCEPTIONS, LAWS
from pendulum_ros.params import load_system


def one(job):
    system, law, controller, interception, duration = job
    rig = load_system(system)
    s = summarize(
        run_experiment(rig, Experiment(law=law, controller=controller, interception=interception, duration=duration))
    )
    ok = math.isfinite(s.balance_time) and not s.left_balance and s.max_dev_settled < 0.05
    return job, s, ok


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=15.0)
    args = ap.parse_args()
    jobs = [
        (sy, law, c, i, args.duration)
        for sy in ("linear", "rotary")
        for law in LAWS
        for c in ("lqr", "dynamic")
        for i in INTERCEPTIONS
    ]
    with Pool(2) as pool:
        results = pool.map(one, jobs)
    print(
        "| rig | law | controller | interception | catch [s] | balance [s] | max excursion | swing-ups "
        "| RMS(φ−π) balance [rad] | up and settled |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for (sy, law, c, i, _d), s, ok in results:
        unit = "m" if sy == "linear" else "rad"
        print(
            f"| {sy} | {law} | {c} | {i} | {s.catch_time:.2f} | {s.balance_time:.2f} | {s.max_excursion:.3f} {unit} | "
            f"{s.swingups} | {s.rms_balance:.4f} | {'yes' if ok else 'no'} |"
        )
    return 0 if all(ok for _j, _s, ok in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
