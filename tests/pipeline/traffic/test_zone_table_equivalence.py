"""The reservation table that scales gives the plans of the one before it (issue 17, item 5).

The oracle is the frozen module ``zone_search_before.py`` (the whole-table re-sort
and full scans the new table replaced): on seeded LFPO schedules, dense enough to
queue at the runways, both must give the same states, waits, times and label
expansions, aircraft by aircraft (but on a fixed route, where the route bound now
drops hopeless labels and retries its cap: test_route_bound.py), and the new plans
must have no encounter by the exact detector. A unit check holds the incremental
per-piece merge and the windows read over ``[since, until]`` against the oracle's
table on random intervals.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.config import SimulateConfig
from pipeline.router import RouteTable
from pipeline.traffic import zone_search as new
from pipeline.traffic.experiment import draw_traffic
from pipeline.traffic.plan_fcfs import fcfs_order
from pipeline.traffic.separation import detect_encounters
from pipeline.traffic.zones import ConflictZones
from tests.pipeline.traffic import zone_search_before as old

FIELDS = ("leg_aircraft", "state", "t_enter", "t_exit", "wait_s", "start_s", "arrival_s")


@pytest.fixture(scope="module")
def lfpo(lfpo_graph):
    return lfpo_graph, ConflictZones.build(lfpo_graph, 60.0), RouteTable(lfpo_graph)


def plan_both(lfpo, n: int, horizon_s: float, seed: int, fixed_routes: bool):
    graph, zones, routes = lfpo
    sim = SimulateConfig(n_aircraft=n, horizon_s=horizon_s, seed=seed)
    traffic = draw_traffic(routes, n, 1, sim)
    o, d, t = traffic.origin[0], traffic.destination[0], traffic.scheduled_s[0]
    out = []
    for module in (new, old):
        out.append(module.plan_in_order(zones, module.TimeModel(graph, sim), o, d, t,
                                        fcfs_order(t), fixed_routes=fixed_routes,
                                        ops=traffic.ops(zones, 0, sim)))
    return zones, out[0], out[1]


@pytest.mark.airports
@pytest.mark.parametrize(("n", "horizon_s", "seed"), [(60, 1800.0, 0), (60, 1800.0, 1),
                                                      (120, 3600.0, 2), (40, 0.0, 3)])
def test_fcfs_plans_equal_the_plans_before(lfpo, n, horizon_s, seed):
    zones, (traj, _, fallbacks), (want, _, want_fb) = plan_both(
        lfpo, n, horizon_s, seed, fixed_routes=True)
    for field in FIELDS:
        assert np.array_equal(getattr(traj, field), getattr(want, field)), field
    assert np.array_equal(fallbacks, want_fb)
    assert (traj.start_s - traj.scheduled_s).max() > 60.0  # the schedule does queue
    assert detect_encounters(zones, traj).empty


@pytest.mark.airports
def test_sipp_plans_equal_the_plans_before(lfpo):
    zones, (traj, expansions, fb), (want, want_exp, want_fb) = plan_both(lfpo, 24, 900.0, 4,
                                                                         fixed_routes=False)
    for field in FIELDS:
        assert np.array_equal(getattr(traj, field), getattr(want, field)), field
    assert np.array_equal(fb, want_fb) and fb.any()  # the fallbacks search a fixed route
    assert np.array_equal(expansions[~fb], want_exp[~fb])
    assert detect_encounters(zones, traj).empty


def test_incremental_merge_and_bounded_windows_match_the_full_table(lfpo_graph):
    zones = ConflictZones.build(lfpo_graph, 60.0)
    rng = np.random.default_rng(5)
    a, b = new.ZoneTable(zones), old.ZoneTable(zones)
    pieces = rng.choice(zones.n_pieces, 40, replace=False)
    a.hold_windows(pieces, 7.0, 40.0)  # the union of the pieces is kept from here on
    for _ in range(60):  # aircraft reserved out of time order, touching and nested intervals
        p = rng.choice(pieces, 30)
        lo = np.round(rng.uniform(0, 2000, 30), 0)
        hi = lo + np.round(rng.exponential(40, 30), 0)
        blocks = new._merge_by_key(p, lo, hi)
        a.add_blocks(blocks)
        b.add_blocks(blocks)
    for p in pieces.tolist():
        assert a.blocked(p) == b.blocked(p)
    states = [s for s in range(lfpo_graph.n_states)
              if np.isin(a.state_pieces[s], pieces).any()][:30]
    for since, until in [(-np.inf, np.inf), (500.0, 900.0), (1200.0, np.inf), (0.0, 30.0)]:
        a.focus(since)
        for s in states:
            got, want = a.entry_windows(s, 12.5, until), b.entry_windows(s, 12.5)
            assert _within(got, since, until) == _within(want, since, until)
        got = a.hold_windows(pieces, 7.0, 40.0, until)
        assert _within(got, since, until) == _within(b.hold_windows(pieces, 7.0, 40.0),
                                                     since, until)


def _within(windows: list[tuple[float, float]], since: float, until: float
            ) -> list[tuple[float, float]]:
    """The windows clipped to ``[since, until]`` (what a search there can see)."""
    out = [(max(w0, since), min(w1, until)) for w0, w1 in windows]
    return [w for w in out if w[0] < w[1] or (w[0] == w[1] == since)]


@pytest.mark.airports
def test_a_fixed_route_is_not_cut_by_the_route_free_budget(lfpo):
    """zones.max_expansions bounds the route-free search; FCFS on a fixed route always
    finds its plan (it stopped with 'no plan within N expansions' in a long queue)."""
    from pipeline.config import ZonesConfig
    from pipeline.traffic.plan_fcfs import plan_fcfs

    graph, zones, routes = lfpo
    sim = SimulateConfig(n_aircraft=60, horizon_s=1800.0, seed=0)
    traffic = draw_traffic(routes, 60, 1, sim)
    args = (zones, new.TimeModel(graph, sim), traffic.origin[0], traffic.destination[0],
            traffic.scheduled_s[0])
    res = plan_fcfs(*args, cfg=ZonesConfig(max_expansions=100), ops=traffic.ops(zones, 0, sim))
    assert res.expansions.max() > 100 and not res.fallbacks.any()
    want = old.plan_in_order(zones, old.TimeModel(graph, sim), *args[2:],
                             fcfs_order(traffic.scheduled_s[0]), fixed_routes=True,
                             max_expansions=10_000, ops=traffic.ops(zones, 0, sim))[0]
    for field in FIELDS:
        assert np.array_equal(getattr(res.traj, field), getattr(want, field)), field
