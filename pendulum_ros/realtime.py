"""Real-time settings of the loop's thread: SCHED_FIFO priority, CPU pinning, locked memory.

The conventions of ros2_control's ``ros2_control_node`` (parameters ``thread_priority``,
``cpu_affinity``, ``lock_memory``) and of realtime_tools (``configure_sched_fifo``,
``set_current_thread_affinity``, ``lock_memory``), opt-in here:

==============  =========================================================================
priority        0: off (SCHED_OTHER, the default); 1..99: SCHED_FIFO at that priority
cpus            () : every CPU; else the CPUs the thread may run on (0-based)
lock_memory     ``mlockall(MCL_CURRENT | MCL_FUTURE)``: no page faults in the loop
==============  =========================================================================

:func:`apply` acts on the *calling thread* only (Linux: pid 0 of ``sched_setscheduler`` and
``sched_setaffinity`` is the calling thread): threads that exist already (the DDS threads,
a side executor) keep their policy; threads the caller creates later inherit it (the
EventsExecutor's timer thread, created when it first spins: on SCHED_FIFO it keeps the loop's
priority; the composed graph's loop on SCHED_OTHER moves it to SCHED_BATCH, :func:`batch_threads_since`).
Memory locking is per process. A setting the OS refuses (no CAP_SYS_NICE, an rtprio
limit, no RT budget in the cgroup, a memlock limit) is one warning, never a failure:
the loop then runs as it would without it.

No rclpy here (the core is ROS-free); :mod:`pendulum_ros.nodes.common` applies the
config on the executor thread right before it spins.
"""

from __future__ import annotations

import ctypes
import errno
import os
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

#: SCHED_FIFO priorities on Linux (``sched_get_priority_min/max(SCHED_FIFO)``).
PRIORITY_MIN, PRIORITY_MAX = 1, 99
#: <sys/mman.h> on Linux x86, arm, riscv (alpha, powerpc, sparc use other values).
MCL_CURRENT, MCL_FUTURE = 1, 2
#: <linux/prctl.h>: set the calling thread's name.
PR_SET_NAME = 15
#: The parameter value of ``cpu_affinity`` that means "every CPU" (a ROS integer array
#: cannot default to an empty list: rclpy infers its type from the default).
ALL_CPUS = (-1,)

POLICIES = {
    getattr(os, "SCHED_OTHER", 0): "OTHER",
    getattr(os, "SCHED_FIFO", 1): "FIFO",
    getattr(os, "SCHED_RR", 2): "RR",
    getattr(os, "SCHED_BATCH", 3): "BATCH",
    getattr(os, "SCHED_IDLE", 5): "IDLE",
}


def cpu_count() -> int:
    return os.cpu_count() or 1


@dataclass(frozen=True)
class RealtimeConfig:
    """What the loop's thread asks of the OS.

    Attributes
    ----------
    priority : int
        SCHED_FIFO priority 1..99 of the loop's thread; 0 leaves it SCHED_OTHER.
    cpus : tuple of int
        CPUs (0-based, each < ``os.cpu_count()``) the loop's thread may run on; () for all.
    lock_memory : bool
        Lock the process's pages in RAM, present and future (``mlockall``).
    """

    priority: int = 0
    cpus: tuple[int, ...] = ()
    lock_memory: bool = False

    def __post_init__(self) -> None:
        reason = cpus_reason(self.cpus)
        if reason:
            raise ValueError(f"cpu_affinity: {reason}")
        object.__setattr__(self, "cpus", parse_cpus(self.cpus))
        reason = self.reason()
        if reason:
            raise ValueError(reason)

    def reason(self) -> str:
        """Why this config is not valid ("" when it is)."""
        if isinstance(self.priority, bool) or not isinstance(self.priority, int):
            return f"thread_priority: must be an integer, got {self.priority!r}"
        if self.priority != 0 and not PRIORITY_MIN <= self.priority <= PRIORITY_MAX:
            return f"thread_priority: must be 0 (off) or in [{PRIORITY_MIN}, {PRIORITY_MAX}], got {self.priority}"
        reason = cpus_reason(self.cpus)
        return f"cpu_affinity: {reason}" if reason else ""

    @property
    def enabled(self) -> bool:
        return bool(self.priority or self.cpus or self.lock_memory)

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> RealtimeConfig:
        """From the ROS parameters ``thread_priority``, ``cpu_affinity`` ([-1], [] or unset:
        every CPU) and ``lock_memory``; ValueError naming the parameter."""
        return cls(
            priority=values.get("thread_priority", 0),
            cpus=parse_cpus(values.get("cpu_affinity")),
            lock_memory=bool(values.get("lock_memory", False)),
        )

    def describe(self) -> str:
        sched = f"SCHED_FIFO {self.priority}" if self.priority else "SCHED_OTHER"
        cpus = ",".join(map(str, self.cpus)) if self.cpus else "all"
        return f"{sched}, CPUs {cpus}, memory {'locked' if self.lock_memory else 'not locked'}"


def parse_cpus(value: Any) -> tuple[int, ...]:
    """``cpu_affinity`` as a tuple of CPUs: None, [] and [-1] mean every CPU (())."""
    if value is None:
        return ()
    cpus = tuple(value)
    return () if cpus in ((), ALL_CPUS) else cpus


def cpus_reason(cpus: Any) -> str:
    """Why ``cpus`` is not a set of CPUs of this machine ("" when it is)."""
    if cpus is None:
        return ""
    try:
        cpus = tuple(cpus)
    except TypeError:
        return f"must be a list of CPU numbers, got {cpus!r}"
    if cpus in ((), ALL_CPUS):
        return ""
    n = cpu_count()
    if any(isinstance(c, bool) or not isinstance(c, int) for c in cpus):
        return f"must be CPU numbers, got {list(cpus)!r}"
    bad = [c for c in cpus if not 0 <= c < n]
    if bad:
        return f"this machine has CPUs 0..{n - 1} ([-1]: all), got {list(cpus)!r}"
    if len(set(cpus)) != len(cpus):
        return f"a CPU listed twice in {list(cpus)!r}"
    return ""


@dataclass(frozen=True)
class ThreadState:
    """The scheduling of one thread and the process's locked memory, as the OS reports them."""

    policy: str
    priority: int
    cpus: tuple[int, ...]
    locked_kb: int

    def describe(self) -> str:
        sched = f"SCHED_{self.policy}" + (f" {self.priority}" if self.priority else "")
        return f"{sched}, CPUs {','.join(map(str, self.cpus))}, {self.locked_kb} kB locked"


def in_force(tid: int = 0) -> ThreadState:
    """What is in force for thread ``tid`` (0: the calling thread)."""
    policy = os.sched_getscheduler(tid)
    return ThreadState(
        policy=POLICIES.get(policy, str(policy)),
        priority=os.sched_getparam(tid).sched_priority,
        cpus=tuple(sorted(os.sched_getaffinity(tid))),
        locked_kb=locked_kb(),
    )


def locked_kb() -> int:
    """The process's locked memory (``VmLck`` of /proc/self/status) [kB]; 0 where unknown."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmLck:"):
                return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return 0


def threads(pid: int | str = "self") -> list[tuple[int, str, str, int]]:
    """Every thread of process ``pid`` (this one by default): (tid, name, policy, priority), by tid."""
    rows = []
    for entry in sorted(Path(f"/proc/{pid}/task").iterdir(), key=lambda p: int(p.name)):
        tid = int(entry.name)
        try:
            name = (entry / "comm").read_text().strip()
            policy = os.sched_getscheduler(tid)
            priority = os.sched_getparam(tid).sched_priority
        except OSError:  # the thread ended meanwhile
            continue
        rows.append((tid, name, POLICIES.get(policy, str(policy)), priority))
    return rows


def batch_other_threads() -> list[str]:
    """Every other thread of this process that runs SCHED_OTHER now (the middleware's, a side
    executor's) to SCHED_BATCH; the names of the threads moved. A batch thread keeps its fair
    share of the CPU, but its wake-up never preempts a thread that is running (Linux's fair
    scheduler: batch tasks are preempted and placed by the tick only), so the DDS threads that
    wake for the recorder feed's acknowledgements, parameter and service traffic no longer take
    the loop's CPU in the middle of a sample. Threads the caller creates later inherit the
    caller's policy; real-time threads are left as they are; needs no privilege. Linux only
    (elsewhere nothing is moved)."""
    return _to_batch(lambda tid: True)


def batch_threads_since(known: set[int]) -> list[str]:
    """The threads this process started since ``known`` (thread ids, :func:`thread_ids`) that run
    SCHED_OTHER, to SCHED_BATCH (:func:`batch_other_threads`); the names of the threads moved.
    For the EventsExecutor's timer thread, which starts when the executor first spins and
    inherits the loop's policy: at SCHED_OTHER its wake-ups (about three per tick of the loop's
    timer, two of them while the tick's callback runs) preempted the loop thread twice a sample."""
    return _to_batch(lambda tid: tid not in known)


def thread_ids() -> set[int]:
    """The ids of this process's threads now (Linux; elsewhere empty)."""
    try:
        return {int(p.name) for p in Path("/proc/self/task").iterdir()}
    except OSError:
        return set()


def _to_batch(chosen) -> list[str]:
    batch = getattr(os, "SCHED_BATCH", None)
    if batch is None or not Path("/proc/self/task").is_dir():
        return []
    me = threading.get_native_id()
    moved = []
    for tid, name, policy, _priority in threads():
        if tid == me or policy != "OTHER" or not chosen(tid):
            continue
        try:
            os.sched_setscheduler(tid, batch, os.sched_param(0))
        except OSError:  # ended meanwhile
            continue
        moved.append(name)
    return moved


def _refused(what: str, exc: OSError, hint: str) -> str:
    name = errno.errorcode.get(exc.errno or 0, str(exc.errno))
    return f"{what} refused by the OS ({name}: {exc.strerror or exc}); {hint}"


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(None, use_errno=True)


def _lock_memory() -> str:
    if not sys.platform.startswith("linux"):
        return "lock_memory is supported on Linux only; memory stays pageable"
    if _libc().mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        exc = OSError(err, os.strerror(err))
        return _refused("mlockall", exc, "needs CAP_IPC_LOCK or a larger 'ulimit -l'; memory stays pageable")
    return ""


def _pin(cpus: tuple[int, ...]) -> str:
    try:
        os.sched_setaffinity(0, cpus)
    except OSError as exc:
        return _refused(f"cpu_affinity {list(cpus)}", exc, "the loop runs on the CPUs it had")
    got = tuple(sorted(os.sched_getaffinity(0)))
    if got != tuple(sorted(cpus)):  # a cpuset allows only part of them
        return f"cpu_affinity {list(cpus)} gave CPUs {list(got)} (cgroup cpuset)"
    return ""


def _sched_fifo(priority: int) -> str:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        hint = "needs CAP_SYS_NICE or 'ulimit -r', and an RT budget in the cgroup; the loop runs SCHED_OTHER"
        return _refused(f"SCHED_FIFO priority {priority}", exc, hint)
    return ""


def apply(config: RealtimeConfig) -> list[str]:
    """Apply ``config`` to the calling thread (memory: to the process); the warnings, one per
    setting the OS refused (empty when everything is in force). Never raises for a refusal."""
    warnings = []
    if config.lock_memory:
        warnings.append(_lock_memory())
    if config.cpus:
        warnings.append(_pin(config.cpus))
    if config.priority:
        warnings.append(_sched_fifo(config.priority))
    return [w for w in warnings if w]


def name_thread(name: str) -> None:
    """Give the calling thread an OS name (``/proc/self/task/*/comm``, ``top -H``, ``ps -L``;
    at most 15 bytes): which thread is which when checking what :func:`threads` reports.
    Linux only, best effort. Not for the main thread (its name is the process's)."""
    if sys.platform.startswith("linux"):
        try:
            _libc().prctl(PR_SET_NAME, name.encode()[:15], 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no prctl in this libc
            pass
