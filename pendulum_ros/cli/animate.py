"""``animate``: the rig drawn from a bag, frame by frame, as a GIF (or an mp4 where ffmpeg is found)."""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from ..analysis.animation import animate, check_output
from ..analysis.bag import BagError
from .common import number, parse, run_tool


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="pendulum_ros animate", description=__doc__.splitlines()[0])
    p.add_argument("bag", help="a recorded (or simulated) run")
    p.add_argument("--out", required=True, help="FILE.gif (matplotlib's PillowWriter) or FILE.mp4 (needs ffmpeg)")
    p.add_argument(
        "--speed", type=number("--speed", 0.01, 10.0), default=1.0, help="rig seconds per second (0.25: 4x slower)"
    )
    p.add_argument("--fps", type=number("--fps", 1.0, 60.0), default=20.0, help="frames per second of playback")
    p.add_argument("--dpi", type=number("--dpi", 30, 300, integer=True), default=80, help="pixels per inch")
    p.add_argument(
        "--namespace", default=None, help="namespace of the rig's topics in the bag (default: the one the bag has)"
    )
    p.add_argument("--config", default=None, help="rig YAML for the lengths (default: the packaged one)")
    args = parse(p, argv)

    def body() -> int:
        try:
            check_output(args.out)
            out, frames = animate(args.bag, args.out, args.speed, args.fps, args.namespace, args.config, args.dpi)
        except BagError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(f"{out}: {frames} frames at {args.fps:g} fps, {out.stat().st_size / 1e6:.2f} MB")
        return 0

    return run_tool(body)


if __name__ == "__main__":
    raise SystemExit(main())
