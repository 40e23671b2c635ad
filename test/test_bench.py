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
from graph_helpers import RECORDER_GRACE, Proc, new_domain, release_domain, ros_env

from pendulum_ros.cli.bench import options
from pendulum_ros.perf.benchmarks import RECORDED_RUNS, LoopTimer, figures
from pendulum_ros.perf.harness import GROUPS, group_of, per_topic_rate, report, run_once, unanswered_latency_keys
from pendulum_ros.perf.loopstats import LoopStats, thread_usage
from pendulum_ros.perf.processes import (
    CLK_TCK,
    ChildProcess,
    child_pids,
    end_session,
    process_tree,
    session_pids,
    tree_cpu_between,
    tree_cpu_seconds,
    tree_cpu_snapshot,
)
from pendulum_ros.perf.recorded import (
    UPRIGHT_TOLERANCE,
    driver_diagnostics,
    exit_counts,
    first_error,
    first_fault,
    judge_recorded_run,
    judge_run,
    run_figures,
    user_command,
)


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
    expected = figures(["linear", "rotary"], recorded_runs=1)
    missing = [f.key for f in expected if not math.isfinite(doc["median"].get(f.key, math.nan))]
    # NaN is honest in one place only: the latency of the five-process linear graph (it needs more CPU
    # than two cores) when its window got no answer at all (missed == samples, said under the table)
    unanswered = unanswered_latency_keys(doc["median"])
    assert set(missing) <= set(unanswered), (missing, unanswered)
    assert {k.rsplit(".", 1)[0] for k in unanswered} <= {"linear.multiproc"}, unanswered
    assert [f["key"] for f in doc["figures"]] == [f.key for f in expected]
    assert [f["target"] for f in doc["figures"]] == [list(f.target) if f.target else None for f in expected]
    for key in ("cpu", "nproc", "memory_gib", "loadavg"):
        assert key in doc["machine"]
    for f in expected:
        assert f.label in text, f.label
    table = text[text.index("pendulum_ros bench:") :]
    nan_labels = {f.label for f in expected if f.key in missing}
    nan_lines = [line for line in table.splitlines() if " nan " in line]
    assert all(any(line.startswith(label + " ") for label in nan_labels) for line in nan_lines), nan_lines
    if missing:
        assert "latency nan in linear.multiproc: no answer came back" in table
    # the recorded run was judged and its verdict printed, with the reasons if it did not balance
    assert doc["median"]["recorded_runs.runs"] == 1.0 and len(doc["details"]["recorded_runs"]) == 1
    assert "recorded run 1/1 (" in table


def test_a_late_answer_is_counted_busy_preempted_or_waiting_from_the_thread_usage() -> None:
    """Period 1 ms; usage (CPU s, s waiting for a CPU) at send and at the answer: over a period of
    its own CPU is busy, else more time queued for a CPU than asleep is preempted, else it waited;
    an answer in time, unknown usage or one from another thread is not classified."""
    st = LoopStats(0.001)
    for cpu, queued, latency in (
        (0.0012, 0.0000, 0.0015),  # busy
        (0.0012, 0.0007, 0.0020),  # busy, though also preempted
        (0.0003, 0.0010, 0.0020),  # preempted: 1.0 ms queued, 0.7 ms asleep
        (0.0002, 0.0001, 0.0030),  # waiting: 2.7 ms asleep
        (0.0001, 0.0000, 0.0005),  # in time
        (0.0003, float("nan"), 0.002),  # no run-queue figure on this OS: not classified
    ):
        st.sent((10.0, 4.0))
        st.answered(latency, (10.0 + cpu, 4.0 + queued))
    st.sent((10.0, 4.0))
    st.answered(0.002, (float("nan"), 4.0))
    w = st.window()
    assert (w["late_answers"], w["late_busy"], w["late_preempted"], w["late_waiting"]) == (6, 2, 1, 1)
    import threading

    st.sent((10.0, 4.0))
    other = threading.Thread(target=st.answered, args=(0.003, (10.0, 4.0)))
    other.start()
    other.join()
    w = st.window()
    assert w["late_answers"] == 7 and w["late_busy"] + w["late_preempted"] + w["late_waiting"] == 4
    t = time.perf_counter()  # the wall time brackets both readings
    cpu0, queued0 = thread_usage()
    while time.perf_counter() - t < 0.005:
        pass
    cpu1, queued1 = thread_usage()
    assert 0.0 < cpu1 - cpu0 <= time.perf_counter() - t and queued1 >= queued0  # exact, not tick-grained
    time.sleep(0.02)
    assert thread_usage()[0] - cpu1 < 0.01  # asleep: no CPU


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
    assert "late_busy" not in w  # no sent(): no reading to say why (the nodes other than the driver)
    st.tick(0.04)
    w = st.window()
    assert w["samples_in_window"] == 1 and w["samples"] == 4 and w["overruns"] == 2
    assert math.isclose(w["max_interval_ms"], 10.0) and math.isnan(w["mean_latency_ms"])
    for start, busy in ((0.05, 0.014), (0.064, 0.012)):  # two long callbacks, the second shorter than the first
        st.tick(start)
        st.done(start + busy)
    assert st.window()["overruns"] == 2 + 2  # each counted, not only a new longest one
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


def test_an_executable_that_outlives_its_wait_leaves_its_stacks_in_its_log(tmp_path) -> None:
    """A test that times out on a process shows where that process is (its threads' Python
    stacks, written on SIGUSR1), and the process goes on: the recorder still ends with exit 0."""
    domain = new_domain()
    p = Proc(["recorder", "--ros-args", "-p", f"record:={tmp_path / 'bag'}"], ros_env(domain), tmp_path / "r.log")
    try:
        end = time.monotonic() + 60
        while "recording" not in p.output() and time.monotonic() < end and p.running():
            time.sleep(0.05)
        assert "recording" in p.output(), p.output()
        assert p.wait(0.5) is None
        out = p.output()
        assert "most recent call first" in out and "pendulum_ros/nodes/recorder.py" in out, out
    finally:
        code = p.stop(RECORDER_GRACE)
        release_domain(domain)
    assert code == 0, p.output()


def test_bench_options() -> None:
    args, rigs, only = options(["--quick", "--rigs", "rotary", "--only", "composed,core", "--domain", "7"])
    assert (args.duration, args.lockstep_duration, args.warmup, args.runs) == (2.0, 2.0, 0.5, 1)
    assert (args.recorded_runs, args.recorded_duration) == (1, 4.0)
    full = options([])[0]
    assert (full.recorded_runs, full.recorded_duration) == (RECORDED_RUNS, 12.0) and RECORDED_RUNS >= 10
    assert rigs == ["rotary"] and only == {"composed", "core"} and args.domain == 7
    assert options([])[2] == set(GROUPS)
    bad_args = (["--rigs", "planar"], ["--rigs", ","], ["--runs", "0"], ["--duration", "0"], ["--recorded-runs", "0"])
    for bad in (*bad_args, ["--recorded-duration", "-1"]):
        assert "--rigs must be" in options(bad)
    assert "unknown measurement(s) nope" in options(["--only", "core,nope"])
    two = options(["--recorded-param", "thread_priority:=50", "--recorded-param", "cpu_affinity:=[1]"])[0]
    assert two.recorded_param == ["thread_priority:=50", "cpu_affinity:=[1]"] and full.recorded_param == []
    for bad in ("thread_priority", ":=50"):
        assert "--recorded-param takes NAME:=VALUE" in options(["--recorded-param", bad])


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

    def composed_rec(self, rig: str) -> dict[str, float]:
        return self._res(f"{rig}.composed_rec", latency_p50_ms=0.2)

    def multiproc(self, rig: str) -> dict[str, float]:
        return self._res(f"{rig}.multiproc", latency_p50_ms=2.0)

    def lockstep(self, rig: str) -> dict[str, float]:
        return self._res(f"{rig}.lockstep", wall_s=6.0)

    def core(self, rig: str) -> dict[str, float]:
        return self._res(f"{rig}.core", wall_s=2.0)

    def recorder(self) -> dict[str, float]:
        return self._res("recorder", lost=0.0)

    def recorded_runs(self) -> dict[str, float]:
        return self._res("recorded_runs", balanced=3.0)


def test_run_once_ratios_and_selection() -> None:
    b = _FakeBench()
    figs, load = run_once(b, ["linear", "rotary"], set(GROUPS), lambda _text: None)  # type: ignore[arg-type]
    assert b.calls[:7] == [f"linear.{g}" for g in GROUPS[:7]] and b.calls[-2:] == ["recorder", "recorded_runs"]
    assert figs["linear.composed.p50_over_floor"] == pytest.approx(4.0)
    assert figs["rotary.composed_rec.p50_over_floor"] == pytest.approx(2.0)  # over the 1-process floor
    assert figs["recorded_runs.balanced"] == 3.0
    assert figs["rotary.multiproc.p50_over_floor"] == pytest.approx(4.0)
    assert figs["linear.lockstep.core_over_graph"] == pytest.approx(3.0)
    assert set(load) == set(b.calls)
    b = _FakeBench()
    figs, _ = run_once(b, ["rotary"], {"composed"}, lambda _text: None)  # type: ignore[arg-type]
    assert b.calls == ["rotary.composed"] and math.isnan(figs["rotary.composed.p50_over_floor"])
    assert {group_of(k) for k in figs} == {"composed"}
    b = _FakeBench()  # a later bench run: the recorded runs (N runs already) only in the first
    run_once(b, ["rotary"], set(GROUPS), lambda _text: None, first=False)  # type: ignore[arg-type]
    assert "recorded_runs" not in b.calls and b.calls[-1] == "recorder"


def test_figures_groups_and_report() -> None:
    figs = figures(["linear", "rotary"])
    keys = [f.key for f in figs]
    assert len(keys) == len(set(keys))
    assert {group_of(k) for k in keys} == set(GROUPS)
    targets = {f.key: f.target for f in figs if f.target}
    # issue 12's targets ...
    issue12 = {
        "linear.composed_rec.on_time_pct": (">=", 99.9),
        "linear.composed_rec.p50_over_floor": ("<=", 2.5),
        "linear.composed_rec.latency_p99_ms": ("<=", 0.5),
        "linear.composed_rec.cpu_pct": ("<=", 40.0),
        "linear.composed_rec.lost": ("==", 0.0),
        "linear.composed.cpu_pct": ("<=", 25.0),
        "rotary.composed_rec.on_time_pct": (">=", 99.99),
        "rotary.composed_rec.cpu_pct": ("<=", 8.0),
        "rotary.composed_rec.lost": ("==", 0.0),
        "rotary.multiproc.on_time_pct": (">=", 99.9),
        "rotary.multiproc.cpu_pct": ("<=", 30.0),
        "recorder.lost": ("==", 0.0),
        "recorder.cpu_pct": ("<=", 12.0),
        "linear.lockstep.rtf": (">=", 8.0),
        "rotary.lockstep.rtf": (">=", 40.0),
        "linear.lockstep.timeouts": ("==", 0.0),
        "rotary.lockstep.timeouts": ("==", 0.0),
        "rotary.core.rtf": (">=", 300.0),
        "linear.core.rtf": (">=", 60.0),
        "recorded_runs.balanced": ("==", float(RECORDED_RUNS)),
    }
    assert {k: targets.get(k) for k in issue12} == issue12
    # ... and issue 7's where issue 12 sets none
    issue7 = {
        "linear.composed.latency_p50_ms": ("<=", 0.3),
        "linear.composed.latency_p99_ms": ("<=", 1.0),
        "linear.composed.on_time_pct": (">=", 99.5),
        "linear.composed.p50_over_floor": ("<=", 3.0),
        "rotary.composed.latency_p99_ms": ("<=", 1.0),
        "rotary.composed.on_time_pct": (">=", 99.9),
        "rotary.composed.cpu_pct": ("<=", 15.0),
        "recorder.missing_joint_states": ("==", 0.0),
    }
    assert {k: targets.get(k) for k in issue7} == issue7
    assert set(targets) == set(issue12) | set(issue7)
    assert {f.key: f.target for f in figures(["linear"], recorded_runs=5)}["recorded_runs.balanced"] == ("==", 5.0)
    assert per_topic_rate({"a": 30, "b": 60}, {"published_total": 10.0}) == 9000.0
    args = Namespace(runs=2, duration=2.0, lockstep_duration=2.0)
    info = {"cpu": "cpu", "nproc": 2, "memory_gib": 1.0, "python": "3"}
    runs = [{"recorder.lost": 0.0}, {"recorder.lost": 2.0}]
    text = report(args, info, [f for f in figs if f.key == "recorder.lost"], runs, [{"recorder": 0.5}] * 2)
    assert text.startswith("pendulum_ros bench: cpu, 2 cores") and "MISS" in text and "0..2.00" in text


# ---------------------------------------------------------------------------- issue 12: CPU of a process tree


def test_child_pids_from_task_children_or_by_walking_proc() -> None:
    """``/proc/<pid>/task/*/children`` where the kernel has it, else every ``/proc/<n>/stat`` whose ppid matches."""
    files = {"/proc/10/task/10/children": "11 12 ", "/proc/10/task/13/children": "14", "/proc/11/task/11/children": ""}
    dirs = {"/proc/10/task": ["10", "13"], "/proc/11/task": ["11"]}

    def read(path: str) -> str:
        if path not in files:
            raise FileNotFoundError(path)
        return files[path]

    assert child_pids(10, read, dirs.__getitem__) == [11, 12, 14]
    assert child_pids(11, read, dirs.__getitem__) == []
    assert child_pids(99, read, lambda p: (_ for _ in ()).throw(FileNotFoundError(p))) == []  # gone
    # no children files: walk /proc (a comm with spaces and parentheses must not confuse the ppid)
    stats = {"/proc/20/stat": "20 (a) S 1 0", "/proc/21/stat": "21 (x) y) S 20 0", "/proc/22/stat": "22 (b) S 21 0"}
    dirs2 = {"/proc/20/task": ["20"], "/proc": ["20", "21", "22", "self", "23"]}

    def read2(path: str) -> str:
        if path not in stats:
            raise FileNotFoundError(path)  # no children file; pid 23 ended meanwhile
        return stats[path]

    assert child_pids(20, read2, dirs2.__getitem__) == [21]


def test_tree_cpu_counts_descendants_born_and_ended_in_the_window() -> None:
    """Graph 1 with a recorder child 2 and a helper 3 at the start; in the window 3 ends (its CPU
    moves to 1's cutime) and 4 is born: the sum over the tree is exactly the CPU used in between."""
    tree0 = {1: [2, 3], 2: [], 3: []}
    cpu0 = {1: 10.0, 2: 5.0, 3: 1.0}
    before = tree_cpu_snapshot(1, tree0.__getitem__, cpu0.__getitem__)
    assert process_tree(1, tree0.__getitem__) == [1, 2, 3] and before == cpu0
    tree1 = {1: [2], 2: [4], 4: []}
    cpu1 = {1: 10.5 + 1.25, 2: 7.0, 4: 0.5}  # 1 used 0.5 s itself, and 3 ended at 1.25 s (0.25 s in the window)
    after = tree_cpu_snapshot(1, tree1.__getitem__, cpu1.__getitem__)
    assert tree_cpu_between(before, after) == pytest.approx(0.5 + 0.25 + 2.0 + 0.5)
    gone = tree_cpu_snapshot(1, tree1.__getitem__, lambda p: (_ for _ in ()).throw(FileNotFoundError(p)))
    assert gone == {} and math.isnan(tree_cpu_between(before, gone))
    stat = "7 (python -m x) S 1 7 7 0 -1 0 0 0 0 0 100 50 30 20 20 0 1"  # utime stime cutime cstime = 100 50 30 20
    assert tree_cpu_seconds(7, lambda _p: stat) == pytest.approx(200 / CLK_TCK)


def test_child_process_tree_cpu_includes_a_child_process(tmp_path) -> None:
    """A real tree (no ROS): a sleeping parent whose child burns 0.3 s of CPU; the root alone shows ~0."""
    burn = "import time\nt = time.process_time()\nwhile time.process_time() - t < 0.3: pass\nprint('burnt', flush=True)"
    code = f"import subprocess, sys, time; subprocess.Popen([sys.executable, '-c', {burn!r}]).wait(); time.sleep(30)"
    p = ChildProcess(_python(code), dict(os.environ), tmp_path / "t.log", die_with_parent=True)
    try:
        before = p.tree_cpu()
        end = time.monotonic() + 60
        while "burnt" not in p.output() and time.monotonic() < end:
            time.sleep(0.05)
        time.sleep(0.2)  # the parent waits for the child: its CPU is in the parent's cutime now
        after = p.tree_cpu()
        assert tree_cpu_between(before, after) >= 0.29
        assert p.cpu() < 0.29  # the root's own CPU (utime + stime) does not include it
    finally:
        p.stop(grace=1.0)
    assert p.tree_cpu() == {}


def test_session_members_exclude_other_sessions_and_zombies_and_are_killed_after_grace() -> None:
    """/proc stat's session field (a comm with ") " in it must not shift it); a zombie has ended;
    end_session waits while a member is still closing, then SIGKILLs what is left."""
    stats = {
        "/proc/30/stat": "30 (graph) S 1 30 30 0",
        "/proc/31/stat": "31 (rec ) S x) S 1 31 30 0",  # own group 31, session 30
        "/proc/32/stat": "32 (old) Z 1 32 30 0",
        "/proc/33/stat": "33 (other) S 1 33 33 0",
    }
    listing = ["30", "31", "32", "33", "34", "self"]  # 34 ended meanwhile

    def read(path: str) -> str:
        if path not in stats:
            raise FileNotFoundError(path)
        return stats[path]

    assert session_pids(30, read, lambda _d: listing) == [30, 31]
    t = [0.0]
    killed: list[tuple[int, int]] = []
    alive = {31: 0.3, 35: 99.0}  # 31 closes its bag in 0.3 s, 35 never ends

    def members(_sid: int) -> list[int]:
        return sorted(pid for pid, until in alive.items() if t[0] < until)

    def sleep(dt: float) -> None:
        t[0] += dt

    left = end_session(30, 1.0, members, lambda pid, sig: killed.append((pid, sig)), sleep, lambda: t[0])
    assert left == [35] and killed == [(35, signal.SIGKILL)] and t[0] == pytest.approx(1.0, abs=0.06)
    assert end_session(30, 1.0, lambda _s: [], killed.append, sleep, lambda: t[0]) == []


def test_stop_ends_a_descendant_in_a_process_group_of_its_own(tmp_path) -> None:
    """Like the composed graph's recorder: the child starts a grandchild with ``process_group=0``
    that ignores SIGINT; after ``stop`` no process of the child's session is left."""
    grandchild = "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); time.sleep(60)"
    code = (
        "import subprocess, sys, time\n"
        f"g = subprocess.Popen([sys.executable, '-c', {grandchild!r}], process_group=0)\n"
        "print('grandchild', g.pid, flush=True)\ntime.sleep(60)"
    )
    p = ChildProcess(_python(code), dict(os.environ), tmp_path / "t.log")
    try:
        end = time.monotonic() + 30
        while "grandchild" not in p.output() and time.monotonic() < end:
            time.sleep(0.05)
        pid = int(p.output().split()[1])
        assert pid in session_pids(p.p.pid) and os.getpgid(pid) == pid
    finally:
        p.stop(grace=1.0)
    assert p.killed_after == [pid]
    assert session_pids(p.p.pid) == []


# ---------------------------------------------------------------------------- issue 12: recorded runs


def _summary(**over) -> dict:
    s = {
        "samples": 12000,
        "duration": 11.999,
        "modes": ["idle", "swingup", "catch", "balance"],
        "catch_time": 1.2,
        "balance_time": 1.45,
        "final_upright_error": 0.01,
    }
    s.update(over)
    return s


_CLEAN = {"watchdog_trips": 0.0, "estops": 0.0, "late_controller_answers": 0.0, "late_answers": 0.0, "lost": 0.0}


def test_judge_run_balanced_and_each_reason_it_did_not() -> None:
    ok = judge_run(_summary(), _CLEAN, 0, 12.0)
    assert ok.balanced and ok.reasons == [] and ok.text() == "balanced"
    assert ok.figures["final_upright_error"] == 0.01 and ok.figures["watchdog_trips"] == 0.0
    cases = [
        (dict(summary=_summary(modes=["idle", "swingup", "catch", "swingup"])), "never_balanced", "never reached"),
        (
            dict(summary=_summary(modes=["idle", "swingup", "balance", "fallen", "swingup", "balance"])),
            "fell",
            "fallen after the first balance (1 x fallen, 0 x fault; last mode balance)",
        ),
        (dict(summary=_summary(modes=["idle", "swingup", "balance", "fault"])), "fell", "fault after"),
        (dict(summary=_summary(final_upright_error=0.5)), "upright_error", "0.500 rad"),
        (dict(counts={**_CLEAN, "watchdog_trips": 3.0}), "watchdog", "3 watchdog trips"),
        (dict(counts={**_CLEAN, "late_answers": 2.0}), "late", "2 late answers at the driver (command more"),
        (
            dict(counts={**_CLEAN, "late_answers": 3.0, "late_busy": 0.0, "late_preempted": 2.0, "late_waiting": 1.0}),
            "late",
            "3 late answers at the driver (command more than a period after its sample; 2 preempted, 1 waiting)",
        ),
        (dict(counts={**_CLEAN, "late_controller_answers": 5.0}), "late", "5 late controller answers"),
        (dict(counts={**_CLEAN, "lost": 4.0}), "other", "recorder lost 4"),
        (dict(counts={k: v for k, v in _CLEAN.items() if k != "lost"}), "other", "no loss count"),
        (dict(rc=None), "other", "killed at its deadline"),
        (dict(rc=1), "other", "exit code 1"),
        (
            dict(rc=1, error="error: the recorder exited with status -11"),
            "other",
            "exit code 1 (first error: error: the",
        ),
        (dict(rc=None, error="Fatal Python error: x"), "other", "killed at its deadline (first error: Fatal"),
        (dict(summary=_summary(duration=7.0)), "other", "covers 7.00 s of the 12 s run"),
        (dict(summary=None, problem="bag x: no such bag"), "other", "no such bag"),
    ]
    for over, cause, text in cases:
        v = judge_run(
            over.get("summary", _summary()),
            over.get("counts", _CLEAN),
            over.get("rc", 0),
            12.0,
            over.get("problem", ""),
            error=over.get("error", ""),
        )
        assert not v.balanced and cause in v.causes and text in v.text(), (over, v.text())
    two = judge_run(_summary(final_upright_error=float("nan")), {**_CLEAN, "watchdog_trips": 1.0}, 0, 12.0)
    assert two.causes == {"upright_error", "watchdog"} and len(two.reasons) == 2
    # the supervisor's first fault is named where the modes show one (a run's own output)
    out = (
        "[INFO] [1.0] [supervisor]: t=0.300: mode: idle -> swingup\n"
        "[ERROR] [1.2] [rig_a.supervisor]: t=0.503: fault: estimator stalled: 4 samples behind\n"
        "[INFO] [1.3] [supervisor]: t=0.900: fault: travel limit\n"
    )
    assert first_fault(out) == "estimator stalled: 4 samples behind" and first_fault("mode: swingup") == ""
    assert first_error(out) == "[ERROR] [1.2] [rig_a.supervisor]: t=0.503: fault: estimator stalled: 4 samples behind"
    assert first_error("ok\nerror: the recorder did not appear within 120 s\n") == (
        "error: the recorder did not appear within 120 s"
    )
    assert first_error("a [WARN] line\nno error: here\n") == ""
    faulted = judge_run(_summary(modes=["idle", "swingup", "fault"]), _CLEAN, 0, 12.0, fault=first_fault(out))
    assert "never reached balance (modes idle -> swingup -> fault); first fault: estimator stalled" in faulted.text()
    fell = judge_run(_summary(modes=["idle", "swingup", "balance", "fallen"]), _CLEAN, 0, 12.0, fault="x")
    assert "first fault" not in fell.text()  # no fault among the modes: nothing to name
    late = judge_run(_summary(), {**_CLEAN, "late_answers": 3.0, "late_preempted": 2.0, "late_busy": 1.0}, 0, 12.0)
    figs = run_figures([ok, two, judge_run(None, _CLEAN, None, 12.0), late], [20.0, 30.0, 100.0, 25.0])
    assert (figs["late_answers"], figs["late_preempted"], figs["late_busy"], figs["late_waiting"]) == (3, 2, 1, 0)
    figs = run_figures([ok, two, judge_run(None, _CLEAN, None, 12.0)], [20.0, 30.0, 100.0])
    assert figs["runs"] == 3 and figs["balanced"] == 1 and figs["upright_error"] == 1 and figs["other"] == 1
    assert figs["never_balanced"] == 0 and figs["wall_per_run_s"] == 30.0


def test_exit_reports_and_driver_diagnostics_counts() -> None:
    out = (
        "driver: 12001 samples, 0 lockstep timeouts, commands rejected: 0 non-finite, 0 out of range, 291 stale, "
        "0 malformed; 130 watchdog trips, 1 e-stops, 0 backend errors; status finished\n"
        "supervisor: 12000 samples (12.00 s rig time), swing-ups 3, mode fault, active lqr, late controller answers 5\n"
    )
    assert exit_counts(out) == {"watchdog_trips": 130.0, "estops": 1.0, "late_controller_answers": 5.0}
    assert all(math.isnan(v) for v in exit_counts("killed\n").values())
    msgs = [
        [
            {"name": "/ns/driver", "values": {"watchdog_trips": "2", "late_answers": "7"}},
            {"name": "/ns/supervisor", "values": {"late_answers": "99"}},
        ],
        [{"name": "/ns/driver", "values": {"watchdog_trips": "3", "late_answers": "9", "late_busy": "2", "x": "y"}}],
        [{"name": "/ns/driver", "values": {"late_answers": "bad"}}],
    ]
    got = driver_diagnostics(msgs)
    assert {k: v for k, v in got.items() if not math.isnan(v)} == {
        "watchdog_trips": 3.0,
        "late_answers": 9.0,
        "late_busy": 2.0,
    }
    assert set(got) == {"watchdog_trips", "late_answers", "late_busy", "late_preempted", "late_waiting"}
    assert all(math.isnan(v) for v in driver_diagnostics([]).values())


def test_judge_recorded_run_from_a_bag(tmp_path, linear_rig) -> None:
    """A simulated run written as the graph's bag (with the recorder's loss count) judges balanced;
    the same bag with a killed run, or a recorder that lost messages, does not."""
    import yaml

    from pendulum_ros.analysis.bag import write_run
    from pendulum_ros.loop.closed_loop import Experiment, run_experiment

    bag = write_run(run_experiment(linear_rig, Experiment(duration=4.0)), tmp_path / "run", namespace="/bench_1")
    meta_path = bag / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    meta["rosbag2_bagfile_information"]["custom_data"] = {"pendulum_ros.lost": "0"}
    meta_path.write_text(yaml.safe_dump(meta))
    out = "driver: 4001 samples, 0 watchdog trips, 0 e-stops\nsupervisor: 4000 samples, late controller answers 0\n"
    v = judge_recorded_run(bag, "/bench_1", out, 0, 4.0)
    assert v.balanced, v.text()
    assert v.figures["final_upright_error"] < UPRIGHT_TOLERANCE and v.figures["balance_time"] > 0
    assert math.isnan(v.figures["late_answers"])  # no diagnostics in a simulated bag: the supervisor's count judges
    killed = judge_recorded_run(bag, "/bench_1", "", None, 4.0)
    assert not killed.balanced and "killed at its deadline" in killed.text() and "no watchdog count" in killed.text()
    meta["rosbag2_bagfile_information"]["custom_data"] = {"pendulum_ros.lost": "3"}
    meta_path.write_text(yaml.safe_dump(meta))
    assert "recorder lost 3 messages" in judge_recorded_run(bag, "/bench_1", out, 0, 4.0).text()
    missing = judge_recorded_run(tmp_path / "nope", "/bench_1", out, 0, 4.0)
    assert not missing.balanced and "no bag to judge" in missing.text()
    assert user_command(bag, 12.0)[:2] == ["supervisor", "--ros-args"] and f"record:={bag}" in user_command(bag, 12.0)


def test_unanswered_latency_figures() -> None:
    """Latency is NaN, and says so, only where a window got no answer at all."""
    figs = {
        "linear.multiproc.samples": 2000.0,
        "linear.multiproc.missed": 2000.0,
        "linear.composed.samples": 2000.0,
        "linear.composed.missed": 3.0,
        "rotary.multiproc.samples": 0.0,
        "rotary.multiproc.missed": 0.0,
    }
    assert unanswered_latency_keys(figs) == [
        "linear.multiproc.latency_p50_ms",
        "linear.multiproc.latency_p99_ms",
        "linear.multiproc.latency_max_ms",
        "linear.multiproc.p50_over_floor",
    ]
    args = Namespace(runs=1, duration=2.0, lockstep_duration=2.0)
    info = {"cpu": "cpu", "nproc": 2, "memory_gib": 1.0, "python": "3"}
    figs_list = [f for f in figures(["linear"]) if f.key == "linear.multiproc.latency_p50_ms"]
    text = report(args, info, figs_list, [figs], [{}], ["recorded run 1/1: balanced"])
    assert "latency nan in linear.multiproc: no answer came back" in text and text.endswith(
        "recorded run 1/1: balanced"
    )


def test_a_figure_that_fails_names_the_last_lines_of_each_of_its_processes(tmp_path) -> None:
    from pendulum_ros.perf.harness import BenchError, FigureGroup

    env = dict(os.environ, PYTHONUNBUFFERED="1")
    printing = "import sys, time; print(sys.argv[1]); time.sleep(30)"
    with FigureGroup(Namespace()) as g:
        for name, text in (("ping", "ping: waiting for an answer"), ("pong", "pong: could not open its port")):
            child = ChildProcess(
                [sys.executable, "-c", printing, text], env, tmp_path / f"{name}.log", name=name, lines=True
            )
            g.procs.append(child)
        ping, _pong = g.procs
        with pytest.raises(BenchError) as err:
            g.wait_line(ping, "ready", timeout=3.0)
    text = str(err.value)
    assert text.startswith("ping: no 'ready' within 3 s\nping: waiting for an answer")
    assert "--- pong (last lines)\npong: could not open its port" in text
