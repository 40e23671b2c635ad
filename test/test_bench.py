"""The benchmark harness runs from one command and produces every figure (no timing assertions)."""

from __future__ import annotations

import json
import math

from graph_helpers import Proc, new_domain, ros_env

from pendulum_ros.perf.benchmarks import LoopTimer, figures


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
