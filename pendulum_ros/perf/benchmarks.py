"""Loop-performance figures of ``python -m pendulum_ros bench`` (pure: no rclpy).

:class:`LoopTimer` measures, per sample of a periodic loop, the time from the
moment sample k is published to the moment the answer to it comes back
(sensor-to-command latency), whether that answer arrived before the next
period started (on time), and the period-to-period jitter of the loop's own
timer (an interval over :data:`~.loopstats.OVERRUN_FACTOR` periods is an
overrun, the rule of the nodes' :class:`~.loopstats.LoopStats`). It knows
nothing about ROS: the node calls ``tick()``, ``published()`` and ``replied()``
with ``time.perf_counter()`` readings. Storage is preallocated, so the hot path
only writes floats into lists.

Answers carry no sample number (``command`` is a bare Float64), so the n-th
answer is paired with the n-th sample. To make that exact, the timer runs in
phases: ``warmup`` (until the loop answers, then ``warmup`` seconds more),
``drain`` (the loop's ticks are skipped until nothing has come back for
``quiet`` seconds: the pipeline is empty), ``measure`` (``window`` seconds),
``done``. Reliable in-order delivery keeps the pairing from then on; a lost
answer would shift it by one sample and show up as ``missed`` > 0.

The rest of the module is the report: the machine, medians over runs,
targets, the table (the processes and their CPU: :mod:`.processes`).
"""

from __future__ import annotations

import math
import os
import platform
from dataclasses import dataclass
from typing import Callable, Iterable, Mapping, Sequence

from .loopstats import OVERRUN_FACTOR

WARMUP, DRAIN, MEASURE, DONE = "warmup", "drain", "measure", "done"
#: lines a measuring process prints for the harness: window start / end, and its result as JSON
START, END, RESULT = "BENCH_WINDOW_START", "BENCH_WINDOW_END", "BENCH_RESULT "


class LoopTimer:
    """Per-sample latency and timing of one periodic loop (see the module docstring).

    Parameters
    ----------
    period : the loop's sample period [s]
    window : length of the measurement [s]
    warmup : time the loop runs after its first answer before the measurement [s]
    quiet : the drain ends when no answer came for this long [s]
    max_wait : give up waiting for a first answer after this long [s] (``failed``)
    on_phase : called with the new phase name when the phase changes
    """

    def __init__(
        self,
        period: float,
        window: float,
        warmup: float = 1.0,
        quiet: float = 0.02,
        max_wait: float = 120.0,
        on_phase: Callable[[str], None] | None = None,
    ) -> None:
        self.period = period
        self.window = window
        self.warmup = warmup
        self.quiet = quiet
        self.max_wait = max_wait
        self.on_phase = on_phase
        n = int(math.ceil(window / period * 1.2)) + 100
        self.capacity = n
        self.t_pub = [0.0] * n
        self.latency = [0.0] * n
        self.t_tick = [0.0] * n
        self.n_pub = 0
        self.n_reply = 0
        self.n_tick = 0
        self.late = 0
        self.extra = 0  # answers without a published sample (should stay 0)
        self.phase = WARMUP
        self.failed = False
        self._t0: float | None = None
        self._first_reply: float | None = None
        self._last_reply = -math.inf
        self._phase_t = 0.0
        self.t_start = math.nan
        self.t_end = math.nan

    def _enter(self, phase: str, now: float) -> None:
        self.phase = phase
        self._phase_t = now
        if phase == MEASURE:
            self.t_start = now
        elif phase == DONE:
            self.t_end = now
        if self.on_phase is not None:
            self.on_phase(phase)

    def tick(self, now: float) -> bool:
        """At the start of a period: True if the loop should run it (False while draining / done)."""
        ph = self.phase
        if ph == MEASURE:
            if now - self.t_start >= self.window:
                self._enter(DONE, now)
                return False
            i = self.n_tick
            if i < self.capacity:
                self.t_tick[i] = now
                self.n_tick = i + 1
            return True
        if ph == WARMUP:
            if self._t0 is None:
                self._t0 = now
            if self._first_reply is not None and now - self._first_reply >= self.warmup:
                self._enter(DRAIN, now)
                return False
            if self._first_reply is None and now - self._t0 > self.max_wait:
                self.failed = True
                self._enter(DONE, now)
                return False
            return True
        if ph == DRAIN:
            if now - self._last_reply >= self.quiet and now - self._phase_t >= self.quiet:
                self._enter(MEASURE, now)
                return self.tick(now)
            return False
        return False

    def hold_warmup(self) -> None:
        """Not ready yet (e.g. a subscriber has not matched): the warm-up starts again at the next answer."""
        if self.phase == WARMUP:
            self._first_reply = None

    def published(self, now: float) -> None:
        """Sample k left the loop's source (call before publishing it)."""
        if self.phase == MEASURE:
            i = self.n_pub
            if i < self.capacity:
                self.t_pub[i] = now
                self.n_pub = i + 1

    def replied(self, now: float) -> None:
        """The answer to the oldest unanswered sample arrived."""
        ph = self.phase
        if ph == MEASURE:
            i = self.n_reply
            if i < self.n_pub:
                self.latency[i] = now - self.t_pub[i]
                if self.n_pub > i + 1:
                    self.late += 1  # the next period had started: it ran with the previous answer
                self.n_reply = i + 1
            else:
                self.extra += 1
        elif ph != DONE:
            self._last_reply = now
            if self._first_reply is None:
                self._first_reply = now

    @property
    def done(self) -> bool:
        return self.phase == DONE

    def summary(self) -> dict[str, float]:
        """Latency percentiles [ms], on-time fraction [%], late/missed answers, timer overruns."""
        lat = sorted(self.latency[: self.n_reply])
        n = self.n_pub
        intervals = [b - a for a, b in zip(self.t_tick[: self.n_tick - 1], self.t_tick[1 : self.n_tick])]
        overruns = sum(1 for d in intervals if d > OVERRUN_FACTOR * self.period)
        jitter = sorted(abs(d - self.period) for d in intervals)
        on_time = self.n_reply - self.late
        return {
            "samples": float(n),
            "latency_p50_ms": percentile(lat, 50) * 1e3,
            "latency_p99_ms": percentile(lat, 99) * 1e3,
            "latency_max_ms": (lat[-1] if lat else math.nan) * 1e3,
            "on_time_pct": 100.0 * on_time / n if n else math.nan,
            "late": float(self.late),
            "missed": float(n - self.n_reply),
            "timer_overruns": float(overruns),
            "tick_jitter_p99_ms": percentile(jitter, 99) * 1e3,
            "window_s": self.t_end - self.t_start,
            "failed": float(self.failed),
        }


def percentile(sorted_values: Sequence[float], q: float) -> float:
    """Nearest-rank percentile of already sorted values (NaN if empty)."""
    if not sorted_values:
        return math.nan
    k = max(0, min(len(sorted_values) - 1, int(math.ceil(q / 100.0 * len(sorted_values))) - 1))
    return float(sorted_values[k])


def median(values: Iterable[float]) -> float:
    v = sorted(x for x in values if x is not None and math.isfinite(x))
    if not v:
        return math.nan
    m = len(v) // 2
    return v[m] if len(v) % 2 else 0.5 * (v[m - 1] + v[m])


# ---------------------------------------------------------------------------- machine


def machine() -> dict[str, object]:
    """CPU model, cores, memory, kernel, Python and load of this machine."""
    model = ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    mem_kb = 0
    try:
        with open("/proc/meminfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("MemTotal:"):
                    mem_kb = int(line.split()[1])
    except OSError:
        pass
    return {
        "cpu": model or platform.processor(),
        "nproc": os.cpu_count(),
        "memory_gib": round(mem_kb / 1024 / 1024, 1),
        "kernel": platform.release(),
        "python": platform.python_version(),
        "loadavg": list(os.getloadavg()),
    }


# ---------------------------------------------------------------------------- figures, targets, table


@dataclass(frozen=True)
class Figure:
    """One line of the table: JSON key, label, unit, and the target (op, value) if there is one."""

    key: str
    label: str
    unit: str
    target: tuple[str, float] | None = None

    def meets(self, value: float) -> bool | None:
        if self.target is None or not math.isfinite(value):
            return None
        op, ref = self.target
        return value <= ref if op == "<=" else value >= ref if op == ">=" else value == ref


def _latency_figures(prefix: str, label: str, targets: Mapping[str, tuple[str, float]]) -> list[Figure]:
    rows = [
        ("latency_p50_ms", "latency p50", "ms"),
        ("latency_p99_ms", "latency p99", "ms"),
        ("latency_max_ms", "latency max", "ms"),
        ("on_time_pct", "periods on time", "%"),
        ("late", "late answers", "samples"),
        ("missed", "missed answers", "samples"),
        ("timer_overruns", f"timer overruns (>{OVERRUN_FACTOR:g} T)", "ticks"),
        ("cpu_pct", "CPU", "% core"),
    ]
    return [Figure(f"{prefix}.{k}", f"{label}: {name}", unit, targets.get(k)) for k, name, unit in rows]


@dataclass(frozen=True)
class _RigTargets:
    """The targets of one rig (issue 12's; issue 7's where issue 12 sets none, see :func:`_targets`)."""

    realtime: Mapping[str, tuple[str, float]]  # composed graph, real time, no recording: figure -> target
    p50_over_floor: tuple[str, float] | None
    recording: Mapping[str, tuple[str, float]]  # composed graph, real time, recording on
    recording_p50_over_floor: tuple[str, float] | None
    multiproc: Mapping[str, tuple[str, float]]  # the graph in five processes
    lockstep_rtf: tuple[str, float] | None
    core_rtf: tuple[str, float] | None


def _targets(rig: str) -> _RigTargets:
    """Issue 12 ("real time with headroom"), per rig. Kept from issue 7 where issue 12 sets none:
    the linear composed graph without recording (latency p50 <= 0.3 ms, p99 <= 1 ms, >= 99.5 % on
    time, p50 <= 3x the floor; issue 12 sets its CPU, <= 25 %), the rotary composed graph without
    recording (p99 <= 1 ms, >= 99.9 % on time, CPU <= 15 %) and zero lockstep timeouts."""
    if rig == "linear":
        rt = {
            "latency_p50_ms": ("<=", 0.3),  # issue 7
            "latency_p99_ms": ("<=", 1.0),  # issue 7
            "on_time_pct": (">=", 99.5),  # issue 7
            "cpu_pct": ("<=", 25.0),  # issue 12
        }
        rec = {"latency_p99_ms": ("<=", 0.5), "on_time_pct": (">=", 99.9), "cpu_pct": ("<=", 40.0)}
        return _RigTargets(rt, ("<=", 3.0), rec, ("<=", 2.5), {}, (">=", 8.0), (">=", 60.0))
    rt = {"latency_p99_ms": ("<=", 1.0), "on_time_pct": (">=", 99.9), "cpu_pct": ("<=", 15.0)}  # issue 7
    rec = {"on_time_pct": (">=", 99.99), "cpu_pct": ("<=", 8.0)}
    multi = {"on_time_pct": (">=", 99.9), "cpu_pct": ("<=", 30.0)}
    return _RigTargets(rt, None, rec, None, multi, (">=", 40.0), (">=", 300.0))


def _realtime_figures(p: str, tg: _RigTargets) -> list[Figure]:
    """Floors, the composed graph (recording off and on) and the five-process graph of rig ``p``, in real time."""
    out = _latency_figures(f"{p}.pingpong", f"{p} ping-pong floor (1 process)", {})
    out += _latency_figures(f"{p}.pingpong2", f"{p} ping-pong floor (2 processes)", {})
    out += _latency_figures(f"{p}.composed", f"{p} composed graph, real time", tg.realtime)
    out.append(
        Figure(
            f"{p}.composed.p50_over_floor",
            f"{p} composed graph, real time: latency p50 / floor p50",
            "x",
            tg.p50_over_floor,
        )
    )
    head = f"{p} composed graph, real time, recording on"
    out += _latency_figures(f"{p}.composed_rec", head, tg.recording)
    out[-1] = Figure(out[-1].key, f"{head}: CPU (graph + descendants)", "% core", out[-1].target)
    out += [
        Figure(
            f"{p}.composed_rec.p50_over_floor", f"{head}: latency p50 / floor p50", "x", tg.recording_p50_over_floor
        ),
        Figure(f"{p}.composed_rec.lost", f"{head}: recorder's messages lost", "msgs", ("==", 0.0)),
        Figure(f"{p}.composed_rec.recorder_cpu_pct", f"{head}: its recorder process's CPU (descendants)", "% core"),
        Figure(f"{p}.composed_rec.processes", f"{head}: processes (graph and descendants)", ""),
    ]
    out += _latency_figures(f"{p}.multiproc", f"{p} graph in 5 processes, real time", tg.multiproc)
    out.append(
        Figure(
            f"{p}.multiproc.p50_over_floor",
            f"{p} graph in 5 processes, real time: latency p50 / 2-process floor p50",
            "x",
        )
    )
    return out


def _lockstep_figures(p: str, tg: _RigTargets) -> list[Figure]:
    """The lockstep composed graph and the pure core of rig ``p``."""
    return [
        Figure(f"{p}.lockstep.wall_s", f"{p} lockstep composed graph: wall time of the experiment", "s"),
        Figure(f"{p}.lockstep.rtf", f"{p} lockstep composed graph: real-time factor", "x", tg.lockstep_rtf),
        Figure(f"{p}.lockstep.us_per_sample", f"{p} lockstep composed graph: wall per sample", "us"),
        Figure(f"{p}.lockstep.timeouts", f"{p} lockstep composed graph: lockstep timeouts", "", ("==", 0.0)),
        Figure(f"{p}.lockstep.cpu_pct", f"{p} lockstep composed graph: CPU", "% core"),
        Figure(f"{p}.lockstep.process_wall_s", f"{p} lockstep composed graph: process wall incl. start-up", "s"),
        Figure(f"{p}.core.wall_s", f"{p} pure-core simulate: wall time of the experiment", "s"),
        Figure(f"{p}.core.rtf", f"{p} pure-core simulate: real-time factor", "x", tg.core_rtf),
        Figure(f"{p}.core.us_per_sample", f"{p} pure-core simulate: wall per sample", "us"),
        Figure(f"{p}.lockstep.core_over_graph", f"{p} lockstep: graph wall / core wall", "x"),
    ]


def _recorder_figures() -> list[Figure]:
    """The recorder process beside the composed linear graph at 1 kHz (about 9,000 messages per second)."""
    head = "recorder (own process) at 1 kHz"
    return [
        Figure("recorder.lost", f"{head}, all topics: messages lost (sequence gaps)", "msgs", ("==", 0.0)),
        Figure(
            "recorder.missing_joint_states",
            f"{head}: window's joint_states published - recorded",
            "msgs",
            ("==", 0.0),
        ),
        Figure("recorder.messages_per_s", f"{head}: messages written per second", "msg/s"),
        Figure("recorder.drain_after_graph_s", f"{head}: still writing after the graph ended", "s"),
        Figure("recorder.cpu_pct", f"{head}: recorder CPU", "% core", ("<=", 12.0)),
        Figure("recorder.graph_cpu_pct", f"{head}: graph process CPU", "% core"),
    ]


def _recorded_run_figures(n: int) -> list[Figure]:
    """N recorded real-time linear runs as users start them (:mod:`.recorded`)."""
    from .loopstats import LATE_KINDS

    head = "recorded real-time linear runs"
    causes = [
        ("never_balanced", "never balanced"),
        ("fell", "fallen/fault after balance"),
        ("upright_error", "|phi - pi| at the end"),
        ("watchdog", "watchdog trips"),
        ("late", "late answers"),
        ("other", "killed, exit, bag, losses, e-stop"),
    ]
    return [
        Figure("recorded_runs.runs", f"{head}: runs", "runs"),
        Figure("recorded_runs.balanced", f"{head}: balanced", "runs", ("==", float(n))),
        *[Figure(f"recorded_runs.{k}", f"{head}: failed by {text}", "runs") for k, text in causes],
        Figure("recorded_runs.late_answers", f"{head}: late answers, all runs", "samples"),
        *[Figure(f"recorded_runs.late_{k}", f"{head}: ... of them {k}", "samples") for k in LATE_KINDS],
        Figure("recorded_runs.wall_per_run_s", f"{head}: wall per run incl. start-up", "s"),
    ]


#: the issue's target: 20 of 20 recorded real-time linear runs balanced
RECORDED_RUNS = 20


def figures(rigs: Sequence[str], recorder: bool = True, recorded_runs: int = RECORDED_RUNS) -> list[Figure]:
    """Every figure the harness produces, in table order, with the targets (:func:`_targets`);
    the recorded runs' target is all ``recorded_runs`` of them balanced."""
    out: list[Figure] = []
    for rig in rigs:
        tg = _targets(rig)
        out += _realtime_figures(rig, tg) + _lockstep_figures(rig, tg)
    if recorder:
        out += _recorder_figures() + _recorded_run_figures(recorded_runs)
    return out


def _fmt(v: float) -> str:
    if not math.isfinite(v):
        return "nan"
    a = abs(v)
    if a == 0 or a >= 1000:
        return f"{v:.0f}"
    if a >= 100:
        return f"{v:.1f}"
    if a >= 1:
        return f"{v:.2f}"
    return f"{v:.3f}"


def table(figs: Sequence[Figure], runs: Sequence[Mapping[str, float]], load: Mapping[str, float]) -> str:
    """Median over runs, min..max, target and verdict, the median 1-min load during the figure."""
    med = {f.key: median(r.get(f.key, math.nan) for r in runs) for f in figs}
    label_w = max(len(f.label) for f in figs)
    head = f"{'figure':<{label_w}}  {'unit':<7} {'median':>9} {'min..max':>17}  {'target':>9}  {'ok':<4} load1"
    lines = [head, "-" * len(head)]
    for f in figs:
        vals = [r.get(f.key, math.nan) for r in runs]
        finite = [v for v in vals if math.isfinite(v)]
        rng = f"{_fmt(min(finite))}..{_fmt(max(finite))}" if len(finite) > 1 else ""
        tgt = f"{f.target[0]} {_fmt(f.target[1])}" if f.target else ""
        ok = f.meets(med[f.key])
        verdict = "" if ok is None else "yes" if ok else "MISS"
        group = f.key.rsplit(".", 1)[0]
        ld = load.get(group, math.nan)
        lines.append(
            f"{f.label:<{label_w}}  {f.unit:<7} {_fmt(med[f.key]):>9} {rng:>17}  {tgt:>9}  {verdict:<4} {_fmt(ld)}"
        )
    return "\n".join(lines)
