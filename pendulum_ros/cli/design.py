"""``design``: print the linearization, transfer functions and (later) gains of a rig."""

from __future__ import annotations

import argparse
import json
from typing import Sequence

from ..analysis.report import design_report, format_report
from .common import add_rig_arguments, load_from_args, parse, run_tool


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="pendulum_ros design", description="Design report of a rig, computed from its YAML."
    )
    add_rig_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    args = parse(parser, argv)

    def body() -> int:
        rep = design_report(load_from_args(args))
        print(json.dumps(rep, indent=2) if args.json else format_report(rep))
        return 0

    return run_tool(body)


if __name__ == "__main__":
    raise SystemExit(main())
