"""Paired A/B of the pure core: two checkouts take turns running one experiment each.

    .venv/bin/python scripts/ab_core.py RIG TREE_A TREE_B PAIRS

Each tree runs in a worker process of its own (``PYTHONPATH=TREE``), warmed up once, then the
two run the default 20 s experiment (``run_experiment``) in turn, the order swapped every pair.
A shared machine's speed changes within seconds, so the figure to compare is the per-pair ratio
A/B (its median), not the two medians (docs/benchmarks.md, "What took the CPU out").
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys

WORKER = r"""
import sys, time
from pendulum_ros.params import load_system
from pendulum_ros.loop.closed_loop import Experiment, run_experiment
rig = load_system(sys.argv[1])
run_experiment(rig, Experiment(duration=1))
print("ready", flush=True)
for _line in sys.stdin:
    t = time.perf_counter()
    run_experiment(rig, Experiment(duration=20))
    print(time.perf_counter() - t, flush=True)
"""


def main(argv: list[str]) -> int:
    if len(argv) != 4:
        print(__doc__, file=sys.stderr)
        return 2
    rig, tree_a, tree_b, pairs = argv[0], argv[1], argv[2], int(argv[3])
    workers = []
    try:
        for tree in (tree_a, tree_b):
            env = {**os.environ, "PYTHONPATH": os.path.abspath(tree)}
            p = subprocess.Popen(
                [sys.executable, "-c", WORKER, rig], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env
            )
            workers.append(p)
            if p.stdout.readline().strip() != "ready":
                print(f"worker for {tree} did not start", file=sys.stderr)
                return 1

        def one(p: subprocess.Popen) -> float:
            p.stdin.write("go\n")
            p.stdin.flush()
            return float(p.stdout.readline())

        walls: dict[int, list[float]] = {0: [], 1: []}
        for i in range(pairs):
            for w in (0, 1) if i % 2 == 0 else (1, 0):
                walls[w].append(one(workers[w]))
        ratios = [a / b for a, b in zip(walls[0], walls[1])]
        ma, mb = statistics.median(walls[0]), statistics.median(walls[1])
        print(
            f"{rig}: A median {ma * 1e3:.1f} ms ({20 / ma:.0f}x), B median {mb * 1e3:.1f} ms ({20 / mb:.0f}x); "
            f"A/B per pair median {statistics.median(ratios):.3f} (min {min(ratios):.3f} max {max(ratios):.3f}, "
            f"{pairs} pairs)"
        )
        return 0
    finally:
        for p in workers:
            p.kill()
            p.wait()


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
