"""scripts/loop_preemptors.py names what ran on the loop thread's CPU while the loop waited for it
(msg_docs/realtime.md quotes its output), from ``perf sched timehist`` lines."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "loop_preemptors.py"

HEADER = """           time    cpu  task name                       wait time  sch delay   run time
                        [tid/pid]                          (msec)     (msec)     (msec)
--------------- ------  ------------------------------  ---------  ---------  ---------
"""
# the loop (python[100]) ran on cpu 1 till 10.0000; the recorder (python[200]) and a kernel thread
# ran there from 10.0010 to 10.0030; the loop, woken at 10.0010, got the CPU back at 10.0030 and
# ran 0.2 ms (sch delay 2.0 ms); on cpu 0 a thread of the recorder ran meanwhile (not the loop's CPU)
LINES = """   10.000000 [0001]  python[100]                         0.000      0.010      0.300
   10.002500 [0001]  python[200]                         1.000      0.000      1.500
   10.002900 [0000]  dds.ev.0[201/200]                   0.000      0.000      0.100
   10.003000 [0001]  kdamond.0[343]                      0.000      0.000      0.500
   10.003200 [0001]  python[100]                         0.000      2.000      0.200
   10.004200 [0001]  python[100]                         0.500      0.100      0.300
"""


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=60)


def test_an_episode_names_what_ran_on_the_loops_cpu(tmp_path) -> None:
    f = tmp_path / "timehist.txt"
    f.write_text(HEADER + LINES)
    out = run(str(f), "--tids", "python[100]")
    assert out.returncode == 0, out.stderr
    assert (
        "python[100] at 10.0030 s on cpu 1: waited 2.000 ms; meanwhile python[200] 1.500 ms, kdamond.0[343] 0.500 ms"
        in out.stdout
    )
    assert "episodes over 0.4 ms: 1;" in out.stdout  # the 0.1 ms delay is no episode
    assert "dds.ev.0" not in out.stdout  # it ran on the other CPU
    # without --tids: main threads named python with enough switches (the recorder has 1, the loop 3)
    auto = run(str(f), "--min-switches", "3")
    assert auto.returncode == 0 and "loop threads: python[100]\n" in auto.stdout
    none = run(str(f))  # no thread switches 10,000 times here
    assert none.returncode == 2 and "no loop thread found" in none.stderr
