"""``experiment``: run an identification experiment (2.3) on a rig and record it as a bag."""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from ..analysis.bag import BagError, write_record
from ..plant.experiments import KINDS, default_plan, run_plan
from ..rig_io.backends import BACKENDS
from .common import add_rig_arguments, fresh_output, load_from_args, number, parse, run_tool


def _backend_problem(backend: str) -> str:
    """Why the tool cannot run on ``backend`` ("" for sim): nothing but the rig's driver (its
    watchdog, its travel e-stop) moves the motor, and this tool has no device to open."""
    if backend == "sim":
        return ""
    return (
        f"--backend {backend}: no device here; an experiment on the rig runs through the driver "
        "(python -m pendulum_ros driver); nothing recorded"
    )


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="pendulum_ros experiment", description=__doc__.splitlines()[0])
    add_rig_arguments(p)
    p.add_argument("--kind", required=True, choices=KINDS, help="free oscillation, input steps, or a chirp")
    p.add_argument("--out", required=True, help="bag folder to write (refuses to overwrite)")
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default="sim",
        help="sim only: this tool has no device; on the rig, experiments go through the driver",
    )
    p.add_argument(
        "--duration",
        type=number("--duration", 0.0, 600.0, low_open=True),
        default=None,
        help="seconds, in (0, 600] (default: 8 free/step, 10 chirp)",
    )
    p.add_argument(
        "--amplitude",
        type=number("--amplitude", 0.0),  # at most half the input limit: default_plan, per rig
        default=None,
        help="input amplitude, at most half the input limit (default: a safe one per rig)",
    )
    p.add_argument("--seed", type=number("--seed", 0, 2**63 - 1, integer=True), default=0)
    args = parse(p, argv)

    def body() -> int:
        problem = _backend_problem(args.backend) or fresh_output(args.out)
        if problem:
            print(f"error: {problem}", file=sys.stderr)
            return 2
        rig = load_from_args(args)
        try:
            plan = default_plan(rig, args.kind, args.duration, args.amplitude)
        except ValueError as exc:  # "amplitude must be ...": the option's name, as every other refusal
            print(f"error: {'--' if str(exc).startswith('amplitude') else ''}{exc}", file=sys.stderr)
            return 2
        if plan.duration < rig.sample_period:
            print(f"error: --duration must be at least one sample period ({rig.sample_period:g} s)", file=sys.stderr)
            return 2
        record, truth = run_plan(rig, plan, seed=args.seed)
        try:
            write_record(record, rig, args.out, truth)
        except BagError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(
            f"{rig.system} {plan.kind}: {len(record.t)} samples, amplitude {plan.amplitude}, "
            f"initial angle {plan.angle} rad -> {args.out}"
        )
        return 0

    return run_tool(body)


if __name__ == "__main__":
    raise SystemExit(main())
