"""The simulate stage on a hand-made grid: artifact files, reuse, schedules, a policy.

The grid has no runway, so these runs draw ``simulate.pairs=random``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.artifacts import ArtifactStore
from pipeline.config import load_config
from pipeline.cost_model import StateGraph
from pipeline.errors import InputDataError, UsageError
from pipeline.traffic.simulate import run_simulate
from tests.figures import assert_drawn, colour_pixels, over_white
from tests.pipeline.traffic.layouts import GRID_NODES, GRID_SEGMENTS, GRID_SIDE
from tests.policies import hand_policy, write_graph


@pytest.fixture
def store(tmp_path: Path) -> ArtifactStore:
    store = ArtifactStore(tmp_path / "artifacts")
    write_graph(store, "GRID", GRID_NODES, GRID_SEGMENTS)
    return store


RANDOM = ["simulate.pairs=random"]


def test_router_run_writes_trajectories_encounters_and_is_reused(store: ArtifactStore):
    cfg = load_config(overrides=["simulate.horizon_s=60", *RANDOM])
    result = run_simulate(store, cfg, "router", n_aircraft=8, seed=3)
    art = result.artifact
    assert not result.reused
    assert {"aircraft.parquet", "trajectories.parquet", "encounters.parquet",
            "incursions.parquet", "routes.json"} <= set(art.manifest["outputs"])
    aircraft = art.read_table("aircraft.parquet")
    assert len(aircraft) == 8 and aircraft["reached"].all()
    # by hand: on the grid a shortest route is a staircase of |rows| + |columns| segments
    row, col = np.divmod(np.array([aircraft["origin"], aircraft["destination"]]) - 1, GRID_SIDE)
    hops = np.abs(row[0] - row[1]) + np.abs(col[0] - col[1])
    assert aircraft["n_nodes"].tolist() == (hops + 1).tolist()
    legs = art.read_table("trajectories.parquet")
    assert set(legs["method"]) == {"shared", "fcfs"}
    found = art.read_table("encounters.parquet")
    assert len(found) and (found["method"] == "shared").all()  # none for the planner
    assert (found["min_distance_m"] < 60.0).all()
    summary = art.summary
    assert summary["encounters"] == len(found) and summary["planner"] == "fcfs"
    assert summary["planner_encounters"] == 0
    assert (aircraft["planned_delay_s"] >= 0).all()
    again = run_simulate(store, cfg, "router", n_aircraft=8, seed=3)
    assert again.reused and again.artifact.id == art.id


def test_schedule_file_sets_pairs_and_start_times(store: ArtifactStore, tmp_path: Path):
    # two aircraft crossing the grid's middle in opposite directions, 1 s apart
    schedule = tmp_path / "schedule.csv"
    pd.DataFrame({"departure": [5, 8], "destination": [8, 5], "start_s": [0.0, 1.0]}).to_csv(
        schedule, index=False)
    art = run_simulate(store, load_config(), "router", schedule=schedule).artifact
    aircraft = art.read_table("aircraft.parquet")
    assert aircraft["origin"].tolist() == [5, 8]
    assert aircraft["scheduled_s"].tolist() == [0.0, 1.0]
    found = art.read_table("encounters.parquet")
    assert found[found["method"] == "shared"]["kind"].tolist() == ["head_on"]
    # the planner holds the second one at its gate until the row is clear
    assert aircraft["planned_delay_s"].iloc[0] == 0 and aircraft["planned_delay_s"].iloc[1] > 0
    assert art.summary["planner_encounters"] == 0


def test_bad_schedule_and_counts_are_refused(store: ArtifactStore, tmp_path: Path):
    bad = tmp_path / "bad.csv"
    pd.DataFrame({"departure": [5], "arrival": [8]}).to_csv(bad, index=False)
    with pytest.raises(InputDataError, match="departure, destination"):
        run_simulate(store, load_config(), "router", schedule=bad)
    unknown = tmp_path / "unknown.csv"
    pd.DataFrame({"departure": [5], "destination": [999]}).to_csv(unknown, index=False)
    with pytest.raises(InputDataError, match="999"):
        run_simulate(store, load_config(), "router", schedule=unknown)
    with pytest.raises(UsageError, match="--aircraft 0"):
        run_simulate(store, load_config(overrides=RANDOM), "router", n_aircraft=0)


def test_an_optimal_policy_flies_optimal_routes(store: ArtifactStore):
    policy = hand_policy(store, "oracle")
    art = run_simulate(store, load_config(overrides=RANDOM), policy.id, n_aircraft=5,
                       seed=1).artifact
    aircraft = art.read_table("aircraft.parquet")
    assert aircraft["reached"].all()
    assert np.allclose(aircraft["cost_s"], aircraft["cost_optimal_s"])
    assert art.summary["routes_from"] == f"policy:{policy.id}"
    assert [i["stage"] for i in art.manifest["inputs"]] == ["annotate-segments", "train"]


def test_figures_and_routes_geojson(store: ArtifactStore, tmp_path: Path):
    import matplotlib.colors as mcolors
    import matplotlib.pyplot as plt

    from pipeline.traffic.figures import aircraft_routes_figure, time_distance_figure

    art = run_simulate(store, load_config(overrides=RANDOM), "router", n_aircraft=4,
                       seed=5).artifact
    features = art.read_json("routes.geojson")["features"]
    assert sorted({f["properties"]["method"] for f in features}) == ["fcfs", "shared"]
    aircraft = art.read_table("aircraft.parquet")
    graph = store.resolve("annotate-segments", "latest").read_table("nodes.parquet")
    where = graph.set_index("node_id")
    for f, (_, row) in zip(features[:4], aircraft.iterrows(), strict=True):
        first, last = f["geometry"]["coordinates"][0], f["geometry"]["coordinates"][-1]
        assert first == pytest.approx([where.lon[row.origin], where.lat[row.origin]])
        assert last == pytest.approx([where.lon[row.destination], where.lat[row.destination]])
    tab10 = [mcolors.to_hex(plt.get_cmap("tab10")(i)) for i in range(4)]
    for draw, colours in ((aircraft_routes_figure, [over_white(c, 0.85) for c in tab10]),
                          (time_distance_figure, tab10)):
        png = draw(art, tmp_path / "figs" / f"{draw.__name__}.png", dpi=60)
        img = assert_drawn(png)
        height, width = img.shape[:2]
        assert width > 300 and height > 200
        # the four aircraft's lines, in their colours (legend swatches: a few pixels at dpi 60)
        drawn = sum(colour_pixels(img, c) for c in colours)
        assert drawn >= 150, f"{png.name}: {drawn} pixels of the aircraft colours"


def test_aircraft_whose_policy_never_moves_is_not_reached_and_the_run_goes_on(
        store: ArtifactStore, tmp_path: Path):
    policy = hand_policy(store, "stuck")  # scores an invalid slot highest: no valid move
    art = run_simulate(store, load_config(overrides=RANDOM), policy.id, n_aircraft=3,
                       seed=2).artifact
    aircraft = art.read_table("aircraft.parquet")
    assert not aircraft["reached"].any() and aircraft["no_move"].all()
    assert aircraft["not_reached_reason"].tolist() == ["no valid move"] * 3
    assert (aircraft["delta"] == 0).all() and (aircraft["n_nodes"] == 1).all()
    assert aircraft["arrival_s"].isna().all() and aircraft["cost_s"].isna().all()
    summary = art.summary
    assert (summary["reached"], summary["no_move"], summary["encounters"]) == (0, 3, 0)
    # the planner beside it still routes every aircraft
    assert aircraft["planned_arrival_s"].notna().all()
    assert (art.read_table("trajectories.parquet")["method"] == "fcfs").all()
    nodes = [a["nodes"] for a in art.read_json("routes.json")["aircraft"]]
    assert nodes == [[o] for o in aircraft["origin"]]
    from pipeline.traffic.figures import aircraft_routes_figure, time_distance_figure

    for draw in (aircraft_routes_figure, time_distance_figure):  # nobody moved: empty plots
        assert_drawn(draw(art, tmp_path / f"{draw.__name__}.png", dpi=40))  # axes, no crash


def test_planners_table_reuses_finished_chunks(store: ArtifactStore, tmp_path: Path):
    """An interrupted ``simulate --samples`` re-plans only the chunks it had not finished."""
    import json

    from pipeline.config import Config, ExecutionConfig, SimulateConfig
    from pipeline.network import load_network
    from pipeline.router import RouteTable
    from pipeline.traffic.experiment import draw_traffic
    from pipeline.traffic.zone_experiment import _Planning, plan_chunk, zone_table
    from pipeline.traffic.zones import ConflictZones

    graph = StateGraph.build(load_network(store)[0])
    zones, routes = ConflictZones.build(graph, 60.0), RouteTable(graph)
    sim = SimulateConfig(pairs="random", horizon_s=60.0)
    traffic = draw_traffic(routes, 6, 4, sim)
    cfg, run = Config().zones, ExecutionConfig(chunk_samples=2)
    methods = ("shared", "fcfs")
    plain = zone_table(zones, routes, traffic, sim, cfg, methods, execution=run)
    cache = tmp_path / "chunks"
    # the first run stopped after its first chunk: that chunk's figures are on disk
    plan_chunk(_Planning(zones, routes, traffic, sim, cfg, methods, None, cache), (0, 2))
    assert sorted(p.name for p in cache.iterdir()) == ["chunk-0-2.json"]
    again = zone_table(zones, routes, traffic, sim, cfg, methods, execution=run, cache_dir=cache)
    timing = ["plan_ms_per_aircraft"]
    pd.testing.assert_frame_equal(plain.drop(columns=timing), again.drop(columns=timing),
                                  check_exact=True)
    assert sorted(p.name for p in cache.iterdir()) == ["chunk-0-2.json", "chunk-2-4.json"]
    # what is read back is the file's: a changed figure shows in the next table
    done = json.loads((cache / "chunk-0-2.json").read_text())
    done["shared"][0]["encounters_per_100"] += 400.0
    (cache / "chunk-0-2.json").write_text(json.dumps(done))
    moved = zone_table(zones, routes, traffic, sim, cfg, methods, execution=run, cache_dir=cache)
    def shared(table: pd.DataFrame) -> float:
        return float(table.loc[table["method"] == "shared", "encounters_per_100"].iloc[0])

    assert shared(moved) == pytest.approx(shared(plain) + 100.0)  # +400 in one of 4 samples
