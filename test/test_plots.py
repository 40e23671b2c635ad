"""plot: the figures of a real run are written and are non-trivial images; bad input is one error."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import run_module


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp("plots")
    out = []
    for law in ("energy", "sine"):
        bag = d / law
        res = run_module(
            "simulate", "--system", "rotary", "--swingup", law, "--duration", "6", "--step", "0.5@4", "--out", str(bag)
        )
        assert res.returncode == 0, res.stderr
        out.append(bag)
    return out


def _nontrivial(png) -> None:
    import matplotlib.image as mpimg

    assert png.stat().st_size > 10_000, png
    img = mpimg.imread(png)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 400
    # many distinct colours and real structure, not a blank canvas
    assert np.std(img[..., :3]) > 0.05
    assert len(np.unique((img[..., :3] * 255).astype(int).reshape(-1, 3), axis=0)) > 50


def test_plot_one_run(bags, tmp_path) -> None:
    res = run_module("plot", str(bags[0]), "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    assert names == sorted(f"energy_{k}.png" for k in ("overview", "angle", "position", "control", "estimate"))
    for png in tmp_path.glob("*.png"):
        _nontrivial(png)


def test_plot_compare(bags, tmp_path) -> None:
    res = run_module(
        "plot", *map(str, bags), "--compare", "--labels", "energy (3.3),sine (3.7)", "--out", str(tmp_path)
    )
    assert res.returncode == 0, res.stderr
    for key in ("angle", "position", "control"):
        _nontrivial(tmp_path / f"compare_{key}.png")


def test_plot_bad_input(tmp_path, bags) -> None:
    res = run_module("plot", str(tmp_path / "missing"), "--out", str(tmp_path))
    assert res.returncode == 2 and "no such bag" in res.stderr
    from rosbags.typesys import Stores, get_typestore

    from pendulum_ros.analysis.bag import new_writer

    empty = tmp_path / "empty"
    with new_writer(empty) as w:
        w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=get_typestore(Stores.ROS2_KILTED))
    res = run_module("plot", str(empty), "--out", str(tmp_path))
    assert res.returncode == 2 and "nothing to plot" in res.stderr
    res = run_module("plot", *map(str, bags), "--compare", "--labels", "one", "--out", str(tmp_path))
    assert res.returncode == 2 and "1 labels for 2 bags" in res.stderr
