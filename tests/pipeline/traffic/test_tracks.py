"""Position samples (``tracks.parquet``) against positions worked out by hand, and on LFPO.

The hand case: north 300 m at 30 kt, a 10 s wait at the corner, then east
300 m at the 10 kt turn speed. Expected positions are distances from the
first node, computed here with a haversine of their own.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.artifacts import ArtifactStore
from pipeline.config import TracksConfig, load_config
from pipeline.cost_model import StateGraph
from pipeline.errors import ConfigError
from pipeline.traffic.simulate import run_simulate
from pipeline.traffic.tracks import TRACK_COLUMNS, flight_names, sample_tracks, start_time
from pipeline.traffic.trajectory import build_trajectories
from tests.graphs import make_network

KT = 1852 / 3600
CORNER = {1: (0.0, 0.0), 2: (0.0, 300.0), 3: (300.0, 300.0)}


def haversine(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    p1, p2 = math.radians(lat1), math.radians(lat2)
    a = (math.sin((p2 - p1) / 2) ** 2
         + math.cos(p1) * math.cos(p2) * math.sin(math.radians(lon2 - lon1) / 2) ** 2)
    return 2 * 6_371_008.8 * math.asin(math.sqrt(a))


@pytest.fixture
def corner() -> tuple[StateGraph, pd.DataFrame]:
    graph = StateGraph.build(make_network(CORNER, [(1, 2), (2, 3)]))
    traj = build_trajectories(graph, [[0, 2]], [5.0], waits=[np.array([0.0, 10.0])])
    names = flight_names(1, TracksConfig())
    tracks = sample_tracks({"shared": traj}, graph, TracksConfig(), names)
    return graph, tracks


def test_samples_follow_the_route_at_the_cost_model_speeds(corner) -> None:
    graph, tracks = corner
    assert list(tracks.columns) == list(TRACK_COLUMNS)
    leg1 = 300 / (30 * KT)                   # 19.44 s north at 30 kt
    wait_end = 5 + leg1 + 10                 # 10 s at the corner
    arrival = wait_end + 300 / (10 * KT)     # 58.3 s east at the 10 kt turn speed
    assert tracks["t_s"].tolist() == list(np.arange(5, math.floor(arrival) + 1, 1.0))
    nodes = graph.net.nodes.set_index("node_id")
    lat1, lon1 = nodes.loc[1, ["lat", "lon"]]
    lat2, lon2 = nodes.loc[2, ["lat", "lon"]]
    side = haversine(lat1, lon1, lat2, lon2)  # the polyline's length on the sphere
    for row in tracks.itertuples():
        t = row.t_s
        if t <= 5 + leg1:
            along, speed, heading = side * (t - 5) / leg1, 30, 0.0
            got = haversine(lat1, lon1, row.latitude, row.longitude)
        elif t < wait_end:
            along, speed, heading = 0.0, 0, 0.0  # standing at the corner, track kept
            got = haversine(lat2, lon2, row.latitude, row.longitude)
        else:
            along, speed, heading = side * (t - wait_end) / (arrival - wait_end), 10, 90.0
            got = haversine(lat2, lon2, row.latitude, row.longitude)
        assert got == pytest.approx(along, abs=0.5), t
        assert row.groundspeed == pytest.approx(speed * side / 300, rel=2e-3, abs=1e-9), t
        assert row.track == pytest.approx(heading, abs=0.2), t
    assert (tracks["groundspeed"] == 0).sum() == 10  # t = 25 .. 34
    assert tracks["onground"].all()


def test_timestamps_are_utc_from_the_configured_start_and_rate(corner) -> None:
    graph, tracks = corner
    first = tracks.iloc[0]
    assert str(first["timestamp"]) == "2026-01-01 00:00:05+00:00"
    assert first["flight_id"] == "AGD001-shared" and first["callsign"] == "AGD001"
    traj = build_trajectories(graph, [[0, 2]], [5.0])
    cfg = TracksConfig(rate_s=0.5, start="2026-07-14T06:30:00+02:00", callsign_prefix="TST")
    half = sample_tracks({"shared": traj}, graph, cfg, flight_names(1, cfg))
    assert half["t_s"].diff().dropna().eq(0.5).all()
    assert str(half["timestamp"].iloc[0]) == "2026-07-14 04:30:05+00:00"
    assert str(half["timestamp"].dt.tz) == "UTC" and half["callsign"].iloc[0] == "TST001"
    yaml_read = load_config(overrides=["tracks.start=2026-01-01T06:00:00Z"]).tracks
    assert str(start_time(yaml_read)) == "2026-01-01 06:00:00+00:00"
    with pytest.raises(ConfigError, match=r"has no time zone"):
        load_config(overrides=["tracks.start=2026-01-01T00:00:00"])


def test_lfpo_schedule_names_reach_every_output(lfpo_store: ArtifactStore,
                                                tmp_path: Path) -> None:
    schedule = tmp_path / "schedule.csv"
    pd.DataFrame({"flight": ["AF1234", "U24567"], "callsign": ["AFR1234", "EZY4567"],
                  "departure": ["stand:K30", "runway:24"], "destination": ["runway:06", "K18"],
                  "start_s": [0.0, 30.0]}).to_csv(schedule, index=False)
    art = run_simulate(lfpo_store, load_config(), "router", schedule=schedule).artifact
    aircraft = art.read_table("aircraft.parquet")
    assert aircraft[["flight", "callsign", "departure_name", "destination_name"]].values.tolist(
    ) == [["AF1234", "AFR1234", "stand:K30", "runway:06"], ["U24567", "EZY4567", "runway:24",
                                                            "K18"]]
    legs = art.read_table("trajectories.parquet")
    assert set(legs["flight"]) == {"AF1234", "U24567"}
    assert [r["flight"] for r in json.loads(art.file("routes.json").read_text())["aircraft"]
            ] == ["AF1234", "U24567"]
    features = json.loads(art.file("routes.geojson").read_text())["features"]
    assert {(f["properties"]["method"], f["properties"]["callsign"]) for f in features} == {
        (m, c) for m in ("shared", "fcfs") for c in ("AFR1234", "EZY4567")}
    assert {"flight_a", "callsign_a", "flight_b", "callsign_b"} <= set(
        art.read_table("encounters.parquet").columns)
    tracks = art.read_table("tracks.parquet")
    assert set(tracks["flight_id"]) == {f"{f}-{m}" for f in ("AF1234", "U24567")
                                        for m in ("shared", "fcfs")}
    shared = tracks[tracks["method"] == "shared"]
    for a, row in aircraft.iterrows():  # one sample a second from entry to arrival
        mine = shared[shared["aircraft"] == a]
        assert len(mine) == math.floor(row["arrival_s"]) - math.ceil(row["start_s"]) + 1
        assert mine["callsign"].eq(row["callsign"]).all()
        # the ground covered adds up to the route's length (1 s steps cut corners a little)
        steps = [haversine(*p, *q) for p, q in zip(
            mine[["latitude", "longitude"]].values[:-1], mine[["latitude", "longitude"]].values[1:],
            strict=True)]
        assert sum(steps) == pytest.approx(row["length_m"], rel=0.03)
    assert shared["groundspeed"].max() <= 30.5 and shared["track"].between(0, 360).all()
    assert tracks["timestamp"].dt.tz is not None


def test_tracks_doctests() -> None:
    import doctest

    from pipeline.traffic import tracks

    result = doctest.testmod(tracks)
    assert result.attempted >= 1 and result.failed == 0
