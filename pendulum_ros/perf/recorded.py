"""Recorded real-time runs as users start them, judged from their bags and their output (no ROS).

``bench`` runs the README's command ``python -m pendulum_ros supervisor --ros-args -p
system:=linear -p duration:=12.0 -p record:=DIR`` N times, one after the other, each with a
hard deadline (:meth:`~.harness.Bench.recorded_runs`), and judges each run (:func:`judge_run`). A run
*balanced* when all of these hold:

- it exited by itself (exit code 0) before its deadline, and its bag is readable and covers
  the whole ``duration``; the recorder lost nothing (bag metadata ``pendulum_ros.lost``);
- the supervisor reached ``balance`` and never went to ``fallen`` or ``fault`` after it
  (the bag's ``supervisor/mode``; :func:`~pendulum_ros.analysis.bag.summarize_bag`);
- |phi - pi| stayed within :data:`UPRIGHT_TOLERANCE` over the last second (ground truth);
- no watchdog trip (the driver's exit report, else its ``diagnostics`` ``watchdog_trips``);
- no late answer: the driver's ``diagnostics`` ``late_answers`` (a command that came more than
  a period after its sample) and the supervisor's ``late controller answers`` (exit report).

:class:`RunVerdict` carries the reasons a run did not balance, for the table's notes.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from .loopstats import LATE_KINDS

#: |phi - pi| over the last second of a balanced run stays within this [rad]
UPRIGHT_TOLERANCE = 0.1
#: the causes counted in the table (a run can have several)
CAUSES = ("never_balanced", "fell", "upright_error", "watchdog", "late", "other")

_DRIVER = re.compile(r"driver: .*?(\d+) watchdog trips, (\d+) e-stops")
_SUPERVISOR = re.compile(r"supervisor: .*late controller answers (\d+)")


def exit_counts(output: str) -> dict[str, float]:
    """From the driver's and the supervisor's exit reports in ``output``: ``watchdog_trips``,
    ``estops``, ``late_controller_answers`` (NaN where the report is missing)."""
    out = {"watchdog_trips": math.nan, "estops": math.nan, "late_controller_answers": math.nan}
    for m in _DRIVER.finditer(output):
        out["watchdog_trips"], out["estops"] = float(m.group(1)), float(m.group(2))
    for m in _SUPERVISOR.finditer(output):
        out["late_controller_answers"] = float(m.group(1))
    return out


#: the driver's late answers in its diagnostics, and the three kinds they are counted as (perf/loopstats.py)
LATE_KEYS = ("late_answers", *(f"late_{kind}" for kind in LATE_KINDS))


def driver_diagnostics(status_per_message: Sequence[Sequence[Mapping[str, Any]]]) -> dict[str, float]:
    """The driver's running totals ``watchdog_trips`` and :data:`LATE_KEYS`: the largest over its
    ``diagnostics`` messages (``status`` field of :func:`~pendulum_ros.analysis.bag.read_bag`)."""
    out = {key: math.nan for key in ("watchdog_trips", *LATE_KEYS)}
    for statuses in status_per_message:
        for st in statuses:
            if st["name"].rsplit("/", 1)[-1] != "driver":
                continue
            for key in out:
                try:
                    v = float(st["values"][key])
                except (KeyError, ValueError):
                    continue
                out[key] = v if math.isnan(out[key]) else max(out[key], v)
    return out


def bag_custom_data(bag: str | Path) -> dict[str, str]:
    """The recorder's ``custom_data`` of a bag's metadata ({} if there is none)."""
    import yaml

    meta = yaml.safe_load((Path(bag) / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return meta.get("custom_data") or {}


@dataclass
class RunVerdict:
    """One recorded run: balanced or not, why not (``reasons``, ``causes`` of :data:`CAUSES`), its figures."""

    balanced: bool
    reasons: list[str] = field(default_factory=list)
    causes: set[str] = field(default_factory=set)
    figures: dict[str, float] = field(default_factory=dict)

    def text(self) -> str:
        return "balanced" if self.balanced else "not balanced: " + "; ".join(self.reasons)


#: The supervisor's fault line in a run's output (``[supervisor]: t=0.003: fault: REASON``)
_FAULT_LINE = re.compile(r"supervisor\]: t=[-+0-9.e]+: fault: (.+)$", re.MULTILINE)


def first_fault(output: str) -> str:
    """The reason of the first fault the supervisor logged in ``output`` ("" if none)."""
    m = _FAULT_LINE.search(output)
    return m.group(1).strip() if m else ""


#: A line that says a process failed (rclpy's ERROR level, the package's "error:" lines, a crash)
_ERROR_LINE = re.compile(r"^.*(?:\[ERROR\]|^error: |Fatal Python error|^Traceback ).*$", re.MULTILINE)


def first_error(output: str, width: int = 300) -> str:
    """The first line of ``output`` that says something failed ("" if none), at most ``width`` characters."""
    m = _ERROR_LINE.search(output)
    return m.group(0).strip()[:width] if m else ""


def _modes_verdict(modes: Sequence[str], add, fault: str = "") -> None:
    why = f"; first fault: {fault}" if fault and "fault" in modes else ""
    if "balance" not in modes:
        add("never_balanced", f"never reached balance (modes {' -> '.join(modes)}){why}")
        return
    after = list(modes[modes.index("balance") :])
    falls, faults = after.count("fallen"), after.count("fault")
    if falls or faults:
        first = next(m for m in after if m in ("fallen", "fault"))
        add("fell", f"{first} after the first balance ({falls} x fallen, {faults} x fault; last mode {after[-1]}){why}")


def _count_verdict(counts: Mapping[str, float], add) -> None:
    trips = counts.get("watchdog_trips", math.nan)
    if not math.isfinite(trips):
        add("other", "no watchdog count (neither the driver's exit report nor its diagnostics)")
    elif trips > 0:
        add("watchdog", f"{trips:.0f} watchdog trips")
    late, late_sup = counts.get("late_answers", math.nan), counts.get("late_controller_answers", math.nan)
    if late > 0:
        kinds = ", ".join(
            f"{counts[f'late_{kind}']:.0f} {kind}" for kind in LATE_KINDS if counts.get(f"late_{kind}", math.nan) > 0
        )  # NaN: a driver without the kinds
        add(
            "late",
            f"{late:.0f} late answers at the driver (command more than a period after its sample"
            + (f"; {kinds}" if kinds else "")
            + ")",
        )
    if late_sup > 0:
        add("late", f"{late_sup:.0f} late controller answers at the supervisor")
    if math.isnan(late) and math.isnan(late_sup):
        add("other", "no late-answer count (no driver diagnostics, no supervisor report)")
    if counts.get("estops", 0.0) > 0:
        add("other", f"{counts['estops']:.0f} e-stops")


def judge_run(
    summary: Mapping[str, Any] | None,
    counts: Mapping[str, float],
    returncode: int | None,
    duration: float,
    problem: str = "",
    tolerance: float = UPRIGHT_TOLERANCE,
    fault: str = "",
    error: str = "",
) -> RunVerdict:
    """Judge one run (see the module docstring) from its bag's ``summary`` (:func:`summarize_bag`;
    None if the bag could not be read, ``problem`` says why), its ``counts`` (:func:`exit_counts`
    and :func:`driver_diagnostics` merged, plus ``lost``), its exit code (None: killed at the
    deadline) and the run's ``duration`` [s of rig time]; ``fault``: the first fault's reason
    (:func:`first_fault`), named where the modes show a fault; ``error``: the first error line
    (:func:`first_error`), named with a nonzero exit."""
    v = RunVerdict(True)

    def add(cause: str, reason: str) -> None:
        v.balanced = False
        v.causes.add(cause)
        v.reasons.append(reason)

    said = f" (first error: {error})" if error else ""
    if returncode is None:
        add("other", f"killed at its deadline{said}")
    elif returncode != 0:
        add("other", f"exit code {returncode}{said}")
    if problem:
        add("other", problem)
    lost = counts.get("lost", math.nan)
    if math.isnan(lost):
        add("other", "no loss count in the bag's metadata (pendulum_ros.lost)")
    elif lost != 0:
        add("other", f"recorder lost {lost:.0f} messages")
    if summary is None:
        add("other", "no bag to judge")
    else:
        if summary["duration"] < duration - 0.01:
            add("other", f"the bag covers {summary['duration']:.2f} s of the {duration:g} s run")
        _modes_verdict(summary["modes"], add, fault)
        err = summary["final_upright_error"]
        if not err <= tolerance:
            add("upright_error", f"|phi - pi| up to {err:.3f} rad over the last second (> {tolerance:g})")
        v.figures["final_upright_error"] = float(err)
        v.figures["balance_time"] = float(summary["balance_time"])
    _count_verdict(counts, add)
    v.figures.update({k: float(x) for k, x in counts.items()})
    return v


def judge_recorded_run(bag: Path, namespace: str, output: str, returncode: int | None, duration: float) -> RunVerdict:
    """:func:`judge_run` of a finished run from its bag folder and everything it printed."""
    from rosbags.rosbag2 import ReaderError

    from ..analysis.bag import BagError, full_name, read_bag, summarize_bag

    counts = exit_counts(output)
    summary, problem = None, ""
    try:
        custom = bag_custom_data(bag)
        counts["lost"] = float(custom.get("pendulum_ros.lost", "nan"))
        summary = summarize_bag(bag, namespace)
        topic = full_name(namespace, "diagnostics")
        # read_bag with a selection of no topic in the bag would read them all: ask first
        diag = read_bag(bag, [topic])[topic] if topic in _topics(bag) else None
        from_diag = driver_diagnostics(diag.fields.get("status", []) if diag is not None else [])
        counts.update({key: from_diag[key] for key in LATE_KEYS})
        if math.isnan(counts["watchdog_trips"]):
            counts["watchdog_trips"] = from_diag["watchdog_trips"]
    except (BagError, ReaderError, OSError, KeyError, ValueError) as exc:
        problem = f"bag {bag.name}: {exc}"
    return judge_run(
        summary, counts, returncode, duration, problem, fault=first_fault(output), error=first_error(output)
    )


def _topics(bag: Path) -> set[str]:
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        return {c.topic for c in reader.connections}


def run_figures(verdicts: Sequence[RunVerdict], walls: Sequence[float]) -> dict[str, float]:
    """The table's figures of N judged runs: runs, balanced, runs per cause, the driver's late
    answers of all runs and what made them late (:data:`LATE_KEYS`), median wall per run."""
    from .benchmarks import median

    out = {"runs": float(len(verdicts)), "balanced": float(sum(v.balanced for v in verdicts))}
    for cause in CAUSES:
        out[cause] = float(sum(cause in v.causes for v in verdicts))
    for key in LATE_KEYS:  # summed over the runs that report them (a killed run's count is NaN)
        out[key] = float(sum(x for v in verdicts if math.isfinite(x := v.figures.get(key, math.nan))))
    out["wall_per_run_s"] = median(walls)
    return out


def user_command(bag: Path, duration: float) -> list[str]:
    """The README's recorded real-time run: ``supervisor``, linear rig, ``duration``, ``record``."""
    return ["supervisor", "--ros-args", "-p", "system:=linear", "-p", f"duration:={duration}", "-p", f"record:={bag}"]


def wait_for_metadata(bag: Path, limit: float) -> None:
    """A recorder in a process of its own may close the bag after the graph process ended."""
    end = time.monotonic() + limit
    while not (bag / "metadata.yaml").exists() and time.monotonic() < end:
        time.sleep(0.2)
