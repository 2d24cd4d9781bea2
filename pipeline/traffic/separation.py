"""Losses of separation between timed trajectories, exact in continuous time (DESIGN §8).

An aircraft is on the movement area from the moment it enters its first
segment (after any gate delay) until it leaves its last one (it vacates at
arrival). On a leg it moves at the leg's constant speed along the segment
polyline (position = the fraction of the leg's time elapsed times the
polyline's length, as :meth:`~pipeline.traffic.trajectory.Polylines.point`);
between two legs it stands at the node. Its motion is therefore piecewise
linear in time: one *motion piece* per polyline edge driven, and one
standing piece per wait.

For two aircraft of one sample, two motion pieces can only bring them closer
than ``separation_m`` if their polyline edges hold close zone pieces
(:class:`~pipeline.traffic.zones.ConflictZones`) and their time spans
overlap. Those pairs are found by a sorted range join on (sample, edge,
time); on each, the squared distance is a quadratic in time, solved exactly
for the sub-interval below ``separation_m`` and its minimum. Sub-intervals of
one pair of aircraft that touch are one *encounter*: each conflicting
unordered pair is reported once per encounter (a < b).

Kind of an encounter, at its closest point:

``at_node``
    one of the two stands still (waiting at a node);
``following`` / ``head_on``
    both move, their headings differ by less than 45 / more than 135 degrees;
``crossing``
    otherwise, on two segments whose polylines cross without a shared node;
``converging``
    otherwise (merging at or near a junction, nearby taxiways).

The brute-force sampled checker in the tests is written apart from this on
purpose (an independent check); do not merge the two.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cached_property

import numpy as np
import pandas as pd

from pipeline.progress import ProgressCallback, no_progress
from pipeline.traffic.trajectory import Trajectories
from pipeline.traffic.zones import ConflictZones

ENCOUNTER_KINDS = ("at_node", "following", "head_on", "converging", "crossing")
TOUCH_S = 1e-6  # sub-intervals closer than this in time are one encounter
_CHUNK_ROWS = 3_000_000  # probes (motion row x close edge) joined at once
COLUMNS = ("sample", "a", "b", "start_s", "end_s", "min_distance_m", "t_min_s", "kind",
           "segment_a", "segment_b", "x_m", "y_m", "lon", "lat")



class MotionPieces:
    """Piecewise-linear motion of every aircraft: one row per edge driven or wait.

    Attributes (one entry per row)
    ----------
    aircraft, sample, edge, segment : int64
        ``edge`` names the polyline edge (index of its first point in ``lines.xy``);
        a wait sits on the last edge driven before it.
    t0, t1 : float64
        Time span.
    p0 : float64 [n, 2]
        Position at ``t0``; ``vel`` [n, 2] the constant velocity (0 while waiting).
    """

    def __init__(self, zones: ConflictZones, traj: Trajectories):
        lines = zones.lines
        off, cum, xy = lines.offset, lines.cum, lines.xy
        k = traj.segment
        n_pts = off[k + 1] - off[k]
        n_edges = n_pts - 1
        leg = np.repeat(np.arange(len(k)), n_edges)
        j = np.arange(len(leg)) - np.repeat(np.cumsum(n_edges) - n_edges, n_edges)
        g = off[k][leg] + j  # first point of the edge
        total = cum[off[k + 1] - 1][leg]
        fa = np.where(total > 0, cum[g] / np.where(total > 0, total, 1.0),
                      j / np.maximum(n_edges[leg], 1))
        fb = np.where(total > 0, cum[g + 1] / np.where(total > 0, total, 1.0),
                      (j + 1) / np.maximum(n_edges[leg], 1))
        fw = traj.forward[leg]
        t_in, dur = traj.t_enter[leg], (traj.t_exit - traj.t_enter)[leg]
        t0 = np.where(fw, t_in + fa * dur, t_in + (1.0 - fb) * dur)
        t1 = np.where(fw, t_in + fb * dur, t_in + (1.0 - fa) * dur)
        start = np.where(fw[:, None], xy[g], xy[g + 1])
        end = np.where(fw[:, None], xy[g + 1], xy[g])
        moving = t1 > t0
        leg, g, t0, t1, start, end = (leg[moving], g[moving], t0[moving], t1[moving],
                                      start[moving], end[moving])
        vel = (end - start) / (t1 - t0)[:, None]
        # waits between two legs of one aircraft: at the head of the earlier leg
        nxt = np.arange(len(k)) + 1
        same = np.zeros(len(k), bool)
        if len(k):
            same[:-1] = traj.leg_aircraft[1:] == traj.leg_aircraft[:-1]
        w = np.flatnonzero(same)
        w = w[traj.t_enter[nxt[w]] > traj.t_exit[w]]
        w_edge = np.where(traj.forward[w], off[k[w] + 1] - 2, off[k[w]])
        w_pos = np.where(traj.forward[w][:, None], xy[off[k[w] + 1] - 1], xy[off[k[w]]])
        self.aircraft = np.concatenate([traj.leg_aircraft[leg], traj.leg_aircraft[w]])
        self.sample = traj.sample[self.aircraft]
        self.edge = np.concatenate([g, w_edge]).astype(np.int64)
        self.segment = np.concatenate([k[leg], k[w]]).astype(np.int64)
        self.t0 = np.concatenate([t0, traj.t_exit[w]])
        self.t1 = np.concatenate([t1, traj.t_enter[nxt[w]]])
        self.p0 = np.concatenate([start, w_pos])
        self.vel = np.concatenate([vel, np.zeros((len(w), 2))])

    def __len__(self) -> int:
        return len(self.t0)


def detect_encounters(zones: ConflictZones, traj: Trajectories,
                      progress: ProgressCallback = no_progress,
                      label: str = "encounters") -> pd.DataFrame:
    """Every loss of separation between two aircraft of one sample (exact, continuous time).

    Parameters
    ----------
    zones
        Conflict zones of the trajectories' graph (``separation_m`` is theirs).
    traj
        Trajectories of one or many samples.
    progress, label
        Called ``progress(label, probes done, probes)`` as the join goes (it is done
        in slices of at most ``_CHUNK_ROWS`` probes, so memory stays bounded).

    Returns
    -------
    DataFrame
        One row per encounter (see module doc), sorted by sample, start, a, b:
        ``sample, a, b`` (aircraft indices of ``traj``, ``a < b``), ``start_s, end_s``
        (the interval closer than ``separation_m``), ``min_distance_m`` and ``t_min_s``
        (when), ``kind``, ``segment_a, segment_b`` (where each was at the minimum),
        ``x_m, y_m`` (local metres, midpoint of the two) and ``lon, lat``.
    """
    motion = MotionPieces(zones, traj)
    fan = zones.edge_close_ptr[motion.edge + 1] - zones.edge_close_ptr[motion.edge]
    total, done = int(fan.sum()), [0]

    def advance(probes: int) -> None:
        progress(label, done[0], total)
        done[0] += probes

    parts = [_chunk_intervals(zones, motion, rows, advance)
             for rows in _sample_chunks(zones, motion)]
    progress(label, total, total)
    parts = [p for p in parts if len(p)]
    if not parts:
        return _empty()
    return _encounters(zones, pd.concat(parts, ignore_index=True))


def _sample_chunks(zones: ConflictZones, motion: MotionPieces) -> list[np.ndarray]:
    """Row sets of whole samples whose probe expansion stays under ``_CHUNK_ROWS``."""
    fan = zones.edge_close_ptr[motion.edge + 1] - zones.edge_close_ptr[motion.edge]
    order = np.argsort(motion.sample, kind="stable")
    samples, first = np.unique(motion.sample[order], return_index=True)
    per_sample = np.add.reduceat(fan[order], first) if len(first) else np.zeros(0)
    bounds = np.concatenate([first, [len(order)]])
    chunks, lo, acc = [], 0, 0
    for s in range(len(samples)):
        acc += int(per_sample[s])
        if acc >= _CHUNK_ROWS or s == len(samples) - 1:
            chunks.append(order[bounds[lo]:bounds[s + 1]])
            lo, acc = s + 1, 0
    return chunks


def _chunk_intervals(zones: ConflictZones, m: MotionPieces, rows: np.ndarray,
                     advance: Callable[[int], None] = lambda probes: None) -> pd.DataFrame:
    """Sub-intervals below separation for the motion rows of some whole samples.

    A probe (a row and one edge close to its edge, key ``(sample, that edge)``) pairs
    with the rows of its key whose open time spans overlap its own; then one span starts
    inside the other (two disjoint cases, see :class:`_Join`). The probes are cut in
    slices of consecutive start times of at most ``_CHUNK_ROWS`` probes, and a slice is
    joined only with the rows of its times, so its work and memory are its own. The pairs
    come out in the order one join of all the probes gives (the first case by probe, the
    second by row, probe start, probe), whatever the slicing: the order the join before
    gave (its frozen copy: ``tests/pipeline/traffic/separation_before.py``).
    """
    join = _Join(zones, m, rows)
    slices = [(lo, hi) for lo, hi in _slices(join.fan[join.by_start], _CHUNK_ROWS) if hi > lo]
    reaching = _rows_reaching(slices, join.rank0, join.rank1, join.by_start)
    parts = []
    for (lo, hi), q in zip(slices, reaching, strict=True):
        advance(int(join.fan[join.by_start[lo:hi]].sum()))
        parts.append(join.pairs(join.by_start[lo:hi], q))
    (a_i, a_j, a_n), (b_i, b_j, b_n) = (
        [np.concatenate([p[case][c] for p in parts] or [np.zeros(0, np.int64)])
         for c in range(3)] for case in range(2))
    a_order = np.argsort(a_n, kind="stable")  # a probe's rows are already in (start, row)
    b_order = np.lexsort((b_n, join.rank0[b_i], b_j))
    i = np.concatenate([a_i[a_order], b_i[b_order]])
    j = np.concatenate([a_j[a_order], b_j[b_order]])
    return _solve(zones.separation_m, m, rows[i], rows[j])


_Pairs = tuple[np.ndarray, np.ndarray, np.ndarray]  # probing row, probed row, probe number


class _Join:
    """The motion rows of some whole samples, ranked once for the probe join.

    Keys and times are replaced by their ranks (exact), and a row's composite is
    ``(key rank, start rank)`` as one integer. A probe pairs with a row of its key
    when the row starts in the probe's ``[t0, t1)`` (the rows sorted by composite,
    searched by the probes) or the probe starts in the row's ``(t0, t1)`` (the probes
    of a slice sorted, searched by the rows reaching into its times).
    """

    def __init__(self, zones: ConflictZones, m: MotionPieces, rows: np.ndarray):
        self.zones, self.n_pts = zones, len(zones.lines.xy)
        self.edge, self.t0, self.t1 = m.edge[rows], m.t0[rows], m.t1[rows]
        self.sample, self.aircraft = m.sample[rows], m.aircraft[rows]
        self.fan = zones.edge_close_ptr[self.edge + 1] - zones.edge_close_ptr[self.edge]
        self.before = np.cumsum(self.fan) - self.fan  # a row's first probe number
        self.keys, key_rank = np.unique(self.sample * self.n_pts + self.edge,
                                        return_inverse=True)
        times = np.unique(np.concatenate([self.t0, self.t1]))
        self.width = np.int64(len(times))
        self.rank0, self.rank1 = np.searchsorted(times, self.t0), np.searchsorted(times,
                                                                                  self.t1)
        self.comp0 = key_rank * self.width + self.rank0
        self.comp1 = key_rank * self.width + self.rank1
        self.by_start = np.argsort(self.rank0, kind="stable")
        self.start_sorted = self.rank0[self.by_start]

    @cached_property
    def all_starts(self) -> _Starts:
        """All rows sorted by composite (built when a slice first needs it)."""
        return _Starts(self.comp0)

    def probes(self, r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The probes of rows ``r`` whose key some row has: row, number, key rank."""
        f = self.fan[r]
        probe = np.repeat(r, f)
        at = np.arange(len(probe)) - np.repeat(np.cumsum(f) - f, f)
        zones = self.zones
        key = self.sample[probe] * self.n_pts + zones.edge_close_idx[
            zones.edge_close_ptr[self.edge[probe]] + at]
        rank = np.minimum(np.searchsorted(self.keys, key), len(self.keys) - 1)
        found = self.keys[rank] == key
        return probe[found], self.before[probe[found]] + at[found], rank[found]

    def pairs(self, r: np.ndarray, reaching: np.ndarray) -> tuple[_Pairs, _Pairs]:
        """Pairs ``a < b`` of the probes of rows ``r`` (sorted by start), by case."""
        probe, number, rank = self.probes(r)
        comp0 = rank * self.width + self.rank0[probe]
        lo, hi = np.searchsorted(self.start_sorted, [self.rank0[r[0]], self.rank1[r].max()])
        if hi - lo <= 4 * len(r):  # the rows starting in the slice's times (cache-friendly)
            window = np.sort(self.by_start[lo:hi])
            a_p, a_s = _Starts(self.comp0[window]).within(
                comp0, rank * self.width + self.rank1[probe], right_open=True)
            a_j = window[a_s]
        else:  # a long span in the slice: all rows
            a_p, a_j = self.all_starts.within(comp0, rank * self.width + self.rank1[probe],
                                              right_open=True)
        b_q, b_p = _Starts(comp0).within(self.comp0[reaching], self.comp1[reaching],
                                         right_open=False)
        out = []
        for p, j in ((a_p, a_j), (b_p, reaching[b_q])):
            i = probe[p]
            ok = (np.maximum(self.t0[i], self.t0[j]) < np.minimum(self.t1[i], self.t1[j])) & (
                self.aircraft[i] < self.aircraft[j])
            out.append((i[ok], j[ok], number[p][ok]))
        return out[0], out[1]


def _rows_reaching(slices: list[tuple[int, int]], rank0: np.ndarray, rank1: np.ndarray,
                   by_start: np.ndarray) -> list[np.ndarray]:
    """For each slice of the rows sorted by start, the rows (ascending) that a probe
    of the slice can start inside: those starting before its last start and ending
    after its first (times as ranks)."""
    if not slices:
        return []
    first = rank0[by_start[[lo for lo, _ in slices]]]
    last = rank0[by_start[[hi - 1 for _, hi in slices]]]
    k_lo = np.searchsorted(last, rank0, side="right")
    k_hi = np.searchsorted(first, rank1, side="left") - 1
    count = np.maximum(k_hi - k_lo + 1, 0)
    row = np.repeat(np.arange(len(rank0)), count)
    k = np.repeat(k_lo, count) + (np.arange(len(row)) - np.repeat(np.cumsum(count) - count,
                                                                    count))
    order = np.argsort(k, kind="stable")
    row, bounds = row[order], np.searchsorted(k[order], np.arange(len(slices) + 1))
    return [row[bounds[s]:bounds[s + 1]] for s in range(len(slices))]


class _Starts:
    """Rows sorted once by an integer composite (key rank, start rank), for window search."""

    def __init__(self, comp: np.ndarray):
        self.order = np.argsort(comp, kind="stable")
        self.comp = comp[self.order]

    def within(self, q0: np.ndarray, q1: np.ndarray, *, right_open: bool
               ) -> tuple[np.ndarray, np.ndarray]:
        """Pairs (query q, row s) with ``comp[s]`` in ``[q0, q1)`` (``(q0, q1)`` unless
        ``right_open``), by query, then as sorted (composite, row)."""
        lo = np.searchsorted(self.comp, q0, side="left" if right_open else "right")
        hi = np.searchsorted(self.comp, q1, side="left")
        count = np.maximum(hi - lo, 0)
        q = np.repeat(np.arange(len(q0)), count)
        pos = np.repeat(lo, count) + (np.arange(len(q)) - np.repeat(np.cumsum(count) - count,
                                                                      count))
        return q, self.order[pos]


def _slices(fan: np.ndarray, limit: int) -> list[tuple[int, int]]:
    """Consecutive ranges of rows, a new one where the probes before a row pass a multiple
    of ``limit`` (so a range holds at most ``limit`` probes plus its last row's).

    >>> _slices(np.array([2, 2, 2, 5, 1]), 4)
    [(0, 2), (2, 4), (4, 5)]
    """
    before = np.cumsum(fan) - fan
    total = int(before[-1] + fan[-1]) if len(fan) else 0
    cuts = np.unique(np.searchsorted(before, np.arange(0, max(total, 1), limit)))
    bounds = [*cuts.tolist(), len(fan)]
    return [(lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:], strict=True) if hi > lo] or [
        (0, len(fan))]


def _solve(sep: float, m: MotionPieces, i: np.ndarray, j: np.ndarray) -> pd.DataFrame:
    """Exact sub-interval closer than ``sep`` and minimum distance for each row pair."""
    lo = np.maximum(m.t0[i], m.t0[j])
    hi = np.minimum(m.t1[i], m.t1[j])
    pa = m.p0[i] + m.vel[i] * (lo - m.t0[i])[:, None]
    pb = m.p0[j] + m.vel[j] * (lo - m.t0[j])[:, None]
    c = pa - pb
    w = m.vel[i] - m.vel[j]
    ww = (w * w).sum(axis=1)
    cw = (c * w).sum(axis=1)
    cc = (c * c).sum(axis=1)
    span = hi - lo
    moving = ww > 1e-18
    tau = np.where(moving, np.clip(-cw / np.where(moving, ww, 1.0), 0.0, span), 0.0)
    dmin = np.hypot(*(c + w * tau[:, None]).T)  # not from the quadratic: no cancellation
    hit = dmin < sep
    disc = np.maximum(cw * cw - ww * (cc - sep * sep), 0.0)
    root = np.sqrt(disc)
    safe_ww = np.where(moving, ww, 1.0)
    enter = np.where(moving, np.clip((-cw - root) / safe_ww, 0.0, span), 0.0)
    leave = np.where(moving, np.clip((-cw + root) / safe_ww, 0.0, span), span)
    a, b = m.aircraft[i], m.aircraft[j]
    sel = np.flatnonzero(hit)
    at_a = pa[sel] + m.vel[i][sel] * tau[sel, None]
    at_b = pb[sel] + m.vel[j][sel] * tau[sel, None]
    return pd.DataFrame({
        "sample": m.sample[i][sel], "a": a[sel], "b": b[sel],
        "start_s": (lo + enter)[sel], "end_s": (lo + leave)[sel],
        "min_distance_m": dmin[sel], "t_min_s": (lo + tau)[sel],
        "segment_a": m.segment[i][sel], "segment_b": m.segment[j][sel],
        "x_m": 0.5 * (at_a[:, 0] + at_b[:, 0]), "y_m": 0.5 * (at_a[:, 1] + at_b[:, 1]),
        "va_x": m.vel[i][sel, 0], "va_y": m.vel[i][sel, 1],
        "vb_x": m.vel[j][sel, 0], "vb_y": m.vel[j][sel, 1],
    })


def _encounters(zones: ConflictZones, rows: pd.DataFrame) -> pd.DataFrame:
    """Merge touching sub-intervals of one pair into encounters; classify each."""
    rows = rows.sort_values(["sample", "a", "b", "start_s", "end_s"], kind="stable")
    rows = rows.reset_index(drop=True)
    pair = rows[["sample", "a", "b"]].to_numpy()
    new_pair = np.ones(len(rows), bool)
    new_pair[1:] = (pair[1:] != pair[:-1]).any(axis=1)
    group_pair = np.cumsum(new_pair)
    reach = rows.groupby(group_pair)["end_s"].cummax().to_numpy()
    start = rows["start_s"].to_numpy()
    gap = np.ones(len(rows), bool)
    gap[1:] = new_pair[1:] | (start[1:] > reach[:-1] + TOUCH_S)
    rows["encounter"] = np.cumsum(gap) - 1
    best = rows.loc[rows.groupby("encounter")["min_distance_m"].idxmin()]
    span = rows.groupby("encounter").agg(start_s=("start_s", "min"), end_s=("end_s", "max"))
    out = best.set_index("encounter").drop(columns=["start_s", "end_s"]).join(span)
    out["kind"] = _kinds(zones, out)
    lonlat = zones.lines.lonlat(out[["x_m", "y_m"]].to_numpy())
    out["lon"], out["lat"] = lonlat[:, 0], lonlat[:, 1]
    out = out.sort_values(["sample", "start_s", "a", "b"], kind="stable").reset_index(drop=True)
    return out[list(COLUMNS)]


def _kinds(zones: ConflictZones, enc: pd.DataFrame) -> np.ndarray:
    va = enc[["va_x", "va_y"]].to_numpy()
    vb = enc[["vb_x", "vb_y"]].to_numpy()
    na, nb = np.hypot(*va.T), np.hypot(*vb.T)
    still = (na <= 1e-12) | (nb <= 1e-12)
    cos = (va * vb).sum(axis=1) / np.maximum(na * nb, 1e-12)
    n_seg = zones.graph.net.n_segments
    sa, sb = enc["segment_a"].to_numpy(), enc["segment_b"].to_numpy()
    crossing = zones.zones.loc[zones.zones["kind"] == "crossing", ["segment_a", "segment_b"]]
    codes = crossing["segment_a"].to_numpy() * n_seg + crossing["segment_b"].to_numpy()
    crosses = np.isin(np.minimum(sa, sb) * n_seg + np.maximum(sa, sb), codes)
    cos45 = np.cos(np.radians(45.0))
    return np.select([still, cos > cos45, cos < -cos45, crosses],
                     ["at_node", "following", "head_on", "crossing"], "converging")


def _empty() -> pd.DataFrame:
    frame = pd.DataFrame({c: np.zeros(0, np.int64) for c in ("sample", "a", "b")})
    for c in ("start_s", "end_s", "min_distance_m", "t_min_s"):
        frame[c] = np.zeros(0)
    frame["kind"] = np.zeros(0, object)
    for c in ("segment_a", "segment_b"):
        frame[c] = np.zeros(0, np.int64)
    for c in ("x_m", "y_m", "lon", "lat"):
        frame[c] = np.zeros(0)
    return frame[list(COLUMNS)]


def summarize_encounters(enc: pd.DataFrame, n_movements: int) -> dict[str, float]:
    """Encounters (total, per 100 movements, by kind), distinct unordered pairs, aircraft
    with a loss of separation and the minimum distance."""
    out: dict[str, float] = {"movements": int(n_movements), "encounters": len(enc)}
    per = 100.0 / max(n_movements, 1)
    out["encounters_per_100"] = per * len(enc)
    for kind in ENCOUNTER_KINDS:
        out[f"{kind}_per_100"] = per * int((enc["kind"] == kind).sum())
    out["distinct_pairs"] = len(enc[["sample", "a", "b"]].drop_duplicates())
    involved = pd.concat([enc[["sample", "a"]].set_axis(["sample", "x"], axis=1),
                          enc[["sample", "b"]].set_axis(["sample", "x"], axis=1)])
    out["aircraft_in_loss"] = len(involved.drop_duplicates())
    out["min_distance_m"] = float(enc["min_distance_m"].min()) if len(enc) else float("nan")
    return out
