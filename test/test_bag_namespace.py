"""A bag of a rig recorded under a namespace (``-r __ns:=/rig_a``) is read without naming it:
summary, plots and identification find the one namespace; several are one clear error."""

from __future__ import annotations

import numpy as np
import pytest

from pendulum_ros.analysis.bag import (
    BagError,
    read_bag,
    read_record,
    rig_prefix,
    run_epoch,
    summarize_bag,
    write_record,
    write_run,
)
from pendulum_ros.analysis.plots import RunData, plot_run
from pendulum_ros.loop.closed_loop import Experiment, run_experiment
from pendulum_ros.params import load_system
from pendulum_ros.plant.identify import Record


@pytest.fixture(scope="module")
def namespaced(tmp_path_factory):
    """The same simulated rotary run written at the root and under /rig_a."""
    run = run_experiment(load_system("rotary"), Experiment(duration=3.0))
    d = tmp_path_factory.mktemp("ns")
    return write_run(run, d / "root"), write_run(run, d / "rig_a", namespace="/rig_a")


def test_the_one_namespace_of_a_bag_is_found(namespaced) -> None:
    root, ns = namespaced
    expected = summarize_bag(root)
    assert expected["samples"] == 600 and "balance" in expected["modes"]
    assert summarize_bag(ns) == summarize_bag(ns, "/rig_a") == summarize_bag(ns, "rig_a/")
    assert summarize_bag(ns)["modes"] == expected["modes"]
    assert run_epoch(read_bag(ns)) == run_epoch(read_bag(ns), "/rig_a") == 0.0


def test_naming_another_namespace_is_the_missing_topic_error(namespaced) -> None:
    _root, ns = namespaced
    with pytest.raises(BagError, match="no messages on /rig_b/joint_states"):
        summarize_bag(ns, "/rig_b")
    with pytest.raises(BagError, match="no messages on /joint_states"):
        summarize_bag(ns, "/")  # the root, named


def test_plots_and_identification_read_a_namespaced_bag(namespaced, tmp_path) -> None:
    root, ns = namespaced
    a, b = RunData(root), RunData(ns)
    assert len(a.t) == len(b.t) == 600 and (a.phi == b.phi).all()
    files = plot_run(ns, tmp_path / "png")
    assert files and all(f.stat().st_size > 10_000 for f in files)
    rig = load_system("rotary")
    record = read_record(write_record(Record(a.t, np.sin(a.t), a.p, a.phi), rig, tmp_path / "rec_root"))
    again = read_record(write_record(record, rig, tmp_path / "rec_ns", namespace="/rig_a"))
    assert len(again.t) > 500 and (again.u == record.u).all() and (again.phi == record.phi).all()


def test_several_rigs_in_one_bag_are_one_error_naming_them() -> None:
    names = ["/rig_a/joint_states", "/rig_b/joint_states", "/rig_a/supervisor/mode", "/rosout"]
    with pytest.raises(BagError, match=r"rigs of /rig_a, /rig_b: choose one with --namespace"):
        rig_prefix(names, None, "two.mcap")
    assert rig_prefix(names, "/rig_b", "two.mcap") == "/rig_b"
    assert rig_prefix(["/joint_states", "/rig_a/joint_states"], None, "x") == ""  # the root's, as before
    assert rig_prefix(["/rosout"], None, "x") == ""  # none: the caller's missing-topic error
