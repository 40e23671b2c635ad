"""The composed graph's recorder as a process of its own (``record:=DIR``, the default).

In the graph's process the recorder shared the loop's GIL (87 % of a core at 9,000 msg/s on a
side thread). Here it is ``python -m pendulum_ros recorder`` with the graph's own ROS arguments
(namespace, remaps, ``--params-file``, ``-p``) plus ``record:=DIR``, so it records the same
topics under the same names. It runs at a lower priority than the loop: SCHED_BATCH (its
wake-ups never preempt the loop; also when the graph runs under a real-time policy) and
niceness ``NICENESS``; in its own process group
(a Ctrl-C in the terminal reaches only the graph, which stops the recorder after its last
message), with the parent-death signal SIGINT (a killed graph still leaves a closed bag).
Its output goes to the graph's stdout/stderr.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from typing import Callable, Sequence

from .. import topics

#: The recorder's niceness (the loop keeps 0 or a real-time policy)
NICENESS = 10
#: After SIGINT, the recorder drains (up to 3 s) and closes the bag; SIGKILL after this [s]
STOP_GRACE = 20.0
#: How long the graph waits for the recorder's subscriptions to be discovered [s]
START_TIMEOUT = 120.0
_PR_SET_PDEATHSIG = 1


def _lower_priority() -> None:  # pragma: no cover - runs in the child between fork and exec
    try:
        # batch: its wake-ups (a feed message each 50 ms) never preempt the loop (realtime.batch_other_threads)
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
    except (OSError, AttributeError):
        pass
    try:
        os.nice(NICENESS)
    except OSError:
        pass
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGINT))
    except (OSError, AttributeError):
        pass


#: The recorder's exit status when it refuses its bag at the start (exists, read-only, too little
#: space, a bad parameter): it has said why in one line
REFUSED = 2


class RecorderRefused(RuntimeError):
    """The recorder refused to start (its one line is on stderr); ``status``: its exit status."""

    def __init__(self, status: int) -> None:
        super().__init__(f"the recorder exited with status {status} before the run")
        self.status = status


class SideProcess:
    """``python -m pendulum_ros EXECUTABLE`` beside the composed graph (the recorder, the
    visualizer) with the graph's ROS arguments plus ``extra`` ones, below the loop's priority,
    in its own process group, SIGINT when the graph dies (:func:`_lower_priority`)."""

    def __init__(self, executable: str, ros_args: Sequence[str], *extra: str) -> None:
        self.command = [sys.executable, "-m", "pendulum_ros", executable, *ros_args, "--ros-args", *extra]
        self.p = subprocess.Popen(self.command, preexec_fn=_lower_priority, process_group=0)

    def exited(self) -> int | None:
        """The exit status if it has ended."""
        return self.p.poll()

    def end(self, grace: float) -> bool:
        """SIGINT (it finishes its work and exits), SIGKILL after ``grace`` s; False if it had to be killed."""
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGINT)
            try:
                self.p.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(timeout=10)
                return False
        return True


class RecorderProcess(SideProcess):
    """``python -m pendulum_ros recorder`` beside the composed graph."""

    def __init__(self, ros_args: Sequence[str], record: str, feed: bool = False) -> None:
        # feed: the graph's messages come in its recorder feed (nodes/feed.py)
        super().__init__("recorder", ros_args, "-p", f"record:={record}", "-p", f"feed:={str(feed).lower()}")

    def wait_discovered(self, node, timeout: float = START_TIMEOUT) -> None:
        """Until ``node`` sees the recorder's ``joint_states`` reader in the graph (discovery), so
        the driver created next is matched to it from its first sample; RuntimeError if the
        recorder ended (its error is on stderr) or did not appear in ``timeout`` s."""
        end = time.monotonic() + timeout
        ns = node.get_namespace()
        while time.monotonic() < end:
            if self.exited() is not None:
                if self.p.returncode == REFUSED:
                    raise RecorderRefused(REFUSED)
                raise RuntimeError(f"the recorder exited with status {self.p.returncode} before the run")
            infos = node.get_subscriptions_info_by_topic(node.resolve_topic_name(topics.JOINT_STATES))
            if any(i.node_name == "recorder" and i.node_namespace == ns for i in infos):
                return
            time.sleep(0.02)
        raise RuntimeError(f"the recorder did not appear within {timeout:g} s")

    def stop(self, grace: float = STOP_GRACE, say: Callable[[str], None] | None = None, quiet: bool = False) -> int:
        """SIGINT (it drains and closes the bag), SIGKILL after ``grace`` s; its exit status
        (said unless 0 or ``quiet``: the caller reported it already)."""
        say = say or (lambda text: print(text, file=sys.stderr))
        if not self.end(grace):
            say(f"error: the recorder did not close its bag within {grace:g} s: killed (recover the bag)")
        rc = self.p.returncode
        if rc != 0 and not quiet:
            say(f"error: the recorder exited with status {rc}")
        return rc
