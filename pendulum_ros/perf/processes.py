"""Child processes with hard deadlines, for the bench harness and the multi-process tests (no ROS).

A :class:`ChildProcess` runs in its own session (so a signal reaches everything it
started), writes its output to a log file and is always ended by :meth:`ChildProcess.stop`:
SIGINT to the process group, SIGKILL after a grace period (a spinning rclpy process may
ignore SIGINT). With ``lines=True`` a reader thread also puts every output line, with its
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
from typing import Sequence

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
    ) -> None:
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
        """The exit code, or None if the process still runs after ``timeout`` s."""
        try:
            return self.p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def signal(self, sig: int) -> None:
        """``sig`` to the process group (nothing if the process has ended)."""
        if self.p.poll() is None:
            try:
                os.killpg(self.p.pid, sig)
            except ProcessLookupError:
                pass

    def stop(self, grace: float = 5.0) -> int | None:
        """SIGINT to the process group, SIGKILL after ``grace`` s; the exit code."""
        if self.p.poll() is None:
            self.signal(signal.SIGINT)
            if self.wait(grace) is None:
                self.signal(signal.SIGKILL)
                self.p.wait(timeout=10)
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
