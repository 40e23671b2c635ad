"""``plot``: thesis-style PNG figures of recorded or simulated runs."""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from ..analysis.bag import BagError
from ..analysis.plots import plot_compare, plot_run
from .common import parse, run_tool


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="pendulum_ros plot", description=__doc__.splitlines()[0])
    p.add_argument("bags", nargs="+", help="one bag, or several with --compare")
    p.add_argument("--out", default="out/plots", help="folder for the PNG files")
    p.add_argument("--compare", action="store_true", help="overlay the bags in one set of figures")
    p.add_argument("--labels", default=None, help="comma-separated legend labels for --compare")
    p.add_argument(
        "--namespace", default=None, help="namespace of the rig's topics in the bag (default: the one the bag has)"
    )
    args = parse(p, argv)

    def body() -> int:
        try:
            if args.compare:
                files = plot_compare(
                    args.bags, args.out, args.labels.split(",") if args.labels else None, args.namespace
                )
            else:
                files = [f for b in args.bags for f in plot_run(b, args.out, args.namespace)]
        except BagError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        for f in files:
            print(f)
        return 0

    return run_tool(body)


if __name__ == "__main__":
    raise SystemExit(main())
