"""A plain single-aircraft taxi env written straight from docs/design.md §4-§5 (no tensors).

It is the yardstick of the batched :class:`pipeline.rl.env.TaxiEnv`: the
equivalence test drives both with the same actions and compares every
observation, reward and ending, and ``benchmarks/env.py`` measures the speed-up.
So it shares none of the batched slot code: it builds each step's candidate
slots itself, in Python, from the per-state arrays of the StateGraph (tail,
head, bearings, length, curvature, the apron-manoeuvre flags) and the
Network's one-way flags. Only the cost-to-go comes from the router (tested
against brute force on its own).

Slots, after arriving at node v by state ``a``: every state ``b`` leaving v, in
the order (heading change theta, bearing at the start of b, state index), at
most ``n_max``. ``b`` is invalid when it is ``a``'s reverse (the U-turn), drives
a one-way segment backwards, turns by more than ``max_turn_deg`` (unless it is
an apron manoeuvre: ``a`` leaves a stand or ``b`` reaches one), or cannot reach
the destination. Slots for the first move (no ``a``): the states that may be
driven from the node (one-way backwards never departs), by bearing, at
theta = 0. Observation normalisation ``ctg_ratio_v1`` (see :mod:`pipeline.rl.env`).
"""

from __future__ import annotations

import math

from pipeline.cost_model import KNOT_M_S, StateGraph
from pipeline.rl.env import OPTIMAL_TOL, Rewards
from pipeline.router import cost_to_go, route_from_cost_to_go

EMPTY = (-1, math.inf)


class ReferenceTaxiEnv:
    """One aircraft, one episode at a time, Python lists and loops."""

    def __init__(self, graph: StateGraph, n_max: int = 5, rewards: Rewards | None = None,
                 obs_power: float = 1.0):
        self.graph = graph
        self.obs_power = obs_power
        self.n_max = n_max
        self.rewards = rewards or Rewards()
        self.out: dict[int, list[int]] = {}
        for s in range(graph.n_states):
            self.out.setdefault(int(graph.tail[s]), []).append(s)
        self.state: int | None = None
        self.node = -1
        self.destination = -1
        self.steps = 0
        self.limit = 0
        self.sp_nodes = 0

    # ------------------------------------------------------------------ the cost model

    def one_way_backwards(self, s: int) -> bool:
        """State ``s`` drives its segment against its one-way direction: v -> u on a one-way
        segment, or against a ``route.oneway`` override of its ref (``forward``: the way its
        OSM way is drawn, ``way_forward``), or the segment's ref is in ``route.closed``."""
        p, segments = self.graph.params, self.graph.net.segments
        ref = segments["ref"].iloc[s // 2] if "ref" in segments else None
        key = ref.replace(" ", "").upper() if isinstance(ref, str) else None
        if key in {c.replace(" ", "").upper() for c in p.closed}:
            return True
        override = ({r.replace(" ", "").upper(): d for r, d in p.oneway.items()}.get(key)
                    if key is not None else None)
        if override is None:
            return s % 2 == 1 and bool(self.graph.net.oneway[s // 2])
        drawn = (s % 2 == 0) == bool(segments["way_forward"].iloc[s // 2])
        return drawn != (override == "forward")

    def on_runway(self, s: int) -> bool:
        """State ``s`` drives a segment whose ``aeroway`` is ``runway``."""
        segments = self.graph.net.segments
        return "aeroway" in segments and segments["aeroway"].iloc[s // 2] == "runway"

    def taxis_along_runway(self, s: int) -> bool:
        """A runway segment longer than a crossing link (``route.runway_crossing_max_m``)."""
        return self.on_runway(s) and float(self.graph.length_m[s]) > \
            self.graph.params.runway_crossing_max_m

    def can_drive(self, s: int) -> bool:
        """Not one-way backwards, and (``runway_backtrack: forbid``) not along a runway."""
        forbid = self.graph.params.runway_backtrack == "forbid"
        return not self.one_way_backwards(s) and not (forbid and self.taxis_along_runway(s))

    def runway_cost(self, a: int | None, b: int) -> float:
        """``penalize``: seconds per metre of ``b`` when it taxis along a runway."""
        p = self.graph.params
        along = self.taxis_along_runway(b) or (
            a is not None and self.on_runway(a) and self.on_runway(b))
        if p.runway_backtrack != "penalize" or not along:
            return 0.0
        return p.runway_backtrack_s_per_m * float(self.graph.length_m[b])

    @staticmethod
    def heading_change(bearing_from: float, bearing_to: float) -> float:
        """``|wrap(to - from)|`` in [0, 180] degrees."""
        diff = (bearing_to - bearing_from) % 360.0
        return min(diff, 360.0 - diff)

    def drive_cost(self, b: int, theta: float) -> float:
        """Seconds to drive ``b`` after turning by ``theta`` (docs/design.md §4).

        Deliberately its own copy of the cost rule (the independent check of
        :func:`pipeline.cost_model.transition_cost`): the turn speed over the threshold,
        else the straight speed, capped by the segment's ``speed_limit_kt`` column.
        """
        p = self.graph.params
        turning = theta > p.turn_threshold_deg or self.graph.curvature_deg[b] > p.turn_threshold_deg
        speed_kt = p.turn_speed_kt if turning else p.straight_speed_kt
        segments = self.graph.net.segments
        if "speed_limit_kt" in segments:
            speed_kt = min(speed_kt, float(segments["speed_limit_kt"].iloc[b // 2]))
        drive_s = float(self.graph.length_m[b]) / (speed_kt * KNOT_M_S)
        return drive_s + p.turn_penalty_s_per_deg * theta

    def allowed(self, a: int, b: int, theta: float) -> bool:
        """No U-turn, no one-way backwards, no turn over ``max_turn_deg`` off the apron."""
        if b // 2 == a // 2 and b != a:
            return False
        if not self.can_drive(b):
            return False
        if (self.graph.params.runway_backtrack == "forbid" and self.on_runway(a)
                and self.on_runway(b)):
            return False
        apron = bool(self.graph.off_stand[a]) or bool(self.graph.onto_stand[b])
        return apron or theta <= self.graph.params.max_turn_deg + 1e-9

    # ------------------------------------------------------------------ slots

    def slots(self) -> list[tuple[int, float]]:
        """``(next state, transition cost)`` per slot; ``(-1, inf)`` for an empty slot.

        Raises
        ------
        ValueError
            An allowed move would not fit in ``n_max`` slots.
        """
        g = self.graph
        if self.state is None:
            leaving = [b for b in self.out.get(self.node, []) if self.can_drive(b)]
            leaving.sort(key=lambda b: (float(g.bearing_start[b]), b))
            moves = [(b, self.drive_cost(b, 0.0) + self.runway_cost(None, b)) for b in leaving]
        else:
            a = self.state
            ranked = []
            for b in self.out.get(self.node, []):
                theta = self.heading_change(float(g.bearing_end[a]), float(g.bearing_start[b]))
                cost = (self.drive_cost(b, theta) + self.runway_cost(a, b)
                        if self.allowed(a, b, theta) else math.inf)
                ranked.append((theta, float(g.bearing_start[b]), b, cost))
            ranked.sort()
            moves = [(b, cost) for _, _, b, cost in ranked]
        if any(math.isfinite(cost) for _, cost in moves[self.n_max:]):
            raise ValueError(f"node {self.node} has an allowed move beyond n_max={self.n_max}.")
        moves = moves[:self.n_max]
        return moves + [EMPTY] * (self.n_max - len(moves))

    # ------------------------------------------------------------------ the episode

    def reset(self, departure: int, destination: int, alpha: float = 1.0) -> list[float]:
        """Start at dense node ``departure`` (no incoming segment) towards ``destination``."""
        self.ctg = cost_to_go(self.graph, destination)
        self.sp_nodes = route_from_cost_to_go(self.graph, self.ctg, departure,
                                              destination=destination).n_nodes
        self.state, self.node, self.destination = None, departure, destination
        self.steps = 0
        self.limit = math.ceil(alpha * self.sp_nodes - 1e-9)
        return self.observation()

    def totals(self) -> list[float]:
        """``q_i = cost_i + ctg(b_i)`` per slot, inf for an invalid slot."""
        totals = []
        for nxt, cost in self.slots():
            ok = nxt >= 0 and math.isfinite(cost) and math.isfinite(self.ctg[nxt])
            totals.append(cost + float(self.ctg[nxt]) if ok else math.inf)
        return totals

    def valid(self) -> list[bool]:
        """A slot is valid when its q is finite (never read from the observation)."""
        return [math.isfinite(t) for t in self.totals()]

    def observation(self) -> list[float]:
        """(ctg(a) / (cost_i + ctg(b_i))) ** power for viable slots, -1 otherwise."""
        totals = self.totals()
        best = min(totals)
        return [(best / t if t > 0 else 1.0) ** self.obs_power if math.isfinite(t) else -1.0
                for t in totals]

    def step(self, action: int) -> tuple[list[float], float, bool, bool]:
        """Take slot ``action``; returns ``(observation, reward, terminated, truncated)``."""
        obs, valid = self.observation(), self.valid()
        viable = [o for o, ok in zip(obs, valid, strict=True) if ok]
        chosen = obs[action]
        if not valid[action]:
            reward = self.rewards.invalid
        elif chosen >= max(viable) - OPTIMAL_TOL:
            reward = self.rewards.optimal
        elif len(viable) >= 2 and chosen <= min(viable) + OPTIMAL_TOL:
            reward = self.rewards.worst
        else:
            reward = self.rewards.viable
        if valid[action]:
            self.state = self.slots()[action][0]
            self.node = int(self.graph.head[self.state])
        self.steps += 1
        terminated = self.node == self.destination
        truncated = not terminated and self.steps >= self.limit
        return self.observation(), reward, terminated, truncated
