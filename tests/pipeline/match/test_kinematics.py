"""What the reported ground track and ground speed add to matching and timing.

Hand-made graphs whose answers are known: a right-angle runway exit beside a fillet
that leaves 30 m earlier (the positions alone cannot tell them apart), and a take-off
roll accelerating past the runway entry (a straight line between two reports misplaces
the passing time).
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.config import MatchConfig
from pipeline.cost_model import KNOT_M_S, StateGraph
from pipeline.match.hmm import Matcher, movement_graph
from pipeline.match.synthetic import SyntheticConfig, generate_tracks
from pipeline.match.timeline import timeline
from pipeline.match.tracks import Flight, normalise_tracks, split_flights
from pipeline.traffic.trajectory import Polylines
from tests.graphs import make_network

# Runway 1 -> 2 -> 3 -> 4 east; at 3 a right-angle exit north to 5; from 2 (30 m before 3)
# a fillet to 5 bending from 70 to 1 degree, at most 11 m from the corner at 3.
EXIT_NODES = {1: (0, 0), 2: (270, 0), 3: (300, 0), 4: (400, 0), 5: (300, 100)}
EXIT_SEGMENTS = [(1, 2), (2, 3), (3, 4), (3, 5), (2, 5, [(292, 8), (299, 30)])]
CORNER = [0, 2, 6]  # 1 -> 2 -> 3 -> 5: the right-angle exit
FILLET = [0, 8]  # 1 -> 2 -> 5


def _reports(graph: StateGraph, states: list[int], along: np.ndarray, speed: np.ndarray,
             t: np.ndarray, noise_m: float, seed: int) -> Flight:
    """Noisy reports at ``along`` metres of the path ``states`` (speeds in m/s); the
    ground speed and track carry 1 kt of velocity noise per axis, as ADS-B's do."""
    rng = np.random.default_rng(seed)
    lines = Polylines.of(graph)
    length = graph.length_m[states]
    start = np.r_[0.0, np.cumsum(length)[:-1]]

    def at(s: np.ndarray) -> np.ndarray:
        j = np.clip(np.searchsorted(start, s, side="right") - 1, 0, len(states) - 1)
        frac = np.clip((s - start[j]) / length[j], 0.0, 1.0)
        state = np.asarray(states)[j]
        return lines.point(state // 2, np.where(state % 2 == 0, frac, 1.0 - frac))

    ahead = at(along + 0.5) - at(along - 0.5)
    velocity = ahead / np.hypot(*ahead.T)[:, None] * speed[:, None] \
        + rng.normal(0.0, KNOT_M_S, ahead.shape)
    lonlat = lines.lonlat(at(along) + rng.normal(0.0, noise_m, (len(t), 2)))
    return Flight("f", "abc", "X", t, lonlat[:, 1], lonlat[:, 0],
                  np.hypot(*velocity.T) / KNOT_M_S,
                  np.degrees(np.arctan2(velocity[:, 0], velocity[:, 1])) % 360.0)


def _exit_flight(graph: StateGraph, seed: int) -> Flight:
    """The corner path at 8 m/s, a report every 4 s (random phase), 10 m of noise."""
    total = float(graph.length_m[CORNER].sum())
    rng = np.random.default_rng(1000 + seed)
    t = np.arange(rng.uniform(0.0, 4.0), total / 8.0, 4.0)
    return _reports(graph, CORNER, 8.0 * t, np.full(len(t), 8.0), t, 10.0, seed)


def test_the_ground_track_tells_a_right_angle_exit_from_a_fillet():
    """With 10 m of noise the positions near the corner fit the fillet as well (it is the
    straighter path, which the turn prior favours); the reported track (runway heading
    until the corner, then north) does not. Of 30 flights seen every 4 s (one or two
    reports near the corner), 13 keep the corner without tracks, 22 with them."""
    graph = StateGraph.build(make_network(EXIT_NODES, EXIT_SEGMENTS))
    with_track, without = 0, 0
    for seed in range(30):
        flight = _exit_flight(graph, seed)
        blind = Flight(flight.flight_id, flight.icao24, flight.callsign, flight.t,
                       flight.lat, flight.lon, flight.groundspeed_kt)  # no track column
        with_track += Matcher(graph, MatchConfig()).match(flight).path.tolist() == CORNER
        without += Matcher(graph, MatchConfig()).match(blind).path.tolist() == CORNER
    assert with_track >= 20 and without <= 16, (with_track, without)
    assert with_track - without >= 6


def test_tracks_off_a_candidate_change_nothing_when_heading_sigma_is_zero():
    graph = StateGraph.build(make_network(EXIT_NODES, EXIT_SEGMENTS))
    flight = _exit_flight(graph, 0)
    cfg = MatchConfig(heading_sigma_deg=0.0)
    matcher = Matcher(graph, cfg)
    xy = matcher.xy_of(flight)
    plain = matcher.candidates(xy)
    turned = matcher.candidates(xy, (flight.track + 90.0) % 360.0)
    assert all(np.array_equal(a[2], b[2]) for a, b in zip(plain, turned, strict=True))
    aware = Matcher(graph, MatchConfig()).candidates(xy, (flight.track + 90.0) % 360.0)
    assert all((b[2] >= a[2] - 1e-9).all() for a, b in zip(plain, aware, strict=True))
    assert sum((b[2] > a[2] + 1.0).sum() for a, b in zip(plain, aware, strict=True)) > 10


# Stand 1 -> 2 north (taxiway, 300 m), runway 2 -> 3 north (1500 m).
ROLL_NODES = {1: (0, 0), 2: (0, 300), 3: (0, 1800)}


def _roll_graph() -> StateGraph:
    net = make_network(ROLL_NODES, [(1, 2), (2, 3)])
    net.nodes.loc[0, "kind"] = "stand"
    net.segments.loc[1, "aeroway"] = "runway"
    return movement_graph(StateGraph.build(net))  # the roll runs along the runway


def _departure(graph: StateGraph, seed: int) -> tuple[Flight, float]:
    """Parked 40 s, 300 m at 10 kt, then 2 m/s^2 along the runway; reports every 4 s."""
    rng = np.random.default_rng(seed)
    v0, accel, park = 10.0 * KNOT_M_S, 2.0, 40.0 + rng.uniform(0.0, 4.0)
    entry_t = park + 300.0 / v0
    t = np.arange(0.0, entry_t + 30.0, 4.0)
    rolled = np.clip(t - entry_t, 0.0, None)
    along = np.where(t < park, 0.0, np.minimum((t - park) * v0, 300.0))
    along = along + v0 * rolled + 0.5 * accel * rolled ** 2
    speed = np.where(t < park, 0.0, v0 + accel * rolled)
    return _reports(graph, [0, 2], along, speed, t, 10.0, seed), entry_t


def test_the_runway_entry_is_timed_by_the_reported_speeds():
    """The roll accelerates past the entry: a straight line between the reports either
    side of it (no ground speeds) is biased and noisy; dead reckoning on the reported
    speeds, averaging the positions of a window of reports, places it within a second."""
    graph, cfg = _roll_graph(), MatchConfig()
    with_speed, without = [], []
    for seed in range(30):
        flight, entry_t = _departure(graph, seed)
        blind = Flight(flight.flight_id, flight.icao24, flight.callsign, flight.t,
                       flight.lat, flight.lon, np.full(flight.n_points, np.nan))
        for target, f in ((with_speed, flight), (without, blind)):
            tl = timeline(graph, f, Matcher(graph, cfg).match(f), cfg)
            assert tl.kind == "departure" and tl.taxi_states.tolist() == [0]
            target.append(tl.figures["taxi_end_t"] - entry_t)
    with_speed, without = np.abs(with_speed), np.abs(without)
    assert np.median(with_speed) <= 0.6 and with_speed.max() <= 2.0, with_speed
    assert with_speed.mean() < 0.6 * without.mean(), (with_speed.mean(), without.mean())


def test_a_gap_over_the_runway_entry_is_carried_from_the_taxi_side():
    """No report for 24 s around the entry: the taxi side's reports, carried at their
    speed, time it; the roll side (accelerating) would not."""
    graph, cfg = _roll_graph(), MatchConfig()
    errors = []
    for seed in range(10):
        flight, entry_t = _departure(graph, seed)
        keep = np.abs(flight.t - entry_t) > 12.0
        cut = Flight("f", "abc", "X", flight.t[keep], flight.lat[keep], flight.lon[keep],
                     flight.groundspeed_kt[keep], flight.track[keep])
        tl = timeline(graph, cut, Matcher(graph, cfg).match(cut), cfg)
        errors.append(abs(tl.figures["taxi_end_t"] - entry_t))
    assert np.median(errors) <= 2.0 and max(errors) <= 4.0, errors


@pytest.mark.airports
def test_synthetic_tracks_report_the_direction_of_motion(lfpo_match_graph):
    """Noise-free positions every second: the reported track follows the bearing between
    consecutive positions (1 kt of velocity noise: a few degrees), none while parked."""
    tracks, _ = generate_tracks(lfpo_match_graph, 4, seed=2, cfg=SyntheticConfig(
        noise_m=0.0, period_s=1.0, jitter_s=0.0, gap_share=0.0))
    flights = split_flights(normalise_tracks(tracks), 900.0, 10)
    diffs, still = [], []
    for f in flights:
        xy = Matcher(lfpo_match_graph).xy_of(f)
        step = np.diff(xy, axis=0)
        moving = np.hypot(*step.T) > 3.0  # over 6 kt between the two reports
        bearing = np.degrees(np.arctan2(step[:, 0], step[:, 1]))
        track = f.track[1:]
        diffs.extend(np.abs((track - bearing + 180.0) % 360.0 - 180.0)[moving])
        still.extend(np.isnan(f.track[f.groundspeed_kt < 0.5]))
    diffs = np.asarray(diffs)
    assert len(diffs) > 500 and np.isfinite(diffs).all()
    assert np.median(diffs) <= 3.0 and np.percentile(diffs, 90) <= 12.0
    assert np.mean(still) > 0.5  # parked reports carry no track


# A stand S west of runway node A; the runway runs north A -> B -> C -> D (50, 50, 1500 m);
# a taxiway jog from B to C drawn 5 m beside the runway (as at EDDF 18, where a departure
# crosses at one node and lines up at the next). Segments: 0 S-A, 1 A-B, 2 B-C, 3 C-D,
# 4 the jog B-C.
JOG_NODES = {1: (-300, 300), 2: (0, 300), 3: (0, 350), 4: (0, 400), 5: (0, 1900)}
JOG_SEGMENTS = [(1, 2), (2, 3), (3, 4), (4, 5), (3, 4, [(5, 362), (5, 388)])]
JOG_PATH = [0, 2, 8, 6]  # S -> A, A -> B on the runway, the jog B -> C, then the roll


def _jog_departure(graph: StateGraph, seed: int) -> tuple[Flight, float]:
    """Parked 40 s, 10 kt to C (over the runway at A, along the jog), then 2 m/s^2."""
    rng = np.random.default_rng(seed)
    v0, accel, park = 10.0 * KNOT_M_S, 2.0, 40.0 + rng.uniform(0.0, 4.0)
    taxi_m = float(graph.length_m[JOG_PATH[:3]].sum())
    entry_t = park + taxi_m / v0
    t = np.arange(0.0, entry_t + 30.0, 4.0)
    rolled = np.clip(t - entry_t, 0.0, None)
    along = np.where(t < park, 0.0, np.minimum((t - park) * v0, taxi_m))
    along = along + v0 * rolled + 0.5 * accel * rolled ** 2
    speed = np.where(t < park, 0.0, v0 + accel * rolled)
    return _reports(graph, JOG_PATH, along, speed, t, 10.0, seed), entry_t


def test_the_take_off_roll_begins_at_the_entry_the_speeds_show():
    """5 m of jog beside the runway cannot be told from the runway with 10 m of noise: the
    matcher often runs the path along the runway from A. The roll's speed signature (10 kt,
    then 2 m/s^2 from C) still puts the runway entry at C and times it there; taking the
    path's first runway node instead ends the taxi at A, 100 m (20 s) early."""
    net = make_network(JOG_NODES, JOG_SEGMENTS)
    net.nodes.loc[0, "kind"] = "stand"
    net.segments.loc[[1, 2, 3], "aeroway"] = "runway"
    graph, cfg = movement_graph(StateGraph.build(net)), MatchConfig()
    errors, along_runway = [], 0
    for seed in range(20):
        flight, entry_t = _jog_departure(graph, seed)
        matched = Matcher(graph, cfg).match(flight)
        along_runway += 4 in matched.path.tolist()  # A -> B -> C on the runway
        tl = timeline(graph, flight, matched, cfg)
        assert tl.kind == "departure"
        assert graph.net.node_ids[graph.tail[tl.roll_states[0]]] == 4  # entry C
        errors.append(abs(tl.figures["taxi_end_t"] - entry_t))
    assert along_runway >= 5, along_runway  # the ambiguous case is exercised
    assert np.median(errors) <= 1.0 and max(errors) <= 2.5, errors
