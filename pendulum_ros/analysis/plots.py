"""Thesis-style figures of runs (matplotlib, headless): angle, position + reference, control action.

Mode bands (swing-up, catch, balance, fallen, fault) are shaded behind every panel;
dotted guides mark the uprights (φ = ±π, ±3π ... within the data: the linear rig balances
at −π); the balance zoom draws φ − π wrapped to [−π, π), so every upright is 0; the estimate
is drawn against the ground truth, with its error, where a bag has both. Legends sit outside
the data (right of the axes). Comparison figures overlay several runs (as the thesis's
figures 3.1-3.6 do for the swing-up laws), φ wrapped, with one mode-band row per run.

Each figure is built by a function that returns it (``run_figures``, ``compare_figures``),
so tests read the axes, lines and patches; ``plot_run`` / ``plot_compare`` save them as PNG.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .. import topics
from .bag import BagError, read_bag, rig_prefix

MODE_COLORS = {"swingup": "#fde2b3", "catch": "#c6e2ff", "balance": "#d4f4d0", "fallen": "#f7c6c6", "fault": "#e0a0a0"}
#: Modes whose samples set the balance zoom's range (the catch starts up to π/6 away: not a zoom).
ZOOM_MODES = ("balance",)
#: Where the balance figure starts: the first of these modes.
BALANCE_MODES = ("catch", "balance")
UPRIGHT_LABEL = "upright (φ = ±π)"
ANGLE_WRAPPED = "φ − π wrapped [rad] (0 = upright)"


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def wrapped_upright(phi: Any) -> Any:
    """φ − π wrapped to [−π, π) (elementwise): the deviation from the nearest upright."""
    return np.mod(np.asarray(phi, dtype=float), 2.0 * math.pi) - math.pi


def wrapped_trace(phi: Any) -> np.ndarray:
    """:func:`wrapped_upright` of a trace, NaN at each sample where it jumps by 2π (no vertical line)."""
    y = wrapped_upright(phi)
    y[1:][np.abs(np.diff(y)) > math.pi] = np.nan
    return y


class RunData:
    """The signals of one bag needed for plotting (times from the first measurement)."""

    def __init__(self, path: str | Path, namespace: str | None = None) -> None:
        bag = read_bag(path)
        ns = rig_prefix(bag, namespace, path)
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

    def in_modes(self, modes: Sequence[str]) -> np.ndarray:
        """Boolean mask of the samples inside bands of ``modes``."""
        mask = np.zeros(len(self.t), dtype=bool)
        for a, b, m in self.bands:
            if m in modes:
                mask |= (self.t >= a) & (self.t <= b)
        return mask


def _shade(ax, run: RunData) -> None:
    seen = set()
    for a, b, m in run.bands:
        if m in MODE_COLORS:
            ax.axvspan(a, b, color=MODE_COLORS[m], alpha=0.6, lw=0, label=m if m not in seen else None)
            seen.add(m)


def _finish(ax, legend: bool = True) -> None:
    """Grid, and the legend right of the axes (never over the data)."""
    ax.grid(True, lw=0.4, alpha=0.6)
    if legend and ax.get_legend_handles_labels()[1]:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False, borderaxespad=0.0)


def upright_guides(ax, phi: np.ndarray) -> list[float]:
    """Dotted lines at the uprights (odd multiples of π) the trace comes within π/2 of; returns them."""
    lo, hi = float(np.nanmin(phi)), float(np.nanmax(phi))
    first = math.ceil((lo - math.pi / 2 - math.pi) / (2 * math.pi))
    levels = [(2 * k + 1) * math.pi for k in range(first, first + 8) if lo - math.pi / 2 <= (2 * k + 1) * math.pi]
    levels = [v for v in levels if v <= hi + math.pi / 2] or [math.pi if hi > -lo else -math.pi]
    for i, v in enumerate(levels):
        ax.axhline(v, color="k", lw=0.8, ls=":", label=UPRIGHT_LABEL if i == 0 else None)
    return levels


def balance_limit(run: RunData) -> float:
    """Half-range of the balance zoom: the largest |φ − π| in balance (×1.3), at least 0.01 rad."""
    mask = run.in_modes(ZOOM_MODES)
    if not mask.any():
        return math.pi
    return float(min(math.pi, max(0.01, 1.3 * np.max(np.abs(wrapped_upright(run.phi[mask]))))))


def _angle_panel(ax, run: RunData) -> None:
    _shade(ax, run)
    ax.plot(run.t, run.phi, color="C0", lw=1, label="φ measured")
    upright_guides(ax, run.phi)
    ax.set_ylabel("pendulum angle φ [rad]")
    _finish(ax)


def _zoom_panel(ax, run: RunData) -> None:
    _shade(ax, run)
    ax.plot(run.t, wrapped_trace(run.phi), color="C0", lw=1, label="φ − π (wrapped)")
    ax.axhline(0.0, color="k", lw=0.8, ls=":", label="upright")
    lim = balance_limit(run)
    ax.set_ylim(-lim, lim)
    ax.set_ylabel("balance zoom\nφ − π [rad]")
    _finish(ax)


def _position_panel(ax, run: RunData) -> None:
    _shade(ax, run)
    ax.plot(run.t, run.p, color="C1", lw=1, label=f"{run.joints[0]} measured")
    if run.reference is not None:
        ax.plot(run.reference.t - run.t0, run.reference.fields["data"], color="k", lw=1, ls="--", label="reference")
    ax.set_ylabel(f"{run.joints[0]} position [{run.unit}]")
    _finish(ax)


def _control_panel(ax, run: RunData) -> None:
    _shade(ax, run)
    if run.command is not None:
        ax.step(run.command.t - run.t0, run.command.fields["data"], where="post", color="C2", lw=0.8, label="u")
    ax.set_ylabel("control action u [-]")
    ax.set_ylim(-1.05, 1.05)
    _finish(ax)


def overview_figure(plt, run: RunData):
    """Angle with upright guides, the balance zoom, position with its reference, the control action."""
    fig, axes = plt.subplots(4, 1, figsize=(10, 9.5), sharex=True, height_ratios=(1.2, 0.9, 1, 0.8))
    for ax, panel in zip(axes, (_angle_panel, _zoom_panel, _position_panel, _control_panel)):
        panel(ax, run)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"{run.name}: swing-up and balance")
    fig.tight_layout()
    return fig


def _single(plt, run: RunData, panel, size=(9, 3.4)):
    fig, ax = plt.subplots(figsize=size)
    panel(ax, run)
    ax.set_xlabel("time [s]")
    fig.tight_layout()
    return fig


def _balance_figure(plt, run: RunData):
    """The balance phase alone: φ − π and u from the first catch on (the whole run if it never catches)."""
    fig, axes = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    _zoom_panel(axes[0], run)
    _control_panel(axes[1], run)
    starts = [a for a, _, m in run.bands if m in BALANCE_MODES]
    axes[1].set_xlim(max(0.0, starts[0] - 0.2) if starts else 0.0, float(run.t[-1]))
    axes[1].set_xlabel("time [s]")
    fig.suptitle(f"{run.name}: balance (φ − π wrapped, 0 = upright)")
    fig.tight_layout()
    return fig


def estimate_figure(plt, run: RunData):
    """Estimated velocities against the ground truth, and the estimation errors (estimate − truth)."""
    pos, unit = run.joints[0], run.unit
    fig, axes = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    te, tt = run.estimate.t - run.t0, run.truth.t - run.t0
    ev, tv = run.estimate.fields["velocity"], run.truth.fields["velocity"]
    ep, tp = run.estimate.fields["position"], run.truth.fields["position"]
    for i, (ax, label) in enumerate(zip(axes[:2], (f"{pos} velocity [{unit}/s]", "pendulum speed φ̇ [rad/s]"))):
        _shade(ax, run)
        ax.plot(tt, tv[:, i], "k", lw=1.2, label="ground truth")
        ax.plot(te, ev[:, i], "C3", lw=0.8, ls="--", label="estimate")
        ax.set_ylabel(label)
        _finish(ax)
    for ax, est, tru, names, label in (
        (axes[2], ev, tv, (f"{pos} velocity", "φ̇"), f"velocity error [{unit}/s | rad/s]"),
        (axes[3], ep, tp, (pos, "φ"), f"position error [{unit} | rad]"),
    ):
        _shade(ax, run)
        for i, (name, color) in enumerate(zip(names, ("C1", "C0"))):
            ax.plot(te, est[:, i] - np.interp(te, tt, tru[:, i]), color=color, lw=0.8, label=f"{name} error")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(label)
        _finish(ax)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"{run.name}: estimate against ground truth")
    fig.tight_layout()
    return fig


def run_figures(plt, run: RunData) -> dict[str, Any]:
    """Every figure of one run by file key (overview, balance, angle, position, control, estimate)."""
    figs = {
        "overview": overview_figure(plt, run),
        "balance": _balance_figure(plt, run),
        "angle": _single(plt, run, _angle_panel),
        "position": _single(plt, run, _position_panel),
    }
    if run.command is not None:
        figs["control"] = _single(plt, run, _control_panel)
    if run.truth is not None and run.estimate is not None:
        figs["estimate"] = estimate_figure(plt, run)
    return figs


def _save_all(plt, figs: dict[str, Any], out: Path, prefix: str) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for key, fig in figs.items():
        files.append(out / f"{prefix}{key}.png")
        fig.savefig(files[-1], dpi=110)
        plt.close(fig)
    return files


def plot_run(path: str | Path, out: str | Path, namespace: str | None = None) -> list[Path]:
    """Write the figures of one run into ``out``; returns the files written."""
    plt = _mpl()
    run = RunData(path, namespace)
    return _save_all(plt, run_figures(plt, run), Path(out), f"{run.name}_")


def mode_rows(ax, runs: Sequence[RunData], labels: Sequence[str]) -> None:
    """One row of mode bands per run (row i from the top is run i)."""
    n = len(runs)
    seen: set[str] = set()
    for i, run in enumerate(runs):
        lo, hi = (n - 1 - i) / n, (n - i) / n
        for a, b, m in run.bands:
            if m in MODE_COLORS:
                ax.axvspan(a, b, ymin=lo + 0.05 / n, ymax=hi - 0.05 / n, color=MODE_COLORS[m], lw=0, label=None)
                if m not in seen:
                    ax.axvspan(0, 0, color=MODE_COLORS[m], lw=0, label=m)
                    seen.add(m)
    ax.set_ylim(0, n)
    ax.set_yticks([n - 0.5 - i for i in range(n)], list(labels), fontsize=7)
    ax.set_ylabel("mode")
    ax.grid(True, axis="x", lw=0.4, alpha=0.6)
    if seen:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False, borderaxespad=0.0)


def compare_figures(plt, runs: Sequence[RunData], labels: Sequence[str]) -> dict[str, Any]:
    """Overlays of the runs (angle: φ − π wrapped; position; control action), each over mode rows."""
    figs = {}
    for key, ylabel in (
        ("angle", ANGLE_WRAPPED),
        ("position", f"{runs[0].joints[0]} position [{runs[0].unit}]"),
        ("control", "control action u [-]"),
    ):
        fig, (ax, bands) = plt.subplots(
            2, 1, figsize=(10, 4.2 + 0.25 * len(runs)), sharex=True, height_ratios=(4, 0.35 * len(runs) + 0.3)
        )
        for run, label in zip(runs, labels):
            if key == "angle":
                ax.plot(run.t, wrapped_trace(run.phi), lw=1, label=label)
            elif key == "position":
                ax.plot(run.t, run.p, lw=1, label=label)
            elif run.command is not None:
                ax.step(run.command.t - run.t0, run.command.fields["data"], where="post", lw=0.7, label=label)
        if key == "angle":
            ax.axhline(0.0, color="k", lw=0.8, ls=":", label="upright")
            ax.set_ylim(-math.pi, math.pi)
        ax.set_ylabel(ylabel)
        _finish(ax)
        mode_rows(bands, runs, labels)
        bands.set_xlabel("time [s]")
        fig.tight_layout()
        figs[key] = fig
    return figs


def plot_compare(
    paths: Sequence[str | Path], out: str | Path, labels: Sequence[str] | None = None, namespace: str | None = None
) -> list[Path]:
    """Overlay several runs: angle, position, control action (one figure each)."""
    plt = _mpl()
    runs = [RunData(p, namespace) for p in paths]
    labels = list(labels) if labels else [r.name for r in runs]
    if len(labels) != len(runs):
        raise BagError(f"{len(labels)} labels for {len(runs)} bags")
    return _save_all(plt, compare_figures(plt, runs, labels), Path(out), "compare_")


__all__ = [
    "plot_run",
    "plot_compare",
    "RunData",
    "run_figures",
    "compare_figures",
    "wrapped_upright",
    "wrapped_trace",
    "upright_guides",
    "balance_limit",
]
