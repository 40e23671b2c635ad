"""``design``: print the linearization, transfer functions and (later) gains of a rig."""

from __future__ import annotations

import argparse
import json
import time
from typing import Sequence

from ..analysis.report import design_report, format_report
from ..params import RigParams
from .common import add_rig_arguments, load_from_args, parse, run_tool


def optimal_report(rig: RigParams, cold: bool = False) -> dict:
    """T* of the minimum-time swing-up (plant/planner.py) and what planning it from a cold cache took."""
    from ..cache import cache_dir
    from ..plant.planner import PlanOptions, plan_for_rig, resolve_travel

    opts = PlanOptions()
    t0 = time.perf_counter()
    plan = plan_for_rig(rig, opts, use_cache=not cold)
    return {
        "T_star": plan.T,
        "u_max": opts.u_max,
        "travel": resolve_travel(rig, opts),
        "travel_unit": "m" if rig.system == "linear" else "rad",
        "intervals": plan.N,
        "solver_status": plan.status,
        "cold_planning_time": plan.solve_time,
        "from_cache": plan.from_cache,
        "this_call_time": time.perf_counter() - t0,
        "cache": "" if cold else str(cache_dir()),
    }


def optimal_text(o: dict) -> str:
    unit = o["travel_unit"]
    where = f"read from the cache {o['cache']}" if o["from_cache"] else "planned now"
    return (
        "Minimum-time swing-up (optimal law)\n"
        f"  T* = {o['T_star']:.4f} s  (|u| <= {o['u_max']:g}, |p| <= {o['travel']:.4g} {unit}, "
        f"{o['intervals']} intervals, IPOPT: {o['solver_status']})\n"
        f"  planning from a cold cache: {o['cold_planning_time']:.2f} s; "
        f"this call: {o['this_call_time']:.2f} s ({where})"
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="pendulum_ros design", description="Design report of a rig, computed from its YAML."
    )
    add_rig_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    parser.add_argument(
        "--optimal",
        action="store_true",
        help="also plan the minimum-time swing-up (or read it from the cache) and report T* and the planning time",
    )
    parser.add_argument("--cold", action="store_true", help="with --optimal: plan again, ignoring the cache")
    args = parse(parser, argv)

    def body() -> int:
        rig = load_from_args(args)
        rep = design_report(rig)
        if args.optimal:
            rep["optimal_swingup"] = optimal_report(rig, cold=args.cold)
        text = format_report(rep)
        if args.optimal:
            text += "\n" + optimal_text(rep["optimal_swingup"])
        print(json.dumps(rep, indent=2) if args.json else text)
        return 0

    return run_tool(body)


if __name__ == "__main__":
    raise SystemExit(main())
