"""The command-line entry points: python -m pendulum_ros NAME, the design report, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import run_module

from pendulum_ros.__main__ import EXECUTABLES


@pytest.mark.parametrize("system", ["linear", "rotary"])
def test_design_json_is_one_object_with_the_keys(system) -> None:
    out = run_module("design", "--system", system, "--json")
    assert out.returncode == 0, out.stderr
    rep = json.loads(out.stdout)
    for key in ("A", "B", "C", "D", "poles", "zeros_phi", "zeros_x", "tf_phi", "tf_x"):
        assert key in rep, key
    assert np.array(rep["A"]).shape == (4, 4) and np.array(rep["B"]).shape == (4, 1)
    assert np.array(rep["C"]).shape == (2, 4) and np.array(rep["D"]).shape == (2, 1)
    assert rep["tf_phi"]["den"][0] == pytest.approx(1.0)
    unstable = [p for p in rep["poles"] if p[0] > 1e-6]
    assert len(unstable) == 1


def test_design_text_report_names_the_rig() -> None:
    out = run_module("design", "--system", "rotary")
    assert out.returncode == 0, out.stderr
    assert "rotary rig" in out.stdout and "P_theta(s)" in out.stdout and "poles" in out.stdout


def test_design_reads_another_config(tmp_path) -> None:
    from conftest import REPO

    text = (REPO / "config" / "linear.yaml").read_text().replace("K: 5.98", "K: 2.99", 1)
    (tmp_path / "half.yaml").write_text(text)
    out = run_module("design", "--system", "linear", "--config", str(tmp_path / "half.yaml"), "--json")
    assert out.returncode == 0, out.stderr
    base = json.loads(run_module("design", "--system", "linear", "--json").stdout)
    half = json.loads(out.stdout)
    # K is in the design set too? only the nonlinear model changed, so the design is the same ...
    assert half["B"] == base["B"]
    text = text.replace("      K: 5.98\n      K1: 0.006", "      K: 2.99\n      K1: 0.006")
    (tmp_path / "half.yaml").write_text(text)
    half = json.loads(
        run_module("design", "--system", "linear", "--config", str(tmp_path / "half.yaml"), "--json").stdout
    )
    # ... and a changed design coefficient changes the computed B (nothing is a pasted number)
    assert half["B"][0][0] == pytest.approx(base["B"][0][0] / 2)


def test_bad_config_is_one_line_and_exit_2(tmp_path) -> None:
    (tmp_path / "bad.yaml").write_text("/**:\n  ros__parameters:\n    system: linear\n")
    out = run_module("design", "--system", "linear", "--config", str(tmp_path / "bad.yaml"))
    assert out.returncode == 2
    assert out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.yaml: key 'joints': missing" in lines[0]


def test_unknown_system_is_rejected() -> None:
    out = run_module("design", "--system", "furuta")
    assert out.returncode == 2 and "invalid choice: 'furuta'" in out.stderr


def test_unknown_executable_and_listing() -> None:
    out = run_module("nope")
    assert out.returncode == 2 and "unknown executable 'nope'" in out.stderr
    out = run_module("--help")
    assert out.returncode == 0
    for name in EXECUTABLES:
        assert name in out.stdout


def test_demo_main_job_runs_the_graph(tmp_path) -> None:
    from pendulum_ros.analysis.bag import read_bag

    out = run_module(
        "demo",
        "--out",
        str(tmp_path),
        "--duration",
        "6",
        timeout=600,
        env={"ROS_DOMAIN_ID": "87", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"},
    )
    assert out.returncode == 0, out.stdout + out.stderr
    assert "== linear rig" in out.stdout and "== rotary rig" in out.stdout
    assert out.stdout.count("modes: idle -> swingup -> catch -> balance;") == 2, out.stdout
    bags = sorted(tmp_path.glob("*/*"))
    assert [b.name for b in bags] == ["linear", "rotary"]
    modes = read_bag(bags[1])["/supervisor/mode"].fields["data"]
    assert modes[-1].startswith("balance")
