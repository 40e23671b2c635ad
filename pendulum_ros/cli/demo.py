"""``demo``: the README's main job — the whole ROS 2 graph on both simulated rigs.

For each rig it starts ``python -m pendulum_ros supervisor`` (all nodes composed in one
process, lockstep simulation time), lets it swing the pendulum up, catch and balance
it and track a position step (thesis 4.3), records the run as a rosbag2 bag under
``out/demo/<time>/<rig>``, and prints what the bag shows happened.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Sequence

from ..analysis.bag import summarize_bag
from ..loop.lqr import lqr_design
from ..params import SYSTEMS, load_system
from .common import number, parse, run_tool

STEPS = {"linear": 0.05, "rotary": 0.5}


def run_graph(system: str, bag: Path, duration: float, deadline: float) -> tuple[int, str]:
    """One composed lockstep graph run with a hard deadline (SIGINT, then SIGKILL)."""
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    cmd = [
        sys.executable,
        "-m",
        "pendulum_ros",
        "supervisor",
        "--ros-args",
        "-p",
        f"system:={system}",
        "-p",
        "lockstep:=true",
        "-p",
        f"duration:={duration}",
        "-p",
        f"record:={bag}",
        "-p",
        f"reference_steps:=['{STEPS[system]}@4.0']",
    ]
    proc = subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
    )
    try:
        out, _ = proc.communicate(timeout=deadline)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out, _ = proc.communicate()
    return proc.returncode, out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="pendulum_ros demo", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/demo", help="folder for the bags (a new sub-folder per run)")
    parser.add_argument(
        "--duration",
        type=number("--duration", 5.0, 3600.0),
        default=10.0,
        help="rig seconds per run, in [5, 3600] (the step comes at 4 s)",
    )
    args = parse(parser, argv)

    def body() -> int:
        folder = Path(args.out) / time.strftime("%Y%m%d-%H%M%S")
        folder.mkdir(parents=True, exist_ok=True)
        failed = 0
        for system in SYSTEMS:
            rig = load_system(system)
            unit = "m" if system == "linear" else "rad"
            k = lqr_design(rig).K[0]
            print(f"== {system} rig: LQ gain K = [{', '.join(f'{v:.4f}' for v in k)}] (from {rig.source})")
            started = time.monotonic()
            rc, out = run_graph(system, folder / system, args.duration, deadline=60 + 20 * args.duration)
            wall = time.monotonic() - started
            if rc != 0:
                failed += 1
                print(f"   graph run failed (exit {rc}):\n{out}")
                continue
            s = summarize_bag(folder / system)
            print(
                f"   graph run: {s['duration']:.2f} s of rig time in {wall:.1f} s wall, {s['samples']} samples recorded"
            )
            modes = " -> ".join(s["modes"])
            print(f"   modes: {modes}; catch at {s['catch_time']:.2f} s, balance at {s['balance_time']:.2f} s")
            print(
                f"   max excursion {s['max_excursion']:.3f} {unit}; step to {s['final_reference']:.3f} {unit}: "
                f"position {s['final_position']:.3f} {unit} over the last second"
            )
            print(f"   max |phi - pi| over the last second: {s['final_upright_error']:.4f} rad")
            print(f"   bag: {folder / system}")
        return 1 if failed else 0

    return run_tool(body)


if __name__ == "__main__":
    raise SystemExit(main())
