"""The report's many-aircraft figures, drawn from a ``simulate`` artifact (matplotlib, Agg).

- :func:`aircraft_routes_figure`: the study's Figure 9: every aircraft's route
  in its own colour over the airport's segments, departures as orange
  squares, destinations as green squares;
- :func:`time_distance_figure`: distance along its route against time, one
  line per aircraft (waits are flat steps), losses of separation marked by kind;
- :func:`experiment_figure`: the planners' table against traffic density.

Both take the artifact and an output path and return the path written. The
background network comes from the artifact's graph input when it is still in
the same store; the routes themselves are in the artifact (``routes.geojson``).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from pipeline.artifacts import Artifact, ArtifactStore
from pipeline.errors import AirgroundError
from pipeline.stages import ANNOTATE_SEGMENTS

KIND_STYLE = {"at_node": ("o", "tab:red"), "following": ("^", "tab:purple"),
              "head_on": ("X", "black"), "converging": ("v", "tab:brown"),
              "crossing": ("D", "tab:olive")}
MAX_AIRCRAFT_DRAWN = 60


def aircraft_routes_figure(art: Artifact, path: str | Path, *, dpi: int = 120,
                           method: str = "shared") -> Path:
    """Each aircraft's route in its own colour, departures and destinations marked.

    Parameters
    ----------
    art
        A ``simulate`` artifact.
    path
        PNG to write (folders are created).
    method
        ``shared`` (the policy's routes) or the planner's name.
    """
    routes = _routes(art, method)
    fig, ax = plt.subplots(figsize=(9, 7))
    _background(art, ax)
    colours = plt.get_cmap("tab10" if len(routes) <= 10 else "turbo")
    n = max(len(routes), 1)
    for i, feature in enumerate(routes[:MAX_AIRCRAFT_DRAWN]):
        xy = np.asarray(feature["geometry"]["coordinates"], float)
        colour = colours(i if len(routes) <= 10 else i / n)
        aircraft = feature["properties"]["aircraft"]
        ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=2.2, alpha=0.85,
                label=f"aircraft {aircraft}")
        ax.plot(*xy[0], "s", color="tab:orange", ms=9, mec="black", zorder=5)
        ax.plot(*xy[-1], "s", color="tab:green", ms=9, mec="black", zorder=5)
    ax.plot([], [], "s", color="tab:orange", mec="black", label="departure")
    ax.plot([], [], "s", color="tab:green", mec="black", label="destination")
    ax.set_aspect(1.0 / np.cos(np.radians(_mean_lat(routes))))
    ax.set_xlabel("longitude")
    ax.set_ylabel("latitude")
    summary = art.summary
    ax.set_title(f"{art.label}: {summary.get('aircraft', len(routes))} aircraft, one shared "
                 f"policy ({summary.get('routes_from', '?')}); "
                 f"{summary.get('encounters', '?')} losses of separation")
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8, frameon=False,
              ncol=1 + len(routes) // 25)
    return _save(fig, path, dpi)


def time_distance_figure(art: Artifact, path: str | Path, *, dpi: int = 120,
                         method: str = "shared") -> Path:
    """Distance along each aircraft's route against time, losses of separation marked.

    Each encounter is marked on both aircraft's curves at its closest approach.
    """
    legs = art.read_table("trajectories.parquet")
    legs = legs[legs["method"] == method]
    found = art.read_table("encounters.parquet")
    found = found[found["method"] == method]
    fig, ax = plt.subplots(figsize=(10, 6))
    colours = plt.get_cmap("tab10")
    curves = {}
    for i, (aircraft, own) in enumerate(legs.groupby("aircraft", sort=True)):
        t, s = _time_distance(own)
        curves[aircraft] = (t, s)
        if i < MAX_AIRCRAFT_DRAWN:
            ax.plot(t, s, color=colours(i % 10), lw=1.6, label=f"aircraft {aircraft}")
    for kind, (marker, colour) in KIND_STYLE.items():
        rows = found[found["kind"] == kind]
        if rows.empty:
            continue
        for col in ("aircraft_a", "aircraft_b"):
            dist = [np.interp(t0, *curves[a]) if a in curves else np.nan
                    for t0, a in zip(rows["t_min_s"], rows[col], strict=True)]
            ax.scatter(rows["t_min_s"], dist, marker=marker, color=colour, s=45, zorder=5,
                       label=f"{kind} ({len(rows)})" if col == "aircraft_a" else None)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance along route (m)")
    ax.set_title(f"{art.label}: time-distance of {len(curves)} aircraft ({method}), "
                 f"{len(found)} losses of separation")
    ax.grid(alpha=0.3)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8, frameon=False)
    return _save(fig, path, dpi)


def experiment_figure(table: pd.DataFrame, path: str | Path, *, dpi: int = 120) -> Path:
    """Encounters per 100 movements and mean delay of each method against traffic."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2))
    for method, rows in table.groupby("method", sort=False):
        rows = rows.sort_values("aircraft")
        left.errorbar(rows["aircraft"], rows["encounters_per_100"],
                      yerr=rows.get("encounters_per_100_ci"), marker="o", capsize=3,
                      label=str(method))
        right.errorbar(rows["aircraft"], rows["delay_mean_s"], yerr=rows.get("delay_mean_s_ci"),
                       marker="s", capsize=3, label=str(method))
    left.set_xlabel("movements per hour")
    left.set_ylabel("losses of separation per 100 movements")
    left.set_title("encounters < separation (exact detector)")
    right.set_xlabel("movements per hour")
    right.set_ylabel("mean delay per aircraft (s)")
    right.set_title("delay against the fastest free-flow route")
    for ax in (left, right):
        ax.grid(alpha=0.3)
        ax.legend(frameon=False)
    return _save(fig, path, dpi)


def _routes(art: Artifact, method: str) -> list[dict]:
    features = art.read_json("routes.geojson")["features"]
    # an aircraft that never moved (no valid move, not routable) has an empty line
    return [f for f in features if f["properties"].get("method") == method
            and len(f["geometry"]["coordinates"]) >= 2]


def _background(art: Artifact, ax: plt.Axes) -> None:
    """The graph's segments in grey, when its artifact is still in the same store."""
    graph_ref = next((i for i in art.manifest.get("inputs", [])
                      if i.get("stage") == ANNOTATE_SEGMENTS.name), None)
    if graph_ref is None:
        return
    try:
        store = ArtifactStore(art.path.parents[1])
        graph = store.resolve(ANNOTATE_SEGMENTS, graph_ref["artifact_id"])
        segments = graph.read_table("segments.parquet")
    except AirgroundError:
        return
    for geometry in segments["geometry"]:
        xy = np.asarray([list(p) for p in geometry], float)
        ax.plot(xy[:, 0], xy[:, 1], color="0.75", lw=0.8, zorder=0)


def _time_distance(legs: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    legs = legs.sort_values("leg")
    enter, exit_ = legs["t_enter_s"].to_numpy(), legs["t_exit_s"].to_numpy()
    done = np.concatenate([[0.0], np.cumsum(legs["length_m"].to_numpy())])
    t = np.empty(2 * len(legs))
    s = np.empty(2 * len(legs))
    t[0::2], t[1::2] = enter, exit_
    s[0::2], s[1::2] = done[:-1], done[1:]
    return t, s


def _mean_lat(routes: list[dict]) -> float:
    if not routes:
        return 0.0
    return float(np.mean([np.mean(np.asarray(f["geometry"]["coordinates"])[:, 1])
                          for f in routes]))


def _save(fig: plt.Figure, path: str | Path, dpi: int) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return path


def routes_geojson(graph_segments: pd.DataFrame, node_ids: np.ndarray,
                   routes: dict[str, list[np.ndarray]]) -> dict:
    """A FeatureCollection of every aircraft's route (LineString lon/lat along the polylines).

    ``routes`` maps a method name to state arrays per aircraft (state ``2k``
    drives segment ``k`` u -> v, ``2k + 1`` v -> u).
    """
    geometry = graph_segments.sort_values("segment_id")["geometry"].tolist()
    features = []
    for method, per_aircraft in routes.items():
        for aircraft, states in enumerate(per_aircraft):
            coords: list[list[float]] = []
            for state in np.asarray(states, np.int64).tolist():
                line = [list(map(float, p)) for p in geometry[state // 2]]
                line = line if state % 2 == 0 else line[::-1]
                coords.extend(line if not coords else line[1:])
            features.append({"type": "Feature", "geometry": {"type": "LineString",
                                                             "coordinates": coords},
                             "properties": {"aircraft": aircraft, "method": method}})
    return {"type": "FeatureCollection", "features": features}

