"""Identification (2.3) from simulated experiments: recovery of every coefficient, the closed loop
on the identified YAML, and one clear error for every kind of bad input."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from conftest import run_module

from pendulum_ros.loop.closed_loop import Experiment, run_experiment, summarize
from pendulum_ros.params import load_rig, load_system
from pendulum_ros.plant.experiments import default_plan, run_plan
from pendulum_ros.plant.identify import NAMES, IdentificationError, Record, identify

TOLERANCE = {n: 0.03 for n in NAMES} | {"mu": 0.05, "mu_p": 0.05}


@pytest.fixture(scope="module", params=["linear", "rotary"])
def identified(request, tmp_path_factory):
    """experiment x3 -> identify, through the command-line tools and bags."""
    system = request.param
    d = tmp_path_factory.mktemp(f"ident-{system}")
    bags = []
    for i, kind in enumerate(("free", "step", "chirp")):
        bag = d / kind
        out = run_module("experiment", "--system", system, "--kind", kind, "--out", str(bag), "--seed", str(i))
        assert out.returncode == 0, out.stderr
        bags.append(str(bag))
    yaml_path = d / f"{system}-identified.yaml"
    out = run_module("identify", *bags, "--system", system, "--out", str(yaml_path), timeout=300)
    assert out.returncode == 0, out.stderr
    return system, yaml_path, out.stdout


def test_every_coefficient_is_recovered(identified) -> None:
    system, yaml_path, stdout = identified
    truth, est = load_system(system).model, load_rig(yaml_path).model
    errors = {n: getattr(est, n) / getattr(truth, n) - 1 for n in NAMES}
    print(system, {n: f"{100 * e:+.2f}%" for n, e in errors.items()})
    for n, e in errors.items():
        assert abs(e) < TOLERANCE[n], (n, e)
    assert "NRMSE" in stdout and "std. error" in stdout


def test_the_identified_yaml_closes_the_loop_on_the_true_rig(identified) -> None:
    """Gains redesigned from the identified file balance the true (simulated) rig."""
    system, yaml_path, _ = identified
    truth = load_system(system)
    ident = load_rig(yaml_path)
    assert ident.design_model_source.startswith("identified from")
    plant = replace(ident, model=truth.model)  # simulate the true rig, design from the identified file
    run = run_experiment(plant, Experiment(law="energy", duration=12.0))
    s = summarize(run)
    assert math.isfinite(s.balance_time) and not s.left_balance and s.max_dev_settled < 0.05, s


def test_recovery_with_encoder_noise() -> None:
    rig = load_system("rotary")
    rig = replace(rig, encoder=replace(rig.encoder, noise_std=(1e-3, 1e-3)))
    records = [run_plan(rig, default_plan(rig, k), seed=i + 3)[0] for i, k in enumerate(("free", "step", "chirp"))]
    res = identify(records, rig)
    for n in NAMES:
        assert abs(getattr(res.model, n) / getattr(rig.model, n) - 1) < TOLERANCE[n], n
    assert res.nrmse["p"] < 0.01 and res.nrmse["phi"] < 0.01


def _record(rig, n, u=None, p=None, phi=None, label="r"):
    t = np.arange(n) * rig.sample_period
    z = np.zeros(n)
    return Record(t=t, u=z if u is None else u, p=z if p is None else p, phi=z if phi is None else phi, label=label)


def test_bad_records(rotary_rig) -> None:
    rig = rotary_rig
    good = run_plan(rig, default_plan(rig, "free"))[0]
    with pytest.raises(IdentificationError, match="too short"):
        identify([_record(rig, 100)], rig)
    with pytest.raises(IdentificationError, match="motionless"):
        identify([_record(rig, 1000)], rig)
    with pytest.raises(IdentificationError, match="saturated"):
        identify([_record(rig, 1000, u=np.ones(1000), phi=good.phi[:1000])], rig)
    with pytest.raises(IdentificationError, match="non-finite"):
        identify([_record(rig, 1000, phi=np.full(1000, np.nan))], rig)
    gappy = Record(
        t=np.delete(good.t, 500), u=np.delete(good.u, 500), p=np.delete(good.p, 500), phi=np.delete(good.phi, 500)
    )
    with pytest.raises(IdentificationError, match="not evenly spaced"):
        identify([gappy], rig)
    with pytest.raises(IdentificationError, match="no records"):
        identify([], rig)


def test_bad_bags_are_one_clear_error(tmp_path) -> None:
    # a bag without the driver's measurements
    sim_bag = tmp_path / "sim"
    assert run_module("simulate", "--system", "rotary", "--duration", "1", "--out", str(sim_bag)).returncode == 0
    from pendulum_ros.analysis.bag import new_writer

    empty = tmp_path / "empty"
    with new_writer(empty) as w:
        from rosbags.typesys import Stores, get_typestore

        w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=get_typestore(Stores.ROS2_KILTED))
    nobag = tmp_path / "nothing"
    short = tmp_path / "short"
    assert (
        run_module(
            "experiment", "--system", "rotary", "--kind", "step", "--duration", "1", "--out", str(short)
        ).returncode
        == 0
    )
    cases = [
        (empty, "joint_states is empty"),
        (nobag, "no such bag"),
        (short, "too short"),
        (sim_bag, None),  # the simulate bag has joint_states with the input: it is usable, but too short
    ]
    for bag, words in cases:
        out = run_module("identify", str(bag), "--system", "rotary", "--out", str(tmp_path / "x.yaml"))
        assert out.returncode == 2, (bag, out.stdout, out.stderr)
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), out.stderr
        if words:
            assert words in lines[0], lines[0]
    assert not (tmp_path / "x.yaml").exists()
    # a bag of other topics only
    other = tmp_path / "other"
    with new_writer(other) as w:
        w.add_connection("/command", "std_msgs/msg/Float64", typestore=get_typestore(Stores.ROS2_KILTED))
    out = run_module("identify", str(other), "--system", "rotary", "--out", str(tmp_path / "x.yaml"))
    assert out.returncode == 2 and "no topic /joint_states" in out.stderr


def test_experiment_refuses_unsafe_amplitude_and_overwrite(tmp_path) -> None:
    out = run_module(
        "experiment", "--system", "linear", "--kind", "step", "--amplitude", "0.9", "--out", str(tmp_path / "a")
    )
    assert out.returncode == 2 and "half the input limit" in out.stderr
    assert (
        run_module(
            "experiment", "--system", "linear", "--kind", "free", "--duration", "2", "--out", str(tmp_path / "b")
        ).returncode
        == 0
    )
    out = run_module("experiment", "--system", "linear", "--kind", "free", "--out", str(tmp_path / "b"))
    assert out.returncode == 2 and "refusing to overwrite" in out.stderr
