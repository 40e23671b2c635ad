"""plot: the figures of a real run are written and are non-trivial images; bad input is one error."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import run_module
from run_fakes import BALANCE, CATCH, ERROR, fake_bag

from pendulum_ros.analysis import plots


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
    assert names == sorted(
        f"energy_{k}.png" for k in ("overview", "balance", "angle", "position", "control", "estimate")
    )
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


# ------------------------------------------------------------ figure content (from the figure objects)


@pytest.fixture(scope="module")
def fakes(tmp_path_factory):
    """A linear run that balances at -π and a rotary one that balances at +π (known signals)."""
    d = tmp_path_factory.mktemp("fake_plots")
    lin, lin_run = fake_bag(d / "lin", "linear", upright=-math.pi)
    rot, rot_run = fake_bag(d / "rot", "rotary", upright=math.pi)
    return {"linear": (plots.RunData(lin), lin_run), "rotary": (plots.RunData(rot), rot_run)}


@pytest.fixture(scope="module")
def plt():
    p = plots._mpl()
    yield p
    p.close("all")


def _lines(ax) -> dict:
    return {ln.get_label(): ln for ln in ax.get_lines()}


def _bands(ax) -> list[tuple[float, float, str]]:
    """(x0, x1, label) of the shaded mode bands of an axes (its rectangle patches)."""
    return [(p.get_x(), p.get_x() + p.get_width(), p.get_label()) for p in ax.patches]


def _legends_outside(fig) -> None:
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        leg = ax.get_legend()
        if leg is not None:
            assert leg.get_window_extent(renderer).x0 >= ax.get_window_extent(renderer).x1 - 1, ax.get_ylabel()
        assert ax.xaxis.get_gridlines()[0].get_visible(), f"no grid on {ax.get_ylabel()!r}"


def test_upright_guides_are_where_the_trace_balances(plt) -> None:
    fig, ax = plt.subplots()
    assert plots.upright_guides(ax, np.array([0.0, -2.0, -math.pi, -3.1])) == [-math.pi]
    assert plots.upright_guides(ax, np.array([0.0, 2.0, math.pi])) == [math.pi]
    assert plots.upright_guides(ax, np.array([0.0, 7.9, 3 * math.pi])) == [math.pi, 3 * math.pi]
    assert [ln.get_ydata()[0] for ln in ax.get_lines()] == [-math.pi, math.pi, math.pi, 3 * math.pi]
    plt.close(fig)


def test_wrapped_trace_breaks_at_the_wraps() -> None:
    phi = np.array([0.0, 3.0, 3.3, math.pi, -math.pi, 7.9])
    assert np.allclose(
        plots.wrapped_upright(phi), [-math.pi, 3.0 - math.pi, 3.3 - math.pi, 0.0, 0.0, 7.9 - 3 * math.pi]
    )
    y = plots.wrapped_trace(np.array([3.0, 3.3, 3.0]))  # 3.0 - π < 0, 3.3 - π > 0: no jump
    assert not np.isnan(y).any()
    y = plots.wrapped_trace(np.array([0.1, -0.1, -0.2]))  # through the downward position: a 2π jump
    assert np.isnan(y[1]) and not np.isnan(y[[0, 2]]).any()


def test_overview_linear_upright_at_minus_pi_zoom_bands_grid_legends(fakes, plt) -> None:
    run, raw = fakes["linear"]
    fig = plots.overview_figure(plt, run)
    angle, zoom, position, control = fig.axes
    guides = [ln.get_ydata()[0] for ln in angle.get_lines() if ln.get_linestyle() == ":"]
    assert guides == [-math.pi, math.pi]  # the swing (2.8 rad) comes near +π too
    assert _lines(angle)[plots.UPRIGHT_LABEL].get_ydata()[0] == -math.pi
    assert np.allclose(_lines(angle)["φ measured"].get_ydata(), raw.x[:, 3])
    zl = _lines(zoom)["φ − π (wrapped)"].get_ydata()
    assert np.allclose(zl, plots.wrapped_trace(raw.x[:, 3]), equal_nan=True)
    balance = raw.t >= CATCH
    assert np.allclose(zl[balance], raw.x[balance, 3] + math.pi)  # -π is the upright: 0 in the zoom
    wobble = np.max(np.abs(raw.x[raw.t >= BALANCE, 3] + math.pi))
    assert 0.04 < wobble < 0.06 and zoom.get_ylim() == pytest.approx((-1.3 * wobble, 1.3 * wobble), rel=0.02)
    for ax in (angle, zoom, position, control):
        assert [b[2] for b in _bands(ax)] == ["swingup", "catch", "balance"]
        (s0, s1, _), (c0, c1, _), (b0, b1, _) = _bands(ax)
        assert (s0, s1, c1, b1) == pytest.approx((0.0, CATCH, BALANCE, raw.t[-1]), abs=0.011)
    _legends_outside(fig)
    plt.close(fig)


def test_estimate_figure_draws_the_estimation_errors(fakes, plt) -> None:
    for run, raw in fakes.values():
        pos = raw.rig.joints[0]
        fig = plots.estimate_figure(plt, run)
        assert len(fig.axes) == 4
        vel_err, pos_err = _lines(fig.axes[2]), _lines(fig.axes[3])
        assert np.allclose(vel_err[f"{pos} velocity error"].get_ydata(), ERROR[0], atol=1e-9)
        assert np.allclose(vel_err["φ̇ error"].get_ydata(), ERROR[2], atol=1e-9)
        assert np.allclose(pos_err[f"{pos} error"].get_ydata(), ERROR[1], atol=1e-9)
        assert np.allclose(pos_err["φ error"].get_ydata(), ERROR[3], atol=1e-9)
        assert {"ground truth", "estimate"} <= set(_lines(fig.axes[0]))
        _legends_outside(fig)
        plt.close(fig)


def test_compare_wraps_phi_and_has_one_mode_row_per_run(fakes, plt) -> None:
    runs = [fakes["linear"][0], fakes["rotary"][0]]
    figs = plots.compare_figures(plt, runs, ["lin", "rot"])
    assert set(figs) == {"angle", "position", "control"}
    ax, rows = figs["angle"].axes
    for label, system, upright in (("lin", "linear", -math.pi), ("rot", "rotary", math.pi)):
        y, raw = _lines(ax)[label].get_ydata(), fakes[system][1]
        assert np.nanmin(y) >= -math.pi and np.nanmax(y) < math.pi and np.isnan(y).any()  # wrapped, broken at wraps
        balance = raw.t >= CATCH  # one balances at -π, the other at +π: both at 0 here
        assert np.allclose(y[balance], raw.x[balance, 3] - upright)
    assert [t.get_text() for t in rows.get_yticklabels()] == ["lin", "rot"]
    # two runs x three modes, each in its own row (the top row is the first run); plus three legend proxies
    spans = [(p.get_y(), p.get_y() + p.get_height()) for p in rows.patches if p.get_width() > 0]
    assert len(spans) == 6
    assert sum(1 for lo, hi in spans if lo >= 0.5) == 3 and sum(1 for lo, hi in spans if hi <= 0.5) == 3
    for fig in figs.values():
        _legends_outside(fig)
        plt.close(fig)
