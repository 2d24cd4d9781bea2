"""Synthetic surface tracks with known routes, for the matcher's tests and benchmark.

Each flight is a departure (stand -> runway threshold, then the take-off roll)
or an arrival (landing roll-out from a threshold to a runway exit, then exit ->
stand), alternately. The taxi part is the optimal route of
:func:`pipeline.router.astar` (an arrival's from the exit, with the roll-out's
heading), time-stamped by :func:`pipeline.traffic.trajectory.build_trajectories`
(the cost model's speeds), with optional holding at a node on the way. Around
it: a stationary period at the stand (before pushback / after in-block), the
roll at a constant acceleration (take-off: from the taxi speed to lift-off at
``liftoff_kt``; roll-out: from ``touchdown_kt`` down to the first taxi speed at
the exit). Reports are sampled every ``period_s`` seconds (plus a uniform
jitter of ``jitter_s``), moved by Gaussian noise of ``noise_m`` metres per axis,
thinned by gaps, and written in the traffic layout (:mod:`pipeline.match.tracks`);
two airborne reports (``onground`` false) follow a lift-off. Each report carries
the ground speed (the slope of the true motion, plus 1 kt of noise) and, as
ADS-B surface messages do, the ground track (the direction of the true velocity
plus Gaussian noise of ``track_noise_kt`` per axis, as the GNSS velocity it comes
from has: a few degrees at taxi speeds, more when slow; in the messages' 360/128
degree steps; none while the aircraft stands still). The track noise is drawn
from its own random stream, so the flights and their positions do not depend on it.

The truth table has, per flight, the states driven while observed, the taxi
states, and the simulated taxi time (from the start of pushback / the runway
exit to the threshold / the stand, holding included).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from pipeline.cost_model import KNOT_M_S, StateGraph, heading_change
from pipeline.errors import GraphError, RoutingError
from pipeline.match.hmm import movement_graph
from pipeline.router import astar
from pipeline.traffic.trajectory import Polylines, build_trajectories

EPOCH = 1714550400.0  # 2024-05-01T08:00:00Z
STAND_KINDS = ("stand", "gate")


@dataclass(frozen=True)
class SyntheticConfig:
    """How synthetic tracks are made (see the module doc)."""

    noise_m: float = 10.0
    period_s: float = 4.0
    jitter_s: float = 0.5
    gap_share: float = 0.3  # flights with a gap in their reports
    gap_s: tuple[float, float] = (8.0, 30.0)
    hold_share: float = 0.4  # flights holding once at a node on the way
    hold_s: tuple[float, float] = (20.0, 90.0)
    parked_s: tuple[float, float] = (30.0, 120.0)
    roll_m: float = 1800.0
    liftoff_kt: float = 150.0
    touchdown_kt: float = 130.0
    takeoff_accel_m_s2: float = 2.0
    spacing_s: float = 600.0  # between flight starts
    track_noise_kt: float = 1.0  # velocity noise per axis the ground track is read from


@dataclass(frozen=True)
class _Runway:
    threshold: int
    states: np.ndarray  # straight runway states from the threshold
    start_m: np.ndarray  # distance of each state's tail from the threshold


def runway_runs(graph: StateGraph, min_m: float = 800.0) -> list[_Runway]:
    """Straight runs of runway states from every ``runway_end`` node (at least ``min_m``)."""
    net = graph.net
    runway = (net.segments["aeroway"] == "runway").to_numpy() if "aeroway" in net.segments \
        else np.zeros(net.n_segments, bool)
    ends = np.flatnonzero(net.nodes.get("kind", pd.Series([""] * net.n_nodes)).to_numpy()
                          == "runway_end")
    runs = []
    for node in ends.tolist():
        for first in graph.leaving(node).tolist():
            if not (runway[first // 2] and graph.enabled[first]):
                continue
            states = [first]
            while True:
                nxt, _ = graph.successors(states[-1])
                nxt = nxt[runway[nxt // 2]]
                if len(nxt) == 0 or len(states) > 200:
                    break
                theta = heading_change(graph.bearing_end[states[-1]], graph.bearing_start[nxt])
                if theta.min() > 20.0:
                    break
                states.append(int(nxt[np.argmin(theta)]))
            lengths = graph.length_m[states]
            if lengths.sum() >= min_m:
                runs.append(_Runway(node, np.asarray(states, np.int64),
                                    np.r_[0.0, np.cumsum(lengths)[:-1]]))
    return runs


def _side_entries(graph: StateGraph, run: _Runway) -> np.ndarray:
    """Whether the head of each run state has a non-runway segment (an entry or exit)."""
    net = graph.net
    runway = (net.segments["aeroway"] == "runway").to_numpy()
    out = np.zeros(len(run.states), bool)
    for j, state in enumerate(run.states.tolist()):
        leaving = graph.leaving(int(graph.head[state]))
        out[j] = bool((~runway[leaving // 2]).any())
    return out


def generate_tracks(graph: StateGraph, n_flights: int, seed: int = 0,
                    cfg: SyntheticConfig | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``n_flights`` synthetic flights: the reports (traffic layout) and the truth table.

    Raises
    ------
    GraphError
        The graph has no stand with a legal way to or from a runway threshold.
    """
    cfg = cfg or SyntheticConfig()
    rng = np.random.default_rng(seed)
    track_rng = np.random.default_rng([seed, 1])  # the tracks' noise: apart from the rest
    moves = movement_graph(graph)  # the rolls run along runways
    runs = runway_runs(moves, min_m=800.0)
    kinds = graph.net.nodes.get("kind", pd.Series([""] * graph.net.n_nodes)).to_numpy()
    stands = np.flatnonzero(np.isin(kinds, STAND_KINDS) & (graph.net.degree() == 1))
    if not runs or len(stands) == 0:
        raise GraphError("no runway threshold with a straight run of runway, or no stand: "
                         "synthetic tracks need both.")
    lines = Polylines.of(graph)
    reports: list[Any] = []
    truth: list[Any] = []
    attempts = 0
    while len(truth) < n_flights:
        attempts += 1
        if attempts > 50 * n_flights:
            raise GraphError(f"only {len(truth)} of {n_flights} synthetic flights could be "
                             "routed between stands and runways.")
        k = len(truth)
        flight = _draw_flight(graph, moves, rng, runs, stands, cfg, departure=k % 2 == 0)
        if flight is None:
            continue
        start = EPOCH + k * cfg.spacing_s
        rows, info = _sample(graph, lines, flight, (rng, track_rng), cfg, start)
        icao24 = f"{0x3c0000 + k:06x}"
        callsign = f"SIM{k:04d}"
        rows["icao24"], rows["callsign"] = icao24, callsign
        reports.append(rows)
        truth.append({"icao24": icao24, "callsign": callsign, **info})
    return pd.concat(reports, ignore_index=True), pd.DataFrame(truth)


@dataclass
class _Plan:
    departure: bool
    route: np.ndarray
    roll: np.ndarray
    roll_m: float
    hold_leg: int
    hold_s: float
    parked_s: float
    stand: int


def _draw_flight(graph: StateGraph, moves: StateGraph, rng: np.random.Generator,
                 runs: list[_Runway], stands: np.ndarray, cfg: SyntheticConfig, *,
                 departure: bool) -> _Plan | None:
    """One flight's plan: routes on ``graph`` (the rules), rolls on ``moves``."""
    run = runs[int(rng.integers(len(runs)))]
    runway = (graph.net.segments["aeroway"] == "runway").to_numpy()
    stand = int(rng.choice(stands))
    try:
        side = _side_entries(moves, run)
        if departure:  # enter at an intersection within 800 m of the threshold, roll on
            entries = [j for j in range(1, len(run.states)) if side[j - 1]
                       and run.start_m[j] <= 800.0]
            if not entries:
                return None
            j = int(rng.choice(entries))
            route = astar(graph, stand, int(graph.tail[run.states[j]])).states
            if not np.isfinite(moves.transition_cost(int(route[-1]), int(run.states[j]))) \
                    or runway[route[-1] // 2]:  # it enters the runway where it rolls
                return None
            roll = run.states[j:]
            roll_m = min(cfg.roll_m, float(graph.length_m[roll].sum()))
        else:  # land at the threshold, leave at one of the first exits past 800 m
            exits = [j for j in range(len(run.states)) if side[j] and run.start_m[j]
                     + graph.length_m[run.states[j]] >= 800.0]
            if not exits:
                return None
            j = int(rng.choice(exits[:4]))
            roll = run.states[:j + 1]
            exit_node = int(graph.head[roll[-1]])
            if exit_node == stand:
                return None
            route = astar(graph, exit_node, stand, float(graph.bearing_end[roll[-1]])).states
            if runway[route[0] // 2]:  # it vacates the runway at the exit
                return None
            roll_m = float(graph.length_m[roll].sum())
    except RoutingError:
        return None
    hold = bool(rng.random() < cfg.hold_share) and len(route) > 3
    return _Plan(departure, route, roll, roll_m,
                 hold_leg=int(rng.integers(1, len(route) - 1)) if hold else -1,
                 hold_s=float(rng.uniform(*cfg.hold_s)) if hold else 0.0,
                 parked_s=float(rng.uniform(*cfg.parked_s)), stand=stand)


def _sample(graph: StateGraph, lines: Polylines, plan: _Plan,
            rngs: tuple[np.random.Generator, np.random.Generator], cfg: SyntheticConfig,
            start: float) -> tuple[pd.DataFrame, dict]:
    rng, track_rng = rngs
    waits = np.zeros(len(plan.route))
    if plan.hold_leg >= 0:
        waits[plan.hold_leg] = plan.hold_s
    # an arrival's first taxi speed follows its turn off the runway: time it after the
    # roll's last state (the heading the router prices it with), then drop that leg
    lead = 0 if plan.departure else 1
    legs = plan.route if plan.departure else np.r_[plan.roll[-1], plan.route]
    traj = build_trajectories(graph, [legs], waits=[np.r_[np.zeros(lead), waits]])
    t0 = traj.t_enter[lead]
    length = traj.length_m[lead:]
    taxi_t = np.ravel(np.column_stack([traj.t_enter[lead:] - t0, traj.t_exit[lead:] - t0]))
    taxi_s = np.ravel(np.column_stack([np.cumsum(length) - length, np.cumsum(length)]))
    taxi_time = float(taxi_t[-1])
    v_taxi = float(traj.speed_m_s[-1] if plan.departure else traj.speed_m_s[lead])
    roll_t, roll_s = _roll(plan, cfg, v_taxi)
    if plan.departure:  # parked, taxi, roll
        path = np.concatenate([plan.route, plan.roll])
        t = np.r_[0.0, plan.parked_s + taxi_t, plan.parked_s + taxi_time + roll_t[1:]]
        s = np.r_[0.0, taxi_s, taxi_s[-1] + roll_s[1:]]
        taxi_start, end_s = plan.parked_s, float(s[-1])
    else:  # roll-out, taxi, parked
        path = np.concatenate([plan.roll, plan.route])
        t = np.r_[roll_t, roll_t[-1] + taxi_t[1:], roll_t[-1] + taxi_time + plan.parked_s]
        s = np.r_[roll_s, roll_s[-1] + taxi_s[1:], roll_s[-1] + taxi_s[-1]]
        taxi_start, end_s = float(roll_t[-1]), float(s[-1])
    times = np.arange(0.0, t[-1], cfg.period_s)
    times = np.clip(times + rng.uniform(0, cfg.jitter_s, len(times)), 0.0, t[-1])
    times = _gaps(times, rng, cfg)
    along = np.interp(times, t, s)
    xy = _positions(graph, lines, path, along)
    ahead = _positions(graph, lines, path, along + 0.5) - _positions(graph, lines, path,
                                                                      along - 0.5)
    xy += rng.normal(0.0, cfg.noise_m, xy.shape)
    lonlat = lines.lonlat(xy)
    # instantaneous speed (as ADS-B reports it): the slope of s(t) at each report
    piece = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 2)
    speed = np.diff(s)[piece] / np.maximum(np.diff(t)[piece], 1e-9)
    rows = pd.DataFrame({
        "timestamp": pd.to_datetime(start + times, unit="s", utc=True),
        "latitude": lonlat[:, 1], "longitude": lonlat[:, 0],
        "groundspeed": np.abs(np.abs(speed) / KNOT_M_S + rng.normal(0, 1.0, len(times))),
        "track": _track(ahead, np.abs(speed), track_rng, cfg.track_noise_kt * KNOT_M_S),
        "onground": True, "altitude": 0.0})
    if plan.departure:  # two airborne reports after lift-off
        air = rows.iloc[[-1, -1]].copy()
        air["timestamp"] = air["timestamp"] + pd.to_timedelta([4, 8], unit="s")
        air["onground"], air["altitude"] = False, [300.0, 700.0]
        rows = pd.concat([rows, air], ignore_index=True)
    starts = np.r_[0.0, np.cumsum(graph.length_m[path])[:-1]]
    seen = path[starts < along.max()]
    net = graph.net
    info = {"kind": "departure" if plan.departure else "arrival",
            "path_states": seen.tolist(), "taxi_states": plan.route.tolist(),
            "taxi_time_s": taxi_time, "hold_s": plan.hold_s,
            "taxi_start_t": start + taxi_start, "taxi_length_m": float(length.sum()),
            "origin_id": int(net.node_ids[graph.tail[plan.route[0]]]),
            "destination_id": int(net.node_ids[graph.head[plan.route[-1]]]),
            "stand_id": int(net.node_ids[plan.stand]), "roll_m": end_s}
    return rows, info


def _roll(plan: _Plan, cfg: SyntheticConfig, v_taxi: float) -> tuple[np.ndarray, np.ndarray]:
    """Time and distance knots of the roll (constant acceleration), from its start."""
    if plan.departure:
        v0, v1 = v_taxi, cfg.liftoff_kt * KNOT_M_S
        a = cfg.takeoff_accel_m_s2
        dist = min(plan.roll_m, (v1 ** 2 - v0 ** 2) / (2 * a))
    else:
        v0, v1, dist = cfg.touchdown_kt * KNOT_M_S, v_taxi, plan.roll_m
        a = (v1 ** 2 - v0 ** 2) / (2 * dist)
    duration = (np.sqrt(v0 ** 2 + 2 * a * dist) - v0) / a
    tk = np.linspace(0.0, duration, 80)
    return tk, v0 * tk + 0.5 * a * tk ** 2


def _track(ahead: np.ndarray, speed_m_s: np.ndarray, rng: np.random.Generator,
           noise_m_s: float) -> np.ndarray:
    """Reported ground track (deg from north) of each report: the direction of the
    velocity (``speed_m_s`` along ``ahead``, local x east, y north) plus Gaussian noise
    of ``noise_m_s`` per axis, in steps of 360/128 degrees (ADS-B surface position
    messages); NaN while still (the messages flag it invalid)."""
    unit = ahead / np.maximum(np.hypot(*ahead.T), 1e-9)[:, None]
    velocity = unit * speed_m_s[:, None] + rng.normal(0.0, noise_m_s, ahead.shape)
    step = 360.0 / 128.0
    track = np.round(np.degrees(np.arctan2(velocity[:, 0], velocity[:, 1])) / step) * step
    return np.where(speed_m_s > 0, track % 360.0, np.nan)


def _gaps(times: np.ndarray, rng: np.random.Generator, cfg: SyntheticConfig) -> np.ndarray:
    if len(times) < 20 or rng.random() >= cfg.gap_share:
        return times
    lo = float(rng.uniform(times[5], times[-6]))
    width = float(rng.uniform(*cfg.gap_s))
    return times[(times < lo) | (times > lo + width)]


def _positions(graph: StateGraph, lines: Polylines, path: np.ndarray,
               along: np.ndarray) -> np.ndarray:
    lengths = graph.length_m[path]
    starts = np.r_[0.0, np.cumsum(lengths)[:-1]]
    j = np.clip(np.searchsorted(starts, along, side="right") - 1, 0, len(path) - 1)
    frac = np.clip((along - starts[j]) / np.maximum(lengths[j], 1e-9), 0.0, 1.0)
    state = path[j]
    frac = np.where(state % 2 == 0, frac, 1.0 - frac)
    return lines.point(state // 2, frac)


def lcs_share(truth: list[int] | np.ndarray, found: list[int] | np.ndarray) -> float:
    """Share of ``truth`` recovered in order in ``found`` (longest common subsequence).

    >>> lcs_share([1, 2, 3, 4], [1, 2, 9, 4])
    0.75
    """
    truth, found = list(truth), list(found)
    if not truth:
        return 1.0
    prev = [0] * (len(found) + 1)
    for a in truth:
        cur = [0]
        for j, b in enumerate(found):
            cur.append(prev[j] + 1 if a == b else max(prev[j + 1], cur[j]))
        prev = cur
    return prev[-1] / len(truth)
