"""The bench's composed real-time linear figure without or with ``visualize:=true`` (CPU of the graph
process and its children). Usage: python scripts/bench_visualizer.py DOMAIN none|viz|vizall (msg_docs/visualizer.md)."""

import argparse
import json
import sys
import tempfile
from pathlib import Path

from pendulum_ros.perf.harness import Bench, FigureGroup

args = argparse.Namespace(domain=int(sys.argv[1]), startup_timeout=60.0, duration=10.0, warmup=2.0)
viz = sys.argv[2] in ("viz", "vizall")
every = ["-p", "estimate_and_command:=true"] if sys.argv[2] == "vizall" else []
with tempfile.TemporaryDirectory() as d:
    b = Bench(args, Path(d))
    params = [*b._rt("linear")] + (["-p", "visualize:=true", "-p", "visualize_port:=18799", *every] if viz else [])
    with FigureGroup(b) as g:
        p = g.start("linear_composed", "bench", "--worker", "composed", "--ros-args", *params)
        snaps = []  # the tree snapshots at the window's start and end: the graph process's own share
        take = g._cpu
        g._cpu = lambda tree: snaps.append(take(tree)) or snaps[-1]
        res, cpu, w = g.run(p, b.deadline, tree=True)
    (before, after) = (snaps[0][p.name], snaps[-1][p.name])
    graph_only = 100.0 * (after[p.p.pid] - before[p.p.pid]) / w
    keys = {k: v for k, v in res.items() if isinstance(v, (int, float))}
    print(
        ("with" if viz else "without") + " visualizer" + (" (estimate_and_command)" if every else "") + ":",
        json.dumps(
            {
                "tree_cpu_pct": round(cpu[p.name], 1),
                "graph_process_cpu_pct": round(graph_only, 1),
                "graph_cpu_ms_per_sample": round(10.0 * graph_only * w / res["samples"], 3),
                "processes": g.tree_size.get(p.name),
                **keys,
            }
        ),
    )
