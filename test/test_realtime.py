"""Real-time settings of the loop's thread (pendulum_ros.realtime, ROS-free) and how the process
entry applies them (nodes/common.py): SCHED_FIFO on the executor thread only, refusals as one
warning, memory locked only when asked."""

from __future__ import annotations

import ctypes
import errno
import json
import os
import subprocess
import sys
import threading

import pytest

from pendulum_ros import realtime
from pendulum_ros.realtime import RealtimeConfig, apply, in_force

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def on_a_thread(fn):
    """``fn()`` on a fresh thread (whatever it does to its scheduling ends with the thread)."""
    out: list = []
    t = threading.Thread(target=lambda: out.append(fn()))
    t.start()
    t.join(timeout=30)
    assert not t.is_alive()
    return out[0]


# ------------------------------------------------------------------------------ validation


def test_the_default_is_off_and_the_parameter_forms_of_every_cpu() -> None:
    assert not RealtimeConfig().enabled
    assert RealtimeConfig().describe() == "SCHED_OTHER, CPUs all, memory not locked"
    for every in (None, [], [-1], (-1,)):
        assert RealtimeConfig.from_parameters({"cpu_affinity": every}).cpus == ()
    cfg = RealtimeConfig.from_parameters({"thread_priority": 80, "cpu_affinity": [0], "lock_memory": True})
    assert cfg == RealtimeConfig(80, (0,), True) and cfg.enabled
    assert cfg.describe() == "SCHED_FIFO 80, CPUs 0, memory locked"


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"priority": 100}, "thread_priority: must be 0 \\(off\\) or in \\[1, 99\\], got 100"),
        ({"priority": -1}, "thread_priority"),
        ({"priority": True}, "thread_priority: must be an integer"),
        ({"priority": 50.0}, "thread_priority: must be an integer"),
        ({"cpus": (os.cpu_count(),)}, f"cpu_affinity: this machine has CPUs 0..{os.cpu_count() - 1}"),
        ({"cpus": (-2,)}, "cpu_affinity: this machine has CPUs"),
        ({"cpus": (0, 0)}, "cpu_affinity: a CPU listed twice"),
        ({"cpus": ("0",)}, "cpu_affinity: must be CPU numbers"),
        ({"cpus": 3}, "cpu_affinity: must be a list"),
    ],
)
def test_invalid_settings_name_the_parameter(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        RealtimeConfig(**kwargs)


# ------------------------------------------------------------------------------ apply


def _fifo_or_skip(warnings: list[str]) -> None:
    if warnings:
        pytest.skip(f"this machine refuses SCHED_FIFO: {warnings}")


def test_apply_sets_sched_fifo_on_the_calling_thread_only() -> None:
    main_before = in_force()

    def worker():
        warnings = apply(RealtimeConfig(priority=1))
        return warnings, os.sched_getscheduler(0), os.sched_getparam(0).sched_priority, in_force()

    warnings, policy, priority, state = on_a_thread(worker)
    _fifo_or_skip(warnings)
    assert (policy, priority) == (os.SCHED_FIFO, 1)
    assert (state.policy, state.priority) == ("FIFO", 1)
    assert in_force() == main_before  # the main thread (and the process) left alone
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_threads_started_by_a_fifo_thread_inherit_it_older_ones_do_not() -> None:
    """The EventsExecutor's timer thread starts when the executor first spins (after apply): it
    is part of the loop. Threads that existed before (DDS, the side executor) stay below."""
    old_state: list = []
    release = threading.Event()

    def old():
        release.wait(10)
        old_state.append(in_force())

    older = threading.Thread(target=old)
    older.start()

    def worker():
        warnings = apply(RealtimeConfig(priority=1))
        return warnings, on_a_thread(in_force)

    warnings, child = on_a_thread(worker)
    release.set()
    older.join(10)
    _fifo_or_skip(warnings)
    assert (child.policy, child.priority) == ("FIFO", 1)
    assert (old_state[0].policy, old_state[0].priority) == ("OTHER", 0)


def test_apply_pins_the_calling_thread_only() -> None:
    main_cpus = os.sched_getaffinity(0)
    cpu = min(main_cpus)

    def worker():
        return apply(RealtimeConfig(cpus=(cpu,))), os.sched_getaffinity(0)

    warnings, cpus = on_a_thread(worker)
    assert warnings == [] and cpus == {cpu}
    assert os.sched_getaffinity(0) == main_cpus


def test_a_refused_priority_is_one_warning_and_no_exception(monkeypatch) -> None:
    calls = []

    def refuse(*args):
        calls.append(args)
        raise PermissionError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(realtime.os, "sched_setscheduler", refuse)
    warnings = on_a_thread(lambda: apply(RealtimeConfig(priority=80)))
    assert len(calls) == 1 and calls[0][0] == 0  # pid 0: the calling thread
    assert len(warnings) == 1
    assert "SCHED_FIFO priority 80 refused by the OS (EPERM" in warnings[0]
    assert "the loop runs SCHED_OTHER" in warnings[0]


def test_a_refused_affinity_is_one_warning(monkeypatch) -> None:
    def refuse(pid, cpus):
        raise OSError(errno.EINVAL, "Invalid argument")

    monkeypatch.setattr(realtime.os, "sched_setaffinity", refuse)
    warnings = on_a_thread(lambda: apply(RealtimeConfig(cpus=(0,))))
    assert len(warnings) == 1 and "cpu_affinity [0] refused by the OS (EINVAL" in warnings[0]


class FakeLibc:
    def __init__(self, result: int, err: int = 0) -> None:
        self.result, self.err, self.calls = result, err, []

    def mlockall(self, flags: int) -> int:
        self.calls.append(flags)
        ctypes.set_errno(self.err)
        return self.result


def test_memory_is_locked_only_when_asked(monkeypatch) -> None:
    libc = FakeLibc(0)
    monkeypatch.setattr(realtime, "_libc", lambda: libc)
    assert on_a_thread(lambda: apply(RealtimeConfig(cpus=(min(os.sched_getaffinity(0)),)))) == []
    assert on_a_thread(lambda: apply(RealtimeConfig(priority=0))) == []
    assert libc.calls == []
    assert apply(RealtimeConfig(lock_memory=True)) == []
    assert libc.calls == [realtime.MCL_CURRENT | realtime.MCL_FUTURE]


def test_a_refused_mlockall_is_one_warning(monkeypatch) -> None:
    monkeypatch.setattr(realtime, "_libc", lambda: FakeLibc(-1, errno.ENOMEM))
    warnings = apply(RealtimeConfig(lock_memory=True))
    assert len(warnings) == 1 and "mlockall refused by the OS (ENOMEM" in warnings[0]


def test_mlockall_locks_the_process_memory() -> None:
    code = (
        "from pendulum_ros.realtime import RealtimeConfig, apply, locked_kb\n"
        "before = locked_kb(); w = apply(RealtimeConfig(lock_memory=True)); print(before, locked_kb(), w)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert out.returncode == 0, out.stderr
    before, after, warnings = out.stdout.split(maxsplit=2)
    if warnings.strip() != "[]":
        pytest.skip(f"this machine refuses mlockall: {warnings}")
    assert int(before) == 0 and int(after) > 1000  # kB: the interpreter's pages, at least


# ------------------------------------------------------------------------------ the process entry


def ros(*args: str):
    from graph_helpers import ros_context

    return ros_context(*args)


def test_the_parameters_of_the_named_node_give_the_config(tmp_path) -> None:
    from pendulum_ros.nodes.common import read_realtime

    f = tmp_path / "rt.yaml"
    f.write_text("supervisor:\n  ros__parameters:\n    thread_priority: 80\n    cpu_affinity: [0]\n")
    with ros("--params-file", str(f)) as ctx:
        assert read_realtime("supervisor", ctx) == RealtimeConfig(80, (0,), False)
        assert read_realtime("driver", ctx) == RealtimeConfig()  # another node's section
    with ros("-p", "lock_memory:=true") as ctx:
        assert read_realtime("supervisor", ctx) == RealtimeConfig(lock_memory=True)
    assert read_realtime(None) is None
    for bad, match in (
        ("thread_priority:=120", "thread_priority"),
        (f"cpu_affinity:=[{os.cpu_count()}]", "cpu_affinity"),
        ("cpu_affinity:=1", "cpu_affinity"),
    ):
        with ros("-p", bad) as ctx, pytest.raises(ValueError, match=match):
            read_realtime("supervisor", ctx)


#: A process with a loop node (main executor) and a side node (MessageInfo: the side executor),
#: each recording the scheduling its timer callback runs with; the thread table at that time.
PROBE = """
import dataclasses, gc, json, os, sys
from rclpy.node import Node
from pendulum_ros.nodes.common import create_timer, realtime_values, run_nodes
from pendulum_ros.realtime import in_force, threads

seen = {}

class Side(Node):
    needs_message_info = True
    def __init__(self):
        super().__init__("rt_side")
        self.create_timer(0.01, lambda: seen.setdefault("side", dataclasses.asdict(in_force())))

class Loop(Node):
    def __init__(self):
        super().__init__("rt_loop")
        create_timer(self, 0.01, self.tick)
    def tick(self):
        if "side" in seen and "loop" not in seen:
            seen.update(loop=dataclasses.asdict(in_force()), threads=threads(), values=realtime_values())
            seen["frozen"] = gc.get_freeze_count()
            seen["pid"] = os.getpid()

sys.exit(run_nodes([Side, Loop], sys.argv[1:], until=lambda: "loop" in seen,
                   on_exit=lambda: print("SEEN " + json.dumps(seen)), realtime="rt_loop"))
"""


def run_probe(*params: str) -> tuple[subprocess.CompletedProcess, dict]:
    from graph_helpers import new_domain, release_domain

    domain = new_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env["PYTHONPATH"] = REPO + os.pathsep + env.get("PYTHONPATH", "")
    try:
        out = subprocess.run(
            [sys.executable, "-c", PROBE, "--ros-args", *params],
            capture_output=True,
            text=True,
            timeout=60,  # kills the process (a spinning rclpy process may ignore SIGTERM)
            cwd=REPO,
            env=env,
            start_new_session=True,
        )
    finally:
        release_domain(domain)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("SEEN ")]
    return out, json.loads(lines[-1][5:]) if lines else {}


def test_spin_puts_the_executor_thread_on_sched_fifo_and_nothing_else() -> None:
    cpu = min(os.sched_getaffinity(0))
    out, seen = run_probe("-p", "thread_priority:=1", "-p", f"cpu_affinity:=[{cpu}]")
    assert out.returncode == 0 and seen, out.stderr[-2000:]
    if "refused" in out.stderr:
        pytest.skip(f"this machine refuses SCHED_FIFO: {out.stderr[-500:]}")
    assert "[realtime]: real time: loop thread SCHED_FIFO 1, CPUs " in out.stderr
    assert (seen["loop"]["policy"], seen["loop"]["priority"], seen["loop"]["cpus"]) == ("FIFO", 1, [cpu])
    # its first callback may come before spin moved it to SCHED_BATCH (the thread table below is after)
    assert seen["side"]["policy"] in ("OTHER", "BATCH") and seen["side"]["priority"] == 0
    assert len(seen["side"]["cpus"]) == len(os.sched_getaffinity(0))
    by_name = {}
    for _tid, name, policy, _prio in seen["threads"]:
        by_name.setdefault(name, set()).add(policy)
    assert by_name["pr-side-exec"] == {"BATCH"}  # below the loop, as every thread that existed before it
    dds = {n: p for n, p in by_name.items() if n.startswith("dds.")}
    assert dds and all(p == {"BATCH"} for p in dds.values()), dds
    fifo = [tid for tid, _n, policy, _p in seen["threads"] if policy == "FIFO"]
    assert (
        seen["pid"] in fifo and len(fifo) <= 3
    )  # the main thread, the executor's timer thread(s): created after apply
    assert seen["values"]["thread_sched"] == "FIFO 1" and seen["values"]["thread_cpus"] == str(cpu)


def test_spin_freezes_the_heap_and_runs_the_threads_that_existed_before_it_below_the_loop() -> None:
    """Without real-time parameters: what the process built before the loop is frozen out of the
    collector's reach (a full collection walks only the run's); the threads that existed before
    the loop (the middleware's, the side executor's) run SCHED_BATCH; a process without the
    in-process transport keeps the executor's timer thread at the loop's SCHED_OTHER (the
    composed graph moves it to SCHED_BATCH: the recorded composed graph's test below)."""
    out, seen = run_probe()
    assert out.returncode == 0 and seen, out.stderr[-2000:]
    assert seen["loop"]["policy"] == "OTHER" and seen["frozen"] > 10_000, seen["frozen"]
    side = [t for t in seen["threads"] if t[1] == "pr-side-exec"]
    other = [t for t in seen["threads"] if t[2] == "OTHER"]
    assert side and side[0][2] == "BATCH", seen["threads"]
    assert all(t[2] == "BATCH" for t in seen["threads"] if t[1].startswith("dds.")), seen["threads"]
    # the loop's thread and what the executor started when it first spun (after the side executor's)
    assert other and all(t[0] == seen["pid"] or t[0] > side[0][0] for t in other), seen["threads"]


# ------------------------------------------------------------------------------ threads below the loop
def _json_of(script: str) -> dict:
    """The JSON that ``python -c script`` prints last (it must exit 0)."""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_threads_started_since_a_snapshot_go_to_batch_older_ones_and_the_caller_do_not() -> None:
    """batch_threads_since: for the executor's timer thread, which its first spin starts."""
    script = (
        "import json, threading\n"
        "from pendulum_ros.realtime import batch_threads_since, in_force, name_thread, thread_ids\n"
        "from pendulum_ros.realtime import threads as table\n"
        "stop = threading.Event()\n"
        "def waiting(name):\n"
        "    name_thread(name)\n"
        "    stop.wait()\n"
        "threading.Thread(target=waiting, args=('older',)).start()\n"
        "import time; time.sleep(0.1)\n"
        "known = thread_ids()\n"
        "threading.Thread(target=waiting, args=('newer',)).start()\n"
        "time.sleep(0.1)\n"
        "moved = batch_threads_since(known)\n"
        "print(json.dumps({'moved': moved, 'me': in_force().policy,\n"
        "                  'table': {n: p for _tid, n, p, _pr in table()}}))\n"
        "stop.set()\n"
    )
    out = _json_of(script)
    assert out["moved"] == ["newer"], out
    assert (out["me"], out["table"]["older"], out["table"]["newer"]) == ("OTHER", "OTHER", "BATCH"), out


def test_batch_other_threads_moves_every_other_thread_and_later_ones_inherit_the_callers() -> None:
    """The composed graph's rule: the threads that exist when the loop starts (the middleware's,
    a side executor's) go to SCHED_BATCH; the caller, and a thread it starts afterwards, do not."""
    script = (
        "import json, os, threading, time\n"
        "from pendulum_ros.realtime import batch_other_threads, in_force, name_thread\n"
        "stop = threading.Event()\n"
        "def older():\n"
        "    name_thread('older')\n"
        "    stop.wait()\n"
        "threads = [threading.Thread(target=older) for _ in range(2)]\n"
        "[t.start() for t in threads]\n"
        "time.sleep(0.2)\n"
        "moved = batch_other_threads()\n"
        "seen = {}\n"
        "def later():\n"
        "    seen['later'] = in_force().policy\n"
        "t = threading.Thread(target=later); t.start(); t.join()\n"
        "from pendulum_ros.realtime import threads as table\n"
        "print(json.dumps({'moved': moved, 'me': in_force().policy, 'later': seen['later'],\n"
        "                  'table': [(n, p) for _tid, n, p, _pr in table()]}))\n"
        "stop.set()\n"
    )
    out = _json_of(script)
    assert sorted(out["moved"]) == ["older", "older"], out
    assert (out["me"], out["later"]) == ("OTHER", "OTHER"), out
    assert sorted(p for n, p in out["table"] if n == "older") == ["BATCH", "BATCH"], out


def _policies(pid: int) -> dict[str, set[str]]:
    """Thread name -> the scheduling policies of its threads, of process ``pid`` (from /proc)."""
    out: dict[str, set[str]] = {}
    for _tid, name, policy, _priority in realtime.threads(pid):
        out.setdefault(name, set()).add(policy)
    return out


def _children(pid: int) -> list[int]:
    kids = []
    for task in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{task}/children") as f:
                kids += [int(c) for c in f.read().split()]
        except OSError:
            continue
    return kids


@pytest.mark.timeout(240)
def test_the_recorded_composed_graph_runs_every_thread_but_the_loop_below_it(tmp_path) -> None:
    """``supervisor record:=DIR`` in real time: in the graph's process the middleware's threads are
    SCHED_BATCH and the loop's thread (the main one) is not; the recorder process is SCHED_BATCH
    throughout (their wake-ups never preempt the loop in the middle of a sample)."""
    from graph_helpers import Graph, wait_for

    with Graph(tmp_path) as g:
        graph = g.start(
            "graph",
            "supervisor",
            "--ros-args",
            "-p",
            "system:=rotary",
            "-p",
            "duration:=3.0",
            "-p",
            f"record:={tmp_path / 'bag'}",
        )
        wait_for(lambda: "swingup" in graph.output(), 180, "the run's start")
        pid = graph.p.pid
        main = _policies(pid)
        table = realtime.threads(pid)
        with open(f"/proc/{pid}/comm") as f:
            main_name = f.read().strip()
        recorders = _children(pid)
        recorder = _policies(recorders[0]) if recorders else {}
        assert graph.wait(timeout=120) == 0, graph.output()[-3000:]
    assert "OTHER" in main[main_name], main  # the loop's thread
    # ... and only it: the executor's timer thread, started by its first spin, runs below it too
    assert [tid for tid, _n, policy, _p in table if policy == "OTHER"] == [pid], table
    dds = {n: p for n, p in main.items() if n.startswith("dds.")}
    assert dds and all(p == {"BATCH"} for p in dds.values()), main
    assert len(recorders) == 1 and recorder and all(p == {"BATCH"} for p in recorder.values()), recorder
    # config/fastdds*.xml turn Fast DDS's TypeLookup service off: its threads (dds.tls.request,
    # dds.tls.replies, where a recorder crashed) are not started in either process
    assert not [n for n in (*main, *recorder) if n.startswith("dds.tls")], (main, recorder)
