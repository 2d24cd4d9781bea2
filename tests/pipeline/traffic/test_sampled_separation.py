"""The brute-force separation checker on hand-made scenes with answers worked out by hand.

Scenes are drawn in local metres (x east, y north) around ``CENTRE`` and
turned into ``[lon, lat]`` polylines with the checker's own projection given
the same centre, so distances are exact; every aircraft drives 10 m/s.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipeline.geo import haversine_m
from tests.pipeline.traffic.sampled_separation import (
    Lines,
    Projection,
    close_samples,
    pair_summary,
    sampled_encounters,
)

CENTRE = (48.7233, 2.3794)  # LFPO
SPEED = 10.0


def segments(polylines: dict[int, list[tuple[float, float]]]) -> pd.DataFrame:
    """A segments table from polylines in metres around ``CENTRE`` (u first)."""
    to_deg = Projection(*CENTRE).lonlat
    return pd.DataFrame({
        "segment_id": list(polylines),
        "geometry": [to_deg(np.array(p, float)).tolist() for p in polylines.values()]})


def legs(*rows: tuple) -> pd.DataFrame:
    """Legs ``(aircraft, segment, forward, t_enter, length_m)``, legs of one aircraft in order.

    A leg enters at ``t_enter`` and exits ``length_m / SPEED`` later; sample 0.
    """
    frame = pd.DataFrame(rows, columns=["aircraft", "segment_id", "forward", "t_enter_s",
                                        "length_m"])
    frame["t_exit_s"] = frame["t_enter_s"] + frame["length_m"] / SPEED
    frame["leg"] = frame.groupby("aircraft").cumcount()
    return frame.assign(sample=0)


def check(found: pd.DataFrame, *, pairs: list[tuple[int, int]], start: list[float],
          end: list[float], minimum: list[float]) -> None:
    assert list(zip(found["a"], found["b"], strict=True)) == pairs
    assert found["start_s"].to_numpy() == pytest.approx(start)
    assert found["end_s"].to_numpy() == pytest.approx(end)
    assert found["min_distance_m"].to_numpy() == pytest.approx(minimum, abs=1e-6)


STRAIGHT = {0: [(0.0, 0.0), (1000.0, 0.0)]}


def test_head_on_on_one_straight_segment():
    # 0 drives u -> v from t = 0: x = 10 t; 1 drives v -> u from t = 0.05: x = 1000.5 - 10 t.
    # Apart |1000.5 - 20 t| < 60 for t in (47.025, 53.025): ticks 47.1 .. 53.0 (60 of them);
    # closest at the tick t = 50.0: 0.5 m, midpoint x = 500.25.
    found = sampled_encounters(legs((0, 0, True, 0.0, 1000.0), (1, 0, False, 0.05, 1000.0)),
                               segments(STRAIGHT), centre=CENTRE)
    check(found, pairs=[(0, 1)], start=[47.1], end=[53.0], minimum=[0.5])
    row = found.iloc[0]
    assert row["t_min_s"] == pytest.approx(50.0) and row["n_samples"] == 60
    assert (row["x_m"], row["y_m"]) == pytest.approx((500.25, 0.0))
    assert (row["segment_a"], row["segment_b"]) == (0, 0)
    assert row["moving_a"] and row["moving_b"]
    assert (row["lon"], row["lat"]) == pytest.approx(
        tuple(Projection(*CENTRE).lonlat(np.array([[500.25, 0.0]]))[0]))


def test_other_samples_and_methods_never_pair():
    both = legs((0, 0, True, 0.0, 1000.0), (1, 0, False, 0.05, 1000.0))
    both.loc[1, "sample"] = 1
    assert sampled_encounters(both, segments(STRAIGHT), centre=CENTRE).empty
    both["sample"] = 0
    both["method"] = ["shared", "reservation"]
    assert sampled_encounters(both, segments(STRAIGHT), centre=CENTRE).empty
    both["method"] = "shared"
    found = sampled_encounters(both, segments(STRAIGHT), centre=CENTRE)
    assert found["method"].tolist() == ["shared"] and len(found) == 1


CROSS = {0: [(-500.0, 0.0), (500.0, 0.0)], 1: [(0.0, -500.0), (0.0, 500.0)]}


def test_crossing_without_a_shared_node():
    # 0 at (10 t - 500, 0), 1 at (0, 10 t - 500.5) (it enters 0.05 s later). With u = 10 t - 500
    # the squared distance u^2 + (u - 0.5)^2 < 3600 for u in ((1 - sqrt 28799) / 4,
    # (1 + sqrt 28799) / 4) = (-42.18, 42.68): t in (45.78, 54.27), ticks 45.8 .. 54.2; the
    # closest tick is t = 50.0 (u = 0: 0.5 m; the true minimum 0.35 m falls between ticks).
    found = sampled_encounters(legs((0, 0, True, 0.0, 1000.0), (1, 1, True, 0.05, 1000.0)),
                               segments(CROSS), centre=CENTRE)
    check(found, pairs=[(0, 1)], start=[45.8], end=[54.2], minimum=[0.5])
    assert (found.loc[0, "segment_a"], found.loc[0, "segment_b"]) == (0, 1)
    # 20 s later, 1 is 200 m short when 0 crosses: min over u of u^2 + (u - 200)^2 is
    # 2 * 100^2, 141 m apart at best.
    late = sampled_encounters(legs((0, 0, True, 0.0, 1000.0), (1, 1, True, 20.0, 1000.0)),
                              segments(CROSS), centre=CENTRE)
    assert late.empty


PARALLEL = {0: [(0.0, 0.0), (1000.0, 0.0)], 1: [(0.0, 40.0), (1000.0, 40.0)],
            2: [(0.0, -80.0), (1000.0, -80.0)]}


def test_parallel_segments_40_m_apart_conflict_80_m_do_not():
    # 0 east on y = 0, 1 west on y = 40, 2 west on y = -80, all from t = 0. 0 and 1:
    # (1000 - 20 t)^2 + 40^2 < 60^2 for |1000 - 20 t| < sqrt 2000 = 44.72: t in (47.76, 52.24),
    # ticks 47.8 .. 52.2, closest 40 m at t = 50. 0 and 2 are never closer than 80 m, 1 and 2
    # never closer than 120 m.
    found = sampled_encounters(
        legs((0, 0, True, 0.0, 1000.0), (1, 1, False, 0.0, 1000.0), (2, 2, False, 0.0, 1000.0)),
        segments(PARALLEL), centre=CENTRE)
    check(found, pairs=[(0, 1)], start=[47.8], end=[52.2], minimum=[40.0])
    assert found.loc[0, "n_samples"] == 45


def test_following_at_constant_spacing():
    # 1 enters the segment 5 s (50 m) behind 0: both are out there from 5 s (1 enters) to 100 s
    # (0 leaves), 50 m apart all along: one encounter of 951 ticks. 7 s (70 m) behind: none.
    found = sampled_encounters(legs((0, 0, True, 0.0, 1000.0), (1, 0, True, 5.0, 1000.0)),
                               segments(STRAIGHT), centre=CENTRE)
    check(found, pairs=[(0, 1)], start=[5.0], end=[100.0], minimum=[50.0])
    assert found.loc[0, "n_samples"] == 951
    apart = sampled_encounters(legs((0, 0, True, 0.0, 1000.0), (1, 0, True, 7.0, 1000.0)),
                               segments(STRAIGHT), centre=CENTRE)
    assert apart.empty


def test_following_round_a_corner_is_closer_than_along_the_path():
    # One segment bends: (0, 0) -> (100, 0) -> (100, 100). 1 follows 80 m behind (8 s). With
    # u = 10 t and 0 past the corner, 1 before it: 0 at (100, u - 100), 1 at (u - 80, 0),
    # squared distance (180 - u)^2 + (u - 100)^2 < 3600 for u in 140 -+ sqrt 200:
    # t in (12.59, 15.41), ticks 12.6 .. 15.4, closest 40 sqrt 2 = 56.57 m at t = 14.
    bend = {0: [(0.0, 0.0), (100.0, 0.0), (100.0, 100.0)]}
    found = sampled_encounters(legs((0, 0, True, 0.0, 200.0), (1, 0, True, 8.0, 200.0)),
                               segments(bend), centre=CENTRE)
    check(found, pairs=[(0, 1)], start=[12.6], end=[15.4], minimum=[40 * np.sqrt(2)])
    assert found.loc[0, "t_min_s"] == pytest.approx(14.0)


WAIT = {0: [(0.0, 0.0), (1000.0, 0.0)], 3: [(1000.0, 0.0), (1000.0, 1000.0)],
        4: [(1030.0, -500.0), (1030.0, 500.0)]}


def test_waiting_at_a_node_counts_and_arrival_leaves_the_area():
    # 0 reaches node (1000, 0) at 100 s, waits there 30 s, then drives north. 1 drives
    # x = 1030 northwards from t = 60: (1030, 10 t - 1100). Apart 30^2 + (10 t - 1100)^2 < 3600
    # for |10 t - 1100| < sqrt 2700 = 51.96: t in (104.80, 115.20), ticks 104.9 .. 115.1,
    # closest 30 m at t = 110 while 0 waits.
    waiting = legs((0, 0, True, 0.0, 1000.0), (0, 3, True, 130.0, 1000.0),
                   (1, 4, True, 60.0, 1000.0))
    found = sampled_encounters(waiting, segments(WAIT), centre=CENTRE)
    check(found, pairs=[(0, 1)], start=[104.9], end=[115.1], minimum=[30.0])
    row = found.iloc[0]
    assert (row["segment_a"], row["segment_b"]) == (3, 4)  # 0 waits to enter segment 3
    assert not row["moving_a"] and row["moving_b"]
    # the same without the second leg: 0 arrives at 100 s and is gone when 1 passes
    arrived = waiting[waiting["segment_id"] != 3]
    assert sampled_encounters(arrived, segments(WAIT), centre=CENTRE).empty
    # a gate delay is before the first leg: entering at 120 s, 0 is not out there at 110 s
    late = legs((0, 0, False, 120.0, 1000.0), (1, 4, True, 60.0, 1000.0))
    assert sampled_encounters(late, segments(WAIT), centre=CENTRE).empty


def test_pair_summary_counts_distinct_unordered_pairs():
    found = pd.DataFrame({"sample": [0, 0, 0, 1], "a": [0, 0, 1, 0], "b": [1, 1, 2, 1],
                          "min_distance_m": [50.0, 8.0, 25.0, 59.0]})
    assert pair_summary(found) == {"encounters": 4, "pairs": 3, "pairs_under_30_m": 2,
                                   "pairs_under_10_m": 1}


def test_projection_keeps_distances_over_an_airport():
    # 3 km from the centre in both directions: straight-line metres vs the great circle
    lon = CENTRE[1] + np.array([-0.03, 0.04, 0.0, 0.035])
    lat = CENTRE[0] + np.array([0.02, -0.025, 0.027, 0.0])
    xy = Lines.from_segments(pd.DataFrame({"segment_id": [0], "geometry": [
        np.column_stack([lon, lat]).tolist()]})).xy
    i, j = np.triu_indices(len(lon), 1)
    straight = np.hypot(*(xy[i] - xy[j]).T)
    assert straight == pytest.approx(haversine_m(lat[i], lon[i], lat[j], lon[j]), rel=1e-3)
    assert Projection(*CENTRE).lonlat(Projection(*CENTRE).xy(lon, lat)) == pytest.approx(
        np.column_stack([lon, lat]))


def test_legs_out_of_time_order_are_refused():
    bad = legs((0, 0, True, 0.0, 1000.0), (0, 0, False, 50.0, 1000.0))
    with pytest.raises(ValueError, match="not in time order"):
        sampled_encounters(bad, segments(STRAIGHT), centre=CENTRE)
    with pytest.raises(ValueError, match="segment 9"):
        sampled_encounters(legs((0, 9, True, 0.0, 10.0)), segments(STRAIGHT), centre=CENTRE)


def test_grid_finds_exactly_the_pairs_of_a_double_loop():
    # random positions of two samples in a 400 m box: the cell search against every pair
    rng = np.random.default_rng(7)
    n = 2 * 25 * 40
    positions = pd.DataFrame({"sample": np.repeat([0, 1], n // 2),
                              "aircraft": np.tile(np.repeat(np.arange(25), 40), 2),
                              "tick": np.tile(np.arange(40), 50), "x": rng.uniform(-200, 200, n),
                              "y": rng.uniform(-200, 200, n)}).assign(t_s=lambda f: f["tick"] / 10)
    expected = set()
    for (_, tick), at in positions.groupby(["sample", "tick"]):
        for _, p in at.iterrows():
            for _, q in at.iterrows():
                if p["aircraft"] < q["aircraft"] and np.hypot(p["x"] - q["x"],
                                                              p["y"] - q["y"]) < 60.0:
                    expected.add((p["sample"], tick, p["aircraft"], q["aircraft"]))
    close = close_samples(positions, 60.0)
    assert len(expected) > 100
    assert set(zip(close["sample"], close["tick"], close["a"], close["b"], strict=True)) == expected
    assert len(close) == len(expected)
