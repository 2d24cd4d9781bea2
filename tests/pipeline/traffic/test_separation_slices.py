"""The detector whose slices do their own work gives the encounters of the one before it
(issue 17, item 5).

The oracle is the frozen module ``separation_before.py``: its join cut the probes in
slices of consecutive rows and joined each against every motion row. The detector in
``pipeline/`` cuts them by start time and joins a slice only with the rows of its time
span. On seeded LFPO schedules (shared routes, so aircraft meet; seeded waits at nodes,
some long enough to span many slices; twins, whose spans tie; several samples) both
must give the same sub-intervals, pair by pair in the same order, and the same
encounters, column by column, with the new detector cut in many slices and the old one
in one join. A unit check holds the rows each slice is joined with against a brute force.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipeline.config import SimulateConfig
from pipeline.cost_model import StateGraph
from pipeline.router import RouteTable
from pipeline.traffic import separation as new
from pipeline.traffic.experiment import draw_traffic
from pipeline.traffic.trajectory import Trajectories, build_trajectories
from pipeline.traffic.zones import ConflictZones
from tests.pipeline.traffic import separation_before as old

ONE_JOIN = 10**12  # probes per slice: the whole join at once


@pytest.fixture(scope="module")
def lfpo(lfpo_graph: StateGraph) -> tuple[StateGraph, ConflictZones, RouteTable]:
    return lfpo_graph, ConflictZones.build(lfpo_graph, 60.0), RouteTable(lfpo_graph)


def fly(lfpo, n: int, samples: int, horizon_s: float, seed: int, wait_share: float,
        wait_mean_s: float, twins: int = 3) -> Trajectories:
    """Every aircraft on its optimal route, a seeded exponential wait before a share of
    the legs (the first entry of an aircraft is its gate delay, not a wait); in each
    sample, aircraft ``2 m + 1`` is the twin of ``2 m`` for ``m < twins`` (same route,
    start and waits: spans that start and end at the same times)."""
    graph, _, routes = lfpo
    sim = SimulateConfig(n_aircraft=n, horizon_s=horizon_s, seed=seed)
    traffic = draw_traffic(routes, n, samples, sim)
    flown = routes.routes(traffic.origin.ravel(), traffic.destination.ravel())
    rng = np.random.default_rng(seed)
    waits = [np.where(rng.random(len(r)) < wait_share, rng.exponential(wait_mean_s, len(r)),
                      0.0) for r in flown]
    start = traffic.scheduled_s.ravel().copy()
    for a in (s * n + 2 * m for s in range(samples) for m in range(twins)):
        flown[a + 1], waits[a + 1], start[a + 1] = flown[a], waits[a], start[a]
    sample = np.repeat(np.arange(samples), n)
    return build_trajectories(graph, flown, start, sim, waits=waits, sample=sample)


# (aircraft, samples, horizon, seed, share of legs with a wait, mean wait, probes per slice)
SCHEDULES = [
    (40, 3, 1200.0, 0, 0.1, 30.0, 2_000),  # three samples, dense: one chunk, many slices
    (300, 1, 3600.0, 1, 0.1, 30.0, 20_000),  # one hour: hundreds of encounters
    (400, 1, 36_000.0, 2, 0.02, 1_500.0, 20_000),  # 40/h; waits spanning many slices
]


@pytest.mark.airports
@pytest.mark.parametrize(("n", "samples", "horizon_s", "seed", "share", "mean_s", "limit"),
                         SCHEDULES)
def test_sliced_detector_equals_the_one_join_before(lfpo, monkeypatch, n, samples, horizon_s,
                                                    seed, share, mean_s, limit):
    _, zones, _ = lfpo
    traj = fly(lfpo, n, samples, horizon_s, seed, share, mean_s)
    monkeypatch.setattr(old, "_CHUNK_ROWS", ONE_JOIN)
    want = old.detect_encounters(zones, traj)
    motion = new.MotionPieces(zones, traj)
    rows = np.arange(len(motion))
    want_rows = old._chunk_intervals(zones, motion, rows)
    monkeypatch.setattr(new, "_CHUNK_ROWS", limit)
    calls: list[tuple[int, int]] = []
    got = new.detect_encounters(zones, traj, lambda label, done, total: calls.append(
        (done, total)))
    assert len(calls) - 1 >= 10  # one call per slice, then the end: many slices
    assert calls[-1][0] == calls[-1][1] and all(d <= t for d, t in calls)
    pd.testing.assert_frame_equal(new._chunk_intervals(zones, motion, rows), want_rows,
                                  check_exact=True)
    assert len(want) >= 20  # the schedules do meet
    pd.testing.assert_frame_equal(got, want, check_exact=True)
    if mean_s > 1000:  # a wait spans three slices' time or more
        assert (motion.t1 - motion.t0).max() > 3 * horizon_s / (len(calls) - 1)


@pytest.mark.airports
def test_sliced_detector_equals_the_slices_before(lfpo, monkeypatch):
    """Both cut in slices (the old one by rows, the new by time): the same encounters."""
    _, zones, _ = lfpo
    traj = fly(lfpo, 120, 2, 3600.0, 3, 0.1, 60.0)
    for module in (old, new):
        monkeypatch.setattr(module, "_CHUNK_ROWS", 5_000)
    pd.testing.assert_frame_equal(new.detect_encounters(zones, traj),
                                  old.detect_encounters(zones, traj), check_exact=True)


def test_rows_reaching_a_slice_are_the_rows_a_probe_can_start_inside():
    """Brute force: row j can hold a probe of slice k starting inside its open span iff
    it starts before the slice's last start and ends after its first."""
    rng = np.random.default_rng(0)
    rank0 = rng.integers(0, 200, 500)
    rank1 = rank0 + 1 + rng.geometric(0.05, 500)  # a few long spans
    by_start = np.argsort(rank0, kind="stable")
    slices = [(0, 60), (60, 61), (61, 250), (250, 500)]
    got = new._rows_reaching(slices, rank0, rank1, by_start)
    for k, (lo, hi) in enumerate(slices):
        starts = rank0[by_start[lo:hi]]
        want = np.flatnonzero([(rank0[j] < starts.max()) and (rank1[j] > starts.min())
                               for j in range(len(rank0))])
        assert np.array_equal(got[k], want), k
    assert max(len(g) for g in got) < len(rank0)  # the restriction does restrict
