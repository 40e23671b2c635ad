"""``recover``: rebuild a bag from what is intact in its MCAP file (a killed recorder, damaged bytes).

Keeps every chunk of the MCAP file whose structure checks out, skips damaged bytes to the
next intact chunk, and writes a new, valid bag next to it (``BAG_recovered`` or ``--out``)
with the original QoS and recorder counters, marked ``pendulum_ros.recovered``
(``pendulum_ros/analysis/recover.py``). Exit 0: all recovered (a killed recorder's unfinished
last record aside); 1: damaged bytes or messages were skipped (each named on stderr);
2: nothing recovered, not a bag, or the output exists (one line; nothing created).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

from ..analysis.bag import BagError
from ..analysis.recover import recover
from .common import parse, run_tool


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="pendulum_ros recover", description=__doc__.splitlines()[0])
    p.add_argument("bag", help="the bag folder (or .mcap file) to recover")
    p.add_argument("--out", default=None, help="bag folder to write (default: BAG_recovered)")
    args = parse(p, argv)

    def body() -> int:
        bag = Path(args.bag)
        out = Path(args.out) if args.out else bag.with_name(bag.name + "_recovered")
        try:
            rec = recover(bag, out)
        except BagError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(rec.summary())
        for line in rec.details():
            print(line)
        for line in rec.damage():
            print(f"damaged: {line}", file=sys.stderr)
        return 1 if rec.damaged else 0

    return run_tool(body)


if __name__ == "__main__":
    raise SystemExit(main())
