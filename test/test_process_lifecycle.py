"""A process of the package ends in bounded time after its run, whatever the middleware's
teardown does (common.teardown_deadline): the motor is at u = 0 and the bag closed before it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

STALLS = {
    # a teardown blocked with the GIL released (a wait in the middleware): the Python timer ends it
    "waiting": ("time.sleep(60)", 0),
    # one that holds the GIL (C code that never lets go): faulthandler's C thread ends it, exit 1
    "holding the GIL": ("re.match(r'(a+)+$', 'a' * 40 + 'b')", 1),
}


@pytest.mark.parametrize("stall", STALLS, ids=list(STALLS))
def test_a_stuck_teardown_ends_the_process_with_its_stacks(stall) -> None:
    body, code = STALLS[stall]
    script = (
        "import re, time\n"
        "from pendulum_ros.nodes.common import teardown_deadline\n"
        "with teardown_deadline(0, deadline=0.5, hard=1.0):\n"
        f"    {body}\n"
    )
    t = time.monotonic()
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    took = time.monotonic() - t
    assert done.returncode == code, done.stderr
    assert "most recent call first" in done.stderr and "<string>" in done.stderr, done.stderr
    assert took < 30, took
    if code == 0:
        assert "the ROS teardown did not end within 0.5 s" in done.stderr, done.stderr


def test_a_teardown_in_time_leaves_no_trace() -> None:
    script = (
        "import time\n"
        "from pendulum_ros.nodes.common import teardown_deadline\n"
        "with teardown_deadline(3, deadline=0.5, hard=0.5):\n"
        "    pass\n"
        "time.sleep(1.5)\n"
        "print('after')\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert (done.returncode, done.stdout.strip(), done.stderr) == (0, "after", "")


def test_a_crash_in_c_code_prints_the_python_stacks() -> None:
    """A process of the package that dies of SIGSEGV (a fault in rclpy's or the middleware's C
    code) names where it was: every executable and ROS process calls ``enable_stack_dumps``."""
    script = (
        "import ctypes\n"
        "from pendulum_ros.__main__ import enable_stack_dumps\n"
        "enable_stack_dumps()\n"
        "def crash_here():\n"
        "    ctypes.string_at(0)\n"
        "crash_here()\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONFAULTHANDLER"}  # the package's own doing
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, env=env)
    assert done.returncode == -signal.SIGSEGV, (done.returncode, done.stderr)
    assert "Segmentation fault" in done.stderr and "crash_here" in done.stderr, done.stderr
