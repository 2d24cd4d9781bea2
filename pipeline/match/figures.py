"""Figures of a match artifact for the report: real against optimal paths, additional time.

Matplotlib's object API (no pyplot), as :mod:`pipeline.report.figures`, whose
``save``, colours and attribution are reused.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from pipeline.report.figures import AGENT, NETWORK, OPTIMAL, finish_map, save


def paths_map(graph_geometry: list[np.ndarray], paths: dict[str, Any], title: str,
              path: Path, dpi: int = 110) -> Path:
    """Every matched flight's real taxi path (red) over its optimal one (green).

    ``graph_geometry`` holds the segments' ``[k, 2]`` (lon, lat) polylines (grey);
    ``paths`` is the artifact's ``paths.geojson``. Where real and optimal coincide
    only green-under-red shows; detours stand out in red alone.
    """
    fig = Figure(figsize=(8.0, 7.0), layout="constrained")
    ax = fig.subplots()
    lat = np.concatenate([g[:, 1] for g in graph_geometry]) if graph_geometry else np.zeros(1)
    scale = np.cos(np.radians(float(lat.mean())))
    ax.add_collection(LineCollection([g * [scale, 1] for g in graph_geometry], colors=NETWORK,
                                     linewidths=0.5))
    lines: dict[str, list[np.ndarray]] = {"optimal": [], "real": []}
    for feature in paths.get("features", []):
        coords = np.asarray(feature["geometry"]["coordinates"], float)
        lines[feature["properties"]["path"]].append(coords * [scale, 1])
    ax.add_collection(LineCollection(lines["optimal"], colors=OPTIMAL, linewidths=3.5,
                                     alpha=0.5, label=f"optimal ({len(lines['optimal'])})"))
    ax.add_collection(LineCollection(lines["real"], colors=AGENT, linewidths=1.3, alpha=0.8,
                                     label=f"real, map-matched ({len(lines['real'])})"))
    ax.autoscale()
    return finish_map(fig, ax, title, path, dpi)


def additional_time(flights: pd.DataFrame, path: Path, dpi: int = 110) -> Path:
    """Histogram of additional taxi time (real - optimal unimpeded), per kind of flight."""
    fig = Figure(figsize=(7.0, 3.6), layout="constrained")
    ax = fig.subplots()
    ok = flights[flights["matched"].astype(bool)].dropna(subset=["extra_time_s"])
    values = ok["extra_time_s"].to_numpy(float)
    edges = np.histogram_bin_edges(values, bins=30) if len(values) else np.linspace(0, 1, 2)
    for kind, color in (("departure", "#1f77b4"), ("arrival", "#ff7f0e"),
                        ("unknown", "#7f7f7f")):
        part = ok.loc[ok["kind"] == kind, "extra_time_s"].to_numpy(float)
        if len(part):
            ax.hist(part, bins=list(edges), alpha=0.6, color=color,
                    label=f"{kind} ({len(part)}, median {np.median(part):.0f} s)")
    ax.axvline(0.0, color="black", linewidth=0.8)
    ax.set_xlabel("additional taxi time: real - optimal unimpeded (s)")
    ax.set_ylabel("flights")
    if len(values):
        ax.legend(fontsize=8)
    return save(fig, path, dpi)
