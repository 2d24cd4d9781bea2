"""The map matcher against known routes: a hand-made junction, and synthetic LFPO traffic.

The legality of matched paths is checked by :func:`legal_move`, written here from
the segments table apart from the cost model's transition arrays (which the
matcher uses), so a matcher that broke a turn rule would be caught.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pandas as pd
import pytest

from pipeline.config import MatchConfig, RouteConfig
from pipeline.cost_model import KNOT_M_S, StateGraph
from pipeline.match.compare import compare_flight, lineup_route
from pipeline.match.hmm import Matcher
from pipeline.match.stage import match_flights
from pipeline.match.synthetic import SyntheticConfig, generate_tracks, lcs_share
from pipeline.match.timeline import Timeline, timeline
from pipeline.match.tracks import Flight, normalise_tracks, split_flights
from pipeline.router import astar
from pipeline.traffic.trajectory import Polylines
from tests.graphs import make_network

# ------------------------------------------------------------------ a hand-made junction

# 1 is a stand (dead end) south of junction 2; 3 lies north, 4 east, 5 west. A parallel
# twin of 2 -> 4 (via 6) runs 25 m north of it.
NODES = {1: (0, 0), 2: (0, 200), 3: (0, 400), 4: (200, 200), 5: (-200, 200), 6: (200, 225)}
SEGMENTS = [(1, 2), (2, 3), (2, 4), (2, 5), (2, 6, [(20, 225)]), (4, 3), (6, 3)]


def _hand_graph() -> StateGraph:
    net = make_network(NODES, SEGMENTS)
    net.nodes.loc[0, "kind"] = "stand"
    return StateGraph.build(net)


def _flight(graph: StateGraph, states: list[int], speed: float, park_s: float, period: float,
            noise: float, seed: int) -> tuple[Flight, float]:
    """Reports along ``states`` at a constant speed after ``park_s`` parked at the start."""
    rng = np.random.default_rng(seed)
    lines = Polylines.of(graph)
    length = graph.length_m[states]
    total = float(length.sum())
    t = np.arange(0.0, park_s + total / speed + 30.0, period)
    along = np.clip((t - park_s) * speed, 0.0, total)
    start = np.r_[0.0, np.cumsum(length)[:-1]]
    j = np.clip(np.searchsorted(start, along, side="right") - 1, 0, len(states) - 1)
    state = np.asarray(states)[j]
    frac = np.clip((along - start[j]) / length[j], 0, 1)
    xy = lines.point(state // 2, np.where(state % 2 == 0, frac, 1 - frac))
    lonlat = lines.lonlat(xy + rng.normal(0, noise, xy.shape))
    return Flight("f", "abc", "X", t, lonlat[:, 1], lonlat[:, 0], np.full(len(t), np.nan)), \
        total / speed


@pytest.mark.parametrize("seed", range(5))
def test_hand_junction_route_and_taxi_time_are_recovered(seed: int):
    graph = _hand_graph()
    truth = [0, 4]  # 1 -> 2 (north), then 2 -> 4 (east): a 90 degree turn, allowed
    flight, moving_s = _flight(graph, truth, speed=8.0, park_s=60.0, period=4.0, noise=5.0,
                               seed=seed)
    cfg = MatchConfig(sigma_m=5.0)  # the noise of these reports
    matched = Matcher(graph, cfg).match(flight)
    assert matched.path.tolist() == truth and matched.n_breaks == 0
    tl = timeline(graph, flight, matched, cfg)
    assert tl.kind == "departure" and tl.taxi_states.tolist() == truth
    # a 50 s taxi seen every 4 s: each end is placed within half a report interval
    assert tl.figures["taxi_start_t"] == pytest.approx(60.0, abs=2.0)
    assert tl.figures["taxi_end_t"] == pytest.approx(60.0 + moving_s, abs=2.0)
    assert [s["phase"] for s in tl.stops][:1] == ["parked"]


def test_leaving_a_slow_stand_link_is_timed_within_a_report_interval():
    """The stand link is limited to 5 kt: 10 m of noise is 4 s of driving there. The
    reported ground speeds (1 kt of noise) bracket the start between two reports, so
    each of 40 departures seen every 4 s is timed within one interval, most within a
    quarter (before the bracket: up to 4.8 s off, median 1.35 s)."""
    errors = [abs(start - park) for start, park in map(_stand_link_departure, range(40))]
    assert max(errors) <= 4.0 and np.median(errors) <= 1.0


def test_two_slow_speed_reports_after_pushback_do_not_delay_it():
    """At LFPO a departure on a 5 kt stand link reported 5.0, 2.6 and 2.9 kt for its first
    three moving reports (2-sigma draws of 1 kt noise, once in 200 flights); counting
    reports either side of 3 kt put the start after all three, 10 s late. Weighed by
    their likelihood ratio, the 5 kt report outweighs the two just under 3 kt: the start
    stays within one report interval."""
    errors = [start - park for start, park in
              (_stand_link_departure(seed, [5.0, 2.6, 2.9]) for seed in range(20))]
    assert max(np.abs(errors)) <= 4.0, np.round(errors, 1)


def _stand_link_departure(seed: int, first_speeds: list[float] | None = None
                          ) -> tuple[float, float]:
    """A departure leaving a 5 kt stand link, seen every 4 s (10 m and 1 kt of noise,
    ``first_speeds`` replacing its first moving reports): matched taxi start, truth."""
    net = make_network(NODES, SEGMENTS)
    net.nodes.loc[0, "kind"] = "stand"
    net.speed_limit_kt[0] = 5.0
    graph = StateGraph.build(net)
    lines, speed, cfg = Polylines.of(graph), 5.0 * KNOT_M_S, MatchConfig()
    rng = np.random.default_rng(seed)
    park = 60.0 + rng.uniform(0.0, 4.0)
    t = np.arange(0.0, park + 200.0 / speed + 20.0, 4.0)
    along = np.clip((t - park) * speed, 0.0, 200.0)
    xy = lines.point(np.zeros(len(t), np.int64), along / 200.0)
    lonlat = lines.lonlat(xy + rng.normal(0.0, 10.0, xy.shape))
    moving = (t > park) & (along < 200.0)
    gs = np.abs(np.where(moving, 5.0, 0.0) + rng.normal(0.0, 1.0, len(t)))
    if first_speeds is not None:
        first = int(np.flatnonzero(moving)[0])
        gs[first:first + len(first_speeds)] = first_speeds
    flight = Flight("f", "abc", "X", t, lonlat[:, 1], lonlat[:, 0], gs)
    tl = timeline(graph, flight, Matcher(graph, cfg).match(flight), cfg)
    return float(tl.figures["taxi_start_t"]), park


def test_a_parked_report_short_of_the_stand_after_a_gap_does_not_hold_the_arrival():
    """The stand is reached in a gap of the reports; the first report after it is parked
    (0.4 kt) but reads 15 m short of the stand and 28 m aside (noise, out of the parked
    group). Its position said "not there yet",
    which put the arrival at that report, 20 s late; reported still within noise of the
    stand it counts as arrived, and the last moving reports time the arrival."""
    net = make_network(NODES, SEGMENTS)
    net.nodes.loc[0, "kind"] = "stand"
    net.speed_limit_kt[0] = 5.0
    graph = StateGraph.build(net)
    lines, speed, cfg = Polylines.of(graph), 5.0 * KNOT_M_S, MatchConfig()
    arrive = 200.0 / speed
    errors = []
    for seed in range(10):
        rng = np.random.default_rng(seed)
        t = np.arange(rng.uniform(0.0, 4.0), arrive + 60.0, 4.0)
        t = t[(t < arrive - 10.0) | (t > arrive + 20.0)]
        along = np.clip(t * speed, 0.0, 200.0)  # state 1: 2 -> 1, into the stand
        xy = lines.point(np.zeros(len(t), np.int64), 1.0 - along / 200.0)
        xy += rng.normal(0.0, 10.0, xy.shape)
        after = int(np.flatnonzero(t > arrive)[0])
        xy[after] = lines.point(np.zeros(1, np.int64), np.array([15.0 / 200.0]))[0] \
            + np.array([28.0, 0.0])  # 15 m short, 28 m aside: outside the parked group
        lonlat = lines.lonlat(xy)
        gs = np.abs(np.where(t < arrive, 5.0, 0.0) + rng.normal(0.0, 1.0, len(t)))
        gs[after] = 0.4
        flight = Flight("f", "abc", "X", t, lonlat[:, 1], lonlat[:, 0], gs)
        tl = timeline(graph, flight, Matcher(graph, cfg).match(flight), cfg)
        assert tl.kind == "arrival"
        errors.append(tl.figures["taxi_end_t"] - arrive)
    # the last 10 s before the stand are unseen: carried from reports 10 m noisy at 5 kt
    errors = np.abs(errors)
    assert np.median(errors) <= 3.0 and errors.max() <= 8.0, np.round(errors, 1)


def test_hand_junction_never_takes_a_forbidden_turn():
    """1 -> 2 -> 5 is a 90 degree left turn; with max_turn_deg 60 it is forbidden, and the
    reports (west of 2) can only be explained by a break, never by the forbidden move."""
    net = make_network(NODES, SEGMENTS)
    graph = StateGraph.build(net, RouteConfig(max_turn_deg=60.0))
    flight, _ = _flight(graph, [0, 6], speed=8.0, park_s=0.0, period=2.0, noise=3.0, seed=0)
    matched = Matcher(graph, MatchConfig()).match(flight)
    pairs = list(zip(matched.path[:-1], matched.path[1:], strict=True))
    same_piece = matched.path_piece[:-1] == matched.path_piece[1:]
    assert all(legal_move(net, int(a), int(b), 60.0) for (a, b), ok in zip(pairs, same_piece,
                                                                           strict=True) if ok)
    assert matched.n_breaks >= 1


def legal_move(net, a: int, b: int, max_turn: float) -> bool:
    """Independent rule check from the segments table: chained, no U-turn, turn <= max_turn
    (moves off or onto a dead-end stand excepted, as the apron-manoeuvre rule)."""
    return _Rules.of(net).legal(a, b, max_turn)


class _Rules:
    """The segments table as plain lists, read once per network."""

    _cache: ClassVar[dict[int, _Rules]] = {}

    def __init__(self, net) -> None:
        seg = net.segments
        self.u, self.v = seg["u"].tolist(), seg["v"].tolist()
        self.b0, self.b1 = seg["bearing_start_deg"].tolist(), seg["bearing_end_deg"].tolist()
        ends = pd.concat([seg["u"], seg["v"]]).value_counts()
        kinds = net.nodes.set_index("node_id")["kind"]
        self.stands = {n for n, k in kinds.items()
                       if k in ("stand", "gate") and ends.get(n, 0) == 1}

    @classmethod
    def of(cls, net) -> _Rules:
        if id(net) not in cls._cache:
            cls._cache[id(net)] = cls(net)
        return cls._cache[id(net)]

    def legal(self, a: int, b: int, max_turn: float) -> bool:
        ka, kb = a // 2, b // 2
        tail_a, end_a = (self.u[ka], self.v[ka]) if a % 2 == 0 else (self.v[ka], self.u[ka])
        start_b, head_b = (self.u[kb], self.v[kb]) if b % 2 == 0 else (self.v[kb], self.u[kb])
        if end_a != start_b or b == (a ^ 1):
            return False
        bearing_a = self.b1[ka] if a % 2 == 0 else (self.b0[ka] + 180.0) % 360.0
        bearing_b = self.b0[kb] if b % 2 == 0 else (self.b1[kb] + 180.0) % 360.0
        turn = abs((bearing_b - bearing_a + 180.0) % 360.0 - 180.0)
        return turn <= max_turn + 1e-6 or tail_a in self.stands or head_b in self.stands


# ------------------------------------------------------------------ synthetic LFPO traffic


@pytest.fixture(scope="module")
def lfpo_matched(lfpo_match_graph, lfpo_synthetic) -> pd.DataFrame:
    tracks, truth = lfpo_synthetic
    cfg = MatchConfig()
    flights = split_flights(normalise_tracks(tracks), cfg.flight_gap_s, cfg.min_points)
    tables = match_flights(lfpo_match_graph, flights, cfg)
    return tables.flights.merge(truth, on=["icao24", "callsign"], suffixes=("", "_true"))


@pytest.mark.airports
def test_lfpo_synthetic_routes_and_taxi_times_are_recovered(lfpo_matched):
    """30 flights, 10 m noise per axis, 4 s reports: the benchmark's 200-flight figures
    (docs/match.md) are >= 99 % recovered and 97.5-99.5 % of the taxi times within 2 %;
    on these 30 (99.4 %, 30 of 30 within 2 %) the thresholds leave two bad flights."""
    out = lfpo_matched
    assert len(out) == 30 and out["matched"].all()
    assert (out["kind"] == out["kind_true"]).all()
    shares = np.array([lcs_share(t, m) for t, m in zip(out["path_states"], out["driven_states"],
                                                       strict=True)])
    sizes = out["path_states"].map(len).to_numpy()
    assert np.dot(shares, sizes) / sizes.sum() >= 0.98
    error = np.abs(out["taxi_time_s"] / out["taxi_time_s_true"] - 1.0)
    assert np.median(error) < 0.01 and (error <= 0.02).mean() >= 0.93
    assert out["within_share"].mean() > 0.9


@pytest.mark.airports
def test_lfpo_matched_paths_obey_the_turn_rules(lfpo_matched, lfpo_match_graph):
    """Every chained move is legal; a path only skips at a declared break (rare)."""
    net = lfpo_match_graph.net
    seg = net.segments
    moves = unchained = 0
    for path in lfpo_matched["driven_states"]:
        for a, b in zip(path[:-1], path[1:], strict=True):
            end_a = seg["v"].iat[a // 2] if a % 2 == 0 else seg["u"].iat[a // 2]
            start_b = seg["u"].iat[b // 2] if b % 2 == 0 else seg["v"].iat[b // 2]
            if end_a != start_b:
                unchained += 1
                continue
            moves += 1
            assert legal_move(net, int(a), int(b), 90.0), (a, b)
    assert moves > 1000
    assert unchained == lfpo_matched["n_breaks"].sum() <= 3


@pytest.mark.airports
def test_optimal_drivers_score_delta_100_and_no_extra_time(lfpo_matched):
    """Synthetic aircraft drive the optimal route: where the taxi path was recovered exactly
    and nobody held, delta is 100, the cost is optimal, extra time ~ 0 (timing error only)."""
    out = lfpo_matched
    exact = np.array([list(t) == list(m) for t, m in zip(out["taxi_states_true"],
                                                          out["taxi_states"], strict=True)])
    clean = out[exact & (out["hold_s"] == 0)]
    assert len(clean) >= 12
    assert (clean["delta"] == 100.0).all() and clean["exact_match"].all()
    assert np.allclose(clean["cost_ratio"], 100.0)
    assert (clean["extra_distance_m"].abs() < 1e-6).all()
    # the timing error only: with a report every 4 s and 10 m noise, a stand end is
    # bracketed by the reported speeds within one interval, a runway end dead-reckoned
    # from them within about a second (here: at most 3.0 s, median 0.55 s)
    error = clean["extra_time_s"].abs()
    assert error.max() <= 4.0 and error.median() <= 1.0
    assert (error <= 0.02 * clean["taxi_time_optimal_s"]).mean() >= 0.9
    held = out[exact & (out["hold_s"] > 0)]
    assert len(held) and np.allclose(held["extra_time_s"], held["hold_s"], atol=10.0)


@pytest.mark.airports
def test_noise_free_tracks_give_exact_times(lfpo_match_graph):
    tracks, truth = generate_tracks(lfpo_match_graph, 8, seed=3, cfg=SyntheticConfig(
        noise_m=0.0, period_s=1.0, jitter_s=0.0, gap_share=0.0, hold_share=0.0))
    cfg = MatchConfig()
    flights = split_flights(normalise_tracks(tracks), cfg.flight_gap_s, cfg.min_points)
    out = match_flights(lfpo_match_graph, flights, cfg).flights.merge(
        truth, on=["icao24", "callsign"], suffixes=("", "_true"))
    assert [list(t) for t in out["taxi_states"]] == [list(t) for t in out["taxi_states_true"]]
    # the simulated clock and the router price the same route alike (speed limits included)
    assert np.allclose(out["taxi_time_optimal_s"], out["taxi_time_s_true"], atol=1e-6)
    assert np.allclose(out["taxi_time_s"], out["taxi_time_s_true"], atol=1.0)
    assert (out["delta"] == 100.0).all() and (out["extra_time_s"].abs() < 1.0).all()


@pytest.mark.airports
def test_speed_calibration_recovers_the_simulated_speeds(lfpo_match_graph):
    """Tracks simulated with straight 24 kt and turns 12 kt; matching on the default model
    (30 / 10 kt) must measure the simulated speeds back."""
    slow = StateGraph.build(lfpo_match_graph.net,
                            RouteConfig(straight_speed_kt=24.0, turn_speed_kt=12.0))
    tracks, _ = generate_tracks(slow, 24, seed=5)
    cfg = MatchConfig()
    flights = split_flights(normalise_tracks(tracks), cfg.flight_gap_s, cfg.min_points)
    calib = match_flights(lfpo_match_graph, flights, cfg).calibration
    assert calib["straight"]["segments"] >= 30 and calib["turn"]["segments"] >= 10
    assert calib["straight"]["median_kt"] == pytest.approx(24.0, rel=0.05)
    assert calib["turn"]["median_kt"] == pytest.approx(12.0, rel=0.08)
    assert calib["straight"]["key"] == "route.straight_speed_kt"


@pytest.mark.airports
def test_lfpo_per_flight_outputs(lfpo_matched):
    """Runway entry/exit, runway designator, holding and the taxi node sequence."""
    out = lfpo_matched
    departure = out["kind_true"] == "departure"
    expected = np.where(departure, out["destination_id_true"], out["origin_id_true"])
    assert (out["runway_node_id"] == expected).mean() >= 0.9
    assert (out["runway"] != "").all() and (out["stand"] != "").mean() >= 0.9
    held = out[out["hold_s"] > 0]
    assert len(held) >= 5 and (held["stops"] >= 1).all()
    # a stop is seen from its first to its last still report: up to two intervals short
    assert ((held["holding_s"] - held["hold_s"]).abs() <= 10.0).mean() >= 0.8
    assert (out.loc[out["hold_s"] == 0, "holding_s"] == 0).mean() >= 0.9
    for row in out.itertuples():
        assert len(row.taxi_nodes) == len(row.taxi_states) + 1
        assert row.taxi_nodes[0] == row.origin_id and row.taxi_nodes[-1] == row.destination_id
    assert (out["pushback_s"][departure] > 0).all() and (out["runway_s"] > 0).all()


def test_a_parked_aircraft_is_matched_but_not_compared():
    graph = _hand_graph()
    flight, _ = _flight(graph, [0, 4], speed=8.0, park_s=300.0, period=4.0, noise=5.0, seed=0)
    keep = flight.t < 250.0  # the reports end before it moves
    parked = Flight("p", "abc", "X", flight.t[keep], flight.lat[keep], flight.lon[keep],
                    flight.groundspeed_kt[keep])
    row = match_flights(graph, [parked], MatchConfig(sigma_m=5.0)).flights.iloc[0]
    assert row["matched"] and row["status"] == "stationary" and not row["optimal"]
    assert row["taxi_time_s"] < 5.0 and np.isnan(row["extra_time_s"])


# ------------------------------------------------- Viterbi against brute force (independent)


def _brute_force_scores(graph: StateGraph, cands: list, xy: np.ndarray, dt: np.ndarray,
                        cfg: MatchConfig) -> tuple[float, dict]:
    """Best log-likelihood over every candidate sequence, scored apart from the matcher:
    route distances by networkx over the moves :func:`legal_move` allows."""
    import itertools

    import networkx as nx

    from pipeline.cost_model import KNOT_M_S

    net = graph.net
    lines = nx.DiGraph()
    for a in range(graph.n_states):
        for b in range(graph.n_states):
            if legal_move(net, a, b, graph.params.max_turn_deg):
                lines.add_edge(a, b, weight=float(graph.length_m[b]))
    through = dict(nx.all_pairs_dijkstra_path_length(lines))
    length = graph.length_m

    def route(a: int, p: float, b: int, q: float) -> float:
        if a == b:
            return max(q - p, 0.0) if q >= p - cfg.backward_m else p - q
        if b not in through.get(a, {}):
            return np.inf
        return (length[a] - p) + through[a][b] - length[b] + q

    def trans(i: int, j: int, k: int) -> float:  # report i - 1, candidate j -> report i, k
        r = route(cands[i - 1][0][j], cands[i - 1][1][j], cands[i][0][k], cands[i][1][k])
        reach = cfg.max_speed_kt * KNOT_M_S * dt[i] + 2 * cfg.radius_m
        straight = float(np.hypot(*(xy[i] - xy[i - 1])))
        return -np.inf if r > reach else -abs(r - straight) / cfg.beta_m

    def score(seq: tuple[int, ...]) -> float:
        total = sum(-0.5 * (cands[i][2][c] / cfg.sigma_m) ** 2 for i, c in enumerate(seq))
        return total + sum(trans(i, seq[i - 1], seq[i]) for i in range(1, len(seq)))

    scores = {seq: score(seq) for seq in itertools.product(*[range(len(c[0])) for c in cands])}
    return max(scores.values()), scores


@pytest.mark.parametrize("seed", range(3))
def test_viterbi_finds_the_most_likely_sequence(seed: int):
    graph = _hand_graph()
    cfg = MatchConfig(sigma_m=8.0, max_candidates=3, turn_m_per_deg=0.0, stand_prior=0.0)
    flight, _ = _flight(graph, [0, 4], speed=8.0, park_s=0.0, period=6.0, noise=12.0,
                        seed=seed)
    matcher = Matcher(graph, cfg)
    xy = matcher.xy_of(flight)
    pick = np.flatnonzero(np.hypot(*(xy - xy[0] - [0.0, 200.0]).T) < 150.0)[:6]  # at node 2
    xy, dt = xy[pick], np.r_[0.0, np.diff(flight.t[pick])]
    cands = matcher.candidates(xy)
    assert len(pick) == 6 and all(len(c[0]) >= 2 for c in cands)
    choice, piece, _, _, likelihood = matcher.decode(cands, dt, xy)
    best, scores = _brute_force_scores(graph, cands, xy, dt, cfg)
    assert piece[-1] == 0 and len(scores) >= 6 ** 3
    assert likelihood == pytest.approx(best, abs=1e-9)
    assert scores[tuple(int(c) for c in choice)] == pytest.approx(best, abs=1e-9)


def test_the_optimal_departure_route_can_line_up():
    """O -> E directly is shortest, but arrives heading 236 degrees: 146 degrees from the
    runway's 090, a forbidden turn. The comparison's optimum goes round by J (90 + 90)."""
    nodes = {1: (150, 100), 2: (0, 0), 3: (0, 100), 4: (1000, 0), 5: (2000, 0)}
    segments = [(1, 2), (1, 3), (3, 2), (2, 4), (4, 5)]
    net = make_network(nodes, segments)
    net.segments.loc[3:, "aeroway"] = "runway"
    # the roll is driven along the runway: what matching sees (runway_backtrack aside)
    graph = StateGraph.build(net, RouteConfig(runway_backtrack="allow"))
    direct = astar(graph, 0, 1)
    assert direct.states.tolist() == [0] and not np.isfinite(graph.transition_cost(0, 6))
    route = lineup_route(graph, 0, 6)
    assert route.states.tolist() == [2, 4] and np.isfinite(graph.transition_cost(4, 6))
    tl = Timeline("departure", np.array([0]), np.array([6, 8]), None,
                  {"taxi_time_s": direct.taxi_time_s}, pd.DataFrame())
    row = compare_flight(graph, tl)
    assert row["optimal_states"] == [2, 4] and row["delta"] == 100.0
    assert row["cost_ratio"] > 100.0  # the real path was cheaper: it could not line up
