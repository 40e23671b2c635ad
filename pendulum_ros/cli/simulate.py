"""``simulate``: one closed-loop experiment in the pure core, written as a rosbag2 bag."""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from ..analysis.bag import BagError, write_run
from ..loop.closed_loop import Experiment, run_experiment, summarize
from ..loop.lqr import WEIGHT_SETS
from ..loop.supervisor import CONTROLLERS
from ..loop.swingup import INTERCEPTIONS, LAWS
from ..params import ESTIMATOR_KINDS
from .common import add_rig_arguments, load_from_args, parse, run_tool


def _at(text: str, what: str) -> tuple[float, str]:
    """'VALUE@T' -> (T, 'VALUE')."""
    try:
        value, t = text.rsplit("@", 1)
        return float(t), value
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what} must look like VALUE@T, got {text!r}") from None


def _number_at(text: str, option: str, name: str) -> tuple[float, float]:
    """'NUMBER@T' -> (T, NUMBER) for ``option``."""
    t, v = _at(text, option)
    try:
        return t, float(v)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{option} {name} must be a number, got {v!r}") from None


def step_arg(text: str) -> tuple[float, float]:
    return _number_at(text, "--step", "VALUE")


def sine_arg(text: str) -> tuple[float, float, float]:
    t, v = _at(text, "--sine")
    try:
        amp, freq = (float(s) for s in v.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--sine must look like AMP,FREQ@T, got {text!r}") from None
    return amp, freq, t


def kick_arg(text: str) -> tuple[float, float]:
    return _number_at(text, "--disturbance", "IMPULSE")


def swap_arg(text: str) -> tuple[float, str]:
    t, v = _at(text, "--swap")
    if v not in CONTROLLERS:
        raise argparse.ArgumentTypeError(f"--swap CONTROLLER must be one of {', '.join(CONTROLLERS)}, got {v!r}")
    return t, v


def frequency_arg(text: str) -> float | str:
    if text == "resonance":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--sine-frequency must be a number or 'resonance', got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pendulum_ros simulate",
        description="Swing up and balance the simulated rig in the pure core; write the run as a rosbag2 bag.",
    )
    add_rig_arguments(p)
    p.add_argument("--swingup", choices=LAWS, default="energy", help="swing-up law (chapter 3)")
    p.add_argument("--interception", choices=INTERCEPTIONS, default="hard", help="hard or soft switch (3.3)")
    p.add_argument("--controller", choices=CONTROLLERS, default="lqr", help="balance controller (chapter 4)")
    p.add_argument("--weights", choices=WEIGHT_SETS, default="standard", help="LQ weight set (4.1.1)")
    p.add_argument(
        "--estimator",
        choices=ESTIMATOR_KINDS,
        default=None,
        help="linear observer near upright (default: YAML)",
    )
    p.add_argument("--duration", type=float, default=15.0, help="run length [s]")
    p.add_argument(
        "--step",
        type=step_arg,
        action="append",
        default=[],
        metavar="VALUE@T",
        help="reference step to VALUE at T (repeatable)",
    )
    p.add_argument(
        "--sine", type=sine_arg, default=None, metavar="AMP,FREQ@T", help="sinusoidal reference from T (FREQ in rad/s)"
    )
    p.add_argument(
        "--disturbance",
        type=kick_arg,
        action="append",
        default=[],
        metavar="IMPULSE@T",
        help="pendulum speed jump [rad/s] at T (repeatable)",
    )
    p.add_argument(
        "--swap",
        type=swap_arg,
        action="append",
        default=[],
        metavar="CONTROLLER@T",
        help="select another balance controller at T (repeatable)",
    )
    p.add_argument("--u-max", type=float, default=None, help="override the swing-up amplitude of the YAML")
    p.add_argument(
        "--sine-frequency", type=frequency_arg, default=None, help="sine swing-up frequency [rad/s] or 'resonance'"
    )
    p.add_argument("--seed", type=int, default=0, help="noise seed")
    p.add_argument(
        "--out", default=None, help="bag directory to write (refuses to overwrite); omit to only print the summary"
    )
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = parse(build_parser(), argv)

    def body() -> int:
        if args.duration <= 0 or args.duration > 3600:
            print(f"error: --duration must be in (0, 3600] s, got {args.duration}", file=sys.stderr)
            return 2
        rig = load_from_args(args)
        exp = Experiment(
            law=args.swingup,
            interception=args.interception,
            controller=args.controller,
            duration=args.duration,
            steps=args.step,
            sine=args.sine,
            disturbances=args.disturbance,
            swaps=args.swap,
            seed=args.seed,
            weights=args.weights,
            estimator=args.estimator,
            u_max=args.u_max,
            sine_frequency=args.sine_frequency,
        )
        run = run_experiment(rig, exp)
        unit = "m" if rig.system == "linear" else "rad"
        label = f"{rig.system} {args.swingup}/{args.interception}/{args.controller}"
        print(summarize(run).line(label, unit))
        if args.out:
            try:
                write_run(run, args.out, storage=args.storage)
            except BagError as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 2
            print(f"wrote {args.out} ({len(run.t)} samples)")
        return 0

    return run_tool(body)


if __name__ == "__main__":
    raise SystemExit(main())
