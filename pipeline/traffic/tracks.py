"""Position samples of simulated aircraft in the layout users of ``traffic`` (xoolive) expect.

``tracks.parquet`` of a simulate artifact holds one row per aircraft, method
and sample time: ``flight_id``, ``callsign``, ``timestamp`` (UTC datetime:
``tracks.start`` plus simulation seconds), ``latitude``, ``longitude``,
``groundspeed`` (kt), ``track`` (deg true), ``onground`` (always true here),
then ``flight``, ``method`` (``shared`` or the planner), ``aircraft`` and
``t_s``. ``flight_id`` is ``<flight>-<method>`` so each trajectory is one
flight for ``traffic.core.Traffic``; select one method with
``tracks[tracks.method == "shared"]``.

Samples are taken every ``tracks.rate_s`` seconds of the simulation clock
(times ``k * rate_s``) while an aircraft is on the movement area (from when it
enters its first segment to its arrival); positions are
:func:`pipeline.traffic.trajectory.positions_of` (the segment polylines).
Ground speed and track come from the displacement over ``EPS_S`` seconds
around each sample (forward, else backward where the aircraft stops just
after); a waiting aircraft has speed 0 and keeps its last track.

Flight names: a schedule's ``flight`` and ``callsign`` columns (and its
``departure`` / ``destination`` texts) when it has them, else
``tracks.callsign_prefix`` + the aircraft number (``AGD001``...).
"""

from __future__ import annotations

from collections.abc import Mapping
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline.config import TracksConfig
from pipeline.cost_model import KNOT_M_S, StateGraph
from pipeline.traffic.trajectory import Polylines, Trajectories, positions_of

EPS_S = 0.05
FLIGHT_COLUMNS = ("flight", "callsign", "departure_name", "destination_name")
TRACK_COLUMNS = ("flight_id", "callsign", "timestamp", "latitude", "longitude", "groundspeed",
                 "track", "onground", "flight", "method", "aircraft", "t_s")


def start_time(cfg: TracksConfig) -> pd.Timestamp:
    """``tracks.start`` as a UTC timestamp."""
    return pd.Timestamp(datetime.fromisoformat(cfg.start.replace("Z", "+00:00"))).tz_convert(
        "UTC")


def flight_names(n_aircraft: int, cfg: TracksConfig, schedule: Path | None = None,
                 graph: StateGraph | None = None, traffic_nodes: tuple | None = None
                 ) -> pd.DataFrame:
    """One row per aircraft: ``aircraft``, ``flight``, ``callsign``, endpoint names.

    Parameters
    ----------
    schedule
        The schedule file simulate read (its ``flight`` / ``callsign`` /
        ``departure`` / ``destination`` columns are kept as they are).
    graph, traffic_nodes
        For drawn traffic: the graph and ``(origins, destinations)`` dense
        indices, named by OSM node id.
    """
    frame = pd.DataFrame({"aircraft": np.arange(n_aircraft)})
    calls = [f"{cfg.callsign_prefix}{i + 1:03d}" for i in range(n_aircraft)]
    given = _read_schedule_frame(schedule) if schedule is not None else pd.DataFrame()
    frame["callsign"] = _text(given, "callsign", calls)
    frame["flight"] = _text(given, "flight", frame["callsign"].tolist())
    ids = ([[str(i) for i in graph.net.node_ids[n]] for n in traffic_nodes]
           if graph is not None and traffic_nodes is not None else [[""] * n_aircraft] * 2)
    frame["departure_name"] = _text(given, "departure", ids[0])
    frame["destination_name"] = _text(given, "destination", ids[1])
    return frame


def _read_schedule_frame(path: Path) -> pd.DataFrame:
    # The same file simulate's read_schedule has already checked (columns, endpoints).
    if path.suffix.lower() in {".parquet", ".pq"}:
        return pd.read_parquet(path)
    return pd.read_csv(path, dtype=str)


def _text(given: pd.DataFrame, column: str, default: list[str]) -> list[str]:
    if column not in given:
        return default
    return [d if pd.isna(v) or str(v) == "" else str(v)
            for v, d in zip(given[column].tolist(), default, strict=True)]


def with_flights(frame: pd.DataFrame, flights: pd.DataFrame, column: str = "aircraft",
                 suffix: str = "") -> pd.DataFrame:
    """``frame`` with the flight names of its ``column`` (aircraft index) added after it.

    >>> names = pd.DataFrame({"aircraft": [0, 1], "flight": ["AF1", "BA2"],
    ...                       "callsign": ["AFR1", "BAW2"], "departure_name": ["A", "B"],
    ...                       "destination_name": ["06", "24"]})
    >>> with_flights(pd.DataFrame({"aircraft_a": [1]}), names, "aircraft_a", "_a").columns.tolist()
    ['aircraft_a', 'flight_a', 'callsign_a']
    """
    keep = ["flight", "callsign"] if suffix else list(FLIGHT_COLUMNS)
    names = flights.set_index("aircraft")[keep]
    out = frame.copy()
    at = out.columns.get_loc(column) + 1
    for offset, name in enumerate(keep):
        out.insert(at + offset, f"{name}{suffix}",
                   names[name].reindex(out[column].to_numpy()).to_numpy())
    return out


def named_features(collection: dict[str, Any], flights: pd.DataFrame) -> dict[str, Any]:
    """A FeatureCollection whose features carry an ``aircraft`` property, with its
    ``flight`` and ``callsign`` added."""
    names = flights.set_index("aircraft")
    for feature in collection["features"]:
        a = feature["properties"]["aircraft"]
        feature["properties"].update(flight=str(names.at[a, "flight"]),
                                     callsign=str(names.at[a, "callsign"]))
    return collection


def sample_tracks(methods: Mapping[str, Trajectories], graph: StateGraph, cfg: TracksConfig,
                  flights: pd.DataFrame) -> pd.DataFrame:
    """Position samples of every aircraft of every method (see the module doc)."""
    lines = Polylines.of(graph)
    frames = [_sample(traj, lines, cfg.rate_s).assign(method=method)
              for method, traj in methods.items()]
    rows = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    if rows.empty:
        return pd.DataFrame({c: [] for c in TRACK_COLUMNS})
    names = flights.set_index("aircraft")
    rows["flight"] = names["flight"].reindex(rows["aircraft"]).to_numpy()
    rows["callsign"] = names["callsign"].reindex(rows["aircraft"]).to_numpy()
    rows["flight_id"] = rows["flight"] + "-" + rows["method"]
    rows["timestamp"] = start_time(cfg) + pd.to_timedelta(rows["t_s"], unit="s")
    rows["onground"] = True
    rows = rows.sort_values(["method", "aircraft", "t_s"], kind="stable")
    return rows[list(TRACK_COLUMNS)].reset_index(drop=True)


def _sample(traj: Trajectories, lines: Polylines, rate_s: float) -> pd.DataFrame:
    parts = [_sample_one(_one_aircraft(traj, a), lines, rate_s).assign(aircraft=a)
             for a in np.flatnonzero(traj.moved).tolist()]
    if not parts:
        return pd.DataFrame(columns=["aircraft", "t_s", "latitude", "longitude", "groundspeed",
                                     "track"])
    return pd.concat(parts, ignore_index=True)


def _one_aircraft(traj: Trajectories, a: int) -> Trajectories:
    """Aircraft ``a`` alone (its legs and figures, indexed from 0)."""
    legs = slice(int(traj.first_leg[a]), int(traj.first_leg[a] + traj.n_legs[a]))
    per_leg = {f: getattr(traj, f)[legs] for f in (
        "state", "segment", "tail", "head", "forward", "theta_deg", "speed_m_s", "length_m",
        "wait_s", "t_enter", "t_exit")}
    per_aircraft = {f: getattr(traj, f)[a:a + 1] for f in (
        "sample", "scheduled_s", "origin", "destination", "n_legs")}
    return Trajectories(leg_aircraft=np.zeros(traj.n_legs[a], np.int64),
                        first_leg=np.zeros(1, np.int64), **per_leg, **per_aircraft)


def _sample_one(one: Trajectories, lines: Polylines, rate_s: float) -> pd.DataFrame:
    """Samples of a one-aircraft trajectory at ``k * rate_s`` from its start to its arrival."""
    times = np.arange(np.ceil(one.start_s[0] / rate_s),
                      np.floor(one.arrival_s[0] / rate_s) + 1) * rate_s

    xy, moving = positions_of(one, lines, 0, times)
    speed = np.zeros(len(times))
    track = np.full(len(times), np.nan)  # waiting: speed 0, track filled from the neighbours
    if moving.any():
        ahead, still = positions_of(one, lines, 0, times + EPS_S)
        behind, _ = positions_of(one, lines, 0, times - EPS_S)
        d = np.where(still[:, None], ahead - xy, xy - behind)[moving]
        speed[moving] = np.hypot(d[:, 0], d[:, 1]) / EPS_S / KNOT_M_S
        track[moving] = np.degrees(np.arctan2(d[:, 0], d[:, 1])) % 360.0
    lonlat = lines.lonlat(xy) if len(times) else np.zeros((0, 2))
    track = pd.Series(track).ffill().bfill().to_numpy()  # a standing aircraft keeps its track
    return pd.DataFrame({"t_s": times, "latitude": lonlat[:, 1], "longitude": lonlat[:, 0],
                         "groundspeed": speed, "track": track})
