"""animate: frames hold the right sample, the rig is drawn where the geometry puts it, bad input is one line."""

from __future__ import annotations

import math

import numpy as np
import pytest
from run_fakes import BALANCE, CATCH, fake_bag

from pendulum_ros.__main__ import main as pendulum_main
from pendulum_ros.analysis import animation
from pendulum_ros.analysis.plots import RunData
from pendulum_ros.params import load_system
from pendulum_ros.plant.geometry import G, RigGeometry


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp("anim")
    return {s: fake_bag(d / s, s, duration=2.0) for s in ("linear", "rotary")}


def test_geometry_from_the_coefficients() -> None:
    lin, rot = (RigGeometry.from_rig(load_system(s)) for s in ("linear", "rotary"))
    assert lin.pendulum_length == pytest.approx(G / 10.84**2)
    assert lin.arm_radius == 0.0 and lin.travel_limit == 1.0 and lin.max_speed == pytest.approx(5.98 / 3.42)
    assert rot.pendulum_length == pytest.approx(G / 8.83**2)
    assert rot.arm_radius == pytest.approx(1.7485 * G / 8.83**2)
    assert rot.travel_limit == pytest.approx(2 * math.pi)
    # hanging, upright and sideways bobs (conventions: phi = 0 down, counter-clockwise positive)
    ell, r = rot.pendulum_length, rot.arm_radius
    assert lin.bob(0.3, 0.0) == pytest.approx((0.3, 0.0, -lin.pendulum_length))
    assert lin.bob(0.3, math.pi / 2) == pytest.approx((0.3 + lin.pendulum_length, 0.0, 0.0), abs=1e-12)
    assert rot.bob(0.0, math.pi) == pytest.approx((r, 0.0, ell), abs=1e-12)
    assert rot.bob(math.pi / 2, math.pi / 2) == pytest.approx((-ell, r, 0.0), abs=1e-12)


def test_frames_hold_the_last_sample_and_follow_speed(bags) -> None:
    run = RunData(bags["linear"][0])
    f = animation.frame_series(run, fps=10.0, speed=0.5)
    assert np.allclose(np.diff(f.t), 0.05) and f.t[-1] == pytest.approx(2.0)
    assert len(f.t) == 41
    assert np.all(run.t[f.sample] <= f.t + 1e-9) and np.all(f.t - run.t[f.sample] < 0.01 + 1e-9)
    raw = bags["linear"][1]
    assert np.allclose(f.phi, raw.x[f.sample, 3]) and np.allclose(f.p, raw.x[f.sample, 1])
    assert np.allclose(f.u, raw.u[f.sample])
    expected = ["swingup" if t < CATCH - 1e-9 else "catch" if t < BALANCE - 1e-9 else "balance" for t in f.t]
    assert list(f.mode) == expected
    fast = animation.frame_series(run, fps=20.0, speed=2.0)
    assert len(fast.t) == 21  # 2 s of rig time in 1 s of playback at 20 fps
    for fps, speed, what in ((0.5, 1.0, "--fps"), (20.0, 0.0, "--speed"), (20.0, math.nan, "--speed")):
        with pytest.raises(animation.AnimationError, match=what):
            animation.frame_series(run, fps=fps, speed=speed)


@pytest.mark.parametrize("system", ["linear", "rotary"])
def test_each_frame_draws_the_rig_where_the_geometry_puts_it(bags, system) -> None:
    run = RunData(bags[system][0])
    geo = animation.rig_geometry(run)
    assert geo.system == system
    anim = animation.RigAnimation(run, geo, fps=5.0, speed=1.0, dpi=40)
    try:
        for i in (0, 3, 6, len(anim) - 1):
            anim.draw(i)
            f = anim.frames
            p, phi = float(f.p[i]), float(f.phi[i])
            x, y, z = geo.bob(p, phi)
            bx, by = anim.bob.get_xydata()[0]
            if system == "linear":
                assert (bx, by) == pytest.approx((x, z))
                assert anim.cart.get_x() + anim.cart.get_width() / 2 == pytest.approx(p)
            else:
                assert anim.arm.get_xydata()[-1] == pytest.approx(geo.arm_radius * np.array([math.cos(p), math.sin(p)]))
                assert anim.bob_top.get_xydata()[0] == pytest.approx((x, y))
                assert (bx, by) == pytest.approx((geo.pendulum_length * math.sin(phi), z))
            assert anim.cursor.get_xdata()[0] == pytest.approx(f.t[i])
            text = anim.label.get_text()
            assert f"t = {f.t[i]:5.2f} s" in text and f"mode: {f.mode[i]}" in text and f"u = {f.u[i]:+.2f}" in text
    finally:
        anim.plt.close(anim.fig)


def test_gif_is_written_with_every_frame(bags, tmp_path) -> None:
    from PIL import Image

    out = tmp_path / "run.gif"
    path, frames = animation.animate(bags["rotary"][0], out, speed=2.0, fps=4.0, dpi=30)
    assert path == out and frames == 5  # 2 s at 2x speed, 4 fps: t = 0, 0.5, ... 2.0
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == frames and im.info["duration"] == 250
        first = np.asarray(im.convert("RGB"))
        im.seek(frames - 1)
        last = np.asarray(im.convert("RGB"))
    assert first.shape == last.shape and np.any(first != last)  # the rig moved


def test_animate_cli_bad_inputs_are_one_line(bags, tmp_path, capsys, monkeypatch) -> None:
    import matplotlib

    bag = str(bags["linear"][0])
    monkeypatch.setitem(matplotlib.rcParams, "animation.ffmpeg_path", str(tmp_path / "no-ffmpeg"))
    cases = [
        ([bag, "--out", str(tmp_path / "a.png")], "--out must end in .gif or .mp4"),
        ([bag, "--out", str(tmp_path / "a.mp4")], "an .mp4 needs ffmpeg, and none was found"),
        ([bag, "--out", str(tmp_path / "a.gif"), "--speed", "0"], "--speed must be in [0.01, 10]"),
        ([bag, "--out", str(tmp_path / "a.gif"), "--fps", "nan"], "--fps must be in [1, 60]"),
        ([str(tmp_path / "missing"), "--out", str(tmp_path / "a.gif")], "no such bag"),
    ]
    for argv, message in cases:
        code = _exit_code(["animate", *argv])
        err = capsys.readouterr().err
        assert code == 2, (argv, err)
        assert message in err and len(err.strip().splitlines()) == 1, (argv, err)
    assert not list(tmp_path.glob("a.*"))


def _exit_code(argv: list[str]) -> int:
    """``python -m pendulum_ros ARGV`` in this process: its return value or SystemExit code."""
    try:
        return pendulum_main(argv)
    except SystemExit as exc:
        return int(exc.code)
