"""Child processes with hard deadlines, for the bench harness and the multi-process tests (no ROS).

A :class:`ChildProcess` runs in its own session (so a signal reaches everything it
started), writes its output to a log file and is always ended by :meth:`ChildProcess.stop`:
SIGINT to the process group, SIGKILL after a grace period (a spinning rclpy process may
ignore SIGINT), then the same for whatever is left of its session (a descendant in a process
group of its own). With ``lines=True`` a reader thread also puts every output line, with its
arrival time, in a queue (the bench waits for its window markers there).
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable, Mapping, Sequence

CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def pendulum_ros_command(args: Sequence[str]) -> list[str]:
    """``python -m pendulum_ros ARGS`` with this interpreter."""
    return [sys.executable, "-m", "pendulum_ros", *args]


def process_cpu_seconds(pid: int) -> float:
    """User + system CPU time of a running process (all its threads) from /proc/<pid>/stat [s]."""
    with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
        text = fh.read()
    fields = text[text.rindex(")") + 2 :].split()  # after "pid (comm) "; fields[0] is the state
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def _read_text(path: str) -> str:
    with open(path, encoding="ascii") as fh:
        return fh.read()


def _listdir(path: str) -> list[str]:
    return os.listdir(path)


def child_pids(
    pid: int, read: Callable[[str], str] = _read_text, listdir: Callable[[str], list[str]] = _listdir
) -> list[int]:
    """The children of ``pid``: from ``/proc/<pid>/task/*/children``, or (a kernel without
    ``CONFIG_PROC_CHILDREN``) by walking ``/proc`` for processes whose parent is ``pid``.
    ``read`` and ``listdir`` stand for the file system (tests give fakes)."""
    try:
        tasks = listdir(f"/proc/{pid}/task")
    except OSError:
        return []
    try:
        return sorted({int(c) for t in tasks for c in read(f"/proc/{pid}/task/{t}/children").split()})
    except FileNotFoundError:
        pass
    except OSError:
        return []
    return sorted(n for n, fields in _proc_stats(read, listdir) if int(fields[1]) == pid)


def process_tree(pid: int, children: Callable[[int], list[int]] = child_pids) -> list[int]:
    """``pid`` and all its descendants (breadth first)."""
    out, todo, seen = [], [pid], {pid}
    while todo:
        p = todo.pop(0)
        out.append(p)
        for c in children(p):
            if c not in seen:
                seen.add(c)
                todo.append(c)
    return out


def tree_cpu_seconds(pid: int, read: Callable[[str], str] = _read_text) -> float:
    """User + system CPU of one process plus that of its children it has waited for
    (``cutime`` + ``cstime``: the CPU of a descendant that ended stays in the tree) [s]."""
    text = read(f"/proc/{pid}/stat")
    f = text[text.rindex(")") + 2 :].split()
    return sum(int(v) for v in f[11:15]) / CLK_TCK


def tree_cpu_snapshot(
    pid: int,
    children: Callable[[int], list[int]] = child_pids,
    cpu: Callable[[int], float] = tree_cpu_seconds,
) -> dict[int, float]:
    """CPU seconds of ``pid`` and each descendant (:func:`tree_cpu_seconds`), by pid, now.

    :func:`tree_cpu_between` of two snapshots is the CPU the whole tree used in between:
    a process started in between counts from 0, one that ended and was waited for by a
    member of the tree is in its parent's ``cutime``/``cstime``. (Not counted: a descendant
    that ended without being waited for by the tree, e.g. one re-parented to init.)
    """
    out = {}
    for p in process_tree(pid, children):
        try:
            out[p] = cpu(p)
        except (OSError, ValueError):
            pass  # ended meanwhile: its CPU is its parent's once waited for
    return out


def tree_cpu_between(before: Mapping[int, float], after: Mapping[int, float]) -> float:
    """CPU seconds a process tree used between two :func:`tree_cpu_snapshot` (NaN if the root had gone)."""
    if not after or not before:
        return float("nan")
    return sum(after.values()) - sum(before.values())


def _proc_stats(read: Callable[[str], str], listdir: Callable[[str], list[str]]):
    """(pid, the fields of its ``/proc/<pid>/stat`` after "pid (comm) ": state, ppid, pgrp,
    session, ...) of every process now (one that ended meanwhile is left out)."""
    for name in listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            stat = read(f"/proc/{name}/stat")
        except OSError:
            continue
        yield int(name), stat[stat.rindex(")") + 2 :].split()  # a comm may hold ") "


def session_pids(
    sid: int, read: Callable[[str], str] = _read_text, listdir: Callable[[str], list[str]] = _listdir
) -> list[int]:
    """The live processes of session ``sid`` (``/proc/<pid>/stat``'s session field; zombies,
    which have ended and wait only to be reaped, are not counted). A process that made a process
    group of its own (``process_group=0``, the composed graph's recorder) stays in the session."""
    return sorted(n for n, fields in _proc_stats(read, listdir) if int(fields[3]) == sid and fields[0] not in "ZX")


def end_session(
    sid: int,
    grace: float,
    members: Callable[[int], list[int]] = session_pids,
    kill: Callable[[int, int], None] = os.kill,
    sleep: Callable[[float], None] = time.sleep,
    clock: Callable[[], float] = time.monotonic,
) -> list[int]:
    """After a session's leader ended: wait up to ``grace`` s for what is left of the session
    (a recorder that drains and closes its bag on its parent-death signal), then SIGKILL it;
    the pids that had to be killed."""
    end = clock() + grace
    left = members(sid)
    while left and clock() < end:
        sleep(0.05)
        left = members(sid)
    for pid in left:
        try:
            kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return left


def kill_on_parent_death() -> None:
    """In the child before exec: SIGKILL when the parent dies, however it dies (Linux prctl)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass


class ChildProcess:
    """A started process in its own session, its output in ``log``; always ended by ``stop()``.

    Parameters
    ----------
    command : the command line
    env : its environment
    log : file that receives its stdout and stderr
    name : a name for messages (default: the log file's stem)
    cwd : working directory (default: the caller's)
    lines : also queue each output line as ``(time.monotonic(), line)`` in ``self.lines``
    die_with_parent : the child gets SIGKILL when this process dies (``PR_SET_PDEATHSIG``)
    stacks : the child is one of the package's executables, which print their threads' Python
        stacks on SIGUSR1; a ``wait`` that times out asks for them first (in the log)
    """

    def __init__(
        self,
        command: Sequence[str],
        env: dict[str, str],
        log: Path,
        *,
        name: str | None = None,
        cwd: Path | None = None,
        lines: bool = False,
        die_with_parent: bool = False,
        stacks: bool = False,
    ) -> None:
        self.stacks = stacks
        self.name = name or Path(log).stem
        self.log_path = Path(log)
        self._log = open(self.log_path, "w")
        self.lines: queue.Queue[tuple[float, str]] = queue.Queue()
        self.t_start = time.monotonic()
        self.p = subprocess.Popen(
            list(command),
            cwd=cwd,
            env=env,
            stdout=subprocess.PIPE if lines else self._log,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1 if lines else -1,
            start_new_session=True,
            preexec_fn=kill_on_parent_death if die_with_parent else None,
        )
        self.thread: threading.Thread | None = None
        self.killed_after: list[int] = []  # pids of its session SIGKILLed after it ended (stop)
        self._session_ended = False
        if lines:
            self.thread = threading.Thread(target=self._read, daemon=True)
            self.thread.start()

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            self._log.write(line)
            self.lines.put((time.monotonic(), line.rstrip("\n")))
        self._log.flush()

    def running(self) -> bool:
        return self.p.poll() is None

    def wait(self, timeout: float) -> int | None:
        """The exit code, or None if the process still runs after ``timeout`` s (then, for one
        of the package's executables, its threads' stacks are in its log: where it is stuck)."""
        try:
            return self.p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.dump_stacks()
            return None

    def dump_stacks(self, settle: float = 0.5) -> None:
        """SIGUSR1 to a package executable (``__main__.STACKS_SIGNAL``): it writes each thread's
        Python stack to its stderr; ``settle`` s for that to reach the log."""
        if self.stacks and self.p.poll() is None:
            try:
                os.kill(self.p.pid, signal.SIGUSR1)
            except ProcessLookupError:
                return
            time.sleep(settle)

    def signal(self, sig: int) -> None:
        """``sig`` to the process group (nothing if the process has ended)."""
        if self.p.poll() is None:
            try:
                os.killpg(self.p.pid, sig)
            except ProcessLookupError:
                pass

    def stop(self, grace: float = 5.0) -> int | None:
        """SIGINT to the process group, SIGKILL after ``grace`` s; then whatever is left of its
        session (a process in a group of its own, e.g. the composed graph's recorder) gets up
        to ``grace`` s more and SIGKILL (``self.killed_after``: their pids); the exit code."""
        if self.p.poll() is None:
            self.signal(signal.SIGINT)
            if self.wait(grace) is None:
                self.signal(signal.SIGKILL)
                self.p.wait(timeout=10)
        if not self._session_ended:  # once: later, the leader's pid may belong to another session
            self._session_ended = True
            self.killed_after = end_session(self.p.pid, grace)
        if self.thread is not None:
            self.thread.join(timeout=5)
        self._log.close()
        return self.p.returncode

    def cpu(self) -> float:
        """CPU seconds of the process so far (NaN once it has gone)."""
        try:
            return process_cpu_seconds(self.p.pid)
        except (OSError, ValueError):
            return float("nan")

    def tree_cpu(self) -> dict[int, float]:
        """:func:`tree_cpu_snapshot` of the process and its descendants ({} once it has gone)."""
        if self.p.poll() is not None:
            return {}
        return tree_cpu_snapshot(self.p.pid)

    def output(self) -> str:
        """Everything it printed so far."""
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text()

    def tail(self, n: int = 15) -> str:
        """The last ``n`` lines of its output ('' if the log cannot be read)."""
        try:
            return "\n".join(self.output().splitlines()[-n:])
        except OSError:
            return ""
