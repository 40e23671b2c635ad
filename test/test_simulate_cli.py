"""``simulate``: the run as a rosbag2 bag with the graph's topics, a summary line, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import run_module

from pendulum_ros.analysis.bag import read_bag


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_simulate_writes_a_bag_with_every_topic(tmp_path, storage) -> None:
    out = tmp_path / "run"
    res = run_module(
        "simulate",
        "--system",
        "rotary",
        "--swingup",
        "energy",
        "--duration",
        "8",
        "--step",
        "0.5@5",
        "--out",
        str(out),
        "--storage",
        storage,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("rotary energy/hard/lqr: catch ")
    bag = read_bag(out)
    n = 8.0 / 0.005
    for topic in ("/joint_states", "/state_estimate", "/command", "/reference", "/sim/ground_truth"):
        assert len(bag[topic]) == n, topic
    assert bag["/joint_states"].fields["name"] == ["arm", "pendulum"]
    modes = [m.split()[0] for m in bag["/supervisor/mode"].fields["data"]]
    assert modes[0] == "swingup" and "balance" in modes
    u = bag["/command"].fields["data"]
    assert np.all(np.abs(u) <= 1.0)
    r = bag["/reference"].fields["data"]
    t = bag["/reference"].t
    assert r[t < 5.0].max() == 0.0 and r[t >= 5.0].min() == 0.5
    # the pendulum is up at the end, in the ground truth
    phi = bag["/sim/ground_truth"].fields["position"][-1, 1]
    assert abs(math.remainder(phi - math.pi, 2 * math.pi)) < 0.05
    # estimate = measured positions + estimated velocities
    np.testing.assert_array_equal(bag["/state_estimate"].fields["position"], bag["/joint_states"].fields["position"])
    assert np.all(np.isfinite(bag["/state_estimate"].fields["velocity"]))


def test_simulate_refuses_to_overwrite(tmp_path) -> None:
    out = tmp_path / "run"
    assert run_module("simulate", "--system", "rotary", "--duration", "1", "--out", str(out)).returncode == 0
    before = sorted(p.name for p in out.iterdir())
    res = run_module("simulate", "--system", "rotary", "--duration", "1", "--out", str(out))
    assert res.returncode == 2 and "refusing to overwrite" in res.stderr
    assert sorted(p.name for p in out.iterdir()) == before


@pytest.mark.parametrize(
    "args,words",
    [
        (["--step", "fast@3"], "--step VALUE must be a number"),
        (["--step", "0.2"], "VALUE@T"),
        (["--sine", "0.5@3"], "AMP,FREQ@T"),
        (["--swap", "pid@3"], "--swap CONTROLLER"),
        (["--swingup", "pump"], "invalid choice"),
        (["--duration", "-1"], "--duration must be in"),
        (["--sine-frequency", "high"], "--sine-frequency"),
    ],
)
def test_bad_arguments_are_one_clear_error(args, words, capsys) -> None:
    from pendulum_ros.cli.simulate import main

    try:
        rc = main(["--system", "linear", *args])
    except SystemExit as exc:  # argparse
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2
    assert words in err and len(err.strip().splitlines()) == 1, err
