"""Fault injection against the running graph: killed and frozen nodes, an unplugged serial bridge,
fuzzed topics, bad parameters, a recorder stopped during a fault.

Every process runs in its own ROS domain on loopback with a hard deadline
(``graph_helpers``). Each pass criterion is read from recorded data (the bag,
the emulated bridge's log of applied u, exit codes) and the figures (reaction
in periods, inputs tried, messages lost) go to the end-of-run report.
"""

from __future__ import annotations

import contextlib
import math
import signal
import time

import numpy as np
import pytest
import yaml
from graph_helpers import (
    RECORDER_GRACE,
    Graph,
    Observer,
    balance_then_stop_lqr,
    start_driver,
    start_nodes,
    wait_for,
    wait_graph_connected,
)

from pendulum_ros.analysis.bag import read_bag, run_epoch
from pendulum_ros.params import load_system

LOCKSTEP = ["-p", "lockstep:=true"]
ROTARY = load_system("rotary")
DT = ROTARY.sample_period


def last_before_gap(stamps: np.ndarray, after: float) -> float:
    """The last stamp of a per-sample topic before its first gap (a missing sample) after ``after``."""
    s = np.sort(stamps[stamps >= after])
    gaps = np.where(np.diff(s) > 1.5 * DT)[0]
    return float(s[gaps[0]] if len(gaps) else s[-1])


def applied_u(bag) -> tuple[np.ndarray, np.ndarray]:
    """(run time k*dt of sample k, u the driver held over sample k) from the driver's joint_states
    (its stamps less the driver's epoch: real-time stamps carry the ROS clock, as the fault texts do not)."""
    js = bag["/joint_states"]
    mine = np.array([f != "fuzz" for f in js.fields["frame_id"]])
    return js.fields["stamp"][mine] - run_epoch(bag) - DT, js.fields["effort"][mine, 0]


def by_sample(stamps: np.ndarray, values: np.ndarray) -> dict[int, float]:
    return {int(round(s / DT)): float(v) for s, v in zip(stamps, values)}


# ------------------------------------------------------------------ controllers
@pytest.mark.timeout(300)
@pytest.mark.parametrize("how", ["SIGKILL", "SIGSTOP"])
def test_controller_killed_or_frozen_mid_balance(tmp_path, how, figure) -> None:
    bag_dir = tmp_path / "bag"
    common = ["--ros-args", "-p", "system:=rotary", *LOCKSTEP]
    with Graph(tmp_path) as g:
        procs = start_nodes(g, common, bag_dir, "-p", "controller_timeout:=0.5")
        with Observer(g.domain) as obs:
            balance_then_stop_lqr(g, obs, procs, common, getattr(signal, how))
            ok, text = obs.call("stop")
            assert ok
            ok, text = obs.call("start")
            assert not ok and "re-arm first" in text, text  # no swing-up after a fallback without a re-arm
            if how == "SIGSTOP":
                procs["lqr"].signal(signal.SIGCONT)
            start = len(obs.modes)
            wait_for(lambda: len(obs.modes) >= start + 2, 60, "a while after the fallback")
        assert procs["supervisor"].stop() == 0
        sup_out = procs["supervisor"].output()
        assert procs["recorder"].stop(RECORDER_GRACE) == 0
    bag = read_bag(bag_dir)
    modes = bag["/supervisor/mode"].fields["data"]
    lqr = bag["/lqr/command_stamped"]
    dyn = by_sample(
        bag["/dynamic/command_stamped"].fields["stamp"], bag["/dynamic/command_stamped"].fields["effort"][:, 0]
    )
    balance_t = bag["/supervisor/mode"].t[[m.startswith("balance") for m in modes].index(True)]
    last = last_before_gap(lqr.fields["stamp"], balance_t)
    k_last = int(round(last / DT))
    t, u = applied_u(bag)
    u_at = by_sample(t, u)
    # from 3 periods after the controller's last answer on, u is the fallback's output or 0
    first_fallback = next(k for k in range(k_last + 1, k_last + 50) if k in u_at and k in dyn and u_at[k] == dyn[k])
    # the recorder in its own process and the supervisor can disagree on the killed controller's
    # last answers (DDS delivers to each reader apart; seen in runs: one or the other missed the
    # last message in flight, and once a frozen lqr's last 2 answers reached the recorder but not
    # the supervisor): the reaction is counted from the supervisor's own view, in its log line
    # "fallback: lqr -> dynamic (last answer from lqr: sample t=T s)", which must be one of the
    # last answers in the bag (within the stale_samples that the fallback allows)
    seen = float(sup_out.split("last answer from lqr: sample t=")[1].split()[0])
    assert abs(int(round(seen / DT)) - k_last) <= 3, (seen, k_last * DT)
    k_last = int(round(seen / DT))
    reaction = first_fallback - k_last
    checked = [k for k in range(k_last + 4, k_last + 4 + int(1.0 / DT)) if k in u_at]
    assert len(checked) > 100
    assert all(u_at[k] == 0.0 or (k in dyn and u_at[k] == dyn[k]) for k in checked)
    assert reaction <= 3, reaction
    after = [m for m, tm in zip(modes, bag["/supervisor/mode"].t) if tm > last]
    assert not any(m.startswith("swingup") for m in after), after  # never swung up again
    assert any(m.startswith("balance dynamic") for m in after)
    figure(
        f"controller {how}: dynamic in charge {reaction} period(s) after lqr's last answer; "
        f"{len(checked)} samples after it checked, no swing-up without re-arm"
    )


# ------------------------------------------------------------------ estimator
@pytest.mark.timeout(300)
@pytest.mark.parametrize("how", ["SIGKILL", "SIGSTOP"])
def test_estimator_killed_or_frozen_faults_within_3_periods(tmp_path, how, figure) -> None:
    """The supervisor sees the estimator fall behind the driver's samples (lockstep: the driver
    goes on with u = 0 after ``lockstep_timeout``; rig periods are exact)."""
    bag_dir = tmp_path / "bag"
    common = ["--ros-args", "-p", "system:=rotary", *LOCKSTEP, "-p", "lockstep_timeout:=1.0"]
    with Graph(tmp_path) as g:
        procs = start_nodes(g, common, bag_dir)
        with Observer(g.domain) as obs:
            wait_graph_connected(obs)
            start_driver(g, common)
            wait_for(lambda: obs.mode.startswith(("catch", "balance")), 120, "the catch")
            time.sleep(1.0)
            procs["estimator"].signal(getattr(signal, how))
            wait_for(lambda: obs.mode.startswith("fault"), 30, "fault")
            time.sleep(0.5)
            if how == "SIGSTOP":
                procs["estimator"].signal(signal.SIGCONT)
                time.sleep(1.0)
                assert obs.mode.startswith("fault"), obs.mode  # latched: a live estimator is not a re-arm
            # killed: the driver goes on once per lockstep_timeout; wait for a few more samples
            time.sleep(0.5 if how == "SIGSTOP" else 3.0)
        assert procs["recorder"].stop(RECORDER_GRACE) == 0
    bag = read_bag(bag_dir)
    modes = bag["/supervisor/mode"].fields["data"]
    faults = [m for m in modes if m.startswith("fault")]
    assert faults and "estimator stalled" in faults[0], modes
    # the supervisor's own view (a recorder in another process may not have fetched the killed
    # estimator's last messages): "last state_estimate at t=T s, N samples behind joint_states"
    last = float(faults[0].split("last state_estimate at t=")[1].split()[0])
    behind = int(faults[0].split(" samples behind")[0].split()[-1])
    t, u = applied_u(bag)
    after = t > last + 0.5 * DT  # no command for the samples after the last estimate
    assert after.sum() >= 5
    assert np.all(u[after] == 0.0), u[after][u[after] != 0.0][:10]
    nonzero = t[(t > last) & (u != 0.0)]
    zero_after = int(round(((nonzero.max() if len(nonzero) else last) - last) / DT)) + 1
    assert behind <= 3  # in fault 3 periods after the last estimate
    figure(
        f"estimator {how}: fault when the last estimate was {behind} samples behind the driver; "
        f"u = 0 at the rig {zero_after} period(s) after the last estimate, "
        f"{int(after.sum())} samples at u = 0 checked"
    )


# ------------------------------------------------------------------ serial bridge
@pytest.mark.timeout(300)
def test_unplugged_serial_bridge_stops_reconnects_and_waits_for_rearm(tmp_path, figure) -> None:
    from pendulum_ros.rig_io.bridge_emulator import BridgeEmulator

    link = tmp_path / "ttyRIG"
    with BridgeEmulator(ROTARY, link, watchdog=0.05) as bridge, Graph(tmp_path) as g:
        # real time on a shared machine: a late estimate or answer is not what this test is about
        graph = g.start(
            "graph",
            "supervisor",
            "--ros-args",
            "-p",
            "system:=rotary",
            "-p",
            "backend:=serial",
            "-p",
            f"device:={link}",
            "-p",
            "serial_timeout:=0.05",
            "-p",
            "driver_timeout:=1.0",
            "-p",
            "stale_samples:=40",
            "-p",
            "autostart:=true",  # hardware's default is false (test_hardware_sequence.py runs the operator's way)
        )
        with Observer(g.domain) as obs:
            wait_for(lambda: obs.mode.startswith("balance"), 120, "balance through the serial bridge")
            time.sleep(1.0)
            for _ in range(3):  # fewer than max_failures in a row: retried, not a disconnect
                bridge.corrupt_replies(2)
                time.sleep(0.3)
                bridge.drop_replies(1)
                time.sleep(0.3)
            assert obs.mode.startswith("balance"), obs.mode  # retried: garbled and lost replies are survivable
            t_unplug = time.monotonic()
            bridge.unplug()
            wait_for(lambda: obs.status.startswith("disconnected"), 10, "driver reports the unplug")
            t_seen = time.monotonic()
            wait_for(lambda: obs.mode.startswith("fault"), 10, "supervisor fault")
            time.sleep(0.5)
            bridge.replug()
            t_replug = time.monotonic()
            wait_for(lambda: obs.status.startswith("estop"), 10, "reconnected, e-stop still latched")
            ok, text = obs.call("rearm")
            assert not ok and "driver" in text, text  # not while the driver is e-stopped
            time.sleep(1.0)
            moved_before_reset = [u for tm, u in list(bridge.history) if tm > t_replug and u != 0.0]
            ok, text = obs.call("driver/reset")
            assert ok, text
            wait_for(lambda: obs.status == "ok", 10, "driver ok")
            time.sleep(0.5)
            t_reset = time.monotonic()
            moved_before_rearm = [u for tm, u in list(bridge.history) if tm > t_replug and u != 0.0]
            ok, text = obs.call("rearm")
            assert ok, text
            ok, text = obs.call("start")
            assert ok, text
            wait_for(lambda: any(u != 0.0 for tm, u in list(bridge.history) if tm > t_reset), 10, "swing-up again")
            garbled = obs.diag_value("/driver", "backend_garbled")
            lost = obs.diag_value("/driver", "backend_lost")
            trips = bridge.watchdog_trips
            graph.signal(signal.SIGKILL)  # the software dies while driving: the bridge's own watchdog
            wait_for(lambda: bridge.watchdog_trips > trips, 5, "the bridge's watchdog")
            assert bridge.applied_u == 0.0
        graph.stop()
    assert moved_before_reset == [] and moved_before_rearm == []
    assert garbled is not None and int(garbled) >= 6 and lost is not None and int(lost) >= 3
    figure(
        f"serial unplug: driver reported it after {(t_seen - t_unplug) * 1e3:.0f} ms; after the replug "
        f"0 non-zero commands reached the bridge until reset and re-arm; {garbled} garbled and {lost} lost "
        f"replies survived while balancing; graph SIGKILLed: the bridge's watchdog set u = 0"
    )


# ------------------------------------------------------------------ fuzzing
def _fuzz_messages():
    """(topic, type name, message) for every subscribed topic, thousands per field."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, String

    bad = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1e9, -1e9, 1.0000001, -7.0, 5e-324]
    rng = np.random.default_rng(7)

    def floats(n):
        return [bad[i % len(bad)] if i % 3 else float(rng.normal(0, 1e6)) for i in range(n)]

    for topic in ("command", "reference"):
        for v in floats(2000):
            yield topic, Float64(data=v)

    def js(**fields):
        m = JointState()
        m.header.frame_id = "fuzz"
        for k, v in fields.items():
            if k == "sec":
                m.header.stamp.sec = v
            else:
                setattr(m, k, v)
        return m

    shapes = [[], [0.0], [0.0, 0.0, 0.0], [0.0] * 1000]
    for v in floats(2000):  # the driver's input, well-formed but for its value
        yield "command_stamped", js(name=["arm"], effort=[v])
    for topic in (
        "joint_states",
        "state_estimate",
        "command_stamped",
        "lqr/command_stamped",
        "dynamic/command_stamped",
    ):
        yield topic, js()  # empty
        yield topic, js(name=["x"] * 5000)
        for field in ("position", "velocity", "effort"):
            for i, v in enumerate(floats(1000)):
                yield topic, js(name=["arm", "pendulum"], **{field: [v, v] if i % 2 else [0.0, v]})
            for shape in shapes * 50:
                yield topic, js(**{field: shape})
        for sec in (-(2**31), -1, 2**31 - 1, 0):
            yield topic, js(sec=sec, position=[1e300, -1e300], velocity=[math.nan, 0.0], effort=[math.inf])
    texts = ["", " ", "balance", "fault", "catch dynamic", "x" * 100_000, "\u0000", "estop: fuzz", "ok", "idle lqr"]
    for topic in ("supervisor/mode", "driver/status"):
        for i in range(1000):
            yield topic, String(data=texts[i % len(texts)])
    for i in range(1000):
        st = DiagnosticStatus(
            level=bytes([i % 256]),
            name="x" * (i % 300),
            message="\u00ff" * (i % 50),
            values=[KeyValue(key="k", value="v" * (i % 1000))] * (i % 20),
        )
        yield "diagnostics", DiagnosticArray(status=[st] * (i % 5))


@pytest.mark.timeout(600)
def test_fuzzed_topics_keep_every_process_alive_and_u_finite_within_limits(tmp_path, figure) -> None:
    bag_dir = tmp_path / "bag"
    common = ["--ros-args", "-p", "system:=rotary"]
    with Graph(tmp_path) as g:
        procs = start_nodes(g, common, bag_dir, "-p", "driver_timeout:=5.0", "-p", "stale_samples:=40")
        with Observer(g.domain) as obs:
            wait_graph_connected(obs)
            procs["driver"] = start_driver(g, common)
            # the fuzz hits a loop that is driving the rig (the swing-up has left u = 0), with the
            # recorder listening (it once matched the driver only after the fuzz had faulted the graph)
            wait_for(
                lambda: obs.mode.startswith(("swingup", "catch", "balance")) and any(c != 0 for c in obs.commands),
                60,
                "running",
            )
            wait_for(
                lambda: int(obs.diag_value("/driver", "joint_states_subscribers") or 0) >= 4,
                60,
                "the driver's joint_states matched by all 4 readers",
            )
            time.sleep(0.2)
            from pendulum_ros.nodes.common import SAMPLE_QOS, STATE_QOS

            pubs: dict[str, object] = {}
            sent: dict[str, int] = {}
            for i, (topic, msg) in enumerate(_fuzz_messages()):
                if topic not in pubs:
                    qos = STATE_QOS if topic in ("supervisor/mode", "driver/status") else SAMPLE_QOS
                    pubs[topic] = pub = obs.node.create_publisher(type(msg), topic, qos)
                    wait_for(lambda p=pub: p.get_subscription_count() > 0, 30, f"a subscriber on {topic}")
                pubs[topic].publish(msg)  # type: ignore[attr-defined]
                sent[topic] = sent.get(topic, 0) + 1
                if i % 25 == 0:
                    time.sleep(0.003)  # let the subscribers' queues (depth 10) drain: most inputs arrive
            time.sleep(2.0)
            alive = {name: p.p.poll() is None for name, p in procs.items()}
            rejected = [
                obs.diag_value("/driver", f"rejected_{why}")
                for why in ("nonfinite", "range", "stale", "malformed", "foreign")
            ]
            estop_reason = obs.diag_value("/driver", "estop_reason") or ""
        for name, p in procs.items():
            if name != "recorder":
                p.stop()
        assert procs["recorder"].stop(RECORDER_GRACE) == 0, procs["recorder"].output()
    assert all(alive.values()), {n: procs[n].output()[-2000:] for n, a in alive.items() if not a}
    bag = read_bag(bag_dir)
    _t, u = applied_u(bag)
    assert len(u) > 500
    assert np.all(np.isfinite(u)) and np.max(np.abs(u)) <= 1.0
    assert np.max(np.abs(u)) > 0.0  # the driver did apply the graph's commands
    # the fuzzer is a second publisher on the driver's input: none of its commands was applied
    # (the values it sent all differ from what the graph's commands can be), the e-stop names it
    assert int(rejected[4]) > 0 and "/command_stamped" in estop_reason, (rejected, estop_reason)
    total = sum(sent.values())
    figure(
        f"fuzz: {total} messages on {len(sent)} topics ({', '.join(f'{t} {n}' for t, n in sent.items())}); "
        f"all {len(alive)} processes alive; {len(u)} applied u finite, max |u| {np.max(np.abs(u)):.3f}; "
        f"driver rejected {rejected[0]} non-finite, {rejected[1]} out-of-range, {rejected[2]} stale, "
        f"{rejected[3]} malformed and {rejected[4]} foreign commands; e-stop: {estop_reason}"
    )


# ------------------------------------------------------------------ parameters
BAD_RUNTIME = [
    ("supervisor", "active_controller", "pid"),
    ("supervisor", "reference", math.nan),
    ("supervisor", "reference", "far"),
    ("supervisor", "controller_timeout", -1.0),
    ("supervisor", "driver_timeout", 0.0),
    ("supervisor", "stale_samples", 100),
    ("supervisor", "swingup_law", "sine"),
    ("driver", "lockstep_timeout", 0.0),
    ("driver", "lockstep_timeout", math.inf),
    ("driver", "backend", "serial"),
    ("driver", "watchdog_periods", 0),
    ("lqr_controller", "weights", "conservative"),
    ("estimator", "kind", "place"),
    ("dynamic_controller", "model.K", 1.0),
]


@pytest.mark.timeout(300)
def test_bad_runtime_parameters_are_rejected_with_a_reason_and_old_values_kept(tmp_path, figure) -> None:
    with Graph(tmp_path) as g:
        g.start("graph", "supervisor", "--ros-args", "-p", "system:=rotary", *LOCKSTEP)
        with Observer(g.domain) as obs:
            # any running mode: a lockstep run can be past the swing-up before the observer matches
            wait_for(lambda: obs.mode.startswith(("swingup", "catch", "balance", "fallen")), 60, "running")
            before = {(n, k): obs.get_parameter(n, k) for n, k, _v in BAD_RUNTIME}
            reasons = []
            for node, name, value in BAD_RUNTIME:
                ok, reason = obs.set_parameter(node, name, value)
                assert not ok and reason, (node, name, value)
                reasons.append(reason)
            after = {(n, k): obs.get_parameter(n, k) for n, k, _v in BAD_RUNTIME}
            ok, _ = obs.set_parameter("supervisor", "reference", 0.2)  # a good one still works
            assert ok and obs.get_parameter("supervisor", "reference") == 0.2
    assert after == before
    figure(f"{len(BAD_RUNTIME)} invalid runtime parameter changes rejected with a reason, old values kept")


BAD_FILES = {
    "malformed": ("/**:\n  ros__parameters:\n    lqr: [1, 2\n", ""),
    "unknown system": ("/**:\n  ros__parameters:\n    system: pendubot\n", "system"),
    "wrong type": ("/**:\n  ros__parameters:\n    sample_period: fast\n", "sample_period"),
    "negative R": ("/**:\n  ros__parameters:\n    lqr:\n      R: -6.0\n", "lqr.R"),
}


@pytest.mark.timeout(300)
@pytest.mark.parametrize("executable", ["driver", "estimator", "lqr_controller", "dynamic_controller", "supervisor"])
def test_bad_parameter_files_are_refused_before_anything_moves(tmp_path, executable, figure) -> None:
    refused = 0
    for label, (text, key) in BAD_FILES.items():
        f = tmp_path / f"{label.replace(' ', '_')}.yaml"
        f.write_text(text)
        with Graph(tmp_path) as g:
            p = g.start(
                f"{executable}_{f.stem}", executable, "--ros-args", "-p", "system:=rotary", "--params-file", str(f)
            )
            with Observer(g.domain) as obs:
                rc = p.wait(timeout=60)
                commands = list(obs.commands)
            out = p.output()
        assert rc != 0 and rc is not None, (label, out)
        assert "Traceback" not in out and (key in out if key else "error" in out.lower()), (label, out)
        assert commands == []  # nothing was published to the driver
        refused += 1
    figure(f"{executable}: {refused} bad parameter files refused with one error")


# ------------------------------------------------------------------ recorder
@pytest.mark.timeout(300)
@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_recorder_stopped_during_a_fault_run_keeps_a_valid_bag_with_the_fault(tmp_path, sig, figure) -> None:
    """The composed graph recording itself (lockstep), stopped by a signal while in FAULT."""
    bag_dir = tmp_path / "bag"
    with Graph(tmp_path) as g:
        graph = g.start(
            "graph", "supervisor", "--ros-args", "-p", "system:=rotary", *LOCKSTEP, "-p", f"record:={bag_dir}"
        )
        with Observer(g.domain) as obs:
            wait_for(lambda: obs.mode.startswith(("swingup", "catch", "balance")), 60, "swing-up")
            trig = g.start("trigger", "trigger", "driver/estop")  # what an operator types
            assert trig.wait(timeout=60) == 0 and "ok: e-stop latched" in trig.output(), trig.output()
            wait_for(lambda: obs.mode.startswith("fault"), 30, "fault")
            ok, text = obs.call("start")
            assert not ok and "re-arm" in text, text
            nobody = g.start("nobody", "trigger", "no_such_service", "--timeout", "1")
            assert nobody.wait(timeout=60) == 2 and "no service no_such_service" in nobody.output()
            nodes = ["/driver", "/estimator", "/lqr_controller", "/dynamic_controller", "/supervisor", "/recorder"]
            wait_for(lambda: all(n in obs.diagnostics for n in nodes), 10, "a heartbeat from every node")
            levels = {n: obs.diagnostics[n].level[0] for n in nodes}  # type: ignore[attr-defined]
            time.sleep(0.5)
            graph.signal(getattr(signal, sig))
            rc = graph.wait(timeout=30)
        out = graph.output()
    assert rc == 0, out
    bag = read_bag(bag_dir)
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    lost = int(meta["custom_data"]["pendulum_ros.lost"])
    assert lost == 0, meta["custom_data"]
    assert any(s.startswith("estop: driver/estop service") for s in bag["/driver/status"].fields["data"])
    assert any(m.startswith("fault") and "driver estop" in m for m in bag["/supervisor/mode"].fields["data"])
    t, u = applied_u(bag)
    assert len(t) > 100
    assert levels["/driver"] == 2 and levels["/supervisor"] == 2 and levels["/estimator"] == 0, levels
    figure(f"recorder {sig} during a fault run: exit 0, {len(t)} samples and the fault in the bag, {lost} lost")


# ------------------------------------------------------------------ exceptions in the driver
class _FailingBackend:
    """A backend that raises an ordinary exception (a bug, not a BackendError) at sample 20."""

    measurement_lag = 0

    def __init__(self) -> None:
        from pendulum_ros.rig_io.base import Measurement

        self.Measurement = Measurement
        self.samples = 0
        self.applied: list[float] = []

    def initial(self):
        return self.Measurement(0.0, 0.0)

    def sample(self, u: float):
        self.applied.append(u)
        self.samples += 1
        if self.samples == 20:
            raise ZeroDivisionError("a bug in the backend")
        return self.Measurement(0.0, 0.0)

    def ground_truth(self):
        return None

    def reconnect(self) -> bool:
        return True

    def counters(self) -> dict[str, int]:
        return {}

    def close(self) -> None:
        self.applied.append(0.0)


@pytest.mark.timeout(120)
def test_an_exception_in_the_driver_latches_the_estop_with_u_zero(monkeypatch) -> None:
    import rclpy
    from graph_helpers import new_domain
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.serialization import serialize_message

    from pendulum_ros.nodes import driver as driver_module
    from pendulum_ros.nodes.conversions import joint_state

    backend = _FailingBackend()
    monkeypatch.setattr(driver_module, "make_backend", lambda *a, **k: backend)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=new_domain(), args=["x", "--ros-args", "-p", "system:=rotary"])
    try:
        node = driver_module.DriverNode(context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        end = time.monotonic() + 30
        while backend.samples < 40 and time.monotonic() < end:
            # a valid command before every tick, answering the newest sample
            node._on_command(serialize_message(joint_state(node.ledger.stamp(node.k), ["arm"], (), (), (0.5,))))
            ex.spin_once(timeout_sec=0.01)
        assert backend.samples >= 40
        assert node.safety.latched and "ZeroDivisionError" in node.safety.estop_reason
        first_bad = 19  # the 20th sample raised
        assert backend.applied[first_bad] == 0.5 and set(backend.applied[first_bad + 1 :]) == {0.0}
        node.stop_motor()
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


# ------------------------------------------------------------------ driver
@pytest.mark.timeout(300)
def test_frozen_driver_faults_the_supervisor_and_resumes_at_u_zero(tmp_path, figure) -> None:
    bag_dir = tmp_path / "bag"
    # real time on a shared machine: the loop threads on SCHED_FIFO (one warning where refused),
    # as a rig PC would run them, so other load does not fault the graph before the freeze
    common = ["--ros-args", "-p", "system:=rotary", "-p", "thread_priority:=30"]
    with Graph(tmp_path) as g:
        # 1 s of silence, not 0.3: a loaded shared machine once stalled the delivery of samples
        # (DDS threads are not SCHED_FIFO) for 0.3 s before the freeze, and the graph faulted early
        procs = start_nodes(g, common, bag_dir, "-p", "driver_timeout:=1.0", "-p", "stale_samples:=40")
        with Observer(g.domain) as obs:
            wait_graph_connected(obs)
            drv = start_driver(g, common)
            wait_for(
                lambda: obs.mode.startswith(("swingup", "catch", "balance")) and any(c != 0 for c in obs.commands),
                60,
                "running",
            )
            # the recorder must have matched the driver before the freeze, or the bag starts after it
            # (estimator, supervisor, recorder and this observer)
            wait_for(
                lambda: int(obs.diag_value("/driver", "joint_states_subscribers") or 0) >= 4,
                60,
                "the driver's joint_states matched by all 4 readers",
            )
            time.sleep(0.5)
            # the reaction is measured from here: a graph already in fault would show nothing
            assert not obs.mode.startswith("fault"), f"faulted before the freeze: {obs.mode}"
            t_stop = time.monotonic()
            drv.signal(signal.SIGSTOP)
            wait_for(lambda: obs.mode.startswith("fault"), 10, "fault on a silent driver")
            t_fault = time.monotonic()
            time.sleep(0.5)
            drv.signal(signal.SIGCONT)
            time.sleep(1.5)
            assert obs.mode.startswith("fault"), obs.mode
        drv.stop()
        assert procs["recorder"].stop(RECORDER_GRACE) == 0
    bag = read_bag(bag_dir)
    faults = [m for m in bag["/supervisor/mode"].fields["data"] if m.startswith("fault")]
    assert faults and "driver silent" in faults[0], faults
    last = float(faults[0].split("after the one at t=")[1].split()[0])
    t, u = applied_u(bag)
    resumed = t > last + 0.5 * DT
    assert resumed.sum() > 100  # it did run again
    assert np.all(u[resumed] == 0.0), u[resumed][:20]
    figure(
        f"driver SIGSTOP: supervisor in fault {(t_fault - t_stop) * 1e3:.0f} ms after the freeze "
        f"(driver_timeout 1.0 s); after SIGCONT all {int(resumed.sum())} samples at u = 0"
    )


@contextlib.contextmanager
def _node_on_a_fake_clock(monkeypatch, module, node_class: str, *params: str):
    """An in-process rotary ``module.node_class`` whose ``time.monotonic`` is ``clock["t"]``;
    yields (node, clock)."""
    import rclpy
    from graph_helpers import new_domain
    from rclpy.context import Context

    clock = {"t": 1000.0}
    monkeypatch.setattr(module.time, "monotonic", lambda: clock["t"])
    ctx = Context()
    rclpy.init(context=ctx, domain_id=new_domain(), args=["x", "--ros-args", "-p", "system:=rotary", *params])
    try:
        node = getattr(module, node_class)(context=ctx)
        yield node, clock
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


@contextlib.contextmanager
def _driver_on_a_fake_clock(monkeypatch, *params: str):
    """A sim driver on a fake clock; yields (node, clock, answer(k, u)), answer delivering a
    command stamped with sample k's stamp."""
    from rclpy.serialization import serialize_message

    from pendulum_ros.nodes import driver as driver_module
    from pendulum_ros.nodes.conversions import joint_state

    with _node_on_a_fake_clock(monkeypatch, driver_module, "DriverNode", *params) as (node, clock):

        def answer(k: int, u: float) -> None:
            msg = joint_state(0.0, ["arm"], (), (), (u,))
            # sample k's stamp: epoch + (k - lag) dt (real time: the ROS clock at the first tick; lockstep: 0)
            stamp = node.ledger.epoch_ns + (k - node.lag) * round(node.dt * 1e9)
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            node._on_command(serialize_message(msg))

        yield node, clock, answer


@pytest.mark.timeout(120)
@pytest.mark.parametrize("order", ["stale answer first", "fault's zero first"])
def test_a_frozen_driver_never_resumes_with_an_answer_from_before_the_freeze(monkeypatch, order) -> None:
    # after SIGCONT the answer to the last sample before the freeze can arrive after the resume.
    # Its stamp names that sample, published 0.8 s ago: it is stale whenever it arrives.
    with _driver_on_a_fake_clock(monkeypatch) as (node, clock, answer):
        applied = []

        def tick(dt: float = node.dt) -> None:
            clock["t"] += dt
            node._realtime_tick()
            applied.append(node.io.u_held)

        for _ in range(20):
            tick()
            answer(node.k, 0.5)
        assert applied[-5:] == [0.5] * 5
        frozen_at = node.k
        tick()  # sample k + 1 goes out, then the process is stopped
        clock["t"] += 0.8  # ... for 0.8 s; the answer to k + 1 and the supervisor's u = 0 wait in the queue
        before = node.safety.counters.rejected_stale
        tick()  # an overdue tick may run first
        late = [lambda: answer(frozen_at + 1, 0.5), lambda: answer(frozen_at + 1, 0.0)]
        for deliver in late if order == "stale answer first" else late[::-1]:
            deliver()
            tick()
        for _ in range(10):
            tick()
        assert applied[-13:] == [0.0] * 13
        assert node.safety.counters.rejected_stale == before + 2
        # an answer to a new sample is obeyed again (the graph decides; a faulted supervisor sends 0)
        answer(node.k, 0.25)
        tick()
        assert applied[-1] == 0.25
        # a stamp the driver never published is stale too
        answer(node.k + 5, 0.5)
        answer(-3, 0.5)
        assert node.safety.counters.rejected_stale == before + 4


@pytest.mark.timeout(120)
def test_lockstep_drops_a_late_answer_instead_of_pairing_it_with_the_next_sample(monkeypatch) -> None:
    # after a lockstep timeout the late answer to the timed-out sample must not drive the next one
    # (the pipeline would stay one sample out of step: late answers, then a fallback)
    with _driver_on_a_fake_clock(monkeypatch, "-p", "lockstep:=true", "-p", "lockstep_timeout:=0.2") as (
        node,
        clock,
        answer,
    ):
        node._ready = True  # as _start_when_connected does once the graph is matched
        node._publish()
        answer(0, 0.3)
        assert (node.k, node.io.u_held) == (1, 0.3)
        clock["t"] += 0.25  # no answer to sample 1 in time
        node._lockstep_watchdog()
        assert (node.k, node.io.u_held, node.lockstep_timeouts) == (2, 0.0, 1)
        answer(1, 0.7)  # the late answer to sample 1
        assert (node.k, node.safety.counters.rejected_stale) == (2, 1)
        answer(2, -0.2)
        assert (node.k, node.io.u_held) == (3, -0.2)
        answer(3, 0.1)
        answer(3, 0.9)  # a second answer to the same sample does not step the rig twice
        assert (node.k, node.io.u_held) == (4, 0.1)


@contextlib.contextmanager
def _supervisor_on_a_fake_clock(monkeypatch, *params: str):
    """A supervisor on a fake clock; yields (node, tick(dt)), tick advancing the clock by dt and
    running one watchdog tick."""
    from pendulum_ros.nodes import supervisor as sup_module

    with _node_on_a_fake_clock(monkeypatch, sup_module, "SupervisorNode", *params) as (node, clock):

        def tick(dt: float = sup_module.WATCH_PERIOD) -> None:
            clock["t"] += dt
            node._watchdog()

        yield node, tick


def _sample(k: int, dt: float):
    """A rotary JointState (joint_states or state_estimate) stamped at sample k."""
    from sensor_msgs.msg import JointState

    msg = JointState(name=["arm", "pendulum"], position=[0.0, 0.0], velocity=[0.0, 0.0], effort=[0.0])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(round(k * dt * 1e9), 1_000_000_000)
    return msg


@pytest.mark.timeout(120)
def test_a_stall_of_the_supervisor_itself_is_not_a_silent_driver(monkeypatch) -> None:
    # the watchdog counts silence in its own ticks (each worth at most 2 periods): a supervisor
    # descheduled for 0.5 s, with the driver's samples queued behind it, does not fault; a driver
    # that stays silent while the supervisor ticks on time faults after driver_timeout
    with _supervisor_on_a_fake_clock(monkeypatch, "-p", "driver_timeout:=0.1") as (node, tick):
        js = _sample(0, node.rig.sample_period)
        node._on_joint_states(js)
        tick(0.005)
        tick(0.5)  # the supervisor's process was not running for 0.5 s
        assert node.core.mode.value != "fault", node.core.fault_reason
        node._on_joint_states(js)  # the queued sample arrives
        ticks = 0
        while node.core.mode.value != "fault" and ticks < 100:
            tick()
            ticks += 1
        assert node.core.mode.value == "fault" and "driver silent" in node.core.fault_reason
        # 0.1 s of silence in 5 ms ticks: the 20th or 21st tick (rounding of the sums) is past it
        assert 20 <= ticks <= 21, ticks


@pytest.mark.timeout(120)
def test_a_burst_of_samples_ahead_of_the_estimates_is_not_a_stalled_estimator(monkeypatch) -> None:
    # samples that reach the supervisor in a burst, 3 ahead of estimates already on their way (a
    # reader that matched late at start-up, at t = 0.02 s), do not fault it; an estimator
    # still 3 behind at the next on-time watchdog tick does
    with _supervisor_on_a_fake_clock(monkeypatch) as (node, tick):
        dt = node.rig.sample_period
        node._on_joint_states(_sample(1, dt))
        node._on_estimate(_sample(1, dt))
        tick()
        for k in (2, 3, 4):  # a burst: 3 samples ahead of the estimates
            node._on_joint_states(_sample(k, dt))
        for k in (2, 3, 4):  # the estimates arrive before the next tick
            node._on_estimate(_sample(k, dt))
        tick()
        tick()
        assert node.core.mode.value != "fault", node.core.fault_reason
        for k in (5, 6, 7):  # the estimator stops: 3 samples, no estimate
            node._on_joint_states(_sample(k, dt))
        assert node.core.mode.value != "fault"  # not before the watchdog confirms it
        tick()
        assert node.core.mode.value == "fault" and "estimator stalled" in node.core.fault_reason
        assert "3 samples behind" in node.core.fault_reason, node.core.fault_reason
