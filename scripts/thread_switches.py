#!/usr/bin/env python3
"""Per-thread wake-ups and CPU of running processes, from ``/proc``, over a few seconds.

    python3 scripts/thread_switches.py [--seconds 5] PID [PID ...]

For every thread of each PID: context switches a second (voluntary + involuntary, from
``/proc/PID/task/TID/status``) and CPU ticks (utime + stime, from ``.../stat``) over the interval,
then each process's totals. It is how docs/benchmarks.md counted an idle controller node
(``python -m pendulum_ros lqr_controller``) and the threads of the graph in 5 processes.
"""

from __future__ import annotations

import argparse
import os
import sys
import time


def _threads(pid: int) -> dict[int, tuple[str, int, int]]:
    """tid -> (name, context switches so far, CPU ticks so far) of the threads of ``pid``."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        base = f"/proc/{pid}/task/{tid}"
        try:
            with open(f"{base}/status") as f:
                fields = dict(line.split(":", 1) for line in f if ":" in line)
            with open(f"{base}/stat") as f:
                stat = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue  # the thread ended meanwhile
        switches = int(fields["voluntary_ctxt_switches"]) + int(fields["nonvoluntary_ctxt_switches"])
        out[int(tid)] = (fields["Name"].strip(), switches, int(stat[11]) + int(stat[12]))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pids", type=int, nargs="+")
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args(argv)
    hz = os.sysconf("SC_CLK_TCK")
    before = {pid: _threads(pid) for pid in args.pids}
    time.sleep(args.seconds)
    for pid in args.pids:
        after = _threads(pid)
        total_sw, total_ticks = 0.0, 0
        for tid, (name, sw, ticks) in sorted(after.items()):
            _n, sw0, ticks0 = before[pid].get(tid, (name, sw, ticks))
            rate, used = (sw - sw0) / args.seconds, ticks - ticks0
            total_sw, total_ticks = total_sw + rate, total_ticks + used
            if rate or used:
                print(f"{pid}:{tid} {name}: {rate:.1f} switches/s, {used} ticks")
        share = 100.0 * total_ticks / hz / args.seconds
        print(f"{pid} total: {total_sw:.1f} switches/s, {total_ticks} ticks ({share:.1f} % of a core)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
