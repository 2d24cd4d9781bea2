"""Routes in time: every aircraft's route becomes time-stamped legs (docs/design.md §8).

A route is a list of states (directed segments, :mod:`pipeline.cost_model`).
Aircraft ``i`` enters its first segment at its start time and drives each
segment at a constant speed chosen by the cost model's rule: the turn speed
when the heading change into the segment exceeds ``route.turn_threshold_deg``
or the segment itself curves more than that, else the straight speed (the
first segment has heading change 0). The turn penalty of the cost model is
cost, not time; ``simulate.turn_delay_s`` optionally adds real seconds spent at
the node before each such turn (Nottingham's 5 s per turning edge pair).
Extra waits at nodes (from the reservation baseline) are given per leg.

Everything is columnar and vectorised over all aircraft of all samples:
:class:`Trajectories` holds one row per leg. Positions along a segment
interpolate its polyline (``geometry`` of the segments table) in a local
metric projection (:func:`pipeline.geo.local_xy`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from pipeline.config import SimulateConfig
from pipeline.cost_model import KNOT_M_S, StateGraph, heading_change
from pipeline.errors import RoutingError
from pipeline.geo import local_xy


@dataclass(frozen=True)
class Trajectories:
    """Time-stamped legs of many aircraft (one row per driven segment).

    Attributes
    ----------
    leg_aircraft : int64 [L]
        Aircraft index of each leg (legs of one aircraft are consecutive, in order).
    state, segment, tail, head : int64 [L]
        Directed state driven, its segment, and the dense node indices it joins.
    forward : bool [L]
        Driven u -> v.
    theta_deg, speed_m_s, length_m : float64 [L]
        Heading change into the leg, constant speed on it, its length.
    wait_s : float64 [L]
        Seconds waited at the tail node before entering (turn delay included;
        the first leg's wait is a delay at the gate, before the aircraft appears).
    t_enter, t_exit : float64 [L]
        Seconds when the aircraft enters and leaves the segment.
    sample, scheduled_s, origin, destination : [A]
        Per aircraft: traffic sample, scheduled start, dense origin and destination.
    first_leg, n_legs : int64 [A]
        Where each aircraft's legs start in the leg arrays, and how many there are.
    """

    leg_aircraft: np.ndarray
    state: np.ndarray
    segment: np.ndarray
    tail: np.ndarray
    head: np.ndarray
    forward: np.ndarray
    theta_deg: np.ndarray
    speed_m_s: np.ndarray
    length_m: np.ndarray
    wait_s: np.ndarray
    t_enter: np.ndarray
    t_exit: np.ndarray
    sample: np.ndarray
    scheduled_s: np.ndarray
    origin: np.ndarray
    destination: np.ndarray
    first_leg: np.ndarray
    n_legs: np.ndarray

    @property
    def n_aircraft(self) -> int:
        return len(self.scheduled_s)

    @property
    def moved(self) -> np.ndarray:
        """Aircraft with at least one leg (the others never enter the movement area)."""
        return self.n_legs > 0

    @property
    def start_s(self) -> np.ndarray:
        """When each aircraft enters the movement area (after any gate delay; NaN: never)."""
        return self._per_aircraft(self.t_enter, self.first_leg)

    @property
    def arrival_s(self) -> np.ndarray:
        """When each aircraft reaches the end of its route (NaN: it never moved)."""
        return self._per_aircraft(self.t_exit, self.first_leg + self.n_legs - 1)

    def _per_aircraft(self, legs: np.ndarray, index: np.ndarray) -> np.ndarray:
        out = np.full(self.n_aircraft, np.nan)
        out[self.moved] = legs[index[self.moved]]
        return out

    @property
    def taxi_time_s(self) -> np.ndarray:
        """Seconds from entering the movement area to arrival (en-route waits included)."""
        return self.arrival_s - self.start_s

    @property
    def delay_s(self) -> np.ndarray:
        """Seconds of waiting per aircraft (gate delay, en-route waits, turn delays)."""
        return np.bincount(self.leg_aircraft, weights=self.wait_s, minlength=self.n_aircraft)

    def routes(self) -> list[np.ndarray]:
        """The states of each aircraft's route."""
        return [self.state[f:f + n] for f, n in zip(self.first_leg, self.n_legs, strict=True)]

    def legs_frame(self, graph: StateGraph) -> pd.DataFrame:
        """The legs as a table (``trajectories.parquet``), node ids as OSM ids."""
        ids = graph.net.node_ids
        return pd.DataFrame({
            "sample": self.sample[self.leg_aircraft], "aircraft": self.leg_aircraft,
            "leg": np.arange(len(self.state)) - self.first_leg[self.leg_aircraft],
            "state": self.state, "segment_id": self.segment, "forward": self.forward,
            "from_node": ids[self.tail], "to_node": ids[self.head],
            "theta_deg": self.theta_deg, "speed_kt": self.speed_m_s / KNOT_M_S,
            "length_m": self.length_m, "wait_s": self.wait_s,
            "t_enter_s": self.t_enter, "t_exit_s": self.t_exit,
        })

    def aircraft_frame(self, graph: StateGraph) -> pd.DataFrame:
        """One row per aircraft: endpoints, times, taxi time and delay."""
        ids = graph.net.node_ids
        return pd.DataFrame({
            "sample": self.sample, "aircraft": np.arange(self.n_aircraft),
            "origin": ids[self.origin], "destination": ids[self.destination],
            "n_segments": self.n_legs, "n_nodes": self.n_legs + 1,
            "scheduled_s": self.scheduled_s, "start_s": self.start_s,
            "arrival_s": self.arrival_s, "taxi_time_s": self.taxi_time_s,
            "delay_s": self.delay_s,
            "length_m": np.bincount(self.leg_aircraft, weights=self.length_m,
                                    minlength=self.n_aircraft),
        })


def leg_speeds(graph: StateGraph, states: np.ndarray, first: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Heading change into each leg and its speed (m/s), by the cost model's rule.

    Parameters
    ----------
    states
        Concatenated routes.
    first
        True where a leg is the first of its route (heading change 0).
    """
    prev = np.concatenate([[0], states[:-1]])
    theta = heading_change(graph.bearing_end[prev], graph.bearing_start[states])
    theta = np.where(first, 0.0, theta)
    return theta, graph.speed_kt(states, theta) * KNOT_M_S


def turn_delay_s(graph: StateGraph, theta: np.ndarray, sim: SimulateConfig) -> np.ndarray:
    """Seconds spent at the node before a move turning by ``theta`` (``simulate.turn_delay_s``).

    A move turns when ``theta > route.turn_threshold_deg`` (the cost model's threshold).
    """
    return np.where(np.asarray(theta) > graph.params.turn_threshold_deg, sim.turn_delay_s, 0.0)


def build_trajectories(graph: StateGraph, routes: Sequence[Sequence[int] | np.ndarray],
                       scheduled_s: Sequence[float] | np.ndarray | None = None,
                       sim: SimulateConfig | None = None, *,
                       waits: Sequence[np.ndarray] | None = None,
                       sample: Sequence[int] | np.ndarray | None = None,
                       origins: Sequence[int] | np.ndarray | None = None,
                       speed_factors: Sequence[np.ndarray] | None = None) -> Trajectories:
    """Time-stamp routes with the cost model's speeds.

    Parameters
    ----------
    graph
        The state graph the routes' states belong to.
    routes
        One list of consecutive states per aircraft; an empty one is an aircraft
        that never enters the movement area (no legs, NaN times, holds nothing,
        ends at its origin).
    scheduled_s
        Scheduled start of each aircraft (default: all at 0).
    sim
        ``simulate`` section (``turn_delay_s`` is read).
    waits
        Optional extra seconds waited at the tail of each leg, one array per
        aircraft (the first entry is a gate delay).
    sample
        Traffic sample of each aircraft (default: all 0); conflicts are only
        looked for within a sample.
    origins
        Dense origin of each aircraft; needed when a route is empty.
    speed_factors
        Optional multiplier of the cost model's speed on each leg, one array per
        aircraft (execution noise, ``simulate.noise``); default 1.

    Raises
    ------
    RoutingError
        An empty route without ``origins``, or states that do not chain head to tail.

    Examples
    --------
    A 100 m straight segment at 30 kt takes 100 / 15.433 = 6.48 s.
    """
    sim = sim or SimulateConfig()
    n_air = len(routes)
    n_legs = np.array([len(r) for r in routes], np.int64)
    if n_air and n_legs.min() == 0 and origins is None:
        raise RoutingError(f"aircraft {int(np.argmin(n_legs))} has an empty route; pass "
                           "origins= for aircraft that never move.")
    states = (np.concatenate([np.asarray(r, np.int64) for r in routes]) if n_air
              else np.zeros(0, np.int64))
    first_leg = np.concatenate([[0], np.cumsum(n_legs)[:-1]]).astype(np.int64)
    leg_aircraft = np.repeat(np.arange(n_air), n_legs)
    first = np.zeros(len(states), bool)
    first[first_leg[n_legs > 0]] = True
    broken = ~first & (np.concatenate([[-1], graph.head[states[:-1]]]) != graph.tail[states])
    if broken.any():
        bad = int(leg_aircraft[np.flatnonzero(broken)[0]])
        raise RoutingError(f"route of aircraft {bad} does not chain head to tail; pass "
                           "consecutive states.")
    theta, speed = leg_speeds(graph, states, first)
    if speed_factors is not None and n_air:
        speed = speed * np.concatenate([np.asarray(f, float) for f in speed_factors])
    wait = turn_delay_s(graph, theta, sim)
    if waits is not None:
        wait = wait + np.concatenate([np.asarray(w, float) for w in waits])
    length = graph.length_m[states]
    scheduled = (np.zeros(n_air) if scheduled_s is None
                 else np.asarray(scheduled_s, float).reshape(n_air))
    step = wait + length / speed
    done = np.cumsum(step)
    before = np.concatenate([[0.0], done])[first_leg]  # cumulative sum before each aircraft
    t_exit = scheduled[leg_aircraft] + done - before[leg_aircraft]
    t_enter = t_exit - length / speed
    moved = n_legs > 0
    origin = (np.asarray(origins, np.int64).reshape(n_air).copy() if origins is not None
              else np.zeros(n_air, np.int64))
    origin[moved] = graph.tail[states[first_leg[moved]]]
    destination = origin.copy()  # where each one ends: its origin if it never moved
    destination[moved] = graph.head[states[(first_leg + n_legs - 1)[moved]]]
    return Trajectories(
        leg_aircraft=leg_aircraft, state=states, segment=states // 2,
        tail=graph.tail[states], head=graph.head[states], forward=states % 2 == 0,
        theta_deg=theta, speed_m_s=speed, length_m=length, wait_s=wait,
        t_enter=t_enter, t_exit=t_exit,
        sample=(np.zeros(n_air, np.int64) if sample is None
                else np.asarray(sample, np.int64).reshape(n_air)),
        scheduled_s=scheduled,
        origin=origin, destination=destination, first_leg=first_leg, n_legs=n_legs,
    )


@dataclass(frozen=True)
class Polylines:
    """Segment polylines in local metres, for positions along segments.

    ``xy[offset[k]:offset[k + 1]]`` are the points of segment ``k`` (u -> v) and
    ``cum[...]`` their distance from u along the polyline.
    """

    lat0: float
    lon0: float
    xy: np.ndarray
    cum: np.ndarray
    offset: np.ndarray

    @classmethod
    def of(cls, graph: StateGraph) -> Polylines:
        """From the ``geometry`` column, else the straight line between the end nodes."""
        net = graph.net
        lat0, lon0 = float(np.mean(net.lat)), float(np.mean(net.lon))
        if "geometry" in net.segments:
            lines = [np.asarray([list(p) for p in g], float) for g in net.segments["geometry"]]
        else:
            lines = [np.array([[net.lon[u], net.lat[u]], [net.lon[v], net.lat[v]]])
                     for u, v in zip(net.seg_u, net.seg_v, strict=True)]
        counts = np.array([len(line) for line in lines], np.int64)
        flat = np.concatenate(lines)
        xy = local_xy(flat[:, 1], flat[:, 0], lat0, lon0)
        offset = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        step = np.r_[0.0, np.hypot(*np.diff(xy, axis=0).T)]
        step[offset[:-1]] = 0.0
        cum = np.cumsum(step)
        cum -= np.repeat(cum[offset[:-1]], counts)
        return cls(lat0, lon0, xy, cum, offset)

    def point(self, segment: np.ndarray, fraction: np.ndarray) -> np.ndarray:
        """Local x, y (metres) at ``fraction`` (0 at u, 1 at v) of each segment, [n, 2]."""
        segment = np.atleast_1d(np.asarray(segment, np.int64))
        fraction = np.clip(np.atleast_1d(np.asarray(fraction, float)), 0.0, 1.0)
        out = np.empty((len(segment), 2))
        order = np.argsort(segment, kind="stable")  # one interpolation per segment
        cuts = np.flatnonzero(np.diff(segment[order])) + 1
        for rows in np.split(order, cuts) if len(order) else []:
            k = segment[rows[0]]
            lo, hi = self.offset[k], self.offset[k + 1]
            cum, xy = self.cum[lo:hi], self.xy[lo:hi]
            target = fraction[rows] * cum[-1]
            out[rows, 0] = np.interp(target, cum, xy[:, 0])
            out[rows, 1] = np.interp(target, cum, xy[:, 1])
        return out

    def lonlat(self, xy: np.ndarray) -> np.ndarray:
        """Inverse of the local projection, [n, 2] as lon, lat."""
        k = np.pi / 180.0 * 6_371_008.8
        lat = self.lat0 + xy[:, 1] / k
        lon = self.lon0 + xy[:, 0] / (k * np.cos(np.radians(self.lat0)))
        return np.column_stack([lon, lat])


def positions_at(traj: Trajectories, lines: Polylines, t: float) -> pd.DataFrame:
    """Where every aircraft is at time ``t`` (local metres), and whether it is moving.

    An aircraft before its start is at its origin, one after arrival at its
    destination, one waiting at a node at that node.
    """
    rows = []
    for a in np.flatnonzero(traj.moved).tolist():  # one that never moved is not out there
        xy, moving = positions_of(traj, lines, a, np.array([float(t)]))
        rows.append({"aircraft": a, "x": xy[0, 0], "y": xy[0, 1], "moving": bool(moving[0])})
    return pd.DataFrame(rows)


def positions_of(traj: Trajectories, lines: Polylines, a: int, times: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Where aircraft ``a`` is at each of ``times`` (local metres, [m, 2]) and whether it
    is moving there (as :func:`positions_at`, which asks this one time at a time)."""
    lo, n = int(traj.first_leg[a]), int(traj.n_legs[a])
    t_in, t_out = traj.t_enter[lo:lo + n], traj.t_exit[lo:lo + n]
    k = np.searchsorted(t_out, times, side="left")
    after = k >= n
    k = np.minimum(k, n - 1)
    before = ~after & (times < t_in[k])
    forward = traj.forward[lo + k]
    along = (times - t_in[k]) / np.maximum(t_out[k] - t_in[k], 1e-12)
    frac = np.where(after, np.where(forward, 1.0, 0.0), np.where(
        before, np.where(forward, 0.0, 1.0), np.where(forward, along, 1.0 - along)))
    return lines.point(traj.segment[lo + k], frac), ~after & ~before
