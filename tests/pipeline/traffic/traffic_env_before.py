"""FROZEN: pipeline/traffic/traffic_env.py as of commit 1612b6a, the test oracle of its fast paths.

Kept apart on purpose (test_traffic_env_fast.py): this env observes every deciding
aircraft, returns every forced decision to the policy and makes every predicted path
when it is remembered; the one in ``pipeline/`` must fly and observe exactly as this
one does. Do not edit (beyond lint); the original module doc follows.

A timed multi-aircraft env: go / slow / hold actions, the traffic in the view (issue 11).

:class:`TrafficEnv` is a TorchRL ``EnvBase`` in the multi-agent layout (keys
under ``"agents"``, shape ``[E, N]``: ``E`` episodes stepped together, ``N``
aircraft each, one shared policy). An episode is one operational traffic
sample (:func:`pipeline.traffic.experiment.draw_traffic`: departures from a
stand or gate to a runway's line-up entry, arrivals from a runway exit to a
stand), with the runway occupancy, waiting rules and execution noise of the
separation work (:mod:`pipeline.traffic.operations`, :mod:`~pipeline.traffic.zones`,
:mod:`~pipeline.traffic.noise`).

Time (event-driven)
    Each episode has its own clock in seconds. An aircraft *decides* when it is
    at a node: when it becomes ready at its origin (scheduled start plus the
    noise's start delay), reaches the end of a segment, or ends a hold. One env
    step applies the deciding aircraft's actions, then moves the clock to the
    next event of the episode (the earliest segment end, hold end or start);
    the aircraft that are not deciding have one allowed action (index
    ``2 * n_max``, ignored), so their steps carry no policy gradient.

Actions (``2 * n_max + 1``)
    ``2 k``: drive slot ``k``'s segment (the single-aircraft slots,
    :mod:`pipeline.rl.slots`) at the cost model's speed (times the noise's
    factor); ``2 k + 1``: the same at ``traffic.slow_fraction`` of it;
    ``2 n_max``: hold ``traffic.hold_s`` seconds here. Masks: a slot is allowed
    where the single-aircraft task allows it; holding only where
    :func:`~pipeline.traffic.zones.waiting_allowed` says so, or at the gate
    before pushback (never at an arrival's runway exit); a move into the
    blocked area of a runway (zone pieces within separation of the runway's,
    :func:`~pipeline.traffic.zone_search.fan_out`) while that runway is
    occupied by another aircraft's take-off roll or landing window within the
    move's drive time plus ``traffic.runway_lookahead_s`` (a departure's last
    move: plus its own ``takeoff_s``), and a departure's line-up while another
    aircraft is inside that area. With nothing allowed, holding is allowed.

Shield (``traffic.shield``: ``stretch``, ``chain`` or ``book``; off by default)
    Every policy's moves through the claims of the reactive layer
    (:class:`~pipeline.traffic.reactive.Claims`): at its origin or a node where
    waiting is allowed, a move is allowed only if the stretch it starts (the slot,
    then the optimal route to the next waiting point or the destination) is free
    now; ``chain``: or that driven on through the following waiting points, the
    longest free one committed. The aircraft then drives what it committed without
    stopping (the mask leaves its next leg only, at go speed: slow is the first leg's).
    With nothing free it holds, until the earliest time something is free when that is
    known. ``book``: a move at go speed books its whole chain from the earliest time it
    is free, the aircraft holding exactly until then. An arrival held at its exit is held
    in the air: its runway is claimed from the end of what others committed on it, and
    it lands a window after that at the earliest
    (:meth:`~pipeline.traffic.reactive.Claims.hold_landing`). Aircraft deciding at the
    same instant commit in index order; cycles of aircraft blocked for ever by each
    other's open-ended claims are removed (``deadlocked``), as the reactive layer
    does. See docs/traffic_agents.md.

Observation (``("agents", "observation")``, ``6 n_max + 6`` floats)
    Per slot (feature-major: each feature for every slot, then the next): the
    single-aircraft cost-to-go ratio (``ctg_ratio_v1``, -1 for an invalid
    slot); the nearest approach to any other aircraft on the movement area if
    it goes, over the look-ahead times up to :data:`NEAR_S` and over all of
    ``traffic.horizon_s``; the same if it goes slow; whether a runway blocks
    the move. Approaches are ``min(d / separation, 2) / 2`` (0.5: exactly the
    separation). Own: the nearest approach if it stands here (near, far),
    whether it may hold here, seconds held in a row / 60 and seconds since
    ready / 600 (both clipped to 1), the aircraft within twice the separation
    / 4. Predicted positions (:class:`Path`) follow a segment at the speed
    driven (or planned), then the optimal route to the destination at the cost
    model's speeds; each aircraft's path is kept from its last decision (a hold:
    standing, then on). Nothing grows with the airport, and the networks score
    every slot alike, so a policy trained at one airport runs at another.

Reward (``traffic.reward_*``)
    Per aircraft and step: minus ``reward_time_per_min`` per minute it was
    ready and not arrived, plus the same weight times the cost-to-go it gained
    by a move (so an unimpeded optimal move earns about 0, a hold or a slow
    move costs its lost seconds); minus ``reward_loss`` for each loss of
    separation that starts (positions sampled between events at most
    :data:`SEP_STEP_S` apart, straight-line distance under
    ``simulate.separation_m``); minus ``reward_stop`` per stop en
    route; ``reward_arrival`` on arrival; minus the remaining cost-to-go (same
    weight) when truncated.

Done
    An aircraft terminates on reaching its destination (a departure then
    occupies its runway for ``simulate.takeoff_s``) and is truncated
    ``traffic.max_taxi_s`` after it was ready; the episode is done when every
    aircraft is, and is then redrawn from the current stage's pool.

The exact record of what was flown (routes, waits, speed factors) is kept
when ``record=True`` and turned into :class:`~pipeline.traffic.trajectory.Trajectories`
by :meth:`TrafficEnv.trajectories`, which the exact detector and the planners'
table judge like any planner's plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from pipeline.config import SimulateConfig, TrafficConfig
from pipeline.cost_model import StateGraph
from pipeline.errors import UsageError
from pipeline.rl.env import observe_slots
from pipeline.rl.scenarios import TaxiTables, build_tables
from pipeline.traffic.experiment import Traffic
from pipeline.traffic.multi_env import AGENTS, set_agent_specs
from pipeline.traffic.noise import draw_noise
from pipeline.traffic.operations import ARRIVAL, DEPARTURE, runway_pieces
from pipeline.traffic.reactive import Claims, add_landings, make_stretch, wait_cycles
from pipeline.traffic.trajectory import Trajectories, build_trajectories
from pipeline.traffic.zone_search import EPS, ZoneTable
from pipeline.traffic.zones import ConflictZones, waiting_allowed

WAIT, DECIDE, MOVE, HOLD, DONE = range(5)
N_SLOT = 6      # per slot: ratio, approach go near / far, slow near / far, runway blocked
N_OWN = 6       # own: approach if holding near / far, may hold, held, since ready, crowd
NEAR_S = 15.0   # look-ahead times up to this are "near", the rest "far"
AHEAD = 24      # segments of a predicted path (the move, then the optimal continuation)
RESAMPLE_M = 2.0
SEP_STEP_S = 2.0  # the env's separation check samples positions at most this far apart
INF = float("inf")


def obs_size(n_max: int) -> int:
    """Length of one aircraft's observation."""
    return N_SLOT * n_max + N_OWN


@dataclass(frozen=True)
class Path:
    """Predicted paths, ``[B, AHEAD]``: states (-1 past the route's end), begin and end
    times of each, and where on the first one it starts and whether it stands there."""

    state: torch.Tensor
    t0: torch.Tensor
    t1: torch.Tensor
    along0: torch.Tensor
    still0: torch.Tensor


@dataclass(frozen=True)
class World:
    """What the env reads about one airport: graph, zones, tables and their tensors.

    Built by :meth:`World.build` for the destinations some traffic uses.
    """

    label: str
    graph: StateGraph
    zones: ConflictZones
    tables: TaxiTables
    sim: SimulateConfig
    seg_of: torch.Tensor     # int64 [T]: segment of each global state, -1 for a departure state
    fwd: torch.Tensor        # bool [T]
    seg_len: torch.Tensor    # float64 [S]
    node_xy: torch.Tensor    # float64 [Nn, 2]
    rs_xy: torch.Tensor      # float64 [P, 2]: polylines resampled every RESAMPLE_M metres
    rs_ptr: torch.Tensor     # int64 [S]
    rs_n: torch.Tensor       # int64 [S]
    wait_ok: torch.Tensor    # bool [Nn]
    refs: tuple[str, ...]    # runway refs, in the traffic's designator order
    blocked: torch.Tensor    # bool [R + 1, S]: segments in each runway's blocked area (row R: none)
    dest_row: torch.Tensor   # int64 [Nn]: destination row of the tables per dense node, -1 none
    best_next: torch.Tensor  # int64 [D, T + 1]: next state on the optimal route; T: none
    best_drive: torch.Tensor  # float64 [D, T + 1]: its seconds of driving (inf: none)

    @property
    def best_next_flat(self) -> torch.Tensor:
        return self.best_next.view(-1)

    @property
    def best_drive_flat(self) -> torch.Tensor:
        return self.best_drive.view(-1)

    @classmethod
    def build(cls, label: str, graph: StateGraph, zones: ConflictZones, destinations: np.ndarray,
              refs: tuple[str, ...], sim: SimulateConfig, n_max: int, obs_power: float = 1.0
              ) -> World:
        """The world of ``graph`` for these destination nodes and runway refs."""
        from pipeline.traffic.zone_search import fan_out

        dest = np.unique(np.asarray(destinations, np.int64))
        tables = build_tables([(label, graph)], n_max, destinations=[dest],
                              departures_per_destination=0, obs_power=obs_power, hops=False)
        n_seg_states = graph.n_states
        seg_of = np.full(tables.n_states, -1, np.int64)
        seg_of[:n_seg_states] = np.arange(n_seg_states) // 2
        fwd = np.zeros(tables.n_states, bool)
        fwd[:n_seg_states] = np.arange(n_seg_states) % 2 == 0
        lines = zones.lines
        n_seg = graph.net.n_segments
        seg_len = np.array([lines.cum[lines.offset[k + 1] - 1] for k in range(n_seg)])
        pts, ptr, cnt = [], np.zeros(n_seg, np.int64), np.zeros(n_seg, np.int64)
        total = 0
        for k in range(n_seg):
            lo, hi = lines.offset[k], lines.offset[k + 1]
            along = np.arange(0.0, seg_len[k] + RESAMPLE_M, RESAMPLE_M)
            along[-1] = min(along[-1], seg_len[k])
            cum, xy = lines.cum[lo:hi], lines.xy[lo:hi]
            pts.append(np.column_stack([np.interp(along, cum, xy[:, 0]),
                                        np.interp(along, cum, xy[:, 1])]))
            ptr[k], cnt[k] = total, len(along)
            total += len(along)
        node_xy = np.zeros((graph.net.n_nodes, 2))
        starts = lines.offset[:-1]
        ends = lines.offset[1:] - 1
        node_xy[graph.net.seg_u] = lines.xy[starts]
        node_xy[graph.net.seg_v] = lines.xy[ends]
        blocked = np.zeros((len(refs) + 1, n_seg), bool)
        for r, ref in enumerate(refs):
            near = runway_pieces(zones, ref)
            if len(near):
                hit = fan_out(zones, near, np.zeros(len(near)), np.zeros(len(near)))[0]
                blocked[r, zones.piece_segment[hit]] = True
        dest_row = np.full(graph.net.n_nodes, -1, np.int64)
        dest_row[dest] = np.arange(len(dest))
        t = torch.from_numpy
        return cls(label, graph, zones, tables, sim, t(seg_of), t(fwd), t(seg_len), t(node_xy),
                   t(np.concatenate(pts)), t(ptr), t(cnt),
                   t(np.asarray(waiting_allowed(zones), bool)), tuple(refs), t(blocked),
                   t(dest_row), *_best_moves(tables))

    def path(self, state: torch.Tensor, along: torch.Tensor, speed: torch.Tensor,
             dest: torch.Tensor, start: torch.Tensor, wait: torch.Tensor | float = INF
             ) -> Path:
        """A predicted path (all ``[B]``): ``along`` metres into ``state`` at time ``start``,
        driving on at ``speed`` m/s (0: standing still for ``wait`` seconds), then on the
        optimal route to ``dest`` (destination rows) at the cost model's speeds, for
        :data:`AHEAD` segments."""
        seg = self.seg_of[state].clamp(min=0)
        length = torch.where(self.seg_of[state] >= 0, self.seg_len[seg], torch.zeros_like(along))
        wait = torch.as_tensor(wait, dtype=torch.float64).expand_as(along)
        first = torch.where(speed > 0, (length - along).clamp(min=0) / speed.clamp(min=1e-9),
                            wait)
        n_states = self.best_next.shape[1]
        base = dest * n_states
        states, secs = [state], [first]
        cur = state
        for _ in range(AHEAD - 1):  # the dead state n_states - 1 leads to itself at inf cost
            idx = base + cur
            secs.append(self.best_drive_flat[idx])
            cur = self.best_next_flat[idx]
            states.append(cur)
        path = torch.stack(states, -1)
        path = torch.where(path == n_states - 1, torch.full_like(path, -1), path)
        sec = torch.stack(secs, -1)
        t1 = start[..., None] + torch.cumsum(sec, -1)
        return Path(path, t1 - sec, t1, along, speed <= 0)

    def at(self, p: Path, times: torch.Tensor) -> torch.Tensor:
        """Positions ``[B, T, 2]`` on paths ``p`` at absolute ``times`` ``[B, T]``."""
        m = torch.searchsorted(p.t1, times.contiguous()).clamp(max=AHEAD - 1)
        # an ended path stays at the end of its last state
        last = torch.cummax(torch.where(p.state >= 0, torch.arange(AHEAD).expand_as(p.state),
                                        torch.zeros_like(p.state)), -1).values
        k = last.gather(1, m)
        ended = p.state.gather(1, m) < 0
        s_k = p.state.gather(1, k)
        b, e = p.t0.gather(1, k), p.t1.gather(1, k)
        len_k = torch.where(self.seg_of[s_k] >= 0, self.seg_len[self.seg_of[s_k].clamp(min=0)],
                            torch.zeros_like(b))
        frac = torch.where(torch.isfinite(e) & (e > b), (times - b) / (e - b),
                           torch.zeros_like(b)).clamp(0.0, 1.0)
        a0 = torch.where(k == 0, p.along0[:, None], torch.zeros_like(frac))
        still = (k == 0) & p.still0[:, None]
        a = torch.where(still, a0, a0 + frac * (len_k - a0))
        a = torch.where(ended | (times >= e), len_k, a)
        return self.position(s_k, a)

    def position(self, state: torch.Tensor, along: torch.Tensor) -> torch.Tensor:
        """Local x, y of an aircraft ``along`` metres into driving ``state`` (``[..., 2]``).

        A departure state (no segment) is its node.
        """
        seg = self.seg_of[state]
        known = seg >= 0
        s = seg.clamp(min=0)
        length = self.seg_len[s]
        a = torch.where(self.fwd[state], along, length - along).clamp(min=0.0)
        idx = (a / RESAMPLE_M).round().long().clamp(max=self.rs_n[s] - 1) + self.rs_ptr[s]
        node = self.node_xy[self.tables.head_node[state]]
        return torch.where(known[..., None], self.rs_xy[idx], node)


def _best_moves(tables: TaxiTables) -> tuple[torch.Tensor, torch.Tensor]:
    """The optimal move (first on ties) of every (destination row, state): next state
    and its drive seconds; none (at the destination, or no way on) is the extra dead
    state ``T``, which leads to itself at inf seconds."""
    n_dest, n_states = tables.n_destinations, tables.n_states
    nxt_out = torch.full((n_dest, n_states + 1), n_states, dtype=torch.int64)
    drive_out = torch.full((n_dest, n_states + 1), INF, dtype=torch.float64)
    states = torch.arange(n_states)
    nxt = tables.slots                                               # [T, K]
    drive = _drive(tables)
    for d in range(n_dest):
        idx = tables.flat_index(torch.full_like(nxt, d), nxt.clamp(min=0))
        total = torch.where(nxt >= 0, tables.slot_cost + tables.ctg[idx], torch.full(
            nxt.shape, INF))
        best = total.argmin(-1)
        ok = torch.isfinite(total.gather(1, best[:, None])[:, 0]) & (
            tables.head_node[states] != tables.dest_node[d])
        nxt_out[d, :n_states] = torch.where(ok, nxt.gather(1, best[:, None])[:, 0], n_states)
        drive_out[d, :n_states] = torch.where(ok, drive.gather(1, best[:, None])[:, 0], INF)
    return nxt_out, drive_out


def _drive(tables: TaxiTables) -> torch.Tensor:
    if tables.slot_drive_s is None:
        raise ValueError("the tables have no slot drive times; build them with build_tables.")
    return tables.slot_drive_s


@dataclass(frozen=True)
class Pool:
    """Traffic samples of one curriculum stage and their noise uniforms."""

    traffic: Traffic
    start_delay_s: torch.Tensor   # float64 [P, N] at the stage's mean
    factor: torch.Tensor          # float32 [P, N, S] speed factor per segment

    @classmethod
    def of(cls, traffic: Traffic, n_segments: int, start_delay_mean_s: float,
           speed_deviation: float, seed: int, samples: np.ndarray | None = None) -> Pool:
        """The samples with the noise of ``simulate.noise`` (seed ``seed``) at this level.

        ``samples``: the sample number each row's noise is drawn for (default ``0 .. P-1``;
        a part of a larger traffic passes its own numbers, so that its noise is the one
        every other method flies there).
        """
        from pipeline.config import NoiseConfig

        p, n = traffic.origin.shape
        numbers = np.arange(p) if samples is None else np.asarray(samples, np.int64)
        noise = draw_noise(NoiseConfig(start_delay_mean_s=start_delay_mean_s,
                                       speed_deviation=speed_deviation, seed=seed),
                           n_segments, np.repeat(numbers, n), np.tile(np.arange(n), p))
        return cls(traffic, torch.from_numpy(noise.start_delay_s.reshape(p, n)),
                   torch.from_numpy(noise.segment_factor.reshape(p, n, -1).astype(np.float32)))


class TrafficEnv(EnvBase):
    """``E`` traffic episodes of ``N`` aircraft (see the module doc)."""

    def __init__(self, world: World, pools: list[Pool], cfg: TrafficConfig, num_envs: int,
                 *, seed: int = 0, record: bool = False, legs_max: int = 400,
                 observe_all: bool = True):
        super().__init__(batch_size=torch.Size([num_envs]), device="cpu")
        self.world, self.pools, self.cfg = world, pools, cfg
        self.stage = 0
        self.record, self.observe_all = record, observe_all
        self.rng = torch.Generator().manual_seed(seed)
        n = pools[0].traffic.n_aircraft
        if any(p.traffic.n_aircraft != n for p in pools):
            raise ValueError("every pool needs the same number of aircraft per sample.")
        self.n_agents, self.n_max = n, world.tables.n_max
        e, k = num_envs, self.n_max
        self.n_actions = 2 * k + 1
        self.taus = torch.tensor(cfg.horizon_s, dtype=torch.float64)
        shape = (e, n)
        z = torch.zeros
        self.phase = torch.full(shape, DONE, dtype=torch.int64)
        self.state = z(shape, dtype=torch.int64)
        self.along = z(shape, dtype=torch.float64)
        self.speed = z(shape, dtype=torch.float64)
        self.t_next = torch.full(shape, INF, dtype=torch.float64)
        self.clock = z(e, dtype=torch.float64)
        self.dest = z(shape, dtype=torch.int64)
        self.dest_node = z(shape, dtype=torch.int64)
        self.sched = z(shape, dtype=torch.float64)
        self.ready = z(shape, dtype=torch.float64)
        self.role = z(shape, dtype=torch.int64)
        self.runway = torch.full(shape, len(world.refs), dtype=torch.int64)
        self.occ_lo = torch.full(shape, INF, dtype=torch.float64)   # runway use by aircraft
        self.occ_hi = torch.full(shape, -INF, dtype=torch.float64)
        self.held = z(shape, dtype=torch.float64)      # seconds held in a row
        self.moved = z(shape, dtype=torch.bool)
        self.holding_run = z(shape, dtype=torch.bool)
        self.terminated = z(shape, dtype=torch.bool)
        self.truncated = z(shape, dtype=torch.bool)
        self.in_loss = z((e, n, n), dtype=torch.bool)
        self.sample = z(e, dtype=torch.int64)
        self.episode_reward = z(shape, dtype=torch.float32)
        self.encounters = z(shape, dtype=torch.int64)
        self.stops = z(shape, dtype=torch.int64)
        self.decisions = z(shape, dtype=torch.int64)
        self.choices = z(shape, dtype=torch.int64)   # decisions with more than one allowed
        self.factor = torch.ones((e, n, world.graph.net.n_segments), dtype=torch.float32)
        self._obs = z((e, n, obs_size(k)), dtype=torch.float32)
        self._mask = z((e, n, self.n_actions), dtype=torch.bool)
        self._ctg = z(shape, dtype=torch.float64)
        # each aircraft's predicted path since its last decision (what the others see)
        self.p_state = torch.full((e, n, AHEAD), -1, dtype=torch.int64)
        self.p_t0 = torch.full((e, n, AHEAD), INF, dtype=torch.float64)
        self.p_t1 = torch.full((e, n, AHEAD), INF, dtype=torch.float64)
        self.p_along0 = z(shape, dtype=torch.float64)
        self.p_still0 = torch.ones(shape, dtype=torch.bool)
        self.legs_max = legs_max
        if world.sim.turn_delay_s > 0:
            raise UsageError(f"the traffic env does not model simulate.turn_delay_s "
                             f"({world.sim.turn_delay_s:g} s): its clock and the shield's claims "
                             "would run ahead of the trajectories; set simulate.turn_delay_s=0.")
        if cfg.shield not in ("off", "stretch", "chain", "book"):
            raise ValueError(f"traffic.shield is {cfg.shield!r}; use off, stretch, chain or "
                             "book.")
        self.shield = cfg.shield != "off"
        self._chain = cfg.shield in ("chain", "book")
        self._book = cfg.shield == "book"
        self.deadlocked = z(shape, dtype=torch.bool)   # removed from a wait cycle (shield)
        if self.shield:
            self._shield_init()
        if record:
            self.leg_state = torch.full((e, n, legs_max), -1, dtype=torch.int64)
            self.leg_wait = z((e, n, legs_max), dtype=torch.float64)
            self.leg_factor = torch.ones((e, n, legs_max), dtype=torch.float64)
            self.n_legs = z(shape, dtype=torch.int64)
            self.arrived_at = torch.full(shape, math.nan, dtype=torch.float64)
            self.last_t = z(shape, dtype=torch.float64)
        self._make_specs(e, n, k)

    # ------------------------------------------------------------------ specs and resets

    def _make_specs(self, e: int, n: int, k: int) -> None:
        agents = Composite(
            observation=Bounded(-1.0, 1.0, shape=(e, n, obs_size(k)), dtype=torch.float32),
            action_mask=Categorical(2, shape=(e, n, self.n_actions), dtype=torch.bool),
            global_obs=Unbounded(shape=(e, n, N_OWN + 1), dtype=torch.float32),
            deciding=Categorical(2, shape=(e, n, 1), dtype=torch.bool),
            episode_reward=Unbounded(shape=(e, n, 1), dtype=torch.float32),
            shape=(e, n))
        set_agent_specs(self, agents, self.n_actions)

    def set_stage(self, stage: int) -> None:
        """Draw the next episodes from pool ``stage`` (the curriculum)."""
        self.stage = int(stage)

    def _set_seed(self, seed: int | None) -> None:
        self.rng.manual_seed(int(seed or 0))

    def start_samples(self, which: torch.Tensor, samples: torch.Tensor) -> None:
        """Start the episodes ``which`` (bool [E]) on samples of the current pool."""
        pool, w = self.pools[self.stage], self.world
        tr = pool.traffic
        rows = torch.nonzero(which)[:, 0]
        if len(rows) == 0:
            return
        s = samples.long()
        origin = torch.from_numpy(tr.origin)[s]
        dest = torch.from_numpy(tr.destination)[s]
        ap = w.tables.airports[0]
        self.state[rows] = torch.from_numpy(ap.departure_state(origin.numpy()))
        self.dest_node[rows] = dest
        self.dest[rows] = w.dest_row[dest]
        sched = torch.from_numpy(tr.scheduled_s)[s].double()
        self.sched[rows] = sched
        self.ready[rows] = sched + pool.start_delay_s[s]
        self.phase[rows] = WAIT
        self.t_next[rows] = self.ready[rows]
        self.clock[rows] = 0.0
        self.along[rows] = 0.0
        self.speed[rows] = 0.0
        self.held[rows] = 0.0
        self.moved[rows] = False
        self.holding_run[rows] = False
        self.terminated[rows] = False
        self.truncated[rows] = False
        self.in_loss[rows] = False
        self.episode_reward[rows] = 0.0
        self.encounters[rows] = 0
        self.stops[rows] = 0
        self.decisions[rows] = 0
        self.choices[rows] = 0
        self.factor[rows] = pool.factor[s]
        self.sample[rows] = s
        self.p_state[rows] = -1
        self.p_state[rows, :, 0] = self.state[rows]
        self.p_t0[rows] = INF
        self.p_t1[rows] = INF
        self.p_t0[rows, :, 0] = -INF
        self.p_along0[rows] = 0.0
        self.p_still0[rows] = True
        nref = len(w.refs)
        if tr.role is not None and tr.runway is not None:
            role = torch.from_numpy(tr.role.astype(np.int64))[s]
            rwy = torch.from_numpy(tr.runway.astype(np.int64))[s]
            self.role[rows] = role
            self.runway[rows] = torch.where((role != 0) & (rwy >= 0), rwy,
                                            torch.full_like(rwy, nref))
            window = w.sim.final_approach_s + w.sim.landing_s
            arr = role == ARRIVAL
            ready = self.ready[rows]    # a late arrival lands late: its window moves with it
            self.occ_lo[rows] = torch.where(arr, ready - window, torch.full_like(ready, INF))
            self.occ_hi[rows] = torch.where(arr, ready, torch.full_like(ready, -INF))
        else:
            self.role[rows] = 0
            self.runway[rows] = nref
            self.occ_lo[rows] = INF
            self.occ_hi[rows] = -INF
        if self.record:
            self.leg_state[rows] = -1
            self.leg_wait[rows] = 0.0
            self.leg_factor[rows] = 1.0
            self.n_legs[rows] = 0
            self.arrived_at[rows] = math.nan
            self.last_t[rows] = sched
        self.deadlocked[rows] = False
        if self.shield:
            self._shield_start(rows)
        self._advance(rows)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        which = torch.ones(self.batch_size, dtype=torch.bool)
        if tensordict is not None and "_reset" in tensordict:
            which = tensordict["_reset"].reshape(self.batch_size)
        k = int(which.sum())
        if k:
            n_pool = self.pools[self.stage].traffic.n_samples
            self.start_samples(which, torch.randint(n_pool, (k,), generator=self.rng))
        return self._out(None)

    # ------------------------------------------------------------------------ stepping

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict[AGENTS, "action"].reshape(self.phase.shape)
        reward = self._act(action)
        live = torch.nonzero(~self._episode_done())[:, 0]
        reward[live] += self._advance(live)
        return self._out(reward)

    def _episode_done(self) -> torch.Tensor:
        return (self.terminated | self.truncated).all(dim=1)

    def _act(self, action: torch.Tensor) -> torch.Tensor:
        """Apply the deciding aircraft's actions; returns their immediate rewards."""
        w, cfg, k = self.world, self.cfg, self.n_max
        reward = torch.zeros(self.phase.shape, dtype=torch.float32)
        deciding = self.phase == DECIDE
        allowed = self._mask.gather(-1, action[..., None])[..., 0]
        action = torch.where(allowed, action, torch.full_like(action, 2 * k))
        if self.shield:
            action = self._shield_act(action, deciding)
        self.decisions += deciding.long()
        self.choices += (deciding & (self._mask.sum(-1) > 1)).long()
        hold = deciding & (action == 2 * k)
        move = deciding & ~hold
        weight = cfg.reward_time_per_min / 60.0
        if hold.any():
            new_stop = hold & self.moved & ~self.holding_run
            self.stops += new_stop.long()
            reward -= cfg.reward_stop * new_stop.float()
            self.phase[hold] = HOLD
            until = self.clock[:, None].expand_as(hold)[hold] + cfg.hold_s
            if self.shield:  # every move blocked until a known time: hold until then
                until = torch.maximum(until, self._blocked_until[hold])
                booked = self._booked[hold]  # a booked chain starts then, not later
                until = torch.where(booked > -INF, booked, until)
                self._booked[hold] = -INF
            self.t_next[hold] = until
            h_e, h_i = torch.nonzero(hold, as_tuple=True)
            st = self.state[h_e, h_i]
            seg = w.seg_of[st]
            at_end = torch.where(seg >= 0, w.seg_len[seg.clamp(min=0)],
                                 torch.zeros_like(self.clock[h_e]))
            self._remember(h_e, h_i, w.path(st, at_end, torch.zeros_like(at_end),
                                            self.dest[h_e, h_i], self.clock[h_e],
                                            until - self.clock[h_e]))
            self.held[hold] += until - self.clock[h_e]
            self.holding_run |= hold
        if move.any():
            idx = torch.nonzero(move)
            e, i = idx[:, 0], idx[:, 1]
            slot = (action[e, i] // 2).long()
            slow = (action[e, i] % 2) == 1
            st = self.state[e, i]
            nxt = w.tables.slots[st, slot]
            drive = _drive(w.tables)[st, slot]
            seg = w.seg_of[nxt]
            f_noise = self.factor[e, i, seg].double()
            f_slow = torch.where(slow, torch.full_like(drive, cfg.slow_fraction),
                                 torch.ones_like(drive))
            seconds = drive / (f_noise * f_slow)
            ctg_next = w.tables.ctg[w.tables.flat_index(self.dest[e, i], nxt)].double()
            reward[e, i] += (weight * (self._ctg[e, i] - ctg_next)).float()
            if self.record:
                leg = self.n_legs[e, i].clamp(max=self.legs_max - 1)
                self.leg_state[e, i, leg] = nxt
                self.leg_wait[e, i, leg] = self.clock[e] - self.last_t[e, i]
                self.leg_factor[e, i, leg] = (f_noise * f_slow)
                self.n_legs[e, i] += 1
            self.state[e, i] = nxt
            self.along[e, i] = 0.0
            self.speed[e, i] = w.seg_len[seg] / seconds.clamp(min=1e-9)
            self._remember(e, i, w.path(nxt, torch.zeros_like(seconds), self.speed[e, i],
                                        self.dest[e, i], self.clock[e]))
            self.t_next[e, i] = self.clock[e] + seconds
            self.phase[e, i] = MOVE
            self.moved[e, i] = True
            self.holding_run[e, i] = False
            self.held[e, i] = 0.0
        return reward

    def _remember(self, e: torch.Tensor, i: torch.Tensor, p: Path) -> None:
        """Keep the predicted paths of aircraft ``(e, i)`` (made when they decide)."""
        self.p_state[e, i], self.p_t0[e, i], self.p_t1[e, i] = p.state, p.t0, p.t1
        self.p_along0[e, i], self.p_still0[e, i] = p.along0, p.still0

    def _positions(self, rows: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Positions ``[R, N, 2]`` at times ``t`` [R] (``[R, S, N, 2]`` for ``t`` [R, S]),
        from each episode's clock, on the segments driven now."""
        extra = t.dim() - 1
        dt = (t - self.clock[rows].reshape(-1, *([1] * extra)))[..., None]
        state = self.state[rows].reshape(len(rows), *([1] * extra), -1)
        end = self.world.seg_len[self.world.seg_of[state].clamp(min=0)]
        moving = (self.phase[rows] == MOVE).reshape(state.shape)
        along = torch.where(moving, (self.along[rows].reshape(state.shape)
                                     + self.speed[rows].reshape(state.shape) * dt).minimum(end),
                            end)
        return self.world.position(state.expand_as(along), along)

    def _present(self, rows: torch.Tensor) -> torch.Tensor:
        """Ready and not arrived (the time counts)."""
        ph = self.phase[rows]
        return (ph == DECIDE) | (ph == MOVE) | (ph == HOLD)

    def _on_area(self, rows: torch.Tensor) -> torch.Tensor:
        """On the movement area: present and past the gate (an aircraft at its gate, not
        pushed back yet, is off it, as a planner's gate delay)."""
        return self._present(rows) & (self.moved[rows] | (self.role[rows] == ARRIVAL))

    def _advance(self, rows: torch.Tensor) -> torch.Tensor:
        """Move episodes ``rows`` to their next decision; returns the rewards meanwhile."""
        cfg, sim = self.cfg, self.world.sim
        weight = cfg.reward_time_per_min / 60.0
        n = self.n_agents
        other = ~torch.eye(n, dtype=torch.bool)
        out = torch.zeros((len(rows), n), dtype=torch.float32)
        at = torch.arange(len(rows))            # position of each pending episode in ``rows``
        while len(at):
            pending = rows[at]
            ph = self.phase[pending]
            timed = (ph == WAIT) | (ph == MOVE) | (ph == HOLD)
            clock = self.clock[pending]
            t_new = torch.where(timed, self.t_next[pending], torch.full_like(clock[:, None], INF)
                                ).min(dim=1).values
            open_ = ~(self.terminated[pending] | self.truncated[pending]) & (ph != WAIT)
            deadline = torch.where(open_, self.ready[pending] + cfg.max_taxi_s,
                                   torch.full_like(clock[:, None], INF)).min(dim=1).values
            t_new = torch.minimum(t_new, deadline)
            t_new = torch.where(torch.isfinite(t_new), t_new, clock)
            ready = self._present(pending)
            area = self._on_area(pending)
            pair = area[:, :, None] & area[:, None, :] & other
            # positions sampled from the clock to t_new, at most SEP_STEP_S apart: [R, S, N, 2]
            n_s = math.ceil(float((t_new - clock).max()) / SEP_STEP_S) + 1 if len(clock) else 1
            frac = torch.linspace(0.0, 1.0, max(n_s, 2), dtype=torch.float64)
            when = clock[:, None] + (t_new - clock)[:, None] * frac
            xy = self._positions(pending, when)
            within = (torch.cdist(xy, xy) < sim.separation_m) & pair[:, None]
            close, last = within.any(dim=1), within[:, -1]
            started = close & ~self.in_loss[pending]
            self.in_loss[pending] = last
            new_enc = started.sum(dim=2)
            self.encounters[pending] += new_enc
            dt = (t_new - clock)[:, None]
            r = -(weight * dt * ready.float()).float() - cfg.reward_loss * new_enc.float()
            moving = ph == MOVE
            self.along[pending] = torch.where(moving, self.along[pending] + self.speed[pending]
                                              * dt, self.along[pending])
            self.clock[pending] = t_new
            fire = timed & (self.t_next[pending] <= t_new[:, None] + 1e-9)
            r += self._fire(pending, fire)
            trunc = (~(self.terminated[pending] | self.truncated[pending]) & (self.phase[pending]
                     != WAIT) & (t_new[:, None] >= self.ready[pending] + cfg.max_taxi_s - 1e-9))
            if trunc.any():
                r -= (weight * self._ctg[pending] * trunc).float()
                sub_e, sub_i = torch.nonzero(trunc, as_tuple=True)
                if self.shield:
                    for e_, i_ in zip(pending[sub_e].tolist(), sub_i.tolist(), strict=True):
                        self._release(e_, i_, self._recorded_end(e_, i_))
                self.truncated[pending[sub_e], sub_i] = True
                self.phase[pending[sub_e], sub_i] = DONE
                self.t_next[pending[sub_e], sub_i] = INF
            out[at] += r
            deciding = (self.phase[pending] == DECIDE).any(dim=1)
            over = (self.terminated[pending] | self.truncated[pending]).all(dim=1)
            at = at[~deciding & ~over]
        self._observe(rows)
        self.episode_reward[rows] += out
        return out

    def _fire(self, rows: torch.Tensor, fire: torch.Tensor) -> torch.Tensor:
        """The events at the episodes' new clocks: starts, segment ends, hold ends."""
        w, cfg = self.world, self.cfg
        r = torch.zeros(fire.shape, dtype=torch.float32)
        if not fire.any():
            return r
        sub_e, sub_i = torch.nonzero(fire, as_tuple=True)
        e = rows[sub_e]
        ph = self.phase[e, sub_i]
        now = self.clock[e]
        self.t_next[e, sub_i] = INF
        arrived = (ph == MOVE) & (w.tables.head_node[self.state[e, sub_i]]
                                  == self.dest_node[e, sub_i])
        self.phase[e, sub_i] = torch.where(arrived, torch.full_like(ph, DONE),
                                           torch.full_like(ph, DECIDE))
        if self.record:
            done_move = ph == MOVE
            self.last_t[e[done_move], sub_i[done_move]] = now[done_move]
            self.arrived_at[e[arrived], sub_i[arrived]] = now[arrived]
        a_e, a_i = e[arrived], sub_i[arrived]
        self.terminated[a_e, a_i] = True
        r[sub_e[arrived], sub_i[arrived]] += cfg.reward_arrival
        dep = self.role[a_e, a_i] == DEPARTURE
        self.occ_lo[a_e[dep], a_i[dep]] = now[arrived][dep]
        self.occ_hi[a_e[dep], a_i[dep]] = now[arrived][dep] + w.sim.takeoff_s
        return r

    # ---------------------------------------------------------------------- observation

    def _observe(self, rows: torch.Tensor) -> None:
        """Observation and action mask of episodes ``rows`` (see the module doc).

        Every aircraft of the episodes is observed when ``observe_all`` (training: the
        critic reads every step); otherwise only the deciding ones (flying).
        """
        if len(rows) == 0:
            return
        w, cfg, sim = self.world, self.cfg, self.world.sim
        tb = w.tables
        k, n = self.n_max, self.n_agents
        state, dest, ph = self.state[rows], self.dest[rows], self.phase[rows]
        seg_all = w.seg_of[state]
        len_all = torch.where(seg_all >= 0, w.seg_len[seg_all.clamp(min=0)],
                              torch.zeros_like(self.along[rows]))
        taus = self.taus
        when = self.clock[rows][:, None, None] + taus                 # [R, 1, T]
        cached = Path(self.p_state[rows].reshape(-1, AHEAD), self.p_t0[rows].reshape(-1, AHEAD),
                      self.p_t1[rows].reshape(-1, AHEAD), self.p_along0[rows].reshape(-1),
                      self.p_still0[rows].reshape(-1))
        others = w.at(cached, when.expand(len(rows), n, len(taus)).reshape(-1, len(taus))
                      ).reshape(len(rows), n, len(taus), 2)           # [R, N, T, 2]
        area = self._on_area(rows)
        pick = torch.ones_like(ph, dtype=torch.bool) if self.observe_all else ph == DECIDE
        self._mask[rows] = False
        self._mask[rows, :, 2 * k] = True
        r, i = torch.nonzero(pick, as_tuple=True)                     # the observed pairs
        if len(r) == 0:
            return
        st, de = state[r, i], dest[r, i]
        base, valid = observe_slots(tb, st, de)                       # [P, K]
        nxt = tb.slots[st]
        cost = tb.slot_cost[st].double()
        ctg_next = tb.ctg[tb.flat_index(de[:, None], nxt.clamp(min=0))].double()
        total = torch.where(valid, cost + ctg_next, torch.full_like(cost, INF))
        e_abs = rows[r]
        self._ctg[e_abs, i] = torch.where(valid.any(-1), total.min(-1).values,
                                          torch.zeros_like(total[:, 0]))
        sep = sim.separation_m
        theirs = others[r]                                            # [P, Nj, T, 2]
        ok = area[r] & (torch.arange(n)[None, :] != i[:, None])       # [P, Nj]
        near_t = taus <= NEAR_S

        def nearest(mine: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            # mine [P, (K,) T, 2] -> near and far approach to anyone on the area
            extra = mine.dim() - 3
            th = theirs.permute(0, 2, 1, 3).reshape(len(r), *([1] * extra), len(taus), n, 2)
            okx = ok.reshape(len(r), *([1] * extra), 1, n)
            dist = (mine[..., None, :] - th).norm(dim=-1)
            dist = torch.where(okx, dist, torch.full_like(dist, INF)).amin(-1)
            near_d = dist[..., near_t].amin(-1)
            return ((near_d / sep).clamp(max=2.0) / 2.0,
                    (dist.amin(-1) / sep).clamp(max=2.0) / 2.0)

        drive = _drive(tb)[st]                                        # [P, K]
        length = w.seg_len[w.seg_of[nxt.clamp(min=0)].clamp(min=0)]
        v = length / drive.clamp(min=1e-9)
        # own options in one batch: every slot going, every slot slow, standing here
        p_n, n_t = len(r), len(taus)
        now = self.clock[e_abs]
        c = nxt.clamp(min=0).reshape(-1)
        de_k = de[:, None].expand_as(nxt).reshape(-1)
        zero_k = torch.zeros_like(c, dtype=torch.float64)
        now_k = now.repeat_interleave(k)
        speed = torch.cat([v.reshape(-1), v.reshape(-1) * cfg.slow_fraction,
                           torch.zeros_like(now)])
        paths = w.path(torch.cat([c, c, st]), torch.cat([zero_k, zero_k, len_all[r, i]]), speed,
                       torch.cat([de_k, de_k, de]), torch.cat([now_k, now_k, now]))
        times = now[:, None] + taus
        pos = w.at(paths, torch.cat([times.repeat_interleave(k, 0)] * 2 + [times]))
        pos_go = pos[:p_n * k].reshape(p_n, k, n_t, 2)
        pos_slow = pos[p_n * k:2 * p_n * k].reshape(p_n, k, n_t, 2)
        here = pos[2 * p_n * k:]                                      # [P, T, 2]
        feats = []
        for pos in (pos_go, pos_slow):
            for f in nearest(pos):
                feats.append(torch.where(valid, f, torch.zeros_like(f)))
        hold_near, hold_far = nearest(here)
        crowd = (((here[:, None, 0] - theirs[:, :, 0]).norm(dim=-1) < 2 * sep) & ok).sum(-1)
        runway_block = self._runway_blocked(rows, r, i, nxt, drive)
        node = tb.head_node[st]
        at_gate = w.seg_of[st] < 0
        may_hold = torch.where(at_gate, self.role[e_abs, i] != ARRIVAL, w.wait_ok[node])
        own = torch.stack([hold_near, hold_far, may_hold.double(),
                           (self.held[e_abs, i] / 60.0).clamp(max=1.0),
                           ((self.clock[e_abs] - self.ready[e_abs, i]) / 600.0).clamp(0.0, 1.0),
                           (crowd.double() / 4.0).clamp(max=1.0)], dim=-1)
        obs = torch.cat([base.double(), *feats, (runway_block & valid).double(), own], -1)
        self._obs[e_abs, i] = obs.float()
        deciding = ph[r, i] == DECIDE
        moves = (valid & ~runway_block)[..., None].expand(len(r), k, 2).reshape(len(r), 2 * k)
        mask = torch.cat([moves, may_hold[:, None]], -1) & deciding[:, None]
        mask[:, 2 * k] |= ~mask.any(-1)                               # nothing else: hold
        self._mask[e_abs, i] = mask
        if self.shield:
            self._shield_mask(e_abs[deciding], i[deciding])

    def _runway_blocked(self, rows: torch.Tensor, r: torch.Tensor, i: torch.Tensor,
                        nxt: torch.Tensor, drive: torch.Tensor) -> torch.Tensor:
        """[P, K]: the move of aircraft ``i`` of episode ``rows[r]`` enters a runway area
        occupied by another within its look-ahead (see the module doc)."""
        w, cfg, sim = self.world, self.cfg, self.world.sim
        n = self.n_agents
        if len(w.refs) == 0:
            return torch.zeros(nxt.shape, dtype=torch.bool)
        e = rows[r]
        seg_c = w.seg_of[nxt.clamp(min=0)].clamp(min=0)              # [P, K]
        seg_all = w.seg_of[self.state[e]]                             # [P, Nj]
        seg_me = w.seg_of[self.state[e, i]]                           # [P]
        final = (w.tables.head_node[nxt.clamp(min=0)] == self.dest_node[e, i][:, None]) & (
            self.role[e, i] == DEPARTURE)[:, None]
        horizon = drive + cfg.runway_lookahead_s + torch.where(
            final, torch.full_like(drive, sim.takeoff_s), torch.zeros_like(drive))
        lo = self.clock[e][:, None]
        hi = lo + horizon                                             # [P, K]
        rwy_j = self.runway[e]                                        # [P, Nj]
        not_me = torch.arange(n)[None, :] != i[:, None]               # [P, Nj]
        blk = w.blocked[rwy_j[:, None, :], seg_c[..., None]]          # [P, K, Nj]
        inside = w.blocked[rwy_j, seg_me.clamp(min=0)[:, None]] & (seg_me >= 0)[:, None]
        # an arrival at its exit is on its runway: it vacates whatever lands next
        exiting = (self.role[e, i] == ARRIVAL) & (seg_me < 0)
        inside |= exiting[:, None] & (rwy_j == self.runway[e, i][:, None])
        overlap = (self.occ_lo[e][:, None, :] < hi[..., None]) & (
            self.occ_hi[e][:, None, :] > lo[..., None])
        hit = (blk & overlap & (not_me & ~inside)[:, None, :]).any(-1)
        # a departure's line-up: nobody else inside its runway's area
        mine = self.runway[e, i]                                      # [P]
        others_inside = (w.blocked[mine[:, None], seg_all.clamp(min=0)] & (seg_all >= 0)
                         & self._on_area(e) & not_me).any(-1)
        return hit | (final & others_inside[:, None])

    # --------------------------------------------------------------------------- the shield

    def _shield_init(self) -> None:
        w = self.world
        tb = w.tables
        table = ZoneTable(w.zones)
        self._pieces, self._frac = table.state_pieces, table.state_frac
        self._np_slots = tb.slots.numpy()
        self._np_drive = _drive(tb).numpy()
        self._np_head = tb.head_node.numpy()
        self._np_seg = w.seg_of.numpy()
        self._np_wait = w.wait_ok.numpy()
        self._np_next = w.best_next.numpy()
        self._np_best = w.best_drive.numpy()
        self._np_factor = self.factor.numpy()   # a view: the episodes' noise as they start
        e, n = self.phase.shape
        self.claims: list[Claims | None] = [None] * e
        self._ops: list[Any] = [None] * e
        self._left: list[list[list[int]]] = [[[] for _ in range(n)] for _ in range(e)]
        # no move of the aircraft's is free before this (its forced hold lasts until then)
        self._blocked_until = torch.full((e, n), -INF, dtype=torch.float64)
        # book: the time its booked chain starts (it holds exactly until then)
        self._booked = torch.full((e, n), -INF, dtype=torch.float64)
        # per deciding aircraft, per allowed move: (states, occupancy, when it goes)
        self._options: dict[tuple[int, int], dict[int, tuple[list[int], Any, float]]] = {}
        self._stuck: list[dict[int, list[list[Any]]]] = [{} for _ in range(e)]
        self._in_air: list[set[int]] = [set() for _ in range(e)]  # arrivals held in the air
        # arrivals that have vacated their runway (RunwayOps.clears on a committed move)
        self._cleared: list[set[int]] = [set() for _ in range(e)]
        # the chains of each aircraft's moves from the node it stands at
        self._made: dict[tuple[int, int], tuple[int, dict[int, list[tuple[list[int], Any]]]]] = {}

    def _shield_start(self, rows: torch.Tensor) -> None:
        """New episodes' claims: the arrivals' landing windows (as the reactive layer's)."""
        w, tr = self.world, self.pools[self.stage].traffic
        for e in rows.tolist():
            s = int(self.sample[e])
            ops = tr.ops(w.zones, s, w.sim)
            if ops is not None:  # a late arrival lands late: its window moves with it
                ops = replace(ops, scheduled_s=self.ready[e].numpy().copy())
            claims = Claims(w.zones, self.n_agents)
            if ops is not None:
                add_landings(claims, ops)
            self.claims[e], self._ops[e] = claims, ops
            self._left[e] = [[] for _ in range(self.n_agents)]
            self._stuck[e] = {}
            self._in_air[e] = set()
            self._cleared[e] = set()
            self._blocked_until[e] = -INF
            self._booked[e] = -INF
            for table in (self._options, self._made):
                for key in [key for key in table if key[0] == e]:
                    del table[key]

    def _chains(self, e: int, i: int, slot: int, slow: bool) -> list[tuple[list[int], Any]]:
        """What a move may commit: the slot's state (at go or slow speed), then the optimal
        route at go speed to the next node where waiting is allowed (or the destination),
        under the aircraft's noise; with ``traffic.shield: chain`` also that driven on
        through each next waiting point to the destination. Each as (states, occupancy),
        shortest first."""
        st = int(self.state[e, i])
        d, goal = int(self.dest[e, i]), int(self.dest_node[e, i])
        fac = self._np_factor[e, i]
        f_slow = self.cfg.slow_fraction if slow else 1.0
        cur = int(self._np_slots[st, slot])
        states = [cur]
        durs = [float(self._np_drive[st, slot] / (np.float64(fac[self._np_seg[cur]]) * f_slow))]
        dead = self._np_next.shape[1] - 1
        ends = []
        while self._np_head[cur] != goal and len(states) < self.legs_max:
            if self._np_wait[self._np_head[cur]]:
                ends.append(len(states))
                if not self._chain:
                    break
            nxt = int(self._np_next[d, cur])
            if nxt == dead:
                break
            durs.append(float(self._np_best[d, cur] / np.float64(fac[self._np_seg[nxt]])))
            states.append(nxt)
            cur = nxt
        if not ends or ends[-1] != len(states):
            ends.append(len(states))
        ops = self._ops[e]
        vacate = 0 if ops is None or i in self._cleared[e] else ops.vacating(i, states)
        out = []
        for m in ends:
            final = bool(self._np_head[states[m - 1]] == goal)
            after = ops.final_hold(i) if final and ops is not None else None
            out.append((states[:m], make_stretch(self._pieces, self._frac, states[:m], durs[:m],
                                                 [0.0] * m, 0, final, after, vacate=vacate)))
        return out

    def _slot_of(self, state: int, nxt: int) -> int:
        return int(np.flatnonzero(self._np_slots[state] == nxt)[0])

    def _shield_mask(self, es: torch.Tensor, is_: torch.Tensor) -> None:
        """The deciding aircraft's masks through the claims: inside a committed stretch (or
        chain) its next leg; at a stretch's start only the moves with a free one now."""
        k = self.n_max
        for e, i in zip(es.tolist(), is_.tolist(), strict=True):
            row = self._mask[e, i]
            left = self._left[e][i]
            if left:
                row[:] = False
                row[2 * self._slot_of(int(self.state[e, i]), left[0])] = True  # at go speed
                continue
            claims, now = self.claims[e], float(self.clock[e])
            assert claims is not None
            if self._landing_wait(e, i, now):
                row[:] = False
                row[2 * k] = True
                continue
            options: dict[int, tuple[list[int], Any, float]] = {}
            # an arrival still at its exit books a later start only once held in the air
            may_book = self._book and (i in self._in_air[e] or bool(self.moved[e, i])
                                       or int(self.role[e, i]) != ARRIVAL)
            blocked: list[Any] = []
            free_at: list[float] = []
            stuck = True
            here = int(self.state[e, i])
            cache = self._made.get((e, i))
            if cache is None or cache[0] != here:  # standing here: the same stretches
                cache = self._made[(e, i)] = (here, {})
            for a in torch.nonzero(row[:2 * k])[:, 0].tolist():
                if a not in cache[1]:
                    cache[1][a] = self._chains(e, i, a // 2, a % 2 == 1)
                chains = cache[1][a]
                if self._book and a % 2 == 0:  # the whole chain, from when it is free
                    whole = claims.earliest(i, chains[-1][1], now)
                    if whole < INF and (may_book or whole <= now):
                        options[a] = (*chains[-1], max(whole, now))
                        continue
                times = [claims.earliest(i, st, now) for _, st in chains]
                free = [m for m, t in enumerate(times) if t <= now]
                if free:
                    options[a] = (*chains[free[-1]], now)   # as far as it is free
                    continue
                row[a] = False
                free_at.extend(times)
                if min(times) < INF:
                    stuck = False
                blocked.append([st for _, st in chains])
            self._options[(e, i)] = options
            self._blocked_until[e, i] = -INF if options else min(
                (t for t in free_at if t < INF), default=-INF)
            if options:
                self._stuck[e].pop(i, None)
                continue
            row[2 * k] = True   # nothing free: hold (at an arrival's exit: held in the air)
            self._hold_landing(e, i, now)
            if stuck and blocked:
                self._stuck[e][i] = blocked
                self._find_cycles(e, i, now)
            else:
                self._stuck[e].pop(i, None)

    def _hold_landing(self, e: int, i: int, now: float) -> None:
        """An arrival held at its exit lands later: its runway is claimed open-ended from
        the end of what others committed on it (at the earliest its window's start), until
        it leaves the exit (its first commit cuts the claim), and it holds at least until
        a window after that (:meth:`~pipeline.traffic.reactive.Claims.hold_landing`)."""
        ops = self._ops[e]
        if (ops is None or int(self.role[e, i]) != ARRIVAL or bool(self.moved[e, i])
                or ops.start_hold(i) is None):
            return
        self._in_air[e].add(i)
        self._landing_wait(e, i, now)

    def _landing_wait(self, e: int, i: int, now: float) -> bool:
        """Whether arrival i, held in the air, may not land yet; if so it holds until it
        may (or, while another aircraft waits on its runway, asks again later)."""
        claims, ops = self.claims[e], self._ops[e]
        if i not in self._in_air[e] or claims is None or ops is None:
            return False
        held = ops.start_hold(i)
        assert held is not None  # an arrival
        leave = claims.hold_landing(i, held[0], held[1], now)
        if leave <= now:
            return False
        if leave == INF:  # someone waits on its runway: nothing is claimed, ask again
            leave = now + self.cfg.hold_s
        self._blocked_until[e, i] = max(float(self._blocked_until[e, i]), leave)
        return True

    def _find_cycles(self, e: int, i: int, now: float) -> None:
        """Remove the aircraft of a cycle of waits on each other's open-ended claims (as the
        reactive layer does): each one's every move is blocked by the next one's."""
        claims = self.claims[e]
        assert claims is not None

        def blockers(h: int) -> set[int]:
            # still stuck (no chain of any move ever free), waiting on the open-ended claims
            # on the shortest chain of each move
            options = self._stuck[e].get(h)
            if not options or any(claims.earliest(h, st, now) < INF for chains in options
                                  for st in chains):
                return set()
            return set().union(*(claims.blockers(h, chains[0].pieces) for chains in options))

        for group in wait_cycles(i, lambda h: [o for o in blockers(h) if o in self._stuck[e]]):
            for c in sorted(group):
                self._release(e, c, now)
                self.deadlocked[e, c] = True
                self.truncated[e, c] = True
                self.phase[e, c] = DONE
                self.t_next[e, c] = INF
                self._mask[e, c] = False
                self._mask[e, c, 2 * self.n_max] = True

    def _recorded_end(self, e: int, i: int) -> float:
        """Until when a truncated aircraft's trajectory still occupies the area: the end of
        the leg it drives (recorded whole), plus its take-off roll if that leg lines it up;
        now if it stands."""
        if int(self.phase[e, i]) != MOVE:
            return float(self.clock[e])
        end = float(self.t_next[e, i])
        lines_up = (int(self.role[e, i]) == DEPARTURE
                    and int(self._np_head[int(self.state[e, i])]) == int(self.dest_node[e, i]))
        return end + self.world.sim.takeoff_s if lines_up else end

    def _release(self, e: int, i: int, now: float) -> None:
        claims = self.claims[e]
        if claims is not None:
            claims.release(i, now + EPS)
        self._stuck[e].pop(i, None)
        self._left[e][i] = []

    def _shield_act(self, action: torch.Tensor, deciding: torch.Tensor) -> torch.Tensor:
        """Commit the stretches the deciding aircraft start, in aircraft order (one that
        another's commit at the same instant blocked holds instead); inside a stretch, its
        next leg."""
        k = self.n_max
        action = action.clone()
        for e, i in torch.nonzero(deciding).tolist():
            left = self._left[e][i]
            if left:
                action[e, i] = 2 * self._slot_of(int(self.state[e, i]), left.pop(0))
                continue
            a = int(action[e, i])
            option = self._options.pop((e, i), {}).get(a)
            if a == 2 * k or option is None:
                action[e, i] = 2 * k
                continue
            claims, now = self.claims[e], float(self.clock[e])
            assert claims is not None
            states, stretch, go = option
            if claims.earliest(i, stretch, go, present=now) > go:
                action[e, i] = 2 * k  # another's commit at this instant took it
                self._hold_landing(e, i, now)
                continue
            claims.commit(i, stretch, go)
            ops = self._ops[e]
            if ops is not None and ops.clears(i, states):
                self._cleared[e].add(i)
            self._stuck[e].pop(i, None)
            if go > now:  # booked: hold until it starts, then drive all of it
                self._left[e][i] = list(states)
                self._booked[e, i] = go
                action[e, i] = 2 * k
                continue
            self._left[e][i] = states[1:]
        return action

    def _out(self, reward: torch.Tensor | None) -> TensorDictBase:
        done = self.terminated | self.truncated
        own = self._obs[..., -N_OWN:]
        present = self._present(torch.arange(self.batch_size[0])).float()[..., None]
        mean = (own * present).sum(1, keepdim=True) / present.sum(1, keepdim=True).clamp(min=1)
        share = present.mean(1, keepdim=True)
        glob = torch.cat([mean, share], -1).expand(*self.phase.shape, N_OWN + 1)
        mask = self._mask.clone()
        forced = ~(self.phase == DECIDE)
        mask[forced] = False
        mask[..., 2 * self.n_max] |= forced
        fields = {"observation": self._obs.clone(), "action_mask": mask,
                  "global_obs": glob.clone(),
                  "deciding": (self.phase == DECIDE)[..., None].clone(),
                  "episode_reward": self.episode_reward[..., None].clone(),
                  "done": done[..., None].clone(),
                  "terminated": self.terminated[..., None].clone(),
                  "truncated": self.truncated[..., None].clone()}
        if reward is not None:
            fields["reward"] = reward[..., None]
        agents = TensorDict(fields, batch_size=(*self.batch_size, self.n_agents))
        all_done = done.all(dim=1, keepdim=True)
        return TensorDict({AGENTS: agents, "done": all_done,
                           "terminated": self.terminated.all(dim=1, keepdim=True),
                           "truncated": all_done & ~self.terminated.all(dim=1, keepdim=True)},
                          batch_size=self.batch_size)

    # ------------------------------------------------------------------------ the record

    def trajectories(self, e: int, sample: int) -> Trajectories:
        """What episode ``e`` flew, as trajectories (``record=True``)."""
        if not self.record:
            raise ValueError("TrafficEnv(record=True) keeps the flown legs.")
        tr = self.pools[self.stage].traffic
        n = self.n_agents
        routes, waits, factors = [], [], []
        for i in range(n):
            m = int(self.n_legs[e, i])
            routes.append(self.leg_state[e, i, :m].numpy().copy())
            waits.append(self.leg_wait[e, i, :m].numpy().copy())
            factors.append(self.leg_factor[e, i, :m].numpy().copy())
        return build_trajectories(self.world.graph, routes, tr.scheduled_s[sample],
                                  self.world.sim, waits=waits, sample=np.full(n, sample),
                                  origins=tr.origin[sample], speed_factors=factors)
