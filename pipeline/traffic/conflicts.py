"""Conflicts between time-stamped trajectories (docs/design.md §8), vectorised.

Separation ``d = simulate.separation_m`` (default 60 m). Three types:

``node``
    Each aircraft *holds* every node it visits from the moment it arrives
    until it is ``d`` metres along its next segment, i.e. for
    ``[t_arrive, t_leave + d / v_next]`` (waiting included). Its origin is
    held from its start, its destination for ``d / v_last`` after arrival
    (``after_arrival="vacate"``: it leaves the movement area) or to the end
    of time (``"stay"``, the study's "arrived aircraft stay put"). Two
    aircraft whose holds of one node overlap are in conflict: one reached the
    node while the other was less than ``d`` beyond it (the separation time
    at a node is ``d`` over the speed of the aircraft leaving it). Time: the
    start of the overlap.
``head_on``
    Two aircraft on one segment in opposite directions at overlapping times.
    Time and place: where they meet.
``closing``
    Two aircraft on one segment in the same direction, the follower entering
    at least ``d`` behind the leader (closer is a ``node`` conflict at the
    entry node) and the gap shrinking below ``d`` before the leader leaves
    (faster follower; overtaking included). Time and place: where the gap
    reaches ``d``, at the follower's position.

Pairs of intervals that overlap are found per (sample, node) and per
(sample, segment) by sorting and ``searchsorted``, not by all pairs per time
step. Touching intervals (one ends when the other starts) are no conflict.
Not modelled: aircraft near a node on other segments than the one leaving
it (short segments), and geometric crossings of segments that share no node.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from pipeline.config import SimulateConfig
from pipeline.cost_model import StateGraph
from pipeline.geo import local_xy
from pipeline.traffic.trajectory import Polylines, Trajectories

CONFLICT_TYPES = ("node", "head_on", "closing")
FAR_S = 1e12  # "to the end of time" for holds that never end


@dataclass(frozen=True)
class NodeHolds:
    """When each aircraft holds each node it visits (see module doc)."""

    aircraft: np.ndarray
    node: np.ndarray
    t0: np.ndarray
    t1: np.ndarray


def node_holds(traj: Trajectories, sim: SimulateConfig) -> NodeHolds:
    """Every node hold of every aircraft: one per leg (its tail) plus the destination."""
    d = sim.separation_m
    moved = np.flatnonzero(traj.moved)  # an aircraft that never moved holds nothing
    first = np.zeros(len(traj.state), bool)
    first[traj.first_leg[moved]] = True
    prev_exit = np.concatenate([[0.0], traj.t_exit[:-1]])
    # the tail hold starts at arrival there, or at the start for an origin (gate delay excluded)
    t0 = np.where(first, traj.t_enter, prev_exit)
    t1 = traj.t_enter + d / traj.speed_m_s
    last = (traj.first_leg + traj.n_legs - 1)[moved]
    arr = traj.t_exit[last]
    end = (np.full(len(moved), FAR_S) if sim.after_arrival == "stay"
           else arr + d / traj.speed_m_s[last])
    return NodeHolds(
        aircraft=np.concatenate([traj.leg_aircraft, moved]),
        node=np.concatenate([traj.tail, traj.destination[moved]]),
        t0=np.concatenate([t0, arr]), t1=np.concatenate([t1, end]))


def overlapping_pairs(key: np.ndarray, t0: np.ndarray, t1: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(i, j)`` with equal ``key`` and open intervals ``(t0, t1)`` overlapping.

    Sort by (key, t0); in an overlapping pair the later-starting interval
    starts inside the other, so for each ``i`` the partners are the next
    rows of its key starting before ``t1[i]`` (one ``searchsorted``).

    >>> i, j = overlapping_pairs(np.array([0, 0, 0, 1]), np.array([0., 5, 1, 2]),
    ...                          np.array([2., 6, 3, 9]))
    >>> sorted(zip(i.tolist(), j.tolist()))
    [(0, 2)]
    """
    n = len(key)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    order = np.lexsort((t0, key))
    k, a0, a1 = key[order], t0[order], np.minimum(t1[order], FAR_S)
    rank = np.concatenate([[0], np.cumsum(k[1:] != k[:-1])])
    base = float(min(a0.min(), 0.0))
    span = float(a1.max() - base) + 1.0
    composite = rank * span + (a0 - base)
    group_end = np.searchsorted(rank, rank, side="right")
    stop = np.searchsorted(composite, rank * span + (a1 - base), side="left")
    stop = np.minimum(stop, group_end)
    count = np.maximum(stop - np.arange(n) - 1, 0)
    i = np.repeat(np.arange(n), count)
    j = i + 1 + (np.arange(len(i)) - np.repeat(np.cumsum(count) - count, count))
    # composite rounding can admit a touching pair; keep strict overlaps only
    keep = (a0[j] < a1[i]) & (a0[i] < a1[j])
    return order[i[keep]], order[j[keep]]


def detect_conflicts(graph: StateGraph, traj: Trajectories, sim: SimulateConfig | None = None,
                     *, locate: bool = True) -> pd.DataFrame:
    """All conflicts between aircraft of the same sample.

    Parameters
    ----------
    graph
        The state graph of the trajectories.
    traj
        Trajectories of one or many samples.
    sim
        ``simulate`` section (``separation_m``, ``after_arrival``).
    locate
        Add ``x_m, y_m, lon, lat`` of each conflict (polyline interpolation;
        off for the large experiment).

    Returns
    -------
    DataFrame
        One row per conflict: ``sample, type, time_s, aircraft_a, aircraft_b,
        node_id`` (nullable Int64: NA on a segment; OSM-derived ids may be negative),
        ``segment_id`` (-1 at a node),
        ``fraction`` (0 at u, 1 at v), and the location columns when asked.
        ``aircraft_a`` is the one that was there first (leader).
    """
    sim = sim or SimulateConfig()
    frames = [_node_conflicts(graph, traj, sim), *_segment_conflicts(graph, traj, sim)]
    out = pd.concat(frames, ignore_index=True)
    out = out.sort_values(["sample", "time_s", "type", "aircraft_a", "aircraft_b"],
                          kind="stable").reset_index(drop=True)
    if locate:
        out = _locate(graph, out)
    return out


def _node_conflicts(graph: StateGraph, traj: Trajectories, sim: SimulateConfig
                    ) -> pd.DataFrame:
    holds = node_holds(traj, sim)
    key = traj.sample[holds.aircraft] * graph.net.n_nodes + holds.node
    i, j = overlapping_pairs(key, holds.t0, holds.t1)
    a, b = holds.aircraft[i], holds.aircraft[j]
    keep = a != b
    i, j, a, b = i[keep], j[keep], a[keep], b[keep]
    lead_first = holds.t0[i] <= holds.t0[j]
    return _frame(traj.sample[a], "node", np.maximum(holds.t0[i], holds.t0[j]),
                  np.where(lead_first, a, b), np.where(lead_first, b, a),
                  graph.net.node_ids[holds.node[i]], np.full(len(i), -1), np.zeros(len(i)))


def _segment_conflicts(graph: StateGraph, traj: Trajectories, sim: SimulateConfig
                       ) -> tuple[pd.DataFrame, pd.DataFrame]:
    key = traj.sample[traj.leg_aircraft] * graph.net.n_segments + traj.segment
    i, j = overlapping_pairs(key, traj.t_enter, traj.t_exit)
    keep = traj.leg_aircraft[i] != traj.leg_aircraft[j]
    i, j = i[keep], j[keep]
    same = traj.forward[i] == traj.forward[j]
    return _head_on(traj, i[~same], j[~same]), _closing(traj, i[same], j[same], sim)


def _head_on(traj: Trajectories, i: np.ndarray, j: np.ndarray) -> pd.DataFrame:
    # positions along the segment from u: x(t) = v (t - t_in) forward, L - v (t - t_in) back
    length = traj.length_m[i]
    fi = np.where(traj.forward[i], i, j)  # the leg driven u -> v
    bj = np.where(traj.forward[i], j, i)
    vf, vb = traj.speed_m_s[fi], traj.speed_m_s[bj]
    t_meet = (length + vf * traj.t_enter[fi] + vb * traj.t_enter[bj]) / (vf + vb)
    frac = np.where(length > 0, vf * (t_meet - traj.t_enter[fi]) / np.maximum(length, 1e-12),
                    0.5)
    lead_first = traj.t_enter[i] <= traj.t_enter[j]
    a = np.where(lead_first, traj.leg_aircraft[i], traj.leg_aircraft[j])
    b = np.where(lead_first, traj.leg_aircraft[j], traj.leg_aircraft[i])
    return _frame(traj.sample[a], "head_on", t_meet, a, b, None, traj.segment[i], frac)


def _closing(traj: Trajectories, i: np.ndarray, j: np.ndarray, sim: SimulateConfig
             ) -> pd.DataFrame:
    d = sim.separation_m
    lead_first = traj.t_enter[i] <= traj.t_enter[j]
    lead, foll = np.where(lead_first, i, j), np.where(lead_first, j, i)
    t_l, t_f = traj.t_enter[lead], traj.t_enter[foll]
    v_l, v_f = traj.speed_m_s[lead], traj.speed_m_s[foll]
    gap_start = v_l * (t_f - t_l)
    t_end = np.minimum(traj.t_exit[lead], traj.t_exit[foll])
    gap_end = np.minimum(v_l * (t_end - t_l), traj.length_m[lead]) - v_f * (t_end - t_f)
    hit = (gap_start >= d) & (gap_end < d) & (v_f > v_l)
    lead, foll = lead[hit], foll[hit]
    t_l, t_f, v_l, v_f = t_l[hit], t_f[hit], v_l[hit], v_f[hit]
    t_hit = (v_f * t_f - v_l * t_l - d) / (v_f - v_l)
    along = v_f * (t_hit - t_f) / np.maximum(traj.length_m[foll], 1e-12)
    frac = np.where(traj.forward[foll], along, 1.0 - along)
    a, b = traj.leg_aircraft[lead], traj.leg_aircraft[foll]
    return _frame(traj.sample[a], "closing", t_hit, a, b, None, traj.segment[foll], frac)


def _frame(sample: np.ndarray, kind: str, time_s: np.ndarray, a: np.ndarray, b: np.ndarray,
           node_id: np.ndarray | None, segment: np.ndarray, fraction: np.ndarray
           ) -> pd.DataFrame:
    n = len(a)
    node = (pd.arrays.IntegerArray(np.zeros(n, np.int64), np.ones(n, bool)) if node_id is None
            else pd.arrays.IntegerArray(np.asarray(node_id, np.int64), np.zeros(n, bool)))
    return pd.DataFrame({
        "sample": np.asarray(sample, np.int64), "type": np.full(len(a), kind, dtype=object),
        "time_s": np.asarray(time_s, float), "aircraft_a": np.asarray(a, np.int64),
        "aircraft_b": np.asarray(b, np.int64),
        "node_id": node,
        "segment_id": np.asarray(segment, np.int64), "fraction": np.asarray(fraction, float),
    })


def _locate(graph: StateGraph, conflicts: pd.DataFrame) -> pd.DataFrame:
    out = conflicts.copy()
    xy = np.zeros((len(out), 2))
    at_node = out["segment_id"].to_numpy() < 0
    lines = Polylines.of(graph)
    if at_node.any():
        dense = pd.Index(graph.net.node_ids).get_indexer(
            out.loc[at_node, "node_id"].to_numpy(np.int64))
        xy[at_node] = local_xy(graph.net.lat[dense], graph.net.lon[dense], lines.lat0,
                               lines.lon0)
    if (~at_node).any():
        xy[~at_node] = lines.point(out.loc[~at_node, "segment_id"].to_numpy(),
                                   out.loc[~at_node, "fraction"].to_numpy())
    lonlat = lines.lonlat(xy) if len(out) else np.zeros((0, 2))
    out["x_m"], out["y_m"] = xy[:, 0], xy[:, 1]
    out["lon"], out["lat"] = lonlat[:, 0], lonlat[:, 1]
    return out


def summarize_conflicts(conflicts: pd.DataFrame, n_movements: int) -> dict[str, float]:
    """Counts by type, per 100 movements, and the number of distinct conflicting pairs."""
    out: dict[str, float] = {"movements": int(n_movements), "conflicts": len(conflicts)}
    for kind in CONFLICT_TYPES:
        count = int((conflicts["type"] == kind).sum()) if len(conflicts) else 0
        out[f"{kind}_conflicts"] = count
        out[f"{kind}_per_100"] = 100.0 * count / max(n_movements, 1)
    out["conflicts_per_100"] = 100.0 * len(conflicts) / max(n_movements, 1)
    pairs = (conflicts[["sample", "aircraft_a", "aircraft_b"]].drop_duplicates()
             if len(conflicts) else conflicts)
    out["conflicting_pairs"] = len(pairs)
    return out
