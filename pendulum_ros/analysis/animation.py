"""An animation of a recorded run: the rig drawn from its bag, frame by frame (matplotlib, headless).

The linear rig is the cart on its rail with the pendulum; the rotary rig is the arm seen from
above beside the pendulum seen from outside the arm's tip (positive arm travel to the right).
Lengths come from the rig's coefficients (:class:`~pendulum_ros.plant.geometry.RigGeometry`).
Each frame shows the last sample at or before its rig time (sample and hold): the measured
``joint_states``, the ``command`` u (an arrow on the cart or the arm tip) and the mode; a strip
under the rig traces u and φ − π with a cursor. ``speed`` < 1 slows the run down.
A GIF goes through matplotlib's PillowWriter; an mp4 needs an ffmpeg program.
"""

from __future__ import annotations

import math
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..params import load_system
from ..plant.geometry import RigGeometry
from .bag import BagError
from .plots import MODE_COLORS, RunData, _mpl, _shade, wrapped_trace, wrapped_upright

SYSTEM_OF_JOINT = {"cart": "linear", "arm": "rotary"}
#: The trail behind the bob [s of rig time].
TRAIL = 0.4


class AnimationError(BagError):
    """The animation cannot be made (bad output name, no ffmpeg for an mp4, bad speed ...)."""


@dataclass(frozen=True)
class FrameSeries:
    """What each frame shows: rig time [s], position [m | rad], φ [rad], u [-], mode."""

    t: NDArray[np.float64]
    sample: NDArray[np.int64]
    p: NDArray[np.float64]
    phi: NDArray[np.float64]
    u: NDArray[np.float64]
    mode: tuple[str, ...]


def _held(t_frames: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.int64]:
    """Index of the last sample at or before each frame time (the first sample before it starts)."""
    return np.clip(np.searchsorted(t, t_frames, side="right") - 1, 0, len(t) - 1)


def frame_series(run: RunData, fps: float, speed: float) -> FrameSeries:
    """Frames at ``fps`` frames per second of playback, ``speed`` seconds of rig time per second."""
    if not (math.isfinite(fps) and 1.0 <= fps <= 60.0):
        raise AnimationError(f"--fps must be within 1..60, got {fps}")
    if not (math.isfinite(speed) and 0.01 <= speed <= 10.0):
        raise AnimationError(f"--speed must be within 0.01..10 (1 = real time), got {speed}")
    step = speed / fps
    tf = np.arange(0.0, float(run.t[-1]) + 0.5 * step, step)
    k = _held(tf, run.t)
    if run.command is not None:
        ct = run.command.t - run.t0
        u = np.where(tf >= ct[0], np.asarray(run.command.fields["data"], dtype=float)[_held(tf, ct)], 0.0)
    else:
        u = np.zeros_like(tf)
    modes = []
    for t in tf:
        names = [m for a, _, m in run.bands if a <= t]
        modes.append(names[-1] if names else "-")
    return FrameSeries(tf, k, run.p[k], run.phi[k], u, tuple(modes))


class RigAnimation:
    """The figure of one run and :meth:`draw` of frame ``i`` (the artists it moved)."""

    def __init__(self, run: RunData, geometry: RigGeometry, fps: float = 20.0, speed: float = 1.0, dpi: int = 80):
        self.plt = _mpl()
        self.run, self.geo, self.fps, self.speed = run, geometry, fps, speed
        self.frames = frame_series(run, fps, speed)
        linear = geometry.system == "linear"
        self.fig = self.plt.figure(figsize=(7.2, 4.6) if linear else (7.2, 5.0), dpi=dpi)
        grid = self.fig.add_gridspec(
            2, 2, height_ratios=(2.6, 1.0), hspace=0.55, wspace=0.25, top=0.8, bottom=0.1, left=0.08, right=0.97
        )
        if linear:
            self.ax_rig = self.fig.add_subplot(grid[0, :])
            self.ax_side = self.ax_rig
        else:
            self.ax_rig = self.fig.add_subplot(grid[0, 0])
            self.ax_side = self.fig.add_subplot(grid[0, 1])
        self.ax_strip = self.fig.add_subplot(grid[1, :])
        self._strip()
        (self._linear_scene if linear else self._rotary_scene)()
        self.label = self.fig.text(0.02, 0.965, "", fontsize=10, family="monospace", va="top")
        self.fig.suptitle(
            f"{geometry.system} rig, {self._speed_text()}\nbag: {run.name}", x=0.98, ha="right", fontsize=9
        )

    def _speed_text(self) -> str:
        return "real time" if self.speed == 1.0 else f"{self.speed:g}x speed"

    def __len__(self) -> int:
        return len(self.frames.t)

    # ------------------------------------------------------------------ scenes
    def _strip(self) -> None:
        ax, run = self.ax_strip, self.run
        _shade(ax, run)
        if run.command is not None:
            ax.step(run.command.t - run.t0, run.command.fields["data"], where="post", color="C2", lw=0.7, label="u")
        ax.plot(run.t, wrapped_trace(run.phi), color="C0", lw=0.8, label="φ − π (wrapped) [rad]")
        ax.set_xlim(0.0, float(run.t[-1]))
        ax.set_ylim(-math.pi, math.pi)
        ax.set_xlabel("rig time [s]")
        ax.grid(True, lw=0.3, alpha=0.6)
        ax.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=6, fontsize=7, frameon=False, borderaxespad=0.1)
        self.cursor = ax.axvline(0.0, color="k", lw=1.0)

    def _linear_scene(self) -> None:
        ax, g, run = self.ax_rig, self.geo, self.run
        ell = g.pendulum_length
        lo = max(float(run.p.min()) - 1.6 * ell, -g.travel_limit - 0.3 * ell)
        hi = min(float(run.p.max()) + 1.6 * ell, g.travel_limit + 0.3 * ell)
        ax.set_xlim(lo, hi)
        ax.set_ylim(-1.4 * ell, 1.4 * ell)
        ax.set_aspect("equal")
        ax.axhline(0.0, color="0.4", lw=2, zorder=1)
        for edge in (-g.travel_limit, g.travel_limit):
            ax.axvline(edge, color="r", lw=2)
        ax.set_xlabel(f"{g.joints[0]} position [m] (rail ±{g.travel_limit:g} m)")
        ax.set_yticks([])
        w, h = 0.8 * ell, 0.3 * ell
        self.cart = self.plt.Rectangle((-w / 2, -h / 2), w, h, color="C0", zorder=3)
        ax.add_patch(self.cart)
        self._pendulum_artists(ax)

    def _rotary_scene(self) -> None:
        ax, g = self.ax_rig, self.geo
        r, ell = g.arm_radius, g.pendulum_length
        lim = 1.15 * (r + ell)
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.add_patch(self.plt.Circle((0, 0), r, fill=False, ls=":", color="0.5"))
        ax.set_title("arm from above", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        (self.arm,) = ax.plot([], [], color="C0", lw=4, solid_capstyle="round", zorder=3)
        (self.bob_top,) = ax.plot([], [], "o", color="C3", ms=6, zorder=4)
        side = self.ax_side
        side.set_xlim(-1.4 * ell, 1.4 * ell)
        side.set_ylim(-1.4 * ell, 1.4 * ell)
        side.set_aspect("equal")
        side.set_title("pendulum from outside the arm tip", fontsize=9)
        side.set_xlabel("→ positive arm travel")
        side.set_xticks([])
        side.set_yticks([])
        side.plot([0], [0], "s", color="C0", ms=8)
        self._pendulum_artists(side)

    def _pendulum_artists(self, ax) -> None:
        (self.rod,) = ax.plot([], [], color="C3", lw=3, solid_capstyle="round", zorder=4)
        (self.bob,) = ax.plot([], [], "o", color="C3", ms=9, zorder=5)
        (self.trail,) = ax.plot([], [], color="C3", lw=0.8, alpha=0.4, zorder=2)
        self.arrow = ax.annotate(
            "", xy=(0, 0), xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": "C2", "lw": 2}, zorder=6
        )

    # ------------------------------------------------------------------ frames
    def pendulum_xy(self, p: float | NDArray, phi: float | NDArray) -> tuple:
        """Pivot and bob in the drawing's plane (the cart's rail plane or the side view)."""
        ell = self.geo.pendulum_length
        pivot_x = p if self.geo.system == "linear" else 0.0 * np.asarray(p)
        return pivot_x, pivot_x + ell * np.sin(phi), -ell * np.cos(phi)

    def draw(self, i: int) -> list:
        """Move every artist to frame ``i``; returns them (FuncAnimation's blit list)."""
        f, g = self.frames, self.geo
        p, phi, u, t = float(f.p[i]), float(f.phi[i]), float(f.u[i]), float(f.t[i])
        pivot, bx, by = self.pendulum_xy(p, phi)
        self.rod.set_data([pivot, bx], [0.0, by])
        self.bob.set_data([bx], [by])
        k = int(f.sample[i])
        k0 = int(np.searchsorted(self.run.t, self.run.t[k] - TRAIL))
        _, tx, ty = self.pendulum_xy(self.run.p[k0 : k + 1], self.run.phi[k0 : k + 1])
        self.trail.set_data(tx, ty)
        arrow_len = 0.9 * g.pendulum_length * u
        self.arrow.xy = (pivot + arrow_len, 0.0)
        self.arrow.set_position((pivot, 0.0))
        moved = [self.rod, self.bob, self.trail, self.arrow, self.cursor, self.label]
        if g.system == "linear":
            w, h = self.cart.get_width(), self.cart.get_height()
            self.cart.set_xy((p - w / 2, -h / 2))
            moved.append(self.cart)
        else:
            tip = (g.arm_radius * math.cos(p), g.arm_radius * math.sin(p))
            self.arm.set_data([0.0, tip[0]], [0.0, tip[1]])
            x, y, _ = g.bob(p, phi)
            self.bob_top.set_data([x], [y])
            moved += [self.arm, self.bob_top]
        self.cursor.set_xdata([t, t])
        unit = "m" if g.system == "linear" else "rad"
        self.label.set_text(
            f"t = {t:5.2f} s   mode: {f.mode[i]:<8s}  u = {u:+.2f}\n"
            f"{g.joints[0]} = {p:+.3f} {unit}   φ − π = {wrapped_upright(phi):+.3f} rad"
        )
        self.label.set_color(_mode_text_color(f.mode[i]))
        return moved

    def save(self, out: str | Path) -> Path:
        """Write the frames to ``out`` (.gif: PillowWriter; .mp4: ffmpeg) and close the figure."""
        from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter

        out = Path(out)
        writer = PillowWriter(fps=self.fps) if out.suffix == ".gif" else FFMpegWriter(fps=self.fps)
        anim = FuncAnimation(self.fig, self.draw, frames=len(self), blit=False, repeat=False)
        out.parent.mkdir(parents=True, exist_ok=True)
        try:
            anim.save(out, writer=writer, dpi=self.fig.dpi)
        finally:
            self.plt.close(self.fig)
        return out


def _mode_text_color(mode: str) -> str:
    return "k" if mode in ("balance", "catch", "swingup", "idle", "-") or mode not in MODE_COLORS else "#a00000"


def ffmpeg_path() -> str | None:
    """The ffmpeg matplotlib would run (its ``animation.ffmpeg_path`` setting), if it is on this machine."""
    import matplotlib

    return shutil.which(str(matplotlib.rcParams["animation.ffmpeg_path"]))


def check_output(out: str | Path) -> Path:
    """The output path, if its suffix is one this module writes and its writer is present."""
    out = Path(out)
    if out.suffix not in (".gif", ".mp4"):
        raise AnimationError(f"--out must end in .gif or .mp4, got {out.name!r}")
    if out.suffix == ".mp4" and ffmpeg_path() is None:
        raise AnimationError("an .mp4 needs ffmpeg, and none was found on PATH; write a .gif instead")
    return out


def rig_geometry(run: RunData, config: str | Path | None = None) -> RigGeometry:
    """The geometry of the rig whose joints the bag names (its packaged YAML, or ``config``)."""
    system = SYSTEM_OF_JOINT.get(run.joints[0])
    if system is None:
        raise AnimationError(f"{run.name}: position joint {run.joints[0]!r} is neither 'cart' nor 'arm'")
    return RigGeometry.from_rig(load_system(system, config))


def animate(
    bag: str | Path,
    out: str | Path,
    speed: float = 1.0,
    fps: float = 20.0,
    namespace: str | None = None,
    config: str | Path | None = None,
    dpi: int = 80,
) -> tuple[Path, int]:
    """Animate the run in ``bag`` into ``out``; returns the file and its number of frames."""
    out = check_output(out)
    run = RunData(bag, namespace)
    anim = RigAnimation(run, rig_geometry(run, config), fps=fps, speed=speed, dpi=dpi)
    return anim.save(out), len(anim)


__all__ = ["AnimationError", "FrameSeries", "RigAnimation", "animate", "check_output", "ffmpeg_path", "frame_series"]
