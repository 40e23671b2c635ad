"""``demo``: the README's main job.

Prints the design report of both rigs, then runs the thesis's basic experiment
(4.3: swing-up, catch, balance, a position step) on each simulated rig in the
pure core and writes each run as a rosbag2 bag under ``out/demo/<time>/``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Sequence

from ..bag import write_run
from ..closed_loop import Experiment, run_experiment, summarize
from ..params import SYSTEMS, load_system
from ..report import design_report, format_report
from .common import parse, run_tool

STEPS = {"linear": 0.1, "rotary": 1.0}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="pendulum_ros demo", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/demo", help="folder for the bags (a new sub-folder per run)")
    parser.add_argument("--duration", type=float, default=15.0)
    args = parse(parser, argv)

    def body() -> int:
        folder = Path(args.out) / time.strftime("%Y%m%d-%H%M%S")
        for system in SYSTEMS:
            rig = load_system(system)
            print(format_report(design_report(rig)))
            print()
        for system in SYSTEMS:
            rig = load_system(system)
            exp = Experiment(law="energy", controller="lqr", duration=args.duration, steps=[(8.0, STEPS[system])])
            run = run_experiment(rig, exp)
            bag = write_run(run, folder / system)
            unit = "m" if system == "linear" else "rad"
            print(summarize(run).line(f"{system} swing-up (energy) + step {STEPS[system]} {unit} at 8 s", unit))
            print(f"  bag: {bag}")
        return 0

    return run_tool(body)


if __name__ == "__main__":
    raise SystemExit(main())
