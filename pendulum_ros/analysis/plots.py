"""Thesis-style figures of runs (matplotlib, headless): angle, position + reference, control action.

Mode bands (swing-up, catch, balance, fallen, fault) are shaded behind every panel;
the estimate is drawn against the ground truth where a bag has it. Comparison
figures overlay several runs (as the thesis's figures 3.1-3.6 do for the swing-up laws).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

from .. import topics
from .bag import BagError, read_bag

MODE_COLORS = {"swingup": "#fde2b3", "catch": "#c6e2ff", "balance": "#d4f4d0", "fallen": "#f7c6c6", "fault": "#e0a0a0"}


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


class RunData:
    """The signals of one bag needed for plotting (times from the first measurement)."""

    def __init__(self, path: str | Path, namespace: str = "") -> None:
        ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
        bag = read_bag(path)
        js_name = f"{ns}/{topics.JOINT_STATES}"
        if js_name not in bag or len(bag[js_name]) == 0:
            raise BagError(f"{path}: no messages on {js_name}; nothing to plot")
        self.name = Path(path).name
        js = bag[js_name]
        self.t0 = js.t[0]
        self.joints = js.fields.get("name", ["p", "pendulum"])
        self.t = js.t - self.t0
        self.p, self.phi = js.fields["position"][:, 0], js.fields["position"][:, 1]

        def opt(topic: str):
            d = bag.get(f"{ns}/{topic}")
            return d if d is not None and len(d) else None

        self.truth = opt(topics.GROUND_TRUTH)
        self.estimate = opt(topics.STATE_ESTIMATE)
        self.command = opt(topics.COMMAND)
        self.reference = opt(topics.REFERENCE)
        mode = opt(topics.MODE)
        self.bands: list[tuple[float, float, str]] = []
        if mode is not None:
            mt = mode.t - self.t0
            names = [(m.split() or [""])[0] for m in mode.fields["data"]]
            end = self.t[-1]
            for i, (start, m) in enumerate(zip(mt, names)):
                stop = mt[i + 1] if i + 1 < len(mt) else end
                if self.bands and self.bands[-1][2] == m:
                    self.bands[-1] = (self.bands[-1][0], stop, m)
                else:
                    self.bands.append((start, stop, m))

    @property
    def unit(self) -> str:
        return "m" if self.joints[0] == "cart" else "rad"


def _shade(ax, run: RunData) -> None:
    seen = set()
    for a, b, m in run.bands:
        if m in MODE_COLORS:
            ax.axvspan(a, b, color=MODE_COLORS[m], alpha=0.6, lw=0, label=m if m not in seen else None)
            seen.add(m)


def _save(plt, fig, path: Path, files: list[Path]) -> None:
    fig.savefig(path, dpi=110)
    plt.close(fig)
    files.append(path)


def _overview(plt, run: RunData, out: Path, files: list[Path]) -> None:
    """Angle, position with its reference, and the control action, stacked."""
    pos_name = run.joints[0]
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ax = axes[0]
    _shade(ax, run)
    ax.plot(run.t, run.phi, color="C0", lw=1, label="φ measured")
    ax.axhline(math.pi, color="k", lw=0.5, ls=":")
    ax.set_ylabel("pendulum angle φ [rad]")
    ax.legend(loc="lower right", fontsize=8, ncol=3)
    ax = axes[1]
    _shade(ax, run)
    ax.plot(run.t, run.p, color="C1", lw=1, label=f"{pos_name} measured")
    if run.reference is not None:
        ax.plot(run.reference.t - run.t0, run.reference.fields["data"], color="k", lw=1, ls="--", label="reference")
    ax.set_ylabel(f"{pos_name} position [{run.unit}]")
    ax.legend(loc="lower right", fontsize=8)
    ax = axes[2]
    _shade(ax, run)
    if run.command is not None:
        ax.step(run.command.t - run.t0, run.command.fields["data"], where="post", color="C2", lw=0.8, label="u")
    ax.set_ylabel("control action u [-]")
    ax.set_xlabel("time [s]")
    ax.set_ylim(-1.05, 1.05)
    fig.suptitle(f"{run.name}: swing-up and balance")
    fig.tight_layout()
    _save(plt, fig, out / f"{run.name}_overview.png", files)


def _angle_and_position(plt, run: RunData, out: Path, files: list[Path]) -> None:
    """One figure each for the angle and the position (with its reference)."""
    pos_name = run.joints[0]
    for key, ylabel, series in (
        ("angle", "pendulum angle φ [rad]", [(run.t, run.phi, "φ")]),
        ("position", f"{pos_name} position [{run.unit}]", [(run.t, run.p, pos_name)]),
    ):
        fig, ax = plt.subplots(figsize=(8, 3.2))
        _shade(ax, run)
        for t, y, label in series:
            ax.plot(t, y, lw=1, label=label)
        if key == "position" and run.reference is not None:
            ax.plot(run.reference.t - run.t0, run.reference.fields["data"], "k--", lw=1, label="reference")
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=8)
        fig.tight_layout()
        _save(plt, fig, out / f"{run.name}_{key}.png", files)


def _control(plt, run: RunData, out: Path, files: list[Path]) -> None:
    """The control action as held (zero-order hold), if the bag has it."""
    if run.command is None:
        return
    fig, ax = plt.subplots(figsize=(8, 3.2))
    _shade(ax, run)
    ax.step(run.command.t - run.t0, run.command.fields["data"], where="post", lw=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("control action u [-]")
    fig.tight_layout()
    _save(plt, fig, out / f"{run.name}_control.png", files)


def _estimate(plt, run: RunData, out: Path, files: list[Path]) -> None:
    """Estimated velocities against the ground truth, if the bag has both."""
    if run.truth is None or run.estimate is None:
        return
    pos_name = run.joints[0]
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    te, tt = run.estimate.t - run.t0, run.truth.t - run.t0
    for i, (ax, label) in enumerate(zip(axes, (f"{pos_name} velocity [{run.unit}/s]", "pendulum speed φ̇ [rad/s]"))):
        _shade(ax, run)
        ax.plot(tt, run.truth.fields["velocity"][:, i], "k", lw=1.2, label="ground truth")
        ax.plot(te, run.estimate.fields["velocity"][:, i], "C3", lw=0.8, ls="--", label="estimate")
        ax.set_ylabel(label)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    _save(plt, fig, out / f"{run.name}_estimate.png", files)


def plot_run(path: str | Path, out: str | Path, namespace: str = "") -> list[Path]:
    """Write the figures of one run into ``out``; returns the files written."""
    plt = _mpl()
    run = RunData(path, namespace)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    for step in (_overview, _angle_and_position, _control, _estimate):
        step(plt, run, out, files)
    return files


def plot_compare(
    paths: Sequence[str | Path], out: str | Path, labels: Sequence[str] | None = None, namespace: str = ""
) -> list[Path]:
    """Overlay several runs: angle, position, control action (one figure each)."""
    plt = _mpl()
    runs = [RunData(p, namespace) for p in paths]
    labels = list(labels) if labels else [r.name for r in runs]
    if len(labels) != len(runs):
        raise BagError(f"{len(labels)} labels for {len(runs)} bags")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for key, ylabel in (
        ("angle", "pendulum angle φ [rad]"),
        ("position", f"{runs[0].joints[0]} position [{runs[0].unit}]"),
        ("control", "control action u [-]"),
    ):
        fig, ax = plt.subplots(figsize=(8, 3.6))
        for run, label in zip(runs, labels):
            if key == "angle":
                ax.plot(run.t, run.phi, lw=1, label=label)
            elif key == "position":
                ax.plot(run.t, run.p, lw=1, label=label)
            elif run.command is not None:
                ax.step(run.command.t - run.t0, run.command.fields["data"], where="post", lw=0.7, label=label)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=8)
        fig.tight_layout()
        files.append(out / f"compare_{key}.png")
        fig.savefig(files[-1], dpi=110)
        plt.close(fig)
    return files


__all__ = ["plot_run", "plot_compare", "RunData"]
