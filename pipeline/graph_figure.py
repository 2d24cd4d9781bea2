"""A PNG picture of the graph (matplotlib, Agg backend, no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

# Drawing order and style of each segment type: (colour, line width, label).
SEGMENT_STYLE = {
    "runway": ("#555555", 3.0, "runway"),
    "taxiway": ("#1f6fd1", 1.0, "taxiway"),
    "taxilane": ("#7fb3f0", 0.8, "taxilane"),
    "parking_position": ("#2ca02c", 0.6, "stand line"),
    "stand_link": ("#2ca02c", 0.5, "stand link"),
}
NODE_STYLE = {  # kind: (marker, colour, size, label)
    "junction": (".", "#000000", 2, "junction"),
    "holding_position": ("^", "#ff7f0e", 12, "holding position"),
    "stand": ("s", "#2ca02c", 6, "stand"),
    "gate": ("D", "#9467bd", 6, "gate"),
}
DROPPED_COLOUR = "#d62728"


def render_graph(path: str | Path, nodes: pd.DataFrame, lines: list[NDArray],
                 aeroway: NDArray, dropped: pd.DataFrame, title: str) -> Path:
    """Draw segments by type, junctions, stands, gates, holding positions, dropped pieces.

    Parameters
    ----------
    path
        PNG file to write.
    nodes
        Graph nodes (``lon``, ``lat``, ``kind``).
    lines
        One ``(k, 2)`` array of ``[lon, lat]`` per segment.
    aeroway
        Segment type of each line.
    dropped
        Edges of dropped components (``a_lon, a_lat, b_lon, b_lat``).
    title
        Figure title.
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.collections import LineCollection, PathCollection
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    lat0 = float(nodes["lat"].mean())
    wide = max(float(np.ptp(nodes["lon"])) * np.cos(np.radians(lat0)), 1e-6)
    height = float(np.clip(8.5 * float(np.ptp(nodes["lat"])) / wide / 0.89, 5.0, 14.0))
    fig = Figure(figsize=(12, height), dpi=100)
    ax = fig.add_subplot()
    aeroway = np.asarray(aeroway)
    handles: list[Any] = []
    for kind, (colour, width, label) in SEGMENT_STYLE.items():
        chosen = np.flatnonzero(aeroway == kind)
        if len(chosen):  # one compound path per style: one artist, drawn in one pass
            ax.add_collection(PathCollection([polyline_path([lines[i] for i in chosen])],
                                             facecolors="none", edgecolors=colour,
                                             linewidths=width))
            handles.append(Line2D([], [], color=colour, linewidth=width,
                                  label=f"{label} ({len(chosen)})"))
    if len(dropped):
        pieces = dropped[["a_lon", "a_lat", "b_lon", "b_lat"]].to_numpy().reshape(-1, 2, 2)
        handles.append(ax.add_collection(LineCollection(
            pieces, colors=DROPPED_COLOUR, linewidths=1.2, linestyles="dashed",
            label=f"dropped components ({len(dropped)} edges)")))
    for kind, (marker, colour, size, label) in NODE_STYLE.items():
        chosen = nodes[nodes["kind"] == kind]
        if len(chosen):
            handles.append(ax.scatter(chosen["lon"], chosen["lat"], s=size, marker=marker,
                                      c=colour, linewidths=0, zorder=3,
                                      label=f"{label} ({len(chosen)})"))
    ax.autoscale_view()
    ax.set_aspect(1.0 / np.cos(np.radians(lat0)))
    ax.set_title(title)
    ax.set_xlabel("longitude")
    ax.set_ylabel("latitude")
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8,
              markerscale=2)
    ax.text(0.99, 0.01, "© OpenStreetMap contributors", transform=ax.transAxes, ha="right",
            va="bottom", fontsize=7, color="#444444")
    fig.subplots_adjust(left=0.08, right=0.78, bottom=0.07, top=0.94)
    fig.savefig(path, pil_kwargs={"compress_level": 1})
    return Path(path)


def polyline_path(lines: list[NDArray]):
    """One matplotlib ``Path`` of many polylines (a MOVETO at the start of each).

    >>> path = polyline_path([np.zeros((2, 2)), np.ones((3, 2))])
    >>> path.codes.tolist()
    [1, 2, 1, 2, 2]
    """
    from matplotlib.path import Path as MplPath

    vertices = np.concatenate(lines) if lines else np.zeros((0, 2))
    codes = np.full(len(vertices), MplPath.LINETO, np.uint8)
    starts = (np.cumsum([0] + [len(line) for line in lines[:-1]]) if lines
              else np.zeros(0, np.int64))
    codes[np.asarray(starts, np.int64)] = MplPath.MOVETO
    return MplPath(vertices, codes)
