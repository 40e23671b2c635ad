"""Rig PC + desk PC: the lockstep graph in one network namespace, the recorder in another,
over DDS across a veth pair this test creates (README "Rig PC and desk PC"). Skipped where
network namespaces cannot be made (not root, no ``ip``); the namespaces are always deleted."""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest
from graph_helpers import RECORDER_GRACE, REPO, new_domain, release_domain, ros_env

from pendulum_ros.analysis.bag import summarize_bag
from pendulum_ros.perf.processes import ChildProcess, pendulum_ros_command

RIG_IP, DESK_IP = "10.77.0.1", "10.77.0.2"


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)


@pytest.fixture
def hosts():
    """Two namespaces ``rig`` and ``desk`` joined by a veth pair; yields (names, veth names)."""
    if shutil.which("ip") is None:
        pytest.skip("network namespaces: no `ip` command (iproute2) on this machine")
    tag = f"{os.getpid() % 100000}"
    rig, desk, vr, vd = f"pr_rig{tag}", f"pr_desk{tag}", f"pvr{tag}", f"pvd{tag}"
    made = _ip("netns", "add", rig)
    if made.returncode != 0:
        pytest.skip(f"network namespaces not permitted here (`ip netns add`: {made.stderr.strip()})")
    try:
        steps = [
            ("netns", "add", desk),
            ("link", "add", vr, "type", "veth", "peer", "name", vd),
            ("link", "set", vr, "netns", rig),
            ("link", "set", vd, "netns", desk),
            ("-n", rig, "addr", "add", f"{RIG_IP}/24", "dev", vr),
            ("-n", desk, "addr", "add", f"{DESK_IP}/24", "dev", vd),
            ("-n", rig, "link", "set", "lo", "up"),
            ("-n", desk, "link", "set", "lo", "up"),
            ("-n", rig, "link", "set", vr, "up"),
            ("-n", desk, "link", "set", vd, "up"),
        ]
        for step in steps:
            r = _ip(*step)
            if r.returncode != 0:
                pytest.skip(f"veth between namespaces not permitted (`ip {' '.join(step)}`: {r.stderr.strip()})")
        yield (rig, desk), (vr, vd)
    finally:
        for ns in (rig, desk):  # deleting a namespace deletes its end of the veth pair (and so the pair)
            _ip("netns", "del", ns)
        assert rig not in _ip("netns", "list").stdout


def _tx_bytes(ns: str, dev: str) -> int:
    return int(_ip("-n", ns, "-s", "-j", "link", "show", dev).stdout.split('"tx":{"bytes":')[1].split(",")[0])


def _in(ns: str, args: list[str], env: dict, log: Path) -> ChildProcess:
    command = ["ip", "netns", "exec", ns, *pendulum_ros_command(args)]
    return ChildProcess(command, env, log, cwd=REPO, lines=True, stacks=True)


def test_rig_in_one_namespace_recorded_from_another_over_dds(hosts, tmp_path):
    (rig, desk), (vr, _vd) = hosts
    domain = new_domain()
    procs: list[ChildProcess] = []
    try:
        env = {**ros_env(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "PYTHONPATH": str(REPO)}
        bag = tmp_path / "bag"
        desk_env = {**env, "ROS_STATIC_PEERS": RIG_IP}
        rec = _in(desk, ["recorder", "--ros-args", "-p", f"record:={bag}"], desk_env, tmp_path / "recorder.log")
        procs.append(rec)
        end = time.monotonic() + 60.0
        while "recording" not in rec.output() and time.monotonic() < end and rec.running():
            time.sleep(0.1)
        assert "recording" in rec.output(), rec.tail()
        tx0 = _tx_bytes(rig, vr)
        # the lockstep driver waits for that recorder (record_gate), so the bag has every sample
        args = ["-p", "system:=linear", "-p", "lockstep:=true", "-p", "duration:=3.0", "-p", "record_gate:=200"]
        graph = _in(
            rig, ["supervisor", "--ros-args", *args], {**env, "ROS_STATIC_PEERS": DESK_IP}, tmp_path / "graph.log"
        )
        procs.append(graph)
        assert graph.wait(90.0) == 0, graph.tail()
        sent = _tx_bytes(rig, vr) - tx0
        assert rec.stop(RECORDER_GRACE) == 0, rec.tail()
    finally:
        for p in procs:
            p.stop()
        release_domain(domain)
    run = summarize_bag(bag)
    assert run["samples"] == 3001, run  # 0 .. 3 s at 1 ms, every one across the namespaces
    assert run["modes"][-1] == "balance" and run["final_upright_error"] < 0.3, run
    # the samples went over the veth pair (UDP), not through shared memory on this one machine
    assert sent > 1_000_000, sent
