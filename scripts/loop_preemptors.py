#!/usr/bin/env python3
"""Who kept the loop thread waiting for a CPU: read ``perf sched timehist`` output and, for each
time a loop thread was runnable but not running for more than ``--min-delay`` ms (its "sch
delay"), name what ran on its CPU meanwhile. Prints the first episodes and the total run time
per task (a thread of another process is named by its process).

    perf sched record -a -o sched.data -- sleep 95 &
    python -m pendulum_ros bench --only recorded_runs --recorded-runs 5 --rigs linear
    perf sched timehist -i sched.data > timehist.txt
    python3 scripts/loop_preemptors.py timehist.txt

The loop threads are, by default, every main thread (tid = pid) named ``python`` with at least
``--min-switches`` switches in the trace: a real-time composed graph switches about 10,000 times
in a 12 s run, a helper process far less. ``--tids`` names them instead.
"""

from __future__ import annotations

import argparse
import collections
import re
import sys
from typing import Iterable, NamedTuple

_TIME = re.compile(r"^\d+\.\d+$")
_TASK = re.compile(r"^(?P<comm>.*)\[(?P<tid>\d+)(?:/(?P<pid>\d+))?\]$")


class Switch(NamedTuple):
    """One line of ``perf sched timehist``: the task switched out at ``t`` [s] on ``cpu`` after
    running ``run`` ms, having waited ``sch`` ms for a CPU before it ran."""

    t: float
    cpu: int
    task: str
    sch: float
    run: float


def parse(lines: Iterable[str]) -> list[Switch]:
    out = []
    for line in lines:
        p = line.split()
        if len(p) < 6 or not _TIME.match(p[0]):
            continue
        try:
            out.append(Switch(float(p[0]), int(p[1].strip("[]")), " ".join(p[2:-3]), float(p[-2]), float(p[-1])))
        except ValueError:
            continue
    return out


def owner(task: str) -> str:
    """``comm[tid/pid]`` -> ``comm[thread of pid]``; a main thread or a kernel thread as it is."""
    m = _TASK.match(task)
    if m and m.group("pid"):
        return f"{m.group('comm')}[thread of {m.group('pid')}]"
    return task


def loop_threads(rows: list[Switch], min_switches: int) -> set[str]:
    counts = collections.Counter(r.task for r in rows)
    return {
        task
        for task, n in counts.items()
        if n >= min_switches and (m := _TASK.match(task)) and m.group("comm") == "python" and not m.group("pid")
    }


def preemptors(rows: list[Switch], loops: set[str], min_delay: float) -> tuple[list[str], collections.Counter]:
    """(one line per episode, run time [ms] per task that ran on the loop's CPU while it waited)."""
    by_cpu: dict[int, list[Switch]] = collections.defaultdict(list)
    for r in rows:
        by_cpu[r.cpu].append(r)
    lines, total = [], collections.Counter()
    for r in rows:
        if r.task not in loops or r.sch <= min_delay:
            continue
        end = r.t - r.run / 1e3  # when it got the CPU back
        start = end - r.sch / 1e3
        ran = [(o.task, o.run) for o in by_cpu[r.cpu] if start <= o.t <= end + 1e-6 and o.task != r.task]
        for task, run in ran:
            total[owner(task)] += run
        shown = ", ".join(f"{owner(t)} {run:.3f} ms" for t, run in ran[:4])
        lines.append(f"{r.task} at {end:.4f} s on cpu {r.cpu}: waited {r.sch:.3f} ms; meanwhile {shown}")
    return lines, total


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("timehist", help="the output of perf sched timehist")
    ap.add_argument("--tids", default="", help="comma-separated loop threads, e.g. 'python[1653]'")
    ap.add_argument("--min-delay", type=float, default=0.4, help="episodes: waited longer than this [ms]")
    ap.add_argument("--min-switches", type=int, default=10000)
    ap.add_argument("--show", type=int, default=12, help="episodes printed")
    a = ap.parse_args(argv)
    with open(a.timehist) as fh:
        rows = parse(fh)
    loops = set(filter(None, a.tids.split(","))) or loop_threads(rows, a.min_switches)
    if not loops:
        print("error: no loop thread found (give --tids)", file=sys.stderr)
        return 2
    lines, total = preemptors(rows, loops, a.min_delay)
    print(f"loop threads: {', '.join(sorted(loops))}")
    print(*lines[: a.show], sep="\n")
    print(f"episodes over {a.min_delay:g} ms: {len(lines)}; what ran meanwhile [ms]:")
    for task, ms in total.most_common(12):
        print(f"  {ms:8.3f}  {task}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
