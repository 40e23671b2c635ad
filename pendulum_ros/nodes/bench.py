"""``bench``: loop performance of the graph (issue 7), printed as a table and written as JSON.

    python -m pendulum_ros bench [--duration 30] [--lockstep-duration 20] [--runs 3]
                                 [--rigs linear,rotary] [--json PATH] [--quick] [--domain N]

Per rig, each measured in its own processes, one after the other:

- ping-pong floor: a bare two-node rclpy loop (Float64 out, Float64 back) at the
  rig's period, in one process and in two, on the package's executor and QoS;
- composed graph, real time: ``supervisor`` composing every node, with the driver
  probed (:class:`BenchProbe`) to time each sample from ``joint_states``
  out to ``command`` back; CPU of the process;
- the same graph as five processes (driver, estimator, two controllers,
  standalone supervisor); CPU summed over them;
- lockstep: the composed graph runs a ``--lockstep-duration`` experiment (the
  default one of ``simulate``: energy swing-up, hard interception, LQR); wall
  time from the first sample to the last, real-time factor, timeouts; in the
  same run the pure-core ``run_experiment`` of the same experiment;

and once, at 1 kHz (linear rig): a recorder process on every topic beside the
composed real-time graph: messages lost, recorder CPU.

Every process gets a hard deadline (SIGINT, then SIGKILL after a grace period)
and runs under the namespace ``/bench_<pid>`` (isolated even if another graph
shares the ROS domain).
CPU comes from ``/proc/<pid>/stat`` between the window markers the measuring
process prints. The ``--worker`` entry points are what the harness starts.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Sequence

from rclpy.node import Node
from std_msgs.msg import Float64

from ..perf.benchmarks import DONE, MEASURE, LoopTimer, figures, machine, median, process_cpu_seconds, table
from .common import PUBLISH_QOS, SAMPLE_QOS, descriptor, run_nodes
from .driver import DriverNode

START, END, RESULT = "BENCH_WINDOW_START", "BENCH_WINDOW_END", "BENCH_RESULT "
PERIODS = {"linear": 0.001, "rotary": 0.005}


def _marker(phase: str) -> None:
    if phase == MEASURE:
        print(START, flush=True)
    elif phase == DONE:
        print(END, flush=True)


# ---------------------------------------------------------------------------- measuring nodes


class BenchProbe:
    """The bench's :class:`~pendulum_ros.nodes.driver.DriverProbe`: times each sample of the
    driver from ``joint_states`` out to ``command`` back.

    Real time: the window of ``bench_window`` s starts after ``bench_warmup`` s of
    answered samples and a drain (see :class:`~pendulum_ros.perf.benchmarks.LoopTimer`);
    the driver finishes at its end. Lockstep: wall time from the first sample to the
    last (the ``duration`` parameter ends the run as usual). The driver's exit report
    prints the result (``BENCH_RESULT {json}``) first.
    """

    def attach(self, node: DriverNode) -> None:
        self.node = node
        window = node.declare_parameter(
            "bench_window", 30.0, descriptor("measurement window [s]", read_only=True)
        ).value
        warmup = node.declare_parameter(
            "bench_warmup", 2.0, descriptor("answered samples before the window [s]", read_only=True)
        ).value
        self.with_recorder = node.declare_parameter(
            "bench_recorder",
            False,
            descriptor("a recorder must have matched the driver's publishers before the window", read_only=True),
        ).value
        self.lockstep = node.config.lockstep
        self.timer = LoopTimer(node.dt, window, warmup=warmup, on_phase=self._phase)
        self._perf = time.perf_counter
        self._k_first = self._k_last = -1
        self._lockstep_t0 = math.nan
        self._lockstep_t1 = math.nan

    def _phase(self, phase: str) -> None:
        if phase == MEASURE:
            self._k_first = self.node.k + 1  # the window's first sample (real time: published after the next step)
        elif phase == DONE:
            self._k_last = self.node.k
        _marker(phase)

    def on_publish(self) -> None:
        self.timer.published(self._perf())

    def on_command(self) -> None:
        self.timer.replied(self._perf())

    def allow_tick(self) -> bool:
        node = self.node
        if (
            self.with_recorder
            and self.timer.phase == "warmup"
            and (node.pub_js.get_subscription_count() < 2 or node.pub_truth.get_subscription_count() < 1)
        ):
            self.timer.hold_warmup()  # DDS discovery of the recorder can take a second under load
        if not self.timer.tick(self._perf()):
            if self.timer.done:
                node.finished = True
            return False
        return True

    def on_start(self) -> None:
        self._lockstep_t0 = time.perf_counter()
        print(START, flush=True)

    def on_advance(self) -> None:
        if self.lockstep and self.node.finished and math.isnan(self._lockstep_t1):
            self._lockstep_t1 = time.perf_counter()
            print(END, flush=True)

    def on_report(self) -> None:
        node = self.node
        if self.lockstep and math.isnan(self._lockstep_t1):
            self._lockstep_t1 = time.perf_counter()
        if self.lockstep:
            res = {
                "wall_s": self._lockstep_t1 - self._lockstep_t0,
                "samples": float(node.k),
                "timeouts": float(node.lockstep_timeouts),
            }
        else:
            res = self.timer.summary()
            res["published_total"] = float(node.k)
            res["window_first_ns"] = float(round(self._k_first * node.dt * 1e9))
            res["window_last_ns"] = float(round(self._k_last * node.dt * 1e9))
        print(RESULT + json.dumps(res), flush=True)


def bench_driver(**kwargs) -> DriverNode:
    """A driver with the bench's probe (what the bench's driver and composed workers run)."""
    return DriverNode(probe=BenchProbe(), **kwargs)


class PingNode(Node):
    """One end of the floor: publishes sample k at the period, times the echo."""

    def __init__(self, **kwargs) -> None:
        super().__init__("bench_ping", **kwargs)
        period = self.declare_parameter("period", 0.001, descriptor("loop period [s]", read_only=True)).value
        window = self.declare_parameter(
            "bench_window", 30.0, descriptor("measurement window [s]", read_only=True)
        ).value
        warmup = self.declare_parameter(
            "bench_warmup", 2.0, descriptor("answered samples before the window [s]", read_only=True)
        ).value
        self.timer = LoopTimer(period, window, warmup=warmup, on_phase=_marker)
        self.pub = self.create_publisher(Float64, "bench/ping", PUBLISH_QOS)
        self.create_subscription(Float64, "bench/pong", self._on_pong, SAMPLE_QOS)
        self.create_timer(period, self._tick)
        self.msg = Float64()
        self.k = 0
        self._perf = time.perf_counter
        self.finished = False

    def _tick(self) -> None:
        if not self.timer.tick(self._perf()):
            if self.timer.done:
                self.finished = True
            return
        self.k += 1
        self.msg.data = float(self.k)
        self.timer.published(self._perf())
        self.pub.publish(self.msg)

    def _on_pong(self, _msg) -> None:
        self.timer.replied(self._perf())


class PongNode(Node):
    """The other end: echoes every ping."""

    def __init__(self, **kwargs) -> None:
        super().__init__("bench_pong", **kwargs)
        self.pub = self.create_publisher(Float64, "bench/pong", PUBLISH_QOS)
        self.create_subscription(Float64, "bench/ping", self.pub.publish, SAMPLE_QOS)


def _worker(kind: str, args: list[str]) -> int:
    holder: dict[str, Node] = {}

    def make(cls):
        def build() -> Node:
            holder[cls.__name__] = cls()
            return holder[cls.__name__]

        return build

    def finished() -> bool:
        n = holder.get("PingNode") or holder.get("bench_driver")
        return bool(n is not None and n.finished)

    def on_exit() -> None:
        ping = holder.get("PingNode")
        if ping is not None:
            print(RESULT + json.dumps(ping.timer.summary()), flush=True)
        drv = holder.get("bench_driver")
        if drv is not None:
            drv.stop_motor()
            print(drv.report())

    if kind == "composed":
        # the supervisor's own composition, with the measuring driver in place of the driver
        from . import driver, supervisor

        driver.DriverNode = bench_driver  # type: ignore[misc,assignment]
        return supervisor.main(args)
    if kind == "driver":
        return run_nodes([make(bench_driver)], args, until=finished, on_exit=on_exit)
    if kind == "pingpong":
        return run_nodes([make(PongNode), make(PingNode)], args, until=finished, on_exit=on_exit)
    if kind == "ping":
        return run_nodes([make(PingNode)], args, until=finished, on_exit=on_exit)
    if kind == "pong":
        return run_nodes([make(PongNode)], args)
    print(f"error: unknown worker {kind!r}", file=sys.stderr)
    return 2


# ---------------------------------------------------------------------------- process management


def _die_with_parent() -> None:
    """In the child before exec: SIGKILL when the harness dies, however it dies (Linux prctl)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass


class _Proc:
    """A started process in its own session; output lines collected by a thread."""

    def __init__(self, name: str, args: list[str], env: dict[str, str], log_dir: Path) -> None:
        self.name = name
        self.lines: queue.Queue[tuple[float, str]] = queue.Queue()
        self.log_path = log_dir / f"{name}.log"
        self._log = open(self.log_path, "w")
        self.t_start = time.monotonic()
        self.p = subprocess.Popen(
            [sys.executable, "-m", "pendulum_ros", *args],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            start_new_session=True,
            preexec_fn=_die_with_parent,
        )
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            self._log.write(line)
            self.lines.put((time.monotonic(), line.rstrip("\n")))
        self._log.flush()

    def cpu(self) -> float:
        try:
            return process_cpu_seconds(self.p.pid)
        except (OSError, ValueError):
            return math.nan

    def stop(self, grace: float = 5.0) -> int | None:
        """SIGINT to the process group, SIGKILL after ``grace`` s (rclpy may ignore signals while spinning)."""
        if self.p.poll() is None:
            try:
                os.killpg(self.p.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
            try:
                self.p.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(self.p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.p.wait(timeout=10)
        self.thread.join(timeout=5)
        self._log.close()
        return self.p.returncode

    def tail(self, n: int = 15) -> str:
        try:
            return "\n".join(self.log_path.read_text().splitlines()[-n:])
        except OSError:
            return ""


class BenchError(RuntimeError):
    pass


class _Group:
    """Processes of one figure; the primary prints the window markers and the result."""

    def __init__(self, bench: _Bench) -> None:
        self.bench = bench
        self.procs: list[_Proc] = []

    def start(self, name: str, *args: str) -> _Proc:
        # a namespace of our own: another graph that happens to share the ROS domain cannot talk to ours
        p = _Proc(name, [*args, "-r", f"__ns:={self.bench.namespace}"], self.bench.env, self.bench.log_dir)
        self.procs.append(p)
        return p

    def wait_line(self, proc: _Proc, text: str, timeout: float) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                _t, line = proc.lines.get(timeout=0.1)
            except queue.Empty:
                if proc.p.poll() is not None:
                    break
                continue
            if text in line:
                return
        raise BenchError(f"{proc.name}: no {text!r} within {timeout:.0f} s\n{proc.tail()}")

    def run(self, primary: _Proc, timeout: float) -> tuple[dict, dict[str, float], float]:
        """Until the primary's result (or the deadline): result, CPU % per process over the window, window [s]."""
        end = time.monotonic() + timeout
        cpu0: dict[str, float] = {}
        t0 = t1 = math.nan
        cpu: dict[str, float] = {}
        result = None
        while time.monotonic() < end and result is None:
            try:
                t, line = primary.lines.get(timeout=0.1)
            except queue.Empty:
                if primary.p.poll() is not None and primary.lines.empty():
                    break
                continue
            if line.startswith(START):
                t0 = time.monotonic()
                cpu0 = {p.name: p.cpu() for p in self.procs}
            elif line.startswith(END):
                t1 = time.monotonic()
                cpu = {p.name: 100.0 * (p.cpu() - cpu0.get(p.name, math.nan)) / (t1 - t0) for p in self.procs}
            elif line.startswith(RESULT):
                result = json.loads(line[len(RESULT) :])
        if result is None:
            raise BenchError(f"{primary.name}: no result within {timeout:.0f} s (killed)\n{primary.tail()}")
        try:
            primary.p.wait(timeout=max(1.0, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
        if primary.p.returncode not in (0, None) or result.get("failed") or result.get("samples", 1) == 0:
            raise BenchError(f"{primary.name}: failed (exit {primary.p.returncode})\n{primary.tail()}")
        return result, cpu, t1 - t0

    def __enter__(self) -> _Group:
        return self

    def __exit__(self, *exc) -> None:
        for p in reversed(self.procs):
            p.stop()


class _Bench:
    def __init__(self, args: argparse.Namespace, log_dir: Path) -> None:
        self.args = args
        self.log_dir = log_dir
        env = dict(os.environ)
        env["ROS_DOMAIN_ID"] = str(args.domain)
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        env["PYTHONUNBUFFERED"] = "1"
        env.pop("ROS_LOCALHOST_ONLY", None)
        pkg_root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = pkg_root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self.env = env
        self.namespace = f"/bench_{os.getpid()}"
        self.deadline = args.startup_timeout + args.duration + args.warmup + 30.0

    def _rt(self, rig: str) -> list[str]:
        return [
            "-p",
            f"system:={rig}",
            "-p",
            f"bench_window:={self.args.duration}",
            "-p",
            f"bench_warmup:={self.args.warmup}",
        ]

    def pingpong(self, rig: str, two: bool) -> dict[str, float]:
        period = [
            "-p",
            f"period:={PERIODS[rig]}",
            "-p",
            f"bench_window:={self.args.duration}",
            "-p",
            f"bench_warmup:={self.args.warmup}",
        ]
        with _Group(self) as g:
            if two:
                g.start(f"{rig}_pong", "bench", "--worker", "pong", "--ros-args")
                ping = g.start(f"{rig}_ping", "bench", "--worker", "ping", "--ros-args", *period)
            else:
                ping = g.start(f"{rig}_pingpong", "bench", "--worker", "pingpong", "--ros-args", *period)
            res, cpu, _w = g.run(ping, self.deadline)
        res["cpu_pct"] = sum(cpu.values()) if cpu else math.nan
        return res

    def composed(self, rig: str) -> dict[str, float]:
        with _Group(self) as g:
            p = g.start(f"{rig}_composed", "bench", "--worker", "composed", "--ros-args", *self._rt(rig))
            res, cpu, _w = g.run(p, self.deadline)
        res["cpu_pct"] = cpu.get(p.name, math.nan)
        return res

    def multiproc(self, rig: str) -> dict[str, float]:
        common = ["--ros-args", "-p", f"system:={rig}"]
        with _Group(self) as g:
            for name in ("estimator", "lqr_controller", "dynamic_controller"):
                g.start(f"{rig}_{name}", name, *common)
            g.start(f"{rig}_supervisor", "supervisor", *common, "-p", "standalone:=true")
            drv = g.start(f"{rig}_driver", "bench", "--worker", "driver", "--ros-args", *self._rt(rig))
            res, cpu, _w = g.run(drv, self.deadline + 30.0)
        res["cpu_pct"] = sum(cpu.values()) if cpu else math.nan
        for name, v in cpu.items():
            res[f"cpu_pct_{name.split('_', 1)[1]}"] = v
        return res

    def lockstep(self, rig: str) -> dict[str, float]:
        d = self.args.lockstep_duration
        with _Group(self) as g:
            p = g.start(
                f"{rig}_lockstep",
                "bench",
                "--worker",
                "composed",
                "--ros-args",
                "-p",
                f"system:={rig}",
                "-p",
                "lockstep:=true",
                "-p",
                f"duration:={d}",
            )
            res, cpu, _w = g.run(p, self.args.startup_timeout + 60.0 * d + 30.0)
            res["process_wall_s"] = time.monotonic() - p.t_start
        res["cpu_pct"] = cpu.get(p.name, math.nan)
        res["rtf"] = d / res["wall_s"]
        res["us_per_sample"] = res["wall_s"] / max(1.0, res["samples"]) * 1e6
        return res

    def core(self, rig: str) -> dict[str, float]:
        from ..loop.closed_loop import Experiment, run_experiment
        from ..params import load_system

        system = load_system(rig)
        run_experiment(system, Experiment(duration=0.1))  # imports and caches out of the figure
        d = self.args.lockstep_duration
        t = time.perf_counter()
        run = run_experiment(system, Experiment(duration=d))
        wall = time.perf_counter() - t
        return {"wall_s": wall, "rtf": d / wall, "us_per_sample": wall / len(run.t) * 1e6}

    def recorder(self) -> dict[str, float]:
        bag = self.log_dir / f"recorder_bag_{time.monotonic_ns()}"
        with _Group(self) as g:
            rec = g.start("recorder", "recorder", "--ros-args", "-p", f"record:={bag}")
            g.wait_line(rec, "recording", self.args.startup_timeout)
            graph = g.start(
                "recorder_graph",
                "bench",
                "--worker",
                "composed",
                "--ros-args",
                *self._rt("linear"),
                "-p",
                "bench_recorder:=true",
            )
            res, cpu, window = g.run(graph, self.deadline)
            graph.p.wait(timeout=30)
            # a recorder that fell behind still works through its reader queues: let it finish
            # (until it idles: < 2 % CPU over 0.5 s; at most 60 s), then stop it
            end = time.monotonic() + 60.0
            while time.monotonic() < end:
                c0 = rec.cpu()
                time.sleep(0.5)
                if not rec.cpu() - c0 > 0.01:
                    break
            res["recorder_drain_s"] = 60.0 - (end - time.monotonic())
            rec.stop(grace=30.0)
        import yaml
        from rosbags.rosbag2 import Reader

        meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        custom = meta.get("custom_data") or {}
        per_topic = json.loads(custom.get("pendulum_ros.per_topic", "{}"))
        received = float(custom.get("pendulum_ros.received", "nan"))
        # joint_states of the window (the recorder stamps them with the sample's rig time): samples
        # published before the recorder had matched a new publisher (DDS discovery) do not count
        lo, hi = res["window_first_ns"], res["window_last_ns"]
        with Reader(bag) as reader:
            conns = [c for c in reader.connections if c.topic == f"{self.namespace}/joint_states"]
            in_window = sum(1 for _c, t_ns, _raw in reader.messages(connections=conns) if lo <= t_ns <= hi)
        return {
            "lost": float(custom.get("pendulum_ros.lost", "nan")),
            "missing_joint_states": res["samples"] - in_window,
            "messages_per_s": per_topic_rate(per_topic, res),
            "cpu_pct": cpu.get("recorder", math.nan),
            "graph_cpu_pct": cpu.get("recorder_graph", math.nan),
            "received": received,
            "drain_after_graph_s": res["recorder_drain_s"],
        }


def per_topic_rate(per_topic: dict, res: dict) -> float:
    """Messages per rig second: all recorded messages over the samples the driver published."""
    samples = res.get("published_total", math.nan)
    return sum(per_topic.values()) / samples * 1000.0 if samples else math.nan


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pendulum_ros bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=30.0, help="real-time measurement window per figure [s]")
    p.add_argument(
        "--lockstep-duration", type=float, default=20.0, help="rig time of the lockstep / core experiment [s]"
    )
    p.add_argument("--warmup", type=float, default=2.0, help="answered real-time samples before each window [s]")
    p.add_argument("--runs", type=int, default=1, help="repeat everything this many times; the table shows medians")
    p.add_argument("--rigs", default="linear,rotary", help="comma-separated rigs")
    p.add_argument(
        "--only",
        default=",".join(GROUPS),
        help=f"comma-separated measurements to run (default all: {','.join(GROUPS)})",
    )
    p.add_argument("--json", default=None, metavar="PATH", help="write every figure (each run and the medians) here")
    p.add_argument("--quick", action="store_true", help="CI: 2 s windows, 2 s lockstep, 0.5 s warm-up, one run")
    p.add_argument(
        "--domain", type=int, default=None, help="ROS domain of the processes (default: $ROS_DOMAIN_ID or 0)"
    )
    p.add_argument("--startup-timeout", type=float, default=90.0, help="wall seconds a process may take to come up")
    p.add_argument("--logs", default=None, help="keep the processes' logs in this folder")
    return p


GROUPS = ("pingpong", "pingpong2", "composed", "multiproc", "lockstep", "core", "recorder")


def run_once(b: _Bench, rigs: list[str], only: set[str], log) -> tuple[dict[str, float], dict[str, float]]:
    figs: dict[str, float] = {}
    load: dict[str, float] = {}
    nan = {"latency_p50_ms": math.nan, "wall_s": math.nan}

    def put(group: str, res: dict[str, float]) -> None:
        for k, v in res.items():
            figs[f"{group}.{k}"] = float(v)

    def measure(group: str, fn, *a) -> dict[str, float]:
        if group.rsplit(".", 1)[-1] not in only:
            return nan
        load[group] = os.getloadavg()[0]
        log(f"  {group} ...")
        res = fn(*a)
        put(group, res)
        return res

    for rig in rigs:
        floor = measure(f"{rig}.pingpong", b.pingpong, rig, False)
        floor2 = measure(f"{rig}.pingpong2", b.pingpong, rig, True)
        comp = measure(f"{rig}.composed", b.composed, rig)
        if "composed" in only:
            figs[f"{rig}.composed.p50_over_floor"] = comp["latency_p50_ms"] / floor["latency_p50_ms"]
        multi = measure(f"{rig}.multiproc", b.multiproc, rig)
        if "multiproc" in only:
            figs[f"{rig}.multiproc.p50_over_floor"] = multi["latency_p50_ms"] / floor2["latency_p50_ms"]
        lock = measure(f"{rig}.lockstep", b.lockstep, rig)
        core = measure(f"{rig}.core", b.core, rig)
        if "lockstep" in only:
            figs[f"{rig}.lockstep.core_over_graph"] = lock["wall_s"] / core["wall_s"]
    measure("recorder", b.recorder)
    return figs, load


def _group_of(key: str) -> str:
    parts = key.split(".")
    if parts[0] == "recorder":
        return "recorder"
    return "core" if parts[1] == "core" else parts[1]


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--worker"] and len(argv) >= 2:
        return _worker(argv[1], argv[2:])
    args = build_parser().parse_args(argv)
    if args.quick:
        args.duration, args.lockstep_duration, args.warmup, args.runs = 2.0, 2.0, 0.5, 1
    if args.domain is None:
        args.domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
    rigs = [r for r in args.rigs.split(",") if r]
    bad = [r for r in rigs if r not in PERIODS]
    if bad or not rigs or args.runs < 1 or args.duration <= 0 or args.lockstep_duration <= 0:
        print(
            f"error: --rigs must be linear and/or rotary, --runs >= 1, durations > 0 (got {args.rigs})", file=sys.stderr
        )
        return 2
    only = {g for g in args.only.split(",") if g}
    if not only <= set(GROUPS):
        print(f"error: --only: unknown measurement(s) {', '.join(sorted(only - set(GROUPS)))}", file=sys.stderr)
        return 2

    def on_term(_sig, _frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)  # stop the groups (SIGINT, then SIGKILL) on the way out
    tmp = None
    if args.logs:
        log_dir = Path(args.logs)
        log_dir.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="pendulum_ros_bench_")
        log_dir = Path(tmp.name)
    b = _Bench(args, log_dir)
    info = machine()

    def log(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    runs: list[dict[str, float]] = []
    loads: list[dict[str, float]] = []
    t_all = time.monotonic()
    try:
        for i in range(args.runs):
            log(f"run {i + 1}/{args.runs}")
            figs, load = run_once(b, rigs, only, log)
            runs.append(figs)
            loads.append(load)
    except BenchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    finally:
        if tmp is not None:
            tmp.cleanup()
    fig_list = [f for f in figures(rigs) if _group_of(f.key) in only]
    load_med = {g: median(ld.get(g, math.nan) for ld in loads) for g in {k for ld in loads for k in ld}}
    print(
        f"pendulum_ros bench: {info['cpu']}, {info['nproc']} cores, {info['memory_gib']} GiB, "
        f"Python {info['python']}; {args.runs} run(s), real-time windows {args.duration:g} s, "
        f"lockstep {args.lockstep_duration:g} s; medians over runs; load1 = 1-min load average at the figure's start"
    )
    print(table(fig_list, runs, load_med))
    print(
        "latency is exact where missed answers = 0; where commands were lost (an overloaded graph drops from "
        "its depth-10 reader queues) the n-th-command pairing shifts and the latency figures are not meaningful"
    )
    print(f"total wall {time.monotonic() - t_all:.0f} s; load average at the end {os.getloadavg()}")
    if args.json:
        keys = sorted({k for r in runs for k in r})
        doc = {
            "machine": info,
            "args": {k: v for k, v in vars(args).items()},
            "figures": [{"key": f.key, "label": f.label, "unit": f.unit, "target": f.target} for f in fig_list],
            "median": {k: median(r.get(k, math.nan) for r in runs) for k in keys},
            "runs": runs,
            "load1": loads,
            "loadavg_end": list(os.getloadavg()),
        }
        Path(args.json).write_text(json.dumps(doc, indent=1, allow_nan=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
