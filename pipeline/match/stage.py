"""The ``match`` stage: track files + the graph -> matched flights, comparison, calibration.

The artifact (stage ``match``, labelled by the graph's airport) records the
graph artifact and every track file (by sha256) as inputs and holds

- ``flights.parquet``: one row per flight (ends, stand, runway, phase times,
  taxi time and distance, match quality, the optimal route's figures, delta,
  extra distance and time, the driven and optimal states);
- ``segments.parquet``: every driven segment of every flight, with its entry
  and exit times and real speed; ``stops.parquet``: the stops;
- ``points.parquet``: every report with its matched position;
- ``groups.parquet``: unimpeded and additional taxi time per kind, stand group
  and runway; ``calibration.json``: the speed calibration and its ``--set`` lines;
- ``paths.geojson``: real and optimal taxi paths as LineStrings (QGIS, web maps).

The manifest's ``summary`` has the headline figures.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline.artifacts import ArtifactStore, StageResult, sha256_file
from pipeline.config import Config, MatchConfig, section_dict
from pipeline.cost_model import StateGraph
from pipeline.errors import InputDataError
from pipeline.match.compare import (
    calibration,
    calibration_config,
    calibration_overrides,
    compare_flight,
    group_table,
    runway_of,
    stand_group,
    stand_of,
)
from pipeline.match.hmm import Matcher, movement_graph
from pipeline.match.timeline import timeline
from pipeline.match.tracks import Flight, read_tracks, split_flights
from pipeline.network import load_network
from pipeline.progress import ProgressCallback, no_progress
from pipeline.stages import MATCH
from pipeline.traffic.trajectory import Polylines

log = logging.getLogger(__name__)



@dataclass(frozen=True)
class MatchTables:
    """What matching a set of flights produced (the artifact's tables)."""

    flights: pd.DataFrame
    segments: pd.DataFrame
    stops: pd.DataFrame
    points: pd.DataFrame
    groups: pd.DataFrame
    calibration: dict[str, dict[str, Any]]
    seconds: float


@dataclass(frozen=True)
class MatchResult(StageResult):
    """The match artifact (written or found up to date) and its flights table."""

    flights: pd.DataFrame


def match_flights(graph: StateGraph, flights: Sequence[Flight], cfg: MatchConfig,
                  progress: ProgressCallback = no_progress) -> MatchTables:
    """Map-match, time and compare every flight (see the module doc for the tables).

    ``graph`` carries the user's cost model: the comparison's optimal routes follow
    it; matching and timing use :func:`~pipeline.match.hmm.movement_graph` of it.
    """
    matcher = Matcher(movement_graph(graph), cfg)
    started = time.perf_counter()
    rows, segments, stops, points = [], [], [], []
    for k, flight in enumerate(flights):
        row, seg, stop, pts = _one(graph, matcher, flight, cfg)
        rows.append(row)
        segments.append(seg)
        stops.append(stop)
        points.append(pts)
        progress("match", k + 1, len(flights), flight=flight.flight_id)
    seconds = time.perf_counter() - started
    table = pd.DataFrame(rows)
    seg_table = pd.concat(segments, ignore_index=True) if segments else pd.DataFrame()
    matched = int(table["matched"].sum()) if len(table) else 0
    log.info("Matched %d of %d flights in %.1f s (%.1f flights/s)", matched, len(table),
             seconds, len(table) / max(seconds, 1e-9))
    return MatchTables(
        flights=table, segments=seg_table,
        stops=pd.concat(stops, ignore_index=True) if stops else pd.DataFrame(),
        points=pd.concat(points, ignore_index=True) if points else pd.DataFrame(),
        groups=group_table(table, cfg),
        calibration=calibration(seg_table, matcher.graph, cfg) if matched else {},
        seconds=seconds)


def _one(graph: StateGraph, matcher: Matcher, flight: Flight, cfg: MatchConfig
         ) -> tuple[dict, pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    head = {"flight_id": flight.flight_id, "icao24": flight.icao24,
            "callsign": flight.callsign, "n_points": flight.n_points}
    m = matcher.match(flight)
    pts = _points(matcher, flight, m)
    if len(m.path) == 0:
        return ({**head, "matched": False, "status": "no segment within match.radius_m",
                 "within_share": 0.0, "n_breaks": 0, "n_unmatched": m.n_unmatched},
                pd.DataFrame(), pd.DataFrame(), pts)
    tl = timeline(matcher.graph, flight, m, cfg)
    stand = stand_of(graph, tl)
    moved = tl.figures["moved_m"] >= 2.0 * cfg.stop_radius_m
    row = {**head, "matched": True, "status": "ok" if moved else "stationary", **tl.figures,
           "stand": stand, "stand_group": stand_group(stand), "runway": runway_of(graph, tl),
           "within_share": float((m.dist_m <= cfg.within_m).sum() / max(m.n_points, 1)),
           "n_breaks": m.n_breaks, "n_unmatched": m.n_unmatched,
           **compare_flight(graph, tl, moved),
           "runway_node_id": _runway_node(graph, tl),
           "taxi_nodes": graph.net.node_ids[np.r_[graph.tail[tl.taxi_states[:1]],
                                                 graph.head[tl.taxi_states]]].tolist(),
           "driven_states": m.path.tolist(), "taxi_states": tl.taxi_states.tolist(),
           "roll_states": tl.roll_states.tolist()}
    seg = tl.segments.assign(flight_id=flight.flight_id)
    stop = pd.DataFrame(tl.stops).assign(flight_id=flight.flight_id)
    return row, seg, stop, pts


def _runway_node(graph: StateGraph, tl: Any) -> int:
    """OSM id of the runway entry (take-off) or exit (landing) node; -1 without a roll."""
    if len(tl.roll_states) == 0:
        return -1
    node = graph.tail[tl.roll_states[0]] if tl.kind == "departure" \
        else graph.head[tl.roll_states[-1]]
    return int(graph.net.node_ids[node])


def _points(matcher: Matcher, flight: Flight, m: Any) -> pd.DataFrame:
    """Every report with its matched state and position (-1 / NaN: unmatched)."""
    state = np.full(flight.n_points, -1, np.int64)
    dist = np.full(flight.n_points, np.nan)
    lonlat = np.full((flight.n_points, 2), np.nan)
    state[m.point], dist[m.point] = m.state, m.dist_m
    if len(m.point):
        lonlat[m.point] = matcher.lines.lonlat(m.xy)
    return pd.DataFrame({"flight_id": flight.flight_id, "t": flight.t, "lat": flight.lat,
                         "lon": flight.lon, "matched": state >= 0, "state": state,
                         "dist_m": dist, "match_lat": lonlat[:, 1], "match_lon": lonlat[:, 0]})


def paths_geojson(graph: StateGraph, flights: pd.DataFrame) -> dict[str, Any]:
    """Real (driven) and optimal taxi paths of matched flights as GeoJSON LineStrings."""
    lines = Polylines.of(graph)
    features = []
    for row in flights[flights["matched"]].to_dict("records"):
        for which, column in (("real", "taxi_states"), ("optimal", "optimal_states")):
            states = np.asarray(row.get(column) or [], np.int64)
            if len(states) == 0:
                continue
            features.append({"type": "Feature",
                             "properties": {"flight_id": row["flight_id"], "path": which,
                                            "kind": row["kind"],
                                            "extra_time_s": _plain(row.get("extra_time_s"))},
                             "geometry": {"type": "LineString",
                                          "coordinates": path_lonlat(lines, states).tolist()}})
    return {"type": "FeatureCollection", "features": features}


def path_lonlat(lines: Polylines, states: np.ndarray) -> np.ndarray:
    """Lon/lat points along consecutive states (their polylines, in driving direction)."""
    parts = []
    for state in np.asarray(states, np.int64).tolist():
        k = state // 2
        xy = lines.xy[lines.offset[k]:lines.offset[k + 1]]
        parts.append(xy if state % 2 == 0 else xy[::-1])
    return lines.lonlat(np.concatenate(parts)).round(7)


def _plain(value: Any) -> Any:
    return None if value is None or (isinstance(value, float) and not np.isfinite(value)) \
        else float(value)


def run_match(store: ArtifactStore, config: Config, tracks: Sequence[str | Path],
              graph_ref: str = "latest", *, force: bool = False,
              progress: ProgressCallback = no_progress) -> MatchResult:
    """Read track files, match them on a graph and write the match artifact.

    Parameters
    ----------
    config
        Reads ``match`` and ``route`` (the cost model of the comparison).
    tracks
        Track files (Parquet, CSV, JSON lines; gzip allowed).
    graph_ref
        An annotate-segments artifact: ``latest``, id or folder.

    Raises
    ------
    InputDataError
        Unreadable track files, no ground flight in them, or none near the graph.
    ArtifactError
        A missing, corrupt or stale graph artifact.
    """
    cfg = config.match
    table = read_tracks(tracks)  # checks every file before any work
    net, graph_art = load_network(store, graph_ref)
    files = {f"tracks:{Path(p).name}": sha256_file(Path(p)) for p in tracks}
    writer, done = store.begin(
        MATCH, graph_art.label, inputs=[graph_art], extra_inputs=files, force=force,
        config={"match": section_dict(cfg), "route": section_dict(config.route)})
    if done is not None:
        return MatchResult(done.artifact, True, done.artifact.read_table("flights.parquet"))
    flights = split_flights(table, cfg.flight_gap_s, cfg.min_points)
    if not flights:
        raise InputDataError(f"the track files hold no flight with at least {cfg.min_points} "
                             "ground reports (onground true); check the files or lower "
                             "match.min_points.")
    graph = StateGraph.build(net, config.route)
    tables = match_flights(graph, flights, cfg, progress)
    if not tables.flights["matched"].any():
        raise InputDataError(f"none of the {len(flights)} flights comes within "
                             f"match.radius_m={cfg.radius_m:g} m of the {graph_art.label} graph; "
                             "match them on their airport's graph (--graph or --airport).")
    with writer:
        writer.write_table("flights.parquet", tables.flights)
        writer.write_table("segments.parquet", tables.segments)
        writer.write_table("stops.parquet", tables.stops)
        writer.write_table("points.parquet", tables.points)
        writer.write_table("groups.parquet", tables.groups)
        writer.write_json("calibration.json", {
            "classes": tables.calibration, "config": calibration_config(tables.calibration),
            "overrides": calibration_overrides(tables.calibration)})
        writer.write_json("paths.geojson", paths_geojson(graph, tables.flights))
        art = store.finish(writer, summarize(tables)).artifact
    return MatchResult(art, False, tables.flights)


def summarize(tables: MatchTables) -> dict[str, Any]:
    """Headline figures of a match (the manifest's summary)."""
    flights = tables.flights
    ok = flights[flights["matched"].astype(bool)]
    compared = ok[ok["optimal"].fillna(False).astype(bool)] if "optimal" in ok else ok.iloc[:0]

    def med(column: str, frame: pd.DataFrame = compared) -> float | None:
        values = frame[column].dropna() if column in frame else pd.Series(dtype=float)
        return float(values.median()) if len(values) else None

    return {
        "flights": len(flights), "matched": len(ok),
        "departures": int((ok["kind"] == "departure").sum()) if len(ok) else 0,
        "arrivals": int((ok["kind"] == "arrival").sum()) if len(ok) else 0,
        "within_share_mean": float(ok["within_share"].mean()) if len(ok) else None,
        "breaks": int(ok["n_breaks"].sum()) if len(ok) else 0,
        "taxi_time_median_s": med("taxi_time_s", ok),
        "delta_mean": float(compared["delta"].mean()) if len(compared) else None,
        "extra_time_median_s": med("extra_time_s"),
        "extra_distance_median_m": med("extra_distance_m"),
        "share_on_optimal_mean": (float(compared["share_on_optimal"].mean())
                                  if len(compared) else None),
        "flights_per_s": len(flights) / max(tables.seconds, 1e-9),
        "calibration": calibration_overrides(tables.calibration),
    }

