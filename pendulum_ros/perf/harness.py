"""The ``bench`` harness: starts the measuring processes, collects their figures, prints the table (no ROS).

Per rig, each measured in its own processes, one after the other:

- ping-pong floor: a bare two-node rclpy loop (Float64 out, Float64 back) at the
  rig's period, in one process and in two, on the package's executor and QoS;
- composed graph, real time: ``supervisor`` composing every node, with the driver
  probed (:class:`~pendulum_ros.nodes.bench.BenchProbe`) to time each sample
  from ``joint_states`` out to ``command`` back; CPU of the process;
- the same composed graph with ``record:=DIR`` (recording on, as users run it): CPU of
  the graph process and all its descendants (:func:`~.processes.tree_cpu_snapshot`: a
  recorder in a process of its own counts), the recorder's losses from the bag's metadata;
- the same graph as five processes (driver, estimator, two controllers,
  standalone supervisor); CPU summed over them;
- lockstep: the composed graph runs a ``--lockstep-duration`` experiment (the
  default one of ``simulate``: energy swing-up, hard interception, LQR); wall
  time from the first sample to the last, real-time factor, timeouts; in the
  same run the pure-core ``run_experiment`` of the same experiment (median of ``CORE_REPEATS``);

and once, at 1 kHz (linear rig): a recorder process on every topic beside the
composed real-time graph: messages lost, recorder CPU; and (in the first of ``--runs``
only) ``--recorded-runs`` consecutive recorded real-time linear runs started exactly as
the README does, each judged from its bag and output (:mod:`.recorded`).

Every process is a :class:`~.processes.ChildProcess` with a hard deadline (SIGINT,
then SIGKILL after a grace period) that dies with the harness, and runs under the
namespace ``/bench_<pid>`` (isolated even if another graph shares the ROS domain).
CPU comes from ``/proc/<pid>/stat`` between the window markers the measuring
process prints (:data:`~.benchmarks.START`, :data:`~.benchmarks.END`); its figures
come as one :data:`~.benchmarks.RESULT` line of JSON. The measuring processes are
``python -m pendulum_ros bench --worker KIND`` (:mod:`pendulum_ros.nodes.bench`).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import queue
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, Iterator, Mapping, Sequence

from .benchmarks import END, RESULT, START, Figure, figures, machine, median, table
from .processes import ChildProcess, pendulum_ros_command, tree_cpu_between
from .recorded import bag_custom_data, judge_recorded_run, run_figures, user_command, wait_for_metadata

PERIODS = {"linear": 0.001, "rotary": 0.005}
#: The pure-core figure is the median of this many consecutive runs of the experiment: one run of
#: the rotary rig's is 50-70 ms, and this machine's speed changes within seconds (one run each in
#: 3 bench runs of one hour: 234, 239 and 377x real time)
CORE_REPEATS = 5
GROUPS = (
    "pingpong",
    "pingpong2",
    "composed",
    "composed_rec",
    "multiproc",
    "lockstep",
    "core",
    "recorder",
    "recorded_runs",
)

Figures = dict[str, float]


class BenchError(RuntimeError):
    """A measurement did not produce its result (the message carries the last lines of each of
    its processes, the one that failed first)."""


def _root_cpu(before: Mapping[int, float], after: Mapping[int, float], pid: int | None) -> float:
    """CPU seconds the root ``pid`` of two tree snapshots used between them (NaN if unknown)."""
    if pid is None or pid not in before or pid not in after:
        return math.nan
    return after[pid] - before[pid]


class FigureGroup:
    """Processes of one figure; the primary prints the window markers and the result."""

    def __init__(self, bench: Bench) -> None:
        self.bench = bench
        self.procs: list[ChildProcess] = []
        self.tree_size: Figures = {}  # processes in each tree at the window's end (``run(tree=True)``)
        self.descendants_pct: Figures = {}  # CPU of each tree less its root over the window (``run(tree=True)``)

    def start(self, name: str, *args: str) -> ChildProcess:
        # a namespace of our own: another graph that happens to share the ROS domain cannot talk to ours
        command = pendulum_ros_command([*args, "-r", f"__ns:={self.bench.namespace}"])
        log = self.bench.log_dir / f"{name}.log"
        p = ChildProcess(command, self.bench.env, log, name=name, lines=True, die_with_parent=True, stacks=True)
        self.procs.append(p)
        return p

    def wait_line(self, proc: ChildProcess, text: str, timeout: float) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                _t, line = proc.lines.get(timeout=0.1)
            except queue.Empty:
                if not proc.running():
                    break
                continue
            if text in line:
                return
        raise BenchError(f"{proc.name}: no {text!r} within {timeout:.0f} s\n{self.tails(proc)}")

    def tails(self, first: ChildProcess) -> str:
        """The last lines of ``first``, then of every other process of the figure, each named: the
        process that broke a figure is not always the one that noticed (a pong that died, a
        recorder that could not open its bag)."""
        others = [f"--- {p.name} (last lines)\n{p.tail()}" for p in self.procs if p is not first]
        return "\n".join([first.tail(), *others])

    def _cpu(self, tree: bool) -> dict[str, object]:
        """CPU seconds of each process (``tree``: a snapshot of it and all its descendants)."""
        return {p.name: p.tree_cpu() if tree else p.cpu() for p in self.procs}

    def _cpu_pct(self, before: Mapping[str, object], tree: bool, window: float) -> Figures:
        after = self._cpu(tree)
        if tree:
            self.tree_size = {name: float(len(snap)) for name, snap in after.items()}  # type: ignore[arg-type]
            used = {n: tree_cpu_between(before.get(n) or {}, snap) for n, snap in after.items()}  # type: ignore[arg-type]
            roots = {p.name: p.p.pid for p in self.procs}
            self.descendants_pct = {  # each tree less its root process: a graph's recorder process
                n: 100.0 * (used[n] - _root_cpu(before.get(n) or {}, snap, roots.get(n))) / window  # type: ignore[arg-type]
                for n, snap in after.items()
            }
        else:
            used = {n: v - before.get(n, math.nan) for n, v in after.items()}  # type: ignore[operator]
        return {n: 100.0 * v / window for n, v in used.items()}

    def run(self, primary: ChildProcess, timeout: float, tree: bool = False) -> tuple[dict, Figures, float]:
        """Until the primary's result (or the deadline): result, CPU % per process over the window
        (``tree``: each process with all its descendants, their number in ``tree_size``), window [s]."""
        end = time.monotonic() + timeout
        cpu0: dict[str, object] = {}
        t0 = t1 = math.nan
        cpu: Figures = {}
        result = None
        while time.monotonic() < end and result is None:
            try:
                _t, line = primary.lines.get(timeout=0.1)
            except queue.Empty:
                if not primary.running() and primary.lines.empty():
                    break
                continue
            if line.startswith(START):
                t0 = time.monotonic()
                cpu0 = self._cpu(tree)
            elif line.startswith(END):
                t1 = time.monotonic()
                cpu = self._cpu_pct(cpu0, tree, t1 - t0)
            elif line.startswith(RESULT):
                result = json.loads(line[len(RESULT) :])
        if result is None:
            raise BenchError(f"{primary.name}: no result within {timeout:.0f} s (killed)\n{self.tails(primary)}")
        primary.wait(max(1.0, end - time.monotonic()))
        if primary.p.returncode not in (0, None) or result.get("failed") or result.get("samples", 1) == 0:
            raise BenchError(f"{primary.name}: failed (exit {primary.p.returncode})\n{self.tails(primary)}")
        return result, cpu, t1 - t0

    def __enter__(self) -> FigureGroup:
        return self

    def __exit__(self, *exc) -> None:
        for p in reversed(self.procs):
            p.stop()


class Bench:
    """The measurements of one rig, each in processes of its own (``args``: the ``bench`` options)."""

    def __init__(self, args: argparse.Namespace, log_dir: Path) -> None:
        self.args = args
        self.log_dir = log_dir
        env = dict(os.environ)
        env["ROS_DOMAIN_ID"] = str(args.domain)
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        env["PYTHONUNBUFFERED"] = "1"
        env.pop("ROS_LOCALHOST_ONLY", None)
        # --transport: the composed graphs' (nodes/graph.py TRANSPORT_VARIABLE; before rclpy.init it
        # chooses the process's middleware profile too, which the parameter cannot)
        env["PENDULUM_ROS_TRANSPORT"] = getattr(args, "transport", "intra")
        pkg_root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = pkg_root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self.env = env
        self.namespace = f"/bench_{os.getpid()}"
        self.deadline = args.startup_timeout + args.duration + args.warmup + 30.0
        self.notes: list[str] = []  # lines printed under the table (the recorded runs' verdicts)
        self.details: dict[str, list] = {}  # per-run details for the JSON

    def _window(self) -> list[str]:
        return ["-p", f"bench_window:={self.args.duration}", "-p", f"bench_warmup:={self.args.warmup}"]

    def _transport(self) -> list[str]:
        """The composed graph's ``transport`` parameter (``--transport``)."""
        return ["-p", f"transport:={getattr(self.args, 'transport', 'intra')}"]

    def _rt(self, rig: str) -> list[str]:
        return ["-p", f"system:={rig}", *self._window(), *self._transport()]

    def pingpong(self, rig: str, two: bool) -> Figures:
        period = ["-p", f"period:={PERIODS[rig]}", *self._window()]
        with FigureGroup(self) as g:
            if two:
                g.start(f"{rig}_pong", "bench", "--worker", "pong", "--ros-args")
                ping = g.start(f"{rig}_ping", "bench", "--worker", "ping", "--ros-args", *period)
            else:
                ping = g.start(f"{rig}_pingpong", "bench", "--worker", "pingpong", "--ros-args", *period)
            res, cpu, _w = g.run(ping, self.deadline)
        res["cpu_pct"] = sum(cpu.values()) if cpu else math.nan
        return res

    def composed(self, rig: str) -> Figures:
        with FigureGroup(self) as g:
            p = g.start(f"{rig}_composed", "bench", "--worker", "composed", "--ros-args", *self._rt(rig))
            res, cpu, _w = g.run(p, self.deadline)
        res["cpu_pct"] = cpu.get(p.name, math.nan)
        return res

    def composed_rec(self, rig: str) -> Figures:
        """The composed graph with ``record:=DIR`` as users run it; CPU of the graph process and all
        its descendants (a recorder in a process of its own too), the recorder's losses from the bag."""
        bag = self.log_dir / f"{rig}_composed_rec_bag_{time.monotonic_ns()}"
        params = [*self._rt(rig), "-p", f"record:={bag}", "-p", "bench_recorder:=true"]
        with FigureGroup(self) as g:
            p = g.start(f"{rig}_composed_rec", "bench", "--worker", "composed", "--ros-args", *params)
            res, cpu, _w = g.run(p, self.deadline, tree=True)
        res["cpu_pct"] = cpu.get(p.name, math.nan)
        res["processes"] = g.tree_size.get(p.name, math.nan)
        res["recorder_cpu_pct"] = g.descendants_pct.get(p.name, math.nan)
        wait_for_metadata(bag, 30.0)
        try:
            res["lost"] = float(bag_custom_data(bag).get("pendulum_ros.lost", "nan"))
        except (OSError, KeyError, ValueError):
            res["lost"] = math.nan
        return res

    def multiproc(self, rig: str) -> Figures:
        common = ["--ros-args", "-p", f"system:={rig}"]
        with FigureGroup(self) as g:
            for name in ("estimator", "lqr_controller", "dynamic_controller"):
                g.start(f"{rig}_{name}", name, *common)
            # the drain before the window pauses the driver for as long as the backlog takes: that is
            # the bench's pause, not a dead driver (a fault would change the path measured)
            g.start(f"{rig}_supervisor", "supervisor", *common, "-p", "standalone:=true", "-p", "driver_timeout:=5.0")
            drv = g.start(f"{rig}_driver", "bench", "--worker", "driver", "--ros-args", *self._rt(rig))
            res, cpu, _w = g.run(drv, self.deadline + 30.0)
        res["cpu_pct"] = sum(cpu.values()) if cpu else math.nan
        for name, v in cpu.items():
            res[f"cpu_pct_{name.split('_', 1)[1]}"] = v
        return res

    def lockstep(self, rig: str) -> Figures:
        d = self.args.lockstep_duration
        params = ["-p", f"system:={rig}", "-p", "lockstep:=true", "-p", f"duration:={d}", *self._transport()]
        with FigureGroup(self) as g:
            p = g.start(f"{rig}_lockstep", "bench", "--worker", "composed", "--ros-args", *params)
            res, cpu, _w = g.run(p, self.args.startup_timeout + 60.0 * d + 30.0)
            res["process_wall_s"] = time.monotonic() - p.t_start
        res["cpu_pct"] = cpu.get(p.name, math.nan)
        res["rtf"] = d / res["wall_s"]
        res["us_per_sample"] = res["wall_s"] / max(1.0, res["samples"]) * 1e6
        return res

    def core(self, rig: str) -> Figures:
        from ..loop.closed_loop import Experiment, run_experiment
        from ..params import load_system

        system = load_system(rig)
        run_experiment(system, Experiment(duration=0.1))  # imports and caches out of the figure
        d = self.args.lockstep_duration
        walls = []
        for _ in range(CORE_REPEATS):
            t = time.perf_counter()
            run = run_experiment(system, Experiment(duration=d))
            walls.append(time.perf_counter() - t)
        wall = statistics.median(walls)
        return {"wall_s": wall, "rtf": d / wall, "us_per_sample": wall / len(run.t) * 1e6}

    def recorder(self) -> Figures:
        bag = self.log_dir / f"recorder_bag_{time.monotonic_ns()}"
        with FigureGroup(self) as g:
            rec = g.start("recorder", "recorder", "--ros-args", "-p", f"record:={bag}")
            g.wait_line(rec, "recording", self.args.startup_timeout)
            params = [*self._rt("linear"), "-p", "bench_recorder:=true"]
            graph = g.start("recorder_graph", "bench", "--worker", "composed", "--ros-args", *params)
            res, cpu, _window = g.run(graph, self.deadline)
            graph.p.wait(timeout=30)
            res["recorder_drain_s"] = _drain(rec)
            rec.stop(grace=30.0)
        custom, in_window = self._recorded(bag, res["window_first_ns"], res["window_last_ns"])
        per_topic = json.loads(custom.get("pendulum_ros.per_topic", "{}"))
        return {
            "lost": float(custom.get("pendulum_ros.lost", "nan")),
            "missing_joint_states": res["samples"] - in_window,
            "messages_per_s": per_topic_rate(per_topic, res),
            "cpu_pct": cpu.get("recorder", math.nan),
            "graph_cpu_pct": cpu.get("recorder_graph", math.nan),
            "received": float(custom.get("pendulum_ros.received", "nan")),
            "drain_after_graph_s": res["recorder_drain_s"],
        }

    def recorded_runs(self) -> Figures:
        """``--recorded-runs`` consecutive recorded real-time linear runs of ``--recorded-duration`` s as
        users start them (:func:`.recorded.user_command`), each with a hard deadline, judged from its
        bag and output (:func:`.recorded.judge_recorded_run`); each verdict goes to ``notes``."""
        n, d = self.args.recorded_runs, self.args.recorded_duration
        deadline = self.args.startup_timeout + 5.0 * d + 30.0  # an overloaded machine stretches rig time
        verdicts, walls = [], []
        for i in range(n):
            bag = self.log_dir / f"recorded_run_{i + 1}_{time.monotonic_ns()}"
            with FigureGroup(self) as g:
                extra = [a for param in getattr(self.args, "recorded_param", []) for a in ("-p", param)]
                p = g.start(f"recorded_run_{i + 1}", *user_command(bag, d), *extra, *self._transport())
                rc = p.wait(deadline)
                walls.append(time.monotonic() - p.t_start)
            wait_for_metadata(bag, 30.0 if rc is not None else 0.0)
            v = judge_recorded_run(bag, self.namespace, p.output(), rc, d)
            verdicts.append(v)
            self.notes.append(f"recorded run {i + 1}/{n} ({walls[-1]:.0f} s wall): {v.text()}")
            self.details.setdefault("recorded_runs", []).append(
                {"balanced": v.balanced, "reasons": v.reasons, "figures": v.figures, "wall_s": walls[-1]}
            )
        return run_figures(verdicts, walls)

    def _recorded(self, bag: Path, lo: float, hi: float) -> tuple[dict, int]:
        """The recorder's custom metadata, and how many of the window's ``joint_states`` it wrote."""
        from rosbags.rosbag2 import Reader

        # joint_states of the window (the recorder stamps them with the sample's rig time): samples
        # published before the recorder had matched a new publisher (DDS discovery) do not count
        with Reader(bag) as reader:
            conns = [c for c in reader.connections if c.topic == f"{self.namespace}/joint_states"]
            in_window = sum(1 for _c, t_ns, _raw in reader.messages(connections=conns) if lo <= t_ns <= hi)
        return bag_custom_data(bag), in_window


def _drain(rec: ChildProcess, limit: float = 60.0) -> float:
    """A recorder that fell behind still works through its reader queues: wait until it idles
    (< 2 % CPU over 0.5 s; at most ``limit`` s). Returns the time it took [s]."""
    end = time.monotonic() + limit
    while time.monotonic() < end:
        c0 = rec.cpu()
        time.sleep(0.5)
        if not rec.cpu() - c0 > 0.01:
            break
    return limit - (end - time.monotonic())


def per_topic_rate(per_topic: dict, res: dict) -> float:
    """Messages per rig second: all recorded messages over the samples the driver published."""
    samples = res.get("published_total", math.nan)
    return sum(per_topic.values()) / samples * 1000.0 if samples else math.nan


def run_once(
    b: Bench, rigs: list[str], only: set[str], log: Callable[[str], None], first: bool = True
) -> tuple[Figures, Figures]:
    """Every selected measurement once: the figures (``group.name`` keys) and the 1-min load at each
    group's start. The recorded runs (N runs already) only in the ``first`` of several bench runs."""
    figs: Figures = {}
    load: Figures = {}
    nan = {"latency_p50_ms": math.nan, "wall_s": math.nan}

    def measure(group: str, fn, *a) -> Figures:
        if group.rsplit(".", 1)[-1] not in only:
            return nan
        load[group] = os.getloadavg()[0]
        log(f"  {group} ...")
        res = fn(*a)
        for k, v in res.items():
            figs[f"{group}.{k}"] = float(v)
        return res

    for rig in rigs:
        floor = measure(f"{rig}.pingpong", b.pingpong, rig, False)
        floor2 = measure(f"{rig}.pingpong2", b.pingpong, rig, True)
        comp = measure(f"{rig}.composed", b.composed, rig)
        if "composed" in only:
            figs[f"{rig}.composed.p50_over_floor"] = comp["latency_p50_ms"] / floor["latency_p50_ms"]
        rec = measure(f"{rig}.composed_rec", b.composed_rec, rig)
        if "composed_rec" in only:
            figs[f"{rig}.composed_rec.p50_over_floor"] = rec["latency_p50_ms"] / floor["latency_p50_ms"]
        multi = measure(f"{rig}.multiproc", b.multiproc, rig)
        if "multiproc" in only:
            figs[f"{rig}.multiproc.p50_over_floor"] = multi["latency_p50_ms"] / floor2["latency_p50_ms"]
        lock = measure(f"{rig}.lockstep", b.lockstep, rig)
        core = measure(f"{rig}.core", b.core, rig)
        if "lockstep" in only:
            figs[f"{rig}.lockstep.core_over_graph"] = lock["wall_s"] / core["wall_s"]
    measure("recorder", b.recorder)
    if first:
        measure("recorded_runs", b.recorded_runs)
    return figs, load


def group_of(key: str) -> str:
    """The ``--only`` measurement a figure key belongs to."""
    parts = key.split(".")
    if parts[0] in ("recorder", "recorded_runs"):
        return parts[0]
    return "core" if parts[1] == "core" else parts[1]


def _log(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


@contextlib.contextmanager
def _log_dir(keep: str | None) -> Iterator[Path]:
    """The processes' log folder: ``keep`` if given, else a temporary one removed on exit."""
    if keep:
        path = Path(keep)
        path.mkdir(parents=True, exist_ok=True)
        yield path
        return
    with tempfile.TemporaryDirectory(prefix="pendulum_ros_bench_") as tmp:
        yield Path(tmp)


def report(
    args: argparse.Namespace,
    info: Mapping[str, object],
    fig_list: Sequence[Figure],
    runs: Sequence[Figures],
    loads: Sequence[Figures],
    notes: Sequence[str] = (),
) -> str:
    """The header line, the table (medians over runs), the notes on latency and ``notes``."""
    load_med = {g: median(ld.get(g, math.nan) for ld in loads) for g in {k for ld in loads for k in ld}}
    head = (
        f"pendulum_ros bench: {info['cpu']}, {info['nproc']} cores, {info['memory_gib']} GiB, "
        f"Python {info['python']}; {args.runs} run(s), real-time windows {args.duration:g} s, "
        f"lockstep {args.lockstep_duration:g} s, recorded runs {getattr(args, 'recorded_runs', 0)} x "
        f"{getattr(args, 'recorded_duration', 0.0):g} s (first run only"
        f"{''.join(f', -p {p}' for p in getattr(args, 'recorded_param', []))}); medians over runs; "
        "load1 = 1-min load average at the figure's start"
    )
    note = (
        "latency is exact where missed answers = 0; where commands were lost (an overloaded graph drops from "
        "its depth-10 reader queues) the n-th-command pairing shifts and the latency figures are not meaningful"
    )
    lines = [head, table(fig_list, runs, load_med), note]
    unanswered = sorted({k.rsplit(".", 1)[0] for r in runs for k in unanswered_latency_keys(r)})
    if unanswered:
        lines.append(
            f"latency nan in {', '.join(unanswered)}: no answer came back within the window (the graph fell "
            "further behind than the window is long: it needs more than this machine)"
        )
    return "\n".join([*lines, *notes])


def unanswered_latency_keys(figs: Mapping[str, float]) -> list[str]:
    """The latency keys (and latency ratios) of real-time figures that got no answer in their
    window (``missed`` == ``samples`` > 0): NaN there is the measurement, not a failure."""
    out = []
    for key in figs:
        if not key.endswith(".missed"):
            continue
        group = key[: -len(".missed")]
        if figs.get(f"{group}.samples", 0.0) > 0 and figs[key] == figs[f"{group}.samples"]:
            out += [f"{group}.{k}" for k in ("latency_p50_ms", "latency_p99_ms", "latency_max_ms", "p50_over_floor")]
    return out


def write_json(
    path: str,
    args: argparse.Namespace,
    info: Mapping[str, object],
    fig_list: Sequence[Figure],
    runs: Sequence[Figures],
    loads: Sequence[Figures],
    details: Mapping[str, object] | None = None,
) -> None:
    """Every figure of every run, the medians, the machine, the load at each figure and ``details``
    (the recorded runs' verdicts)."""
    keys = sorted({k for r in runs for k in r})
    doc = {
        "machine": dict(info),
        "args": {k: v for k, v in vars(args).items()},
        "figures": [{"key": f.key, "label": f.label, "unit": f.unit, "target": f.target} for f in fig_list],
        "median": {k: median(r.get(k, math.nan) for r in runs) for k in keys},
        "runs": list(runs),
        "load1": list(loads),
        "loadavg_end": list(os.getloadavg()),
        "details": dict(details or {}),
    }
    Path(path).write_text(json.dumps(doc, indent=1, allow_nan=True))


def _raise_interrupt(_sig, _frame) -> None:
    raise KeyboardInterrupt


def run(args: argparse.Namespace, rigs: list[str], only: set[str]) -> int:
    """Measure ``args.runs`` times, print the table, write the JSON; the exit code (1: a figure failed)."""
    signal.signal(signal.SIGTERM, _raise_interrupt)  # stop the groups (SIGINT, then SIGKILL) on the way out
    runs: list[Figures] = []
    loads: list[Figures] = []
    with _log_dir(args.logs) as log_dir:
        b = Bench(args, log_dir)
        info = machine()
        t_all = time.monotonic()
        try:
            for i in range(args.runs):
                _log(f"run {i + 1}/{args.runs}")
                figs, load = run_once(b, rigs, only, _log, first=i == 0)
                runs.append(figs)
                loads.append(load)
        except BenchError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            return 130
    fig_list = [f for f in figures(rigs, recorded_runs=args.recorded_runs) if group_of(f.key) in only]
    print(report(args, info, fig_list, runs, loads, b.notes))
    print(f"total wall {time.monotonic() - t_all:.0f} s; load average at the end {os.getloadavg()}")
    if args.json:
        write_json(args.json, args, info, fig_list, runs, loads, b.details)
    return 0
