"""``experiment``: run an identification experiment (2.3) on a rig and record it as a bag."""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from ..analysis.bag import BagError, write_record
from ..plant.experiments import KINDS, default_plan, run_plan
from ..rig_io.backends import BACKENDS
from .common import add_rig_arguments, load_from_args, parse, run_tool


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="pendulum_ros experiment", description=__doc__.splitlines()[0])
    add_rig_arguments(p)
    p.add_argument("--kind", required=True, choices=KINDS, help="free oscillation, input steps, or a chirp")
    p.add_argument("--out", required=True, help="bag folder to write (refuses to overwrite)")
    p.add_argument("--backend", choices=BACKENDS, default="sim")
    p.add_argument("--duration", type=float, default=None, help="seconds (default: 8 free/step, 10 chirp)")
    p.add_argument("--amplitude", type=float, default=None, help="input amplitude (default: a safe one per rig)")
    p.add_argument("--seed", type=int, default=0)
    args = parse(p, argv)

    def body() -> int:
        rig = load_from_args(args)
        try:
            plan = default_plan(rig, args.kind, args.duration, args.amplitude)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        if plan.duration <= 0 or plan.duration > 600:
            print(f"error: --duration must be in (0, 600] s, got {plan.duration}", file=sys.stderr)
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
