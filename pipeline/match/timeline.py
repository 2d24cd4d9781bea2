"""From a matched flight to its timeline: roll, taxi window, stops, phases, segment times.

Every report gets an along-path position ``s`` (metres from the start of the
driven path: the offset of its matched state plus its position on it). An
aircraft never drives backwards along its path, so ``s`` is fitted by a
non-decreasing function of time (isotonic regression, :func:`isotonic`), and
all times are read off that fit by linear interpolation between reports
(:func:`crossing`):

- the **runway roll** is a run of straight runway segments (consecutive heading
  changes within ``route.turn_threshold_deg``) at the end of the path
  (departure) or at its start (arrival), on which the fitted speed exceeds
  ``match.roll_speed_kt``; a take-off roll begins at the entry of that run (its first
  node, or a node where a taxiway meets it) nearest where the reported speeds show the
  acceleration begin (:func:`_takeoff_entry`): a taxiway drawn a few metres beside the
  runway up to a later entry is not told from the runway by positions;
- the **taxi window** starts when the aircraft leaves its first position or,
  after a landing roll, when it passes the runway exit node; it ends when it
  reaches its last position or, before a take-off roll, when it passes the
  runway entry node. Leaving and reaching are read from the first (last)
  reports more than ``stop_radius_m`` away, moved back (on) over the rest of
  the distance at the cost model's speed profile of the segments in between
  (segment speed limits included), scaled to the pace measured at those
  reports (their reported ground speed, else the speed of their positions):
  the reports do not see that stretch (up to one report interval, or a gap).
  That estimate is kept between the last report still at the first position
  and the first one past it (the first report at the last position and the
  last one before it; a report reported still within ``stop_radius_m + 2 sigma_m``
  of the position counts as at it), and, where ground speeds are reported, between
  the two reports where they switch from still to moving (moving to still: the
  likeliest split, each speed weighed by its likelihood ratio of moving against
  still, :meth:`_Ends._switch`): at a 5 kt stand link 10 m of position noise is
  4 s, and the speeds tell moving from still at any pace.
  Inside that span it is settled as the mean of a normal of its standard
  error (``sigma_m`` at the measured speed) truncated to the span;
  the taxi time includes holding, as the "actual taxi time" of performance
  reviews;
- a **stop** is a stretch of at least ``stop_min_s`` over which the fit moves
  less than ``stop_radius_m``; stops inside the taxi window are holding;
- each driven segment's entry and exit times give its real speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from pipeline.config import MatchConfig
from pipeline.cost_model import KNOT_M_S, STAND_KINDS, StateGraph, heading_change
from pipeline.match.hmm import STILL_KT, Matched
from pipeline.match.roll import gaps, roll_signature
from pipeline.match.tracks import Flight


@dataclass
class Timeline:
    """What a matched flight did, in time (see the module doc).

    ``taxi_states`` are the path states of the taxi window; ``roll_states`` the
    runway roll's; ``heading_deg`` the heading the taxi starts with (after a
    landing roll), None otherwise.
    """

    kind: str
    taxi_states: np.ndarray
    roll_states: np.ndarray
    heading_deg: float | None
    figures: dict[str, Any]
    segments: pd.DataFrame
    stops: list[dict[str, Any]] = field(default_factory=list)
    s_fit: np.ndarray = field(default_factory=lambda: np.zeros(0))


def isotonic(y: np.ndarray) -> np.ndarray:
    """Least-squares non-decreasing fit of ``y`` (pool adjacent violators).

    >>> isotonic(np.array([1.0, 3.0, 2.0, 4.0])).tolist()
    [1.0, 2.5, 2.5, 4.0]
    """
    values: list[float] = []
    weights: list[int] = []
    for v in np.asarray(y, float).tolist():
        values.append(v)
        weights.append(1)
        while len(values) > 1 and values[-2] > values[-1]:
            w = weights[-2] + weights[-1]
            values[-2] = (values[-2] * weights[-2] + values[-1] * weights[-1]) / w
            weights[-2] = w
            values.pop()
            weights.pop()
    return np.repeat(values, weights)


def crossing(t: np.ndarray, s: np.ndarray, level: float) -> float:
    """First time the piecewise-linear, non-decreasing ``s(t)`` reaches ``level``.

    Before the first report: ``t[0]``; never reached: ``t[-1]``.

    >>> crossing(np.array([0.0, 10.0, 20.0]), np.array([0.0, 0.0, 100.0]), 50.0)
    15.0
    """
    k = int(np.searchsorted(s, level, side="left"))
    if k == 0:
        return float(t[0])
    if k >= len(s):
        return float(t[-1])
    ds = s[k] - s[k - 1]
    return float(t[k - 1] + (t[k] - t[k - 1]) * (level - s[k - 1]) / ds) if ds > 0 \
        else float(t[k])


def timeline(graph: StateGraph, flight: Flight, m: Matched, cfg: MatchConfig) -> Timeline:
    """The timeline of one matched flight (its path needs at least one state)."""
    path = m.path
    lengths = graph.length_m[path]
    offset = np.r_[0.0, np.cumsum(lengths)]
    t = flight.t[m.point]
    s_raw = offset[m.path_index] + m.pos_m
    gs = flight.groundspeed_kt[m.point] * KNOT_M_S
    s_fit = isotonic(s_raw)
    speed = np.r_[np.diff(s_fit) / np.maximum(np.diff(t), 1e-9), 0.0]
    theta = np.r_[0.0, heading_change(graph.bearing_end[path[:-1]], graph.bearing_start[path[1:]])]
    lead_end, trail_start = _rolls(graph, path, theta, m, speed, cfg)
    if trail_start is not None:
        trail_start = _takeoff_entry(graph, path, offset, trail_start, t, s_raw, gs, cfg)
    first = lead_end + 1
    last = trail_start - 1 if trail_start is not None else len(path) - 1
    if first > last:  # the whole path is runway roll: nothing taxied
        first, last = 0, len(path) - 1
    model_theta = theta.copy()
    if lead_end < 0:  # the first move has no heading change (after a roll: the turn off)
        model_theta[first] = 0.0
    clock = _Clock(offset, graph.speed_kt(path, model_theta) * KNOT_M_S)
    t_start, t_end = _taxi_window(graph, path, offset, t, s_raw, s_fit, gs, clock,
                                  (first, last), lead_end >= 0, trail_start, cfg)
    stops = _stops(graph, path, offset, t, s_fit, t_start, t_end, cfg)
    taxi_states = path[first:last + 1]
    roll = (path[trail_start:] if trail_start is not None
            else path[:lead_end + 1] if lead_end >= 0 else path[:0])
    kind = _kind(graph, taxi_states, lead_end >= 0, trail_start is not None)
    segments = _segment_times(graph, path, theta, offset, t, s_fit, first, last, lead_end,
                              trail_start, stops)
    holding = sum(s["duration_s"] for s in stops if s["phase"] == "holding")
    off_stand = bool(graph.off_stand[taxi_states[0]])
    figures = {
        "kind": kind, "t_first": float(t[0]), "t_last": float(t[-1]),
        "taxi_start_t": t_start, "taxi_end_t": t_end, "taxi_time_s": t_end - t_start,
        "taxi_distance_m": float(lengths[first:last + 1].sum()),
        "holding_s": float(holding), "stops": sum(s["phase"] == "holding" for s in stops),
        "pushback_s": (crossing(t, s_fit, offset[first + 1]) - t_start) if off_stand else 0.0,
        "runway_s": (float(t[-1]) - t_end if trail_start is not None
                     else t_start - float(t[0]) if lead_end >= 0 else 0.0),
        "max_speed_kt": float(speed.max(initial=0.0) / KNOT_M_S),
        "moved_m": float(s_fit[-1] - s_fit[0]),
    }
    figures["taxi_moving_s"] = figures["taxi_time_s"] - figures["holding_s"]
    heading = float(graph.bearing_end[path[lead_end]]) if lead_end >= 0 else None
    return Timeline(kind, taxi_states, roll, heading, figures, segments, stops, s_fit)


def _taxi_window(graph: StateGraph, path: np.ndarray, offset: np.ndarray, t: np.ndarray,
                 raw: np.ndarray, fit: np.ndarray, gs: np.ndarray, clock: _Clock,
                 span: tuple[int, int], landed: bool, trail_start: int | None,
                 cfg: MatchConfig) -> tuple[float, float]:
    """Start and end time of the taxi (see the module doc); ``span``: its path indices."""
    first, last = span
    h = cfg.stop_radius_m
    dead = graph.net.degree() == 1
    halted = ~(gs >= STILL_KT * KNOT_M_S)  # not reported moving (NaN: not reported)
    ends = _Ends(t, fit, raw, gs, h, clock, cfg.sigma_m)
    if landed:
        t_start = ends.passing(offset[first], steady_after=True)
    else:
        origin = max(offset[first], _resting(fit, gs, last=False))
        parked = halted & (fit <= origin + 1e-6)  # reports at the first position
        if dead[graph.tail[path[first]]] and origin - offset[first] < h:
            origin = offset[first]  # parked at a dead end (a stand): at its node
        t_start = ends.leave(origin, parked)
    if trail_start is not None:
        t_end = ends.passing(offset[trail_start], steady_after=False)
    else:
        end = min(offset[last + 1], _resting(fit, gs, last=True))
        parked = halted & (fit >= end - 1e-6)  # reports at the last position
        if dead[graph.head[path[last]]] and offset[last + 1] - end < h:
            end = offset[last + 1]
        t_end = ends.arrive(end, parked)
    return t_start, max(t_end, t_start)


def _resting(fit: np.ndarray, gs: np.ndarray, *, last: bool) -> float:
    """Where the flight stands at its start (``last``: its end): the median fitted
    position of its leading (trailing) reports reported still, where there are at least
    three (one noisy report split off a parked group must not move the stand), else the
    first (last) fitted position.

    >>> _resting(np.array([4.0, 20.0, 21.0, 21.0, 40.0]), np.array([0, 0, 1, 0, 9.0]),
    ...          last=False)
    20.5
    """
    still = gs < STILL_KT * KNOT_M_S
    run = np.flatnonzero(np.cumprod(still[::-1] if last else still))
    if len(run) < 3:
        return float(fit[-1] if last else fit[0])
    return float(np.median(fit[::-1][run] if last else fit[run]))


@dataclass(frozen=True)
class _Clock:
    """Seconds the cost model takes between two along-path positions (the gap filler)."""

    offset: np.ndarray  # [K + 1] along-path position of each path node
    speed_m_s: np.ndarray  # [K] model speed of each path state

    def seconds(self, a: float, b: float) -> float:
        """Model time to drive from ``a`` to ``b`` (``a <= b``) along the path."""
        lo, hi = self.offset[:-1], self.offset[1:]
        covered = np.clip(np.minimum(hi, b) - np.maximum(lo, a), 0.0, None)
        extra = max(b - self.offset[-1], 0.0) + max(self.offset[0] - a, 0.0)
        return float((covered / self.speed_m_s).sum() + extra / self.speed_m_s[-1])

    def speed_at(self, along: np.ndarray) -> np.ndarray:
        """Model speed at along-path positions."""
        j = np.clip(np.searchsorted(self.offset, along, side="right") - 1, 0,
                    len(self.speed_m_s) - 1)
        return self.speed_m_s[j]


EXTRAPOLATE = 3  # reports each end time is averaged over
PASS_WINDOW_S = 15.0  # reports within this of a runway entry (exit) time its passing


def _speed(t: np.ndarray, raw: np.ndarray, gs_m_s: np.ndarray, rows: np.ndarray) -> float:
    """Speed over ``rows``: the reported ground speed, else the slope of the positions
    (NaN: neither usable, the cost model's speeds are used)."""
    gs = gs_m_s[rows]
    if np.isfinite(gs).any() and np.nanmean(gs) > 0.5:
        return float(np.nanmean(gs))
    if len(rows) >= 2 and np.ptp(t[rows]) > 0:
        slope = float(np.polyfit(t[rows] - t[rows][0], raw[rows], 1)[0])
        if slope > 0.5:
            return slope
    return float("nan")


def _trusted(at: np.ndarray, *, last: bool) -> int:
    """The last (first) of the reports ``at`` a level, unless it stands alone (noise).

    >>> _trusted(np.array([3, 4, 5]), last=True), _trusted(np.array([3, 4, 9]), last=True)
    (5, 4)
    """
    if last:
        return int(at[-1] if at[-2] == at[-1] - 1 else at[-2])
    return int(at[0] if at[1] == at[0] + 1 else at[1])


def _pace(t: np.ndarray, raw: np.ndarray, gs: np.ndarray, rows: np.ndarray,
          clock: _Clock) -> float:
    """Model speed / measured speed at ``rows`` (1 when nothing was measured)."""
    v = _speed(t, raw, gs, rows)
    return float(np.mean(clock.speed_at(raw[rows])) / v) if np.isfinite(v) else 1.0


@dataclass(frozen=True)
class _Ends:
    """When a flight leaves its first position and reaches its last (see the module doc).

    ``t``, ``s``, ``raw``, ``gs``: per report its time, fitted and own along-path
    position and reported ground speed (m/s, NaN: none); ``h``: ``stop_radius_m``;
    ``sigma_m``: the position noise (``match.sigma_m``).
    """

    t: np.ndarray
    s: np.ndarray
    raw: np.ndarray
    gs: np.ndarray
    h: float
    clock: _Clock
    sigma_m: float = 0.0

    @property
    def moving(self) -> np.ndarray:
        """Reported moving: a ground speed at or over :data:`STILL_KT`."""
        return self.gs >= STILL_KT * KNOT_M_S

    @property
    def still(self) -> np.ndarray:
        """Reported still: a ground speed under :data:`STILL_KT` (NaN: not reported)."""
        return self.gs < STILL_KT * KNOT_M_S

    def _rows(self, rows: np.ndarray) -> np.ndarray:
        """The reports extrapolated from: those not reported still, if any."""
        live = rows[~self.still[rows]]
        return live if len(live) else rows

    def _spread(self, rows: np.ndarray, pace: float) -> float:
        """Standard error (s) of an end time moved from ``rows``: ``sigma_m`` of each
        position at the measured speed, averaged over the rows."""
        speed = float(np.mean(self.clock.speed_at(self.raw[rows]))) / pace
        return self.sigma_m / max(speed, 0.1) / np.sqrt(len(rows))

    def _switch(self, rows: np.ndarray, *, to_moving: bool) -> tuple[float, float] | None:
        """When the reported ground speed switches between still and moving over
        ``rows`` (consecutive reports): between the two reports of the likeliest split.

        Each report weighs by its speed's log-likelihood ratio of moving against still:
        with Gaussian speed noise, still at 0 and moving at ``2 STILL_KT``, that ratio is
        proportional to ``speed - STILL_KT`` (capped at either mean: beyond it a report
        says no more). A 5 kt pushback reported at 2.6 kt once is then outweighed by a
        report at 5 kt before it, where counting reports either side of the threshold
        would put the start after both. A tie widens the span; no reported speed gives
        None.

        >>> e = _Ends(np.arange(6.0), np.zeros(6), np.zeros(6),
        ...           np.array([0, 0, 5.0, 2.5, 6, 6]) * KNOT_M_S, 1.0, None)
        >>> e._switch(np.arange(6), to_moving=True)  # the 2.5 kt report is noise
        (1.0, 2.0)
        """
        t, gs = self.t, self.gs[rows] / KNOT_M_S
        known = np.isfinite(gs)
        if not known.any():
            return None
        weight = np.where(known, np.clip(gs, 0.0, 2.0 * STILL_KT) - STILL_KT, 0.0)
        if not to_moving:
            weight = -weight
        # split before position m: the reports before it still, from it on moving
        score = -np.r_[0.0, np.cumsum(weight)] + np.r_[np.cumsum(weight[::-1])[::-1], 0.0]
        best = np.flatnonzero(score >= score.max() - 1e-9)
        lo, hi = int(best[0]), int(best[-1])
        return (float(t[rows[lo - 1]] if lo > 0 else t[max(int(rows[0]) - 1, 0)]),
                float(t[rows[hi]] if hi < len(rows) else t[-1]))

    def passing(self, level: float, steady_after: bool) -> float:
        """When the aircraft passes ``level`` while moving (a runway entry or exit).

        Without reported ground speeds: where the fit crosses ``level``
        (:func:`crossing`). With them, dead reckoning: the distance driven since the
        first report of a window around that crossing (reports within
        :data:`PASS_WINDOW_S`, none across a gap) is the integral of the reported speeds
        (linear between reports), and the path position at the window's start is the
        mean over its reports of their own position minus that distance; the time is
        where start plus distance reaches ``level``. Each report's position noise is
        averaged over the window, and the speeds carry the timing between reports (a
        take-off roll accelerates past the entry, a landing roll slows down to the
        exit), where a straight line between two reports does not. When ``level`` falls
        in a gap (:func:`~pipeline.match.roll.gaps`), only the reports on
        the taxi side (after ``level`` when ``steady_after``) are used, carried over the
        gap at their speed: the roll side's speed changes too fast to carry.
        """
        t, s = self.t, self.s
        linear = crossing(t, s, level)
        k = int(np.searchsorted(s, level, side="left"))
        if k == 0 or k >= len(s):
            return linear
        gap = gaps(t)
        near = np.abs(t - linear) <= PASS_WINDOW_S
        lo, hi = k - 1, k
        if gap[k - 1]:  # the passing is unseen: from the taxi side alone
            lo, hi = (k, k) if steady_after else (k - 1, k - 1)
        while lo > 0 and not gap[lo - 1] and (near[lo - 1] or hi - lo < 3):
            lo -= 1
        while hi < len(t) - 1 and not gap[hi] and (near[hi + 1] or hi - lo < 3):
            hi += 1
        reckoned = self._reckon(lo, hi, level)
        return linear if reckoned is None else reckoned

    def _reckon(self, lo: int, hi: int, level: float) -> float | None:
        """When the path position reaches ``level``, dead-reckoned over the reports
        ``lo..hi`` (see :meth:`passing`), carried on (back) beyond them at the median
        speed of the :data:`EXTRAPOLATE` reports nearest that end (one report's speed
        is noisy, the far ones' may be another segment's); None when a speed is
        missing or an end one is zero."""
        tw, vw = self.t[lo:hi + 1], self.gs[lo:hi + 1]
        if not np.isfinite(vw).all() or (vw[[0, -1]] <= 0).any():
            return None
        driven = np.r_[0.0, np.cumsum(np.diff(tw) * (vw[1:] + vw[:-1]) / 2.0)]
        at = float(np.mean(self.raw[lo:hi + 1] - driven)) + driven
        if level < at[0]:  # before the window
            return float(tw[0] - (at[0] - level) / np.median(vw[:EXTRAPOLATE]))
        if level > at[-1]:  # after it
            return float(tw[-1] + (level - at[-1]) / np.median(vw[-EXTRAPOLATE:]))
        return crossing(tw, at, level)

    def _moving_run(self, i: int, *, forward: bool) -> tuple[int, int]:
        """Reports reported moving from ``i`` on (back), no gap, within
        :data:`PASS_WINDOW_S` of it: the window a stand end is dead-reckoned from."""
        t, moving = self.t, self.moving
        gap = gaps(t)
        j = i
        while True:
            nxt = j + 1 if forward else j - 1
            if not 0 <= nxt < len(t) or not moving[nxt] or gap[min(j, nxt)] \
                    or abs(t[nxt] - t[i]) > PASS_WINDOW_S:
                break
            j = nxt
        return (i, j) if forward else (j, i)

    def leave(self, level: float, parked: np.ndarray) -> float:
        """When the aircraft leaves ``level``.

        The first reports past ``level + h`` (found on the fit ``s``) are each moved back
        from their own position ``raw`` to ``level`` (the cost model's speed profile at
        the measured pace, :func:`_pace`); their mean, between the last ``parked``
        report (still at the first position; :func:`_trusted`: a lone one may be noise)
        and the first of those reports, within the switch of the reported speeds
        (:meth:`_switch`, :func:`_within`), settled in that span (:func:`_settle`).
        """
        t, s = self.t, self.s
        k = int(np.searchsorted(s, level + self.h, side="right"))
        while k < len(s) and self.still[k] and s[k] <= level + self.h + 2.0 * self.sigma_m:
            k += 1  # reported still, its position within noise of the level: not away yet
        if k >= len(s) or k == 0:
            return float(t[min(k, len(t) - 1)])
        rows = self._rows(np.arange(k, min(k + EXTRAPOLATE, len(s))))
        pace = _pace(t, self.raw, self.gs, rows, self.clock)
        back = [self.clock.seconds(level, max(self.raw[i], level)) * pace for i in rows]
        at = np.flatnonzero(parked[:k])
        floor, ceiling = (t[_trusted(at, last=True)] if len(at) >= 2 else t[0]), t[k]
        # the speeds switch from still to moving before the first reports moved away
        span = self._switch(np.arange(min(k + EXTRAPOLATE, len(t))), to_moving=True)
        if span is not None:
            floor, ceiling = _within((floor, ceiling), span)
        first = min(int(np.searchsorted(t, ceiling, side="left")), len(t) - 1)
        found = self._from_run(first, True, level, floor, ceiling)  # the first moving reports
        if found is not None:
            return found
        return _settle(float(np.mean(t[rows] - np.asarray(back))),
                       self._spread(rows, pace), floor, ceiling)

    def _from_run(self, k: int, forward: bool, level: float, floor: float, ceiling: float
                  ) -> float | None:
        """When ``level`` is passed, from the moving reports' own speeds: the run of moving
        reports from report ``k`` (onwards, or backwards), None when ``k`` is still or the
        run does not reckon it."""
        if not self.moving[k]:
            return None
        lo, hi = self._moving_run(k, forward=forward)
        reckoned = self._reckon(lo, hi, level)
        if reckoned is None:
            return None
        sd = self.sigma_m / max(float(self.gs[k]), 0.1) / np.sqrt(hi - lo + 1)
        return _settle(reckoned, sd, floor, ceiling)

    def arrive(self, level: float, parked: np.ndarray) -> float:
        """When the aircraft reaches ``level``: from the last reports short of
        ``level - h``, moved on to ``level``, between the last of them and the first
        ``parked`` report, within the switch of the reported speeds (as :meth:`leave`)."""
        t, s = self.t, self.s
        k = int(np.searchsorted(s, level - self.h, side="left")) - 1
        while k >= 0 and self.still[k] and s[k] >= level - self.h - 2.0 * self.sigma_m:
            k -= 1  # reported still, its position within noise of the level: arrived
        if k < 0 or k >= len(s) - 1:
            return float(t[max(min(k, len(t) - 1), 0)])
        rows = self._rows(np.arange(max(k - EXTRAPOLATE + 1, 0), k + 1))
        pace = _pace(t, self.raw, self.gs, rows, self.clock)
        on = [self.clock.seconds(min(self.raw[i], level), level) * pace for i in rows]
        at = k + 1 + np.flatnonzero(parked[k + 1:])
        floor, ceiling = t[k], (t[_trusted(at, last=False)] if len(at) >= 2 else t[-1])
        # the speeds switch from moving to still after the last reports on the way
        span = self._switch(np.arange(max(k - EXTRAPOLATE + 1, 0), len(t)), to_moving=False)
        if span is not None:
            floor, ceiling = _within((floor, ceiling), span)
        last = max(int(np.searchsorted(t, floor, side="right")) - 1, 0)
        found = self._from_run(last, False, level, floor, ceiling)  # the last moving reports
        if found is not None:
            return found
        return _settle(float(np.mean(t[rows] + np.asarray(on))), self._spread(rows, pace),
                       floor, ceiling)


def _settle(estimate: float, sd: float, lo: float, hi: float) -> float:
    """The expected time of an end estimated at ``estimate`` (standard error ``sd``) that
    lies in ``[lo, hi]``: the mean of the normal truncated to the span (its clip when the
    span is a point or the estimate is far outside it).

    >>> _settle(5.0, 1.0, 0.0, 10.0), _settle(-1.0, 0.0, 0.0, 10.0)
    (5.0, 0.0)
    >>> round(_settle(0.0, 2.0, 0.0, 4.0), 2)  # at the floor: pulled into the span
    1.45
    """
    if sd <= 0 or hi - lo <= 1e-9:
        return float(np.clip(estimate, lo, hi))
    a, b = (lo - estimate) / sd, (hi - estimate) / sd
    mass = 0.5 * (math.erf(b / math.sqrt(2)) - math.erf(a / math.sqrt(2)))
    if mass < 1e-9:
        return float(np.clip(estimate, lo, hi))
    density = (math.exp(-0.5 * a * a) - math.exp(-0.5 * b * b)) / math.sqrt(2 * math.pi)
    return float(np.clip(estimate + sd * density / mass, lo, hi))


def _within(positions: tuple[float, float], speeds: tuple[float, float]
            ) -> tuple[float, float]:
    """Where an end can lie: what the positions allow, within what the reported ground
    speeds allow (they decide when the two disagree: a position is noise metres off, a
    speed tells moving from still at any pace).

    >>> _within((0.0, 10.0), (4.0, 8.0)), _within((0.0, 3.0), (4.0, 8.0))
    ((4.0, 8.0), (4.0, 8.0))
    """
    lo, hi = max(positions[0], speeds[0]), min(positions[1], speeds[1])
    return (lo, hi) if lo <= hi else speeds


def _rolls(graph: StateGraph, path: np.ndarray, theta: np.ndarray, m: Matched,
           speed: np.ndarray, cfg: MatchConfig) -> tuple[int, int | None]:
    """Last index of a leading landing roll (-1: none), first of a trailing take-off roll."""
    net = graph.net
    runway = (net.segments["aeroway"] == "runway").to_numpy()[path // 2] \
        if "aeroway" in net.segments else np.zeros(len(path), bool)
    straight = theta <= graph.params.turn_threshold_deg
    fast = cfg.roll_speed_kt * KNOT_M_S
    lead = -1
    while lead + 1 < len(path) and runway[lead + 1] and (lead < 0 or straight[lead + 1]):
        lead += 1
    if lead >= 0 and not (speed[m.path_index <= lead] > fast).any():
        lead = -1
    trail = len(path)
    while trail - 1 > lead and runway[trail - 1] and (trail == len(path) or straight[trail]):
        trail -= 1
    if trail == len(path) or not (speed[m.path_index >= trail] > fast).any():
        return lead, None
    return lead, trail


def _takeoff_entry(graph: StateGraph, path: np.ndarray, offset: np.ndarray, trail_start: int,
                   t: np.ndarray, raw: np.ndarray, gs: np.ndarray, cfg: MatchConfig) -> int:
    """The first state of the take-off roll: the runway entry of the path's trailing
    runway run nearest where the reported speeds show the roll begin
    (:func:`~pipeline.match.roll.roll_signature`), within ``radius_m`` of it; else the
    run's first state.

    A taxiway drawn a few metres beside the runway up to a later entry cannot be told
    from the runway by the positions: the matched path may run along the runway from an
    earlier node, while the aircraft taxied beside it to the later entry and began its
    roll there. The entries of the run are its first node and every node of it where a
    segment other than a runway meets it.
    """
    start_t = roll_signature(t, gs / KNOT_M_S, cfg.roll_speed_kt).takeoff_start_t
    if start_t is None:
        return trail_start
    at = _position_at(t, raw, gs, start_t)
    if at is None:
        return trail_start
    runway = (graph.net.segments["aeroway"] == "runway").to_numpy()
    entries = [j for j in range(trail_start, len(path)) if j == trail_start
               or not runway[graph.leaving(int(graph.tail[path[j]])) // 2].all()]
    best = min(entries, key=lambda j: abs(offset[j] - at))
    return best if abs(offset[best] - at) <= cfg.radius_m else trail_start


def _position_at(t: np.ndarray, raw: np.ndarray, gs: np.ndarray, time: float
                 ) -> float | None:
    """Path position at ``time``, dead-reckoned (as :meth:`_Ends.passing`) from the
    reports within :data:`PASS_WINDOW_S` before it (at least three, no gap), carried on
    at the last one's speed; None where a speed is missing.

    >>> _position_at(np.arange(5.0), np.array([0.0, 6, 9, 16, 20]), np.full(5, 5.0), 4.5)
    22.7
    """
    hi = int(np.searchsorted(t, time, side="right")) - 1
    if hi < 0:
        return None
    gap = gaps(t)
    lo = hi
    while lo > 0 and not gap[lo - 1] and (t[hi] - t[lo - 1] <= PASS_WINDOW_S or hi - lo < 2):
        lo -= 1
    tw, vw = t[lo:hi + 1], gs[lo:hi + 1]
    if not np.isfinite(vw).all():
        return None
    driven = np.r_[0.0, np.cumsum(np.diff(tw) * (vw[1:] + vw[:-1]) / 2.0)]
    return float(np.mean(raw[lo:hi + 1] - driven) + driven[-1] + vw[-1] * (time - tw[-1]))


def _kind(graph: StateGraph, taxi: np.ndarray, landed: bool, takes_off: bool) -> str:
    if landed and not takes_off:
        return "arrival"
    if takes_off and not landed:
        return "departure"
    kinds = graph.net.nodes["kind"].to_numpy() if "kind" in graph.net.nodes else None
    if kinds is None or landed:
        return "unknown"
    if kinds[graph.tail[taxi[0]]] in STAND_KINDS:
        return "departure"
    return "arrival" if kinds[graph.head[taxi[-1]]] in STAND_KINDS else "unknown"


def _stops(graph: StateGraph, path: np.ndarray, offset: np.ndarray, t: np.ndarray,
           s: np.ndarray, t_start: float, t_end: float, cfg: MatchConfig) -> list[dict]:
    stops, i, n = [], 0, len(t)
    while i < n:
        j = int(np.searchsorted(s, s[i] + cfg.stop_radius_m, side="right")) - 1
        if t[j] - t[i] >= cfg.stop_min_s:
            lo, hi = float(t[i]), float(t[j])
            where = float(s[i])
            k = int(np.clip(np.searchsorted(offset, where, side="right") - 1, 0, len(path) - 1))
            node = graph.head[path[k]] if where - offset[k] > graph.length_m[path[k]] / 2 \
                else graph.tail[path[k]]
            inside = min(hi, t_end) - max(lo, t_start)
            stops.append({"start_t": lo, "end_t": hi, "duration_s": hi - lo,
                          "phase": "holding" if inside > 0.5 * (hi - lo) else "parked",
                          "node_id": int(graph.net.node_ids[node]), "along_m": where,
                          "segment_id": int(path[k] // 2)})
            i = j + 1
        else:
            i += 1
    return stops


def _segment_times(graph: StateGraph, path: np.ndarray, theta: np.ndarray,
                   offset: np.ndarray, t: np.ndarray, s: np.ndarray, first: int, last: int,
                   lead_end: int, trail_start: int | None, stops: list[dict]) -> pd.DataFrame:
    net = graph.net
    t_in = np.array([crossing(t, s, x) for x in offset[:-1]])
    t_out = np.array([crossing(t, s, x) for x in offset[1:]])
    # the first taxi move has no heading change unless it turns off a landing roll (as
    # make_route prices it with the roll's heading)
    theta_model = theta.copy()
    if lead_end < 0:
        theta_model[first] = 0.0
    limit = graph.params.turn_threshold_deg  # the speed rule's turning test, limits aside
    turn = (theta_model > limit) | (graph.curvature_deg[path] > limit)
    stopped = np.zeros(len(path), bool)
    for stop in stops:
        stopped |= (t_in < stop["end_t"]) & (t_out > stop["start_t"])
    phase = np.full(len(path), "taxi", dtype=object)
    phase[:lead_end + 1] = "roll"
    if trail_start is not None:
        phase[trail_start:] = "roll"
    observed = (t_in >= t[0]) & (t_out <= t[-1]) & (s[0] <= offset[:-1]) & (s[-1] >= offset[1:])
    dt = t_out - t_in
    aeroway = (net.segments["aeroway"].to_numpy()[path // 2] if "aeroway" in net.segments
               else np.full(len(path), "taxiway", dtype=object))
    return pd.DataFrame({
        "leg": np.arange(len(path)), "state": path, "segment_id": path // 2,
        "forward": path % 2 == 0, "from_node": net.node_ids[graph.tail[path]],
        "to_node": net.node_ids[graph.head[path]], "aeroway": aeroway,
        "length_m": graph.length_m[path], "theta_deg": theta_model,
        "turning": turn, "phase": phase, "t_enter": t_in, "t_exit": t_out,
        "speed_kt": np.where(dt > 0, graph.length_m[path] / np.maximum(dt, 1e-9), np.nan)
        / KNOT_M_S,
        "stopped": stopped, "observed": observed,
        "in_taxi": (np.arange(len(path)) >= first) & (np.arange(len(path)) <= last),
    })
