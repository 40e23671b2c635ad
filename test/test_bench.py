"""The benchmark harness runs from one command and produces every figure (no timing assertions);
its pieces (loop timers, child processes, option checks, the run loop) on their own, without ROS."""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import time
from argparse import Namespace

import pytest
from graph_helpers import Proc, new_domain, ros_env

from pendulum_ros.cli.bench import options
from pendulum_ros.perf.benchmarks import LoopTimer, figures
from pendulum_ros.perf.harness import GROUPS, group_of, per_topic_rate, report, run_once
from pendulum_ros.perf.loopstats import LoopStats
from pendulum_ros.perf.processes import ChildProcess


def test_quick_bench_produces_every_figure(tmp_path) -> None:
    out_json = tmp_path / "bench.json"
    domain = new_domain()
    # the harness kills what it starts at its own deadlines (and its workers die with it)
    p = Proc(
        ["bench", "--quick", "--json", str(out_json), "--domain", str(domain)], ros_env(domain), tmp_path / "bench.log"
    )
    try:
        rc = p.wait(timeout=420)
    finally:
        p.stop()
    text = p.output()
    assert rc == 0, text[-5000:]
    doc = json.loads(out_json.read_text())
    expected = figures(["linear", "rotary"])
    missing = [f.key for f in expected if not math.isfinite(doc["median"].get(f.key, math.nan))]
    assert missing == [], missing
    assert [f["key"] for f in doc["figures"]] == [f.key for f in expected]
    for key in ("cpu", "nproc", "memory_gib", "loadavg"):
        assert key in doc["machine"]
    for f in expected:
        assert f.label in text, f.label
    table = text[text.index("pendulum_ros bench:") :]
    assert " nan " not in table, table


def test_loop_timer_pairs_answers_with_samples() -> None:
    """Phases warm-up -> drain -> measure -> done, latency, late and missed answers (no clocks involved)."""
    phases = []
    lt = LoopTimer(0.001, window=0.01, warmup=0.002, quiet=0.0015, on_phase=phases.append)
    t = 0.0
    # warm-up: the loop answers from the first tick on
    for _ in range(3):
        assert lt.tick(t)
        lt.published(t)
        lt.replied(t + 0.0002)
        t += 0.001
    assert not lt.tick(t) and lt.phase == "drain"
    t += 0.001
    assert not lt.tick(t)  # quiet for 1 ms only
    t += 0.001
    assert lt.tick(t) and lt.phase == "measure"
    start = t
    for i in range(10):
        if i:
            assert lt.tick(t)
        lt.published(t)
        if i == 4:
            pass  # answered late, after the next tick
        elif i == 5:
            lt.replied(t - 0.001 + 0.0015)  # sample 4's answer
            lt.replied(t + 0.0003)
        elif i < 9:
            lt.replied(t + 0.0001 * (i + 1))
        t += 0.001
    assert not lt.tick(start + 0.0101) and lt.done
    s = lt.summary()
    assert phases == ["drain", "measure", "done"]
    assert s["samples"] == 10 and s["missed"] == 1 and s["late"] == 1
    assert s["on_time_pct"] == 80.0
    assert math.isclose(s["latency_max_ms"], 1.5, rel_tol=1e-6)
    assert s["timer_overruns"] == 0


def test_loop_stats_windows() -> None:
    """Intervals, busy time and latency per window; overruns (late start or long callback) and
    late answers keep counting across windows."""
    st = LoopStats(0.01)
    for start, busy in ((0.0, 0.002), (0.01, 0.004), (0.03, 0.012)):  # 2nd gap 20 ms > 1.5 T; last busy > T
        st.tick(start)
        st.done(start + busy)
    st.answered(0.005)
    st.answered(0.015)  # longer than a period
    w = st.window()
    assert w["samples_in_window"] == 3 and w["samples"] == 3
    assert math.isclose(w["max_interval_ms"], 20.0)
    assert math.isclose(w["mean_busy_ms"], 6.0) and math.isclose(w["max_busy_ms"], 12.0)
    assert math.isclose(w["mean_latency_ms"], 10.0) and math.isclose(w["max_latency_ms"], 15.0)
    assert w["overruns"] == 2 and w["late_answers"] == 1
    st.tick(0.04)
    w = st.window()
    assert w["samples_in_window"] == 1 and w["samples"] == 4 and w["overruns"] == 2
    assert math.isclose(w["max_interval_ms"], 10.0) and math.isnan(w["mean_latency_ms"])
    free = LoopStats(None)  # aperiodic: no overruns, no late answers
    free.tick(0.0)
    free.tick(5.0)
    free.done(6.0)
    free.answered(3.0)
    w = free.window()
    assert w["overruns"] == 0 and w["late_answers"] == 0


def _python(code: str) -> list[str]:
    return [sys.executable, "-c", code]


def test_child_process_queues_lines_and_logs(tmp_path) -> None:
    p = ChildProcess(_python("print('one'); print('two')"), dict(os.environ), tmp_path / "a.log", lines=True)
    assert p.name == "a"
    assert p.wait(30) == 0
    assert p.stop() == 0
    got = [p.lines.get(timeout=5)[1] for _ in range(2)]
    assert got == ["one", "two"]
    assert p.output() == "one\ntwo\n" and p.tail(1) == "two"


def test_child_process_is_killed_when_it_ignores_sigint(tmp_path) -> None:
    """Its own session; SIGINT to the group first, SIGKILL after the grace period."""
    code = "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); print('up', flush=True); time.sleep(60)"
    p = ChildProcess(_python(code), dict(os.environ), tmp_path / "b.log", die_with_parent=True)
    end = time.monotonic() + 30
    while "up" not in p.output() and time.monotonic() < end:
        time.sleep(0.02)
    assert os.getpgid(p.p.pid) == p.p.pid and p.running()
    assert p.wait(0.1) is None
    assert p.cpu() >= 0.0
    t = time.monotonic()
    assert p.stop(grace=0.5) == -signal.SIGKILL
    assert time.monotonic() - t < 10
    assert math.isnan(p.cpu())


def test_test_proc_runs_pendulum_ros(tmp_path) -> None:
    p = Proc(["--help"], dict(os.environ), tmp_path / "c.log")
    try:
        assert p.wait(60) == 0
    finally:
        p.stop()
    assert "bench" in p.output()


def test_bench_options() -> None:
    args, rigs, only = options(["--quick", "--rigs", "rotary", "--only", "composed,core", "--domain", "7"])
    assert (args.duration, args.lockstep_duration, args.warmup, args.runs) == (2.0, 2.0, 0.5, 1)
    assert rigs == ["rotary"] and only == {"composed", "core"} and args.domain == 7
    assert options([])[2] == set(GROUPS)
    for bad in (["--rigs", "planar"], ["--rigs", ","], ["--runs", "0"], ["--duration", "0"]):
        assert "--rigs must be" in options(bad)
    assert "unknown measurement(s) nope" in options(["--only", "core,nope"])


class _FakeBench:
    """Each measurement returns fixed figures; records the order of the calls."""

    def __init__(self) -> None:
        self.calls: list[str] = []

    def _res(self, name: str, **figs: float) -> dict[str, float]:
        self.calls.append(name)
        return dict(figs)

    def pingpong(self, rig: str, two: bool) -> dict[str, float]:
        return self._res(f"{rig}.pingpong{2 if two else ''}", latency_p50_ms=0.5 if two else 0.1)

    def composed(self, rig: str) -> dict[str, float]:
        return self._res(f"{rig}.composed", latency_p50_ms=0.4)

    def multiproc(self, rig: str) -> dict[str, float]:
        return self._res(f"{rig}.multiproc", latency_p50_ms=2.0)

    def lockstep(self, rig: str) -> dict[str, float]:
        return self._res(f"{rig}.lockstep", wall_s=6.0)

    def core(self, rig: str) -> dict[str, float]:
        return self._res(f"{rig}.core", wall_s=2.0)

    def recorder(self) -> dict[str, float]:
        return self._res("recorder", lost=0.0)


def test_run_once_ratios_and_selection() -> None:
    b = _FakeBench()
    figs, load = run_once(b, ["linear", "rotary"], set(GROUPS), lambda _text: None)  # type: ignore[arg-type]
    assert b.calls[:6] == [f"linear.{g}" for g in GROUPS[:6]] and b.calls[-1] == "recorder"
    assert figs["linear.composed.p50_over_floor"] == pytest.approx(4.0)
    assert figs["rotary.multiproc.p50_over_floor"] == pytest.approx(4.0)
    assert figs["linear.lockstep.core_over_graph"] == pytest.approx(3.0)
    assert set(load) == set(b.calls)
    b = _FakeBench()
    figs, _ = run_once(b, ["rotary"], {"composed"}, lambda _text: None)  # type: ignore[arg-type]
    assert b.calls == ["rotary.composed"] and math.isnan(figs["rotary.composed.p50_over_floor"])
    assert {group_of(k) for k in figs} == {"composed"}


def test_figures_groups_and_report() -> None:
    figs = figures(["linear", "rotary"])
    keys = [f.key for f in figs]
    assert len(keys) == len(set(keys))
    assert {group_of(k) for k in keys} == set(GROUPS)
    targets = {f.key: f.target for f in figs if f.target}
    assert targets["linear.composed.latency_p50_ms"] == ("<=", 0.3)
    assert targets["rotary.core.rtf"] == (">=", 200.0) and "linear.core.rtf" not in targets
    assert per_topic_rate({"a": 30, "b": 60}, {"published_total": 10.0}) == 9000.0
    args = Namespace(runs=2, duration=2.0, lockstep_duration=2.0)
    info = {"cpu": "cpu", "nproc": 2, "memory_gib": 1.0, "python": "3"}
    runs = [{"recorder.lost": 0.0}, {"recorder.lost": 2.0}]
    text = report(args, info, [f for f in figs if f.key == "recorder.lost"], runs, [{"recorder": 0.5}] * 2)
    assert text.startswith("pendulum_ros bench: cpu, 2 cores") and "MISS" in text and "0..2.00" in text
