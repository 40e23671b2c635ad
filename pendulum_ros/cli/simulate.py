"""``simulate``: one closed-loop experiment in the pure core, written as a rosbag2 bag."""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from ..analysis.bag import BagError, write_run
from ..loop.closed_loop import Experiment, run_experiment, summarize
from ..loop.lqr import WEIGHT_SETS
from ..loop.supervision import reference_reason
from ..loop.supervisor import CONTROLLERS
from ..loop.swingup import INTERCEPTIONS, LAWS
from ..params import ESTIMATOR_KINDS, RigParams
from .common import add_rig_arguments, fresh_output, load_from_args, number, parse, parse_number, run_tool

#: Largest pendulum speed jump of ``--disturbance`` [rad/s] (a hard tap is a few rad/s)
MAX_IMPULSE = 100.0
#: Largest sine frequency (``--sine``, ``--sine-frequency``) [rad/s]: far above the rigs' dynamics
MAX_FREQUENCY = 1000.0


def _at(text: str, what: str) -> tuple[float, str]:
    """'VALUE@T' -> (T, 'VALUE'), T a finite time >= 0."""
    value, sep, t = text.rpartition("@")
    if not sep:
        raise argparse.ArgumentTypeError(f"{what} must look like VALUE@T, got {text!r}")
    return parse_number(t, f"{what} T", 0.0), value


def step_arg(text: str) -> tuple[float, float]:
    t, v = _at(text, "--step")
    return t, parse_number(v, "--step VALUE")


def sine_arg(text: str) -> tuple[float, float, float]:
    t, v = _at(text, "--sine")
    parts = v.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"--sine must look like AMP,FREQ@T, got {text!r}")
    amp = parse_number(parts[0], "--sine AMP")
    freq = parse_number(parts[1], "--sine FREQ", 0.0, MAX_FREQUENCY, low_open=True)
    return amp, freq, t


def kick_arg(text: str) -> tuple[float, float]:
    t, v = _at(text, "--disturbance")
    return t, parse_number(v, "--disturbance IMPULSE", -MAX_IMPULSE, MAX_IMPULSE)


def swap_arg(text: str) -> tuple[float, str]:
    t, v = _at(text, "--swap")
    if v not in CONTROLLERS:
        raise argparse.ArgumentTypeError(f"--swap CONTROLLER must be one of {', '.join(CONTROLLERS)}, got {v!r}")
    return t, v


def frequency_arg(text: str) -> float | str:
    if text == "resonance":
        return text
    try:
        float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--sine-frequency must be a number or 'resonance', got {text!r}") from None
    return parse_number(text, "--sine-frequency", 0.0, MAX_FREQUENCY, low_open=True)


def rig_problem(args: argparse.Namespace, rig: RigParams) -> str:
    """The first option the rig refuses ("" if none): a run shorter than one sample, a reference
    (``--step``, ``--sine`` amplitude) beyond the supervisor's limit, ``--u-max`` above the input limit."""
    if args.duration < rig.sample_period:
        return f"--duration must be at least one sample period ({rig.sample_period:g} s), got {args.duration!r}"
    refs = [("--step VALUE", v) for _t, v in args.step] + ([("--sine AMP", args.sine[0])] if args.sine else [])
    for what, value in refs:
        why = reference_reason(value, rig)
        if why:
            return f"{what} {why}"
    if args.u_max is not None and args.u_max > rig.input_limit:
        return f"--u-max must be in (0, input_limit={rig.input_limit:g}], got {args.u_max!r}"
    return ""


def _add_events(p: argparse.ArgumentParser) -> None:
    """The timed events of a run: reference steps and sine, disturbances, controller swaps."""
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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pendulum_ros simulate",
        description="Swing up and balance the simulated rig in the pure core; write the run as a rosbag2 bag.",
    )
    add_rig_arguments(p)
    p.add_argument(
        "--swingup",
        choices=LAWS,
        default="energy",
        help="swing-up law (chapter 3; optimal: the planned minimum-time swing-up)",
    )
    p.add_argument("--interception", choices=INTERCEPTIONS, default="hard", help="hard or soft switch (3.3)")
    p.add_argument("--controller", choices=CONTROLLERS, default="lqr", help="balance controller (chapter 4)")
    p.add_argument("--weights", choices=WEIGHT_SETS, default="standard", help="LQ weight set (4.1.1)")
    p.add_argument(
        "--estimator",
        choices=ESTIMATOR_KINDS,
        default=None,
        help="linear observer near upright (default: YAML)",
    )
    p.add_argument(
        "--duration", type=number("--duration", 0.0, 3600.0, low_open=True), default=15.0, help="run length [s]"
    )
    _add_events(p)
    p.add_argument(
        "--u-max",
        type=number("--u-max", 0.0, 1.0, low_open=True),
        default=None,
        help="override the swing-up amplitude of the YAML, in (0, input_limit] "
        "(optimal: the plan's input bound, default 1)",
    )
    p.add_argument(
        "--sine-frequency", type=frequency_arg, default=None, help="sine swing-up frequency [rad/s] or 'resonance'"
    )
    p.add_argument("--seed", type=number("--seed", 0, 2**63 - 1, integer=True), default=0, help="noise seed (>= 0)")
    p.add_argument(
        "--out", default=None, help="bag directory to write (refuses to overwrite); omit to only print the summary"
    )
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = parse(build_parser(), argv)

    def body() -> int:
        rig = load_from_args(args)
        problem = rig_problem(args, rig) or fresh_output(args.out)
        if problem:
            print(f"error: {problem}", file=sys.stderr)
            return 2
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
