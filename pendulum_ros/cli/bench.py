"""``bench``: loop performance of the graph, printed as a table and written as JSON.

    python -m pendulum_ros bench [--duration 30] [--lockstep-duration 20] [--runs 3]
                                 [--recorded-runs 20] [--recorded-duration 12]
                                 [--rigs linear,rotary] [--json PATH] [--quick] [--domain N]

What is measured and how: :mod:`pendulum_ros.perf.harness` and ``docs/benchmarks.md``.
``bench --worker KIND [--ros-args ...]`` is a measuring process the harness starts
(:mod:`pendulum_ros.nodes.bench`); it is the only form that loads rclpy.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Sequence

from ..perf.benchmarks import RECORDED_RUNS
from ..perf.harness import GROUPS, PERIODS, run
from .common import number, parse


def _seconds(what: str):
    """A finite number of seconds; > 0 is a rule of :func:`options` (one message for all)."""
    return number(what, high=3600.0)


def _count(what: str):
    """An integer; >= 1 is a rule of :func:`options`."""
    return number(what, high=10_000, integer=True)


def _recorded_options(p: argparse.ArgumentParser) -> None:
    """The recorded runs' options (``recorded_runs``)."""
    p.add_argument(
        "--recorded-runs",
        type=_count("--recorded-runs"),
        default=RECORDED_RUNS,
        help=f"recorded real-time linear runs as users start them (default {RECORDED_RUNS}, the issue's target)",
    )
    p.add_argument(
        "--recorded-duration",
        type=_seconds("--recorded-duration"),
        default=12.0,
        help="duration of each recorded run [s of rig time]",
    )
    p.add_argument(
        "--recorded-param",
        action="append",
        default=[],
        metavar="NAME:=VALUE",
        help="a ROS parameter added to each recorded run's command (repeatable; e.g. thread_priority:=50)",
    )


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pendulum_ros bench", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--duration", type=_seconds("--duration"), default=30.0, help="real-time measurement window per figure [s]"
    )
    p.add_argument(
        "--lockstep-duration",
        type=_seconds("--lockstep-duration"),
        default=20.0,
        help="rig time of the lockstep / core experiment [s]",
    )
    p.add_argument(
        "--warmup",
        type=number("--warmup", 0.0, 3600.0),
        default=2.0,
        help="answered real-time samples before each window [s]",
    )
    p.add_argument(
        "--runs", type=_count("--runs"), default=1, help="repeat everything this many times; the table shows medians"
    )
    p.add_argument("--rigs", default="linear,rotary", help="comma-separated rigs")
    p.add_argument(
        "--only",
        default=",".join(GROUPS),
        help=f"comma-separated measurements to run (default all: {','.join(GROUPS)})",
    )
    p.add_argument("--json", default=None, metavar="PATH", help="write every figure (each run and the medians) here")
    _recorded_options(p)
    p.add_argument(
        "--quick",
        action="store_true",
        help="CI: 2 s windows, 2 s lockstep, 0.5 s warm-up, one run, one recorded run of 4 s",
    )
    p.add_argument(
        "--domain",
        type=number("--domain", 0, 232, integer=True),
        default=None,
        help="ROS domain of the processes (default: $ROS_DOMAIN_ID or 0)",
    )
    p.add_argument(
        "--startup-timeout",
        type=number("--startup-timeout", 0.0, 3600.0, low_open=True),
        default=90.0,
        help="wall seconds a process may take to come up",
    )
    p.add_argument("--logs", default=None, help="keep the processes' logs in this folder")
    p.add_argument("--transport", choices=("intra", "dds"), default="intra", help="the composed graphs' transport")
    return p


def options(argv: Sequence[str]) -> tuple[argparse.Namespace, list[str], set[str]] | str:
    """The parsed options with ``--quick`` and the domain default applied, the rigs and the
    measurements; or the error message."""
    args = parse(build_parser(), argv)
    if args.quick:
        args.duration, args.lockstep_duration, args.warmup, args.runs = 2.0, 2.0, 0.5, 1
        args.recorded_runs, args.recorded_duration = 1, 4.0
    if args.domain is None:
        args.domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
    rigs = [r for r in args.rigs.split(",") if r]
    bad = [r for r in rigs if r not in PERIODS]
    if any(":=" not in p or p.startswith(":=") for p in args.recorded_param):
        return f"--recorded-param takes NAME:=VALUE (got {args.recorded_param})"
    durations = (args.duration, args.lockstep_duration, args.recorded_duration)
    if bad or not rigs or args.runs < 1 or args.recorded_runs < 1 or min(durations) <= 0:
        return f"--rigs must be linear and/or rotary, --runs and --recorded-runs >= 1, durations > 0 (got {args.rigs})"
    only = {g for g in args.only.split(",") if g}
    if not only <= set(GROUPS):
        return f"--only: unknown measurement(s) {', '.join(sorted(only - set(GROUPS)))}"
    return args, rigs, only


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--worker"] and len(argv) >= 2:
        from ..nodes.bench import _worker  # the measuring processes: the only part that needs rclpy

        return _worker(argv[1], argv[2:])
    parsed = options(argv)
    if isinstance(parsed, str):
        print(f"error: {parsed}", file=sys.stderr)
        return 2
    return run(*parsed)


if __name__ == "__main__":
    raise SystemExit(main())
