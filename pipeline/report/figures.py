"""The report's figures: matplotlib's object API (``Figure``, Agg canvas), PNG files.

No pyplot: each function builds one :class:`~matplotlib.figure.Figure`, draws
on it and writes a PNG, so nothing depends on a display or global state. Every
map carries the OpenStreetMap attribution.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

OSM_ATTRIBUTION = "© OpenStreetMap contributors, ODbL"
AGENT, OPTIMAL, PLAIN, NETWORK = "#d62728", "#2ca02c", "#7f7f7f", "#c7c7c7"
# Curves columns written by the train stage, with older/plain spellings as fallbacks.
CURVE_COLUMNS = {
    "steps": ("frames", "steps"),
    "length": ("train/episode_length", "episode_length"),
    "reward": ("train/episode_reward", "episode_reward"),
    "alpha": ("train/alpha", "alpha"),
    "success": ("train/success_rate", "success"),
    "eval_delta": ("eval/delta_mean", "eval_delta_mean"),
}


def curve(curves: pd.DataFrame, name: str) -> pd.Series | None:
    """A curves column by its role (see :data:`CURVE_COLUMNS`), or None when absent."""
    for column in CURVE_COLUMNS[name]:
        if column in curves:
            return curves[column].astype(float)
    return None


def save(fig: Figure, path: Path, dpi: int) -> Path:
    """Write a figure as PNG (parents made) and return the path."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    return path


def training_curves(curves: pd.DataFrame, title: str, path: Path, dpi: int = 110) -> Path:
    """Paper Fig. 6 in kind: episode length and total reward against steps, with alpha,
    and (c) the held-back evaluation delta (greedy, alpha = 1) that measures learning."""
    steps = curve(curves, "steps")
    fig = Figure(figsize=(14, 3.8), layout="constrained")
    axes = fig.subplots(1, 3)
    eval_panel(axes[2], steps, curve(curves, "eval_delta"))
    for ax, name, label in ((axes[0], "length", "steps per episode"),
                            (axes[1], "reward", "total reward per episode")):
        values = curve(curves, name)
        if steps is not None and values is not None:
            ax.plot(steps, values, color="#1f77b4", lw=1.5)
        ax.set_xlabel("training steps (aircraft-steps)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        alpha = curve(curves, "alpha")
        if steps is not None and alpha is not None:
            twin = ax.twinx()
            twin.plot(steps, alpha, color="#ff7f0e", lw=1, ls="--")
            twin.set_ylabel("alpha (difficulty)", color="#ff7f0e")
    axes[0].set_title("(a) episode length")
    axes[1].set_title("(b) total reward")
    fig.suptitle(title)
    return save(fig, path, dpi)


EVAL = "#2ca02c"


def eval_panel(ax: Axes, steps: pd.Series | None, delta: pd.Series | None) -> None:
    """Held-back evaluation delta (%) against steps, one marker per evaluation."""
    ax.set_title("(c) held-back evaluation")
    ax.set_xlabel("training steps (aircraft-steps)")
    ax.set_ylabel("eval mean delta (%)")
    ax.grid(alpha=0.3)
    if steps is None or delta is None or not delta.notna().any():
        ax.text(0.5, 0.5, "no evaluation in these curves", ha="center", va="center",
                transform=ax.transAxes, color="#777")
        return
    ok = delta.notna()
    ax.plot(steps[ok], delta[ok], color=EVAL, marker="o", ms=5, lw=2)
    ax.set_ylim(min(50.0, float(delta[ok].min()) - 5), 102)


def learning_progress(runs: Sequence[tuple[str, pd.DataFrame]], path: Path, dpi: int = 110
                      ) -> Path:
    """Held-back evaluation delta and training success against steps, one line per run."""
    fig = Figure(figsize=(11, 3.6), layout="constrained")
    axes = fig.subplots(1, 2)
    for name, curves in runs:
        steps = curve(curves, "steps")
        if steps is None:
            continue
        delta = curve(curves, "eval_delta")
        if delta is not None and delta.notna().any():
            ok = delta.notna()
            axes[0].plot(steps[ok], delta[ok], marker="o", ms=3, label=name)
        success = curve(curves, "success")
        if success is not None:
            axes[1].plot(steps, 100 * success if success.max() <= 1 else success, label=name)
    axes[0].set_ylabel("eval mean delta (%)")
    axes[1].set_ylabel("training success (%)")
    for ax in axes:
        ax.set_xlabel("training steps")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    return save(fig, path, dpi)


def success_per_scenario(delta: np.ndarray, title: str, path: Path, dpi: int = 110) -> Path:
    """Paper Fig. 8 in kind: delta of each scenario, with its mean and std."""
    delta = np.asarray(delta, float)
    fig = Figure(figsize=(11, 3.4), layout="constrained")
    ax = fig.subplots()
    ax.plot(np.arange(1, len(delta) + 1), delta, marker="o", ms=2.5, lw=0.6, color="#1f77b4")
    ax.axhline(delta.mean(), color=AGENT, lw=1,
               label=f"mean {delta.mean():.2f} %, std {delta.std():.2f} %")
    ax.set_xlabel("scenario")
    ax.set_ylabel("success coefficient delta (%)")
    ax.set_ylim(min(75.0, float(delta.min()) - 5), 102)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    ax.set_title(title)
    return save(fig, path, dpi)


# Histogram classes of the report: coarse below 90 %, fine near 100 %, and 100 exactly apart.
DELTA_CLASSES = ((0.0, 50.0, "<50"), (50.0, 80.0, "50-80"), (80.0, 90.0, "80-90"),
                 (90.0, 95.0, "90-95"), (95.0, 98.0, "95-98"), (98.0, 100.0, "98-<100"),
                 (100.0, 100.0, "100"))


def delta_classes(delta: np.ndarray) -> list[int]:
    """Scenarios per :data:`DELTA_CLASSES` class (``[lo, hi)``; the last: exactly 100).

    >>> delta_classes(np.array([100.0, 99.0, 96.0, 96.0, 0.0]))
    [1, 0, 0, 0, 2, 1, 1]
    """
    delta = np.asarray(delta, float)
    return [int(np.sum(delta == 100.0)) if lo == hi else int(np.sum((delta >= lo) & (delta < hi)))
            for lo, hi, _ in DELTA_CLASSES]


def delta_histogram(delta: np.ndarray, title: str, path: Path, dpi: int = 110) -> Path:
    """Histogram of delta in :data:`DELTA_CLASSES`, each bar labelled with its count."""
    counts = delta_classes(delta)
    fig = Figure(figsize=(5.5, 3.4), layout="constrained")
    ax = fig.subplots()
    bars = ax.bar([c[2] for c in DELTA_CLASSES], counts, color="#1f77b4")
    ax.bar_label(bars, fontsize=8)
    ax.set_xlabel("delta (%)")
    ax.set_ylabel("scenarios")
    ax.set_title(title)
    ax.grid(alpha=0.3, axis="y")
    return save(fig, path, dpi)


def cross_airport(summary: pd.DataFrame, training: Sequence[str], path: Path, dpi: int = 110
                  ) -> Path:
    """Mean delta (bars, std as error) and exact-match rate (dots) per airport."""
    frame = summary.sort_values("delta_mean")
    x = np.arange(len(frame))
    fig = Figure(figsize=(max(6.0, 0.55 * len(frame) + 2), 3.8), layout="constrained")
    ax = fig.subplots()
    colors = ["#ff7f0e" if a in training else "#1f77b4" for a in frame["airport"]]
    ax.bar(x, frame["delta_mean"], yerr=frame["delta_std"], color=colors, capsize=2,
           label="mean delta (± std)")
    ax.plot(x, frame["exact_match_rate"], "k.", label="exact match rate")
    ax.set_xticks(x, frame["airport"], rotation=60)
    low = float(np.nanmin(np.r_[frame["delta_mean"] - frame["delta_std"],
                                frame["exact_match_rate"]]))
    ax.set_ylim(max(0.0, min(90.0, low - 2)), 100.5)
    ax.set_ylabel("%")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title("zero-shot validation per airport (orange: trained there)")
    return save(fig, path, dpi)


def plain_comparison(frame: pd.DataFrame, path: Path, dpi: int = 110) -> Path:
    """Per airport: share of plain shortest paths with a >90° turn, and their extra cost."""
    x = np.arange(len(frame))
    fig = Figure(figsize=(max(6.0, 0.55 * len(frame) + 2), 3.6), layout="constrained")
    axes = fig.subplots(1, 2)
    axes[0].bar(x, frame["plain_sharp_turn_rate"], color=PLAIN)
    axes[0].set_ylabel("plain routes with a turn > 90° (%)")
    axes[1].bar(x, frame["optimal_extra_length_pct"], color=OPTIMAL)
    axes[1].set_ylabel("optimal route length over plain (%)")
    for ax in axes:
        ax.set_xticks(x, frame["airport"], rotation=60)
        ax.grid(alpha=0.3, axis="y")
    return save(fig, path, dpi)


def route_map(nodes: pd.DataFrame, geometry: Sequence[np.ndarray], agent: Sequence[int],
              optimal: Sequence[int], departure: int, destination: int, title: str,
              path: Path, dpi: int = 110) -> Path:
    """Paper Fig. 7 in kind: the airport graph, the optimal and the agent's route.

    ``geometry`` holds every segment's ``[k, 2]`` (lon, lat) polyline by segment id;
    ``agent`` and ``optimal`` are segment ids in driving order; ``departure`` and
    ``destination`` are row indices of ``nodes`` (orange and green squares).
    """
    fig = Figure(figsize=(7.5, 7.5), layout="constrained")
    ax = fig.subplots()
    scale = np.cos(np.radians(float(nodes["lat"].mean())))
    ax.add_collection(LineCollection([g * [scale, 1] for g in geometry], colors=NETWORK,
                                     linewidths=0.6))
    for ids, color, width, style, label in ((optimal, OPTIMAL, 4.5, "-", "optimal (router)"),
                                            (agent, AGENT, 1.8, "--", "agent (policy)")):
        lines = [geometry[k] * [scale, 1] for k in ids]
        ax.add_collection(LineCollection(lines, colors=color, linewidths=width, linestyles=style,
                                         label=label, capstyle="round"))
    for node, color, label in ((departure, "#ff7f0e", "departure"),
                               (destination, OPTIMAL, "destination")):
        ax.plot(nodes["lon"].iloc[node] * scale, nodes["lat"].iloc[node], "s", ms=11,
                color=color, mec="black", label=label, zorder=5)
    _zoom(ax, [geometry[k] * [scale, 1] for k in [*agent, *optimal]])
    return finish_map(fig, ax, title, path, dpi)


def finish_map(fig: Figure, ax: Axes, title: str, path: Path, dpi: int) -> Path:
    """A map's finish: equal axes without ticks, the legend, the title, the OSM credit."""
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.legend(loc="best", fontsize=8, framealpha=0.85)
    ax.set_title(title, fontsize=10)
    ax.text(0.99, 0.01, OSM_ATTRIBUTION, transform=ax.transAxes, ha="right", va="bottom",
            fontsize=7, color="#555555")
    return save(fig, path, dpi)


def _zoom(ax: Axes, lines: Sequence[np.ndarray], pad: float = 0.25,
          min_span_deg: float = 0.006) -> None:
    """Frame the routes (with a margin) rather than the whole airport."""
    if not lines:
        ax.autoscale()
        return
    points = np.concatenate(lines)
    lo, hi = points.min(axis=0), points.max(axis=0)
    half = np.maximum((hi - lo) * (0.5 + pad), min_span_deg / 2)
    half = np.maximum(half, 0.6 * half.max())  # no thinner than 0.6 : 1
    mid = (lo + hi) / 2
    ax.set_xlim(mid[0] - half[0], mid[0] + half[0])
    ax.set_ylim(mid[1] - half[1], mid[1] + half[1])


def taxi_fuel(frame: pd.DataFrame, path: Path, dpi: int = 110) -> Path:
    """Mean fuel per taxi (kg) per airport: agent, optimal and plain shortest path."""
    x = np.arange(len(frame))
    fig = Figure(figsize=(max(6.0, 0.6 * len(frame) + 2), 3.6), layout="constrained")
    ax = fig.subplots()
    width = 0.27
    for k, (column, color, label) in enumerate((("fuel_agent_kg", AGENT, "agent"),
                                                ("fuel_optimal_kg", OPTIMAL, "optimal"),
                                                ("fuel_plain_kg", PLAIN, "plain shortest"))):
        if column in frame:
            ax.bar(x + (k - 1) * width, frame[column], width, color=color, label=label)
    ax.set_xticks(x, frame["airport"], rotation=60)
    ax.set_ylabel("mean fuel per taxi (kg)")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    return save(fig, path, dpi)
