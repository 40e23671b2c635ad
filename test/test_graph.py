"""The ROS 2 graph end to end with the sim driver, asserted from recorded bags.

Every process runs in its own ROS domain on loopback only, with a hard deadline:
``Graph`` sends SIGINT, then SIGKILL after a grace period, to everything it started.
Lockstep runs use simulation time, so nothing here depends on the wall clock
except the deadlines.
"""

from __future__ import annotations

import math
import signal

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

from pendulum_ros.analysis.bag import read_bag
from pendulum_ros.loop.closed_loop import Experiment, run_experiment
from pendulum_ros.params import load_system

LOCKSTEP = ["-p", "lockstep:=true"]


def composed(system: str, duration: float, bag, *params: str) -> list[str]:
    return [
        "supervisor",
        "--ros-args",
        "-p",
        f"system:={system}",
        *LOCKSTEP,
        "-p",
        f"duration:={duration}",
        "-p",
        f"record:={bag}",
        *[a for p in params for a in ("-p", p)],
    ]


def answers(bag, ns: str = "") -> np.ndarray:
    """The supervisor's ``command`` for every sample: the bag ends with its 3 closing u = 0
    (sent on its way out, recorded by the recorder's own process), checked and cut off."""
    u = np.array(bag[f"{ns}/command"].fields["data"])
    assert len(u) > 3 and list(u[-3:]) == [0.0, 0.0, 0.0], u[-5:]
    return u[:-3]


def modes_of(bag, ns: str = "") -> list[str]:
    return [m.split()[0] for m in bag[f"{ns}/supervisor/mode"].fields["data"]]


def dedup(seq):
    return [m for i, m in enumerate(seq) if i == 0 or m != seq[i - 1]]


def upright_error(bag, ns: str = "") -> np.ndarray:
    phi = bag[f"{ns}/sim/ground_truth"].fields["position"][:, 1]
    return np.abs(np.remainder(phi - math.pi + math.pi, 2 * math.pi) - math.pi)


@pytest.mark.parametrize(
    "system,step,controller",
    [
        ("rotary", 0.5, "lqr"),
        ("rotary", 0.5, "dynamic"),
        ("linear", 0.05, "lqr"),
        ("linear", 0.05, "dynamic"),
    ],
)
def test_lockstep_swing_up_catch_balance_and_step(tmp_path, system, step, controller) -> None:
    duration, t_step = (9.0, 4.5) if system == "rotary" else (10.0, 3.5)
    bag_dir = tmp_path / "bag"
    with Graph(tmp_path) as g:
        p = g.start(
            "graph",
            *composed(
                system, duration, bag_dir, f"reference_steps:=['{step}@{t_step}']", f"active_controller:={controller}"
            ),
        )
        rc = p.wait(timeout=240)
        assert rc == 0, p.output()
        assert "0 lockstep timeouts" in p.output()
    bag = read_bag(bag_dir)
    seq = dedup(modes_of(bag))
    assert seq[:3] == ["idle", "swingup", "catch"] and "balance" in seq, seq
    assert seq[-1] == "balance" and "fault" not in seq and "fallen" not in seq
    n = round(duration / load_system(system).sample_period) + 1  # t = 0 ... duration
    assert len(answers(bag)) == n and len(bag["/joint_states"]) == n
    err = upright_error(bag)
    t = bag["/sim/ground_truth"].t
    assert err[t >= duration - 1.0].max() < 0.05
    # the step: the cart/arm has moved to the new reference
    p_end = bag["/sim/ground_truth"].fields["position"][t >= duration - 0.5, 0]
    assert abs(np.mean(p_end) - step) < 0.1 * step, np.mean(p_end)
    active = {m.split()[1] for m in bag["/supervisor/mode"].fields["data"]}
    assert active == {controller}


def test_lockstep_graph_is_the_core_simulation_bit_for_bit(tmp_path) -> None:
    """Two lockstep runs give identical command sequences, and both equal the pure-core loop."""
    commands = []
    for i in range(2):
        bag_dir = tmp_path / f"bag{i}"
        with Graph(tmp_path) as g:
            p = g.start(f"graph{i}", *composed("rotary", 5.0, bag_dir))
            assert p.wait(timeout=180) == 0, p.output()
        bag = read_bag(bag_dir)
        commands.append(answers(bag))
    np.testing.assert_array_equal(commands[0], commands[1])
    core = run_experiment(load_system("rotary"), Experiment(law="energy", duration=5.0))
    # the recorder puts every message at the sample it belongs to: mode changes at the core's times
    texts, times = bag["/supervisor/mode"].fields["data"], bag["/supervisor/mode"].t
    bag_changes = [
        (round(t, 6), m.split()[0])
        for i, (t, m) in enumerate(zip(times, texts))
        if i > 0 and m.split()[0] != texts[i - 1].split()[0] and texts[i - 1].split()[0] != "idle"
    ]
    core_changes = [
        (round(core.t[k], 6), core.mode[k].value) for k in range(1, len(core.t)) if core.mode[k] != core.mode[k - 1]
    ]
    assert bag_changes == core_changes
    np.testing.assert_allclose(bag["/command"].t[: len(core.t)], core.t, atol=1e-9)
    assert len(commands[0]) == len(core.u) + 1  # the graph also answers the sample at t = 5.0
    np.testing.assert_array_equal(commands[0][: len(core.u)], core.u)


def test_runtime_swap_lqr_dynamic_lqr_stays_up(tmp_path) -> None:
    bag_dir = tmp_path / "bag"
    with Graph(tmp_path) as g:
        p = g.start("graph", *composed("rotary", 0.0, bag_dir))
        with Observer(g.domain) as obs:
            wait_for(lambda: obs.mode.startswith("balance"), 120, "balance")
            ok, reason = obs.set_parameter("supervisor", "active_controller", "dynamic")
            assert ok, reason
            wait_for(lambda: obs.mode == "balance dynamic", 30, "dynamic in charge")
            # an invalid value is rejected with a reason and the old value stays
            ok, reason = obs.set_parameter("supervisor", "active_controller", "pid")
            assert not ok and "lqr or dynamic" in reason
            assert obs.get_parameter("supervisor", "active_controller") == "dynamic"
            start = len(obs.modes)
            wait_for(lambda: len(obs.modes) >= start + 2, 60, "two more mode repeats under dynamic")
            ok, reason = obs.set_parameter("supervisor", "active_controller", "lqr")
            assert ok, reason
            wait_for(lambda: obs.mode == "balance lqr", 30, "lqr back in charge")
            start = len(obs.modes)
            wait_for(lambda: len(obs.modes) >= start + 2, 60, "two more mode repeats under lqr")
        assert p.stop() == 0, p.output()
    bag = read_bag(bag_dir)
    texts = bag["/supervisor/mode"].fields["data"]
    assert "balance dynamic" in texts and texts[-1].startswith(("balance lqr", "idle lqr"))
    first_balance = bag["/supervisor/mode"].t[[m.startswith("balance") for m in texts].index(True)]
    t = bag["/sim/ground_truth"].t
    err = upright_error(bag)
    assert err[t > first_balance + 3.0].max() < 0.05
    u = np.array(bag["/command"].fields["data"])
    assert np.max(np.abs(np.diff(u[len(u) // 2 :]))) < 0.2  # no bump at either swap


def test_separate_processes_and_a_killed_controller_falls_back(tmp_path) -> None:
    bag_dir = tmp_path / "bag"
    common = ["--ros-args", "-p", "system:=rotary", *LOCKSTEP]
    with Graph(tmp_path) as g:
        procs = start_nodes(g, common, bag_dir, "-p", "controller_timeout:=0.5")
        rec, sup = procs["recorder"], procs["supervisor"]
        with Observer(g.domain) as obs:
            balance_then_stop_lqr(g, obs, procs, common, signal.SIGKILL)
            start = len(obs.modes)
            wait_for(lambda: len(obs.modes) >= start + 3, 60, "balancing on dynamic")
        assert sup.stop() == 0, sup.output()
        assert rec.stop(RECORDER_GRACE) == 0, rec.output()
        assert "fallback: lqr -> dynamic" in sup.output()
    bag = read_bag(bag_dir)
    texts = bag["/supervisor/mode"].fields["data"]
    assert dedup([m.split()[0] for m in texts])[:4] == ["idle", "swingup", "catch", "balance"], texts
    assert "balance dynamic" in texts and not any(m.startswith("fault") for m in texts), texts
    # lqr's answers stop at the kill and dynamic's go on (a recorder in another process may have
    # matched a controller late, so the counts from the start are not compared)
    assert bag["/lqr/command"].t[-1] < bag["/dynamic/command"].t[-1] - 1.0
    t = bag["/sim/ground_truth"].t
    first_balance = bag["/supervisor/mode"].t[[m.startswith("balance") for m in texts].index(True)]
    assert upright_error(bag)[t > first_balance + 3.0].max() < 0.05


def test_separate_supervisor_ends_its_run_when_the_driver_finishes(tmp_path) -> None:
    # the driver's duration is over: driver/status "finished" ends the supervisor's run with
    # u = 0 and no fault (not a wait for ever, nor a 'driver silent' fault in real time)
    bag_dir = tmp_path / "bag"
    common = ["--ros-args", "-p", "system:=rotary", *LOCKSTEP]
    with Graph(tmp_path) as g:
        procs = start_nodes(g, common, bag_dir)
        with Observer(g.domain) as obs:
            wait_graph_connected(obs)
            # lockstep runs 3 s in a fraction of a second: without start_readers the recorder
            # may match the driver only after the run is over
            drv = start_driver(g, common, "-p", "duration:=3.0")
            assert drv.wait(timeout=120) == 0, drv.output()
            assert procs["supervisor"].wait(timeout=30) == 0, procs["supervisor"].output()
        assert procs["recorder"].stop(RECORDER_GRACE) == 0, procs["recorder"].output()
    bag = read_bag(bag_dir)
    texts = bag["/supervisor/mode"].fields["data"]
    assert "balance" in modes_of(bag) and not any(m.startswith("fault") for m in texts), texts
    assert bag["/driver/status"].fields["data"][-1] == "finished"
    assert bag["/command"].fields["data"][-1] == 0.0
    assert len(bag["/joint_states"]) == round(3.0 / load_system("rotary").sample_period) + 1  # the whole run


def test_two_rigs_in_one_domain_under_namespaces(tmp_path) -> None:
    with Graph(tmp_path) as g:
        procs = {
            ns: g.start(ns, *composed(system, 5.0, tmp_path / ns), "-r", f"__ns:=/{ns}")
            for ns, system in (("rig_a", "linear"), ("rig_b", "rotary"))
        }
        for p in procs.values():
            assert p.wait(timeout=240) == 0, p.output()
    for ns, joint, n in (("rig_a", "cart", 5001), ("rig_b", "arm", 1001)):
        bag = read_bag(tmp_path / ns)
        # every topic under its namespace but /rosout (one for the domain), and of that only its own nodes' lines
        assert all(topic.startswith(f"/{ns}/") for topic in bag if topic != "/rosout")
        lines = bag["/rosout"].fields["name"]
        assert lines and all(name.startswith(f"{ns}.") for name in lines), sorted(set(lines))
        assert bag[f"/{ns}/joint_states"].fields["name"] == [joint, "pendulum"]
        assert len(bag[f"/{ns}/joint_states"]) == n
        assert len(answers(bag, f"/{ns}")) == n  # one answer per sample, then the closing zeros
        meta = yaml.safe_load((tmp_path / ns / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        assert meta["custom_data"]["pendulum_ros.lost"] == "0", meta["custom_data"]
        assert "balance" in modes_of(bag, f"/{ns}")


def test_real_time_graph_swings_up(tmp_path) -> None:
    bag_dir = tmp_path / "bag"
    with Graph(tmp_path) as g:
        p = g.start(
            "graph",
            "supervisor",
            "--ros-args",
            "-p",
            "system:=rotary",
            "-p",
            "duration:=8.0",
            "-p",
            f"record:={bag_dir}",
            "-p",
            "controller_timeout:=0.004",
        )
        assert p.wait(timeout=120) == 0, p.output()
    bag = read_bag(bag_dir)
    texts = bag["/supervisor/mode"].fields["data"]
    # no fault: neither along the way (a loaded machine descheduling the process is not a silent
    # driver) nor at the end (the driver finishing its duration ends the run)
    assert "balance" in modes_of(bag) and not any(m.startswith("fault") for m in texts), texts
    assert np.all(np.abs(bag["/command"].fields["data"]) <= 1.0)


@pytest.mark.parametrize(
    "args,words",
    [
        (["-p", "system:=furuta"], "unknown system 'furuta'"),
        (["-p", "system:=linear", "-p", "model.b:=-1.0"], "key 'model.b': friction must be >= 0"),
        (["-p", "system:=linear", "-p", "swingup_law:=pump"], "swingup_law"),
    ],
)
def test_bad_configuration_is_one_error_and_the_rig_never_moves(tmp_path, args, words) -> None:
    bag_dir = tmp_path / "bag"
    with Graph(tmp_path) as g:
        p = g.start("graph", "supervisor", "--ros-args", *args, *LOCKSTEP, "-p", "duration:=2.0")
        rc = p.wait(timeout=60)
        out = p.output()
    assert rc == 2, out
    errors = [line for line in out.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and words in errors[0], out
    assert "rig, backend" not in out  # the driver was never created
    assert not bag_dir.exists()


def test_bad_params_file(tmp_path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    lqr:\n      R: -6.0\n")
    with Graph(tmp_path) as g:
        p = g.start("graph", "supervisor", "--ros-args", "-p", "system:=linear", "--params-file", str(bad), *LOCKSTEP)
        rc = p.wait(timeout=60)
        out = p.output()
    assert rc == 2 and "key 'lqr.R': must be > 0" in out, out


def test_ctrl_c_zeroes_the_command_and_exits_cleanly(tmp_path) -> None:
    with Graph(tmp_path) as g:
        p = g.start("graph", "supervisor", "--ros-args", "-p", "system:=rotary", *LOCKSTEP)
        with Observer(g.domain) as obs:
            # the graph may be past the swing-up by the time the observer has discovered it
            wait_for(
                lambda: obs.mode.startswith(("swingup", "catch", "balance")) and any(c != 0.0 for c in obs.commands),
                60,
                "swing-up",
            )
            p.signal(signal.SIGINT)
            rc = p.wait(timeout=20)
            wait_for(lambda: obs.commands[-1] == 0.0, 5, "a zero command")
        out = p.output()
    assert rc == 0, out
    assert "supervisor:" in out and ("mode swingup" in out or "mode catch" in out or "mode balance" in out)
