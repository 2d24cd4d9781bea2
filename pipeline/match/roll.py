"""The runway roll's speed signature: which reports roll, and when a take-off roll begins.

Where OSM draws a taxiway a few metres beside a runway, or a fillet beside a right-angle
exit, 10 m of position noise cannot tell which one an aircraft drove; its reported
ground speeds tell when it was rolling. A landing roll-out decelerates from the
touchdown speed until it turns off; a take-off roll accelerates from the taxi speed
(or from standing, lined up) to lift-off. From the ground speeds alone:

- the **landing roll-out** is the leading run of reports, from a first report faster
  than ``roll_kt``, each faster than ``roll_kt`` or still slowing down by more than
  :data:`CHANGE_KT` over the next :data:`LOOK_S` seconds (at least to the next report);
- the **take-off roll** is the trailing run, to a last report faster than ``roll_kt``,
  each faster than ``roll_kt`` or faster by more than :data:`CHANGE_KT` than over the
  :data:`LOOK_S` seconds before it;
- the take-off roll **begins** at the kink of a two-phase fit of the speeds from
  :data:`FIT_S` (at least three report intervals) before its first report, as long as
  they keep the speed of the report before it (within :data:`CHANGE_KT`), to its first
  report faster than ``roll_kt``: a constant taxi speed, then a constant acceleration
  (least squares, the kink on a 0.1 s grid, at least two reports before it).

No run or fit crosses a gap in the reports (an interval over :data:`GAP_FACTOR` typical
ones): a speed before a gap says nothing about the speed after it. The end of a landing
roll-out is not timed this way: decelerations vary along the roll (braking, reversers,
coasting to the exit), so its speeds have no kink to fit; its reports are only marked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CHANGE_KT = 3.0  # a speed change larger than this (3 sigma of 1 kt ADS-B noise) is real
LOOK_S = 4.0  # seconds over which the change is looked for (at least one report)
GAP_FACTOR = 2.5  # an interval longer than this many typical ones is a gap in the reports
FIT_S = 12.0  # the take-off kink is fitted over at least this long before the roll is fast
FIT_STEP_S = 0.1  # grid of the kink


def gaps(t: np.ndarray) -> np.ndarray:
    """Whether each interval between consecutive reports is a gap (over
    :data:`GAP_FACTOR` times the median interval).

    >>> gaps(np.array([0.0, 4, 8, 30, 34])).tolist()
    [False, False, True, False]
    """
    step = np.diff(t)
    return step > GAP_FACTOR * float(np.median(step)) if len(step) else step > 0


@dataclass(frozen=True)
class RollSignature:
    """The roll reports of one flight and when its take-off roll begins.

    Attributes
    ----------
    roll : bool [P]
        Whether each report belongs to the landing roll-out or to the take-off roll.
    takeoff_start_t : float or None
        When the take-off roll leaves the taxi speed (None: no take-off roll, or too few
        reports before it without a gap).
    """

    roll: np.ndarray
    takeoff_start_t: float | None


def roll_signature(t: np.ndarray, gs_kt: np.ndarray, roll_kt: float) -> RollSignature:
    """The rolls of a flight from its reported ground speeds (see the module doc).

    A landing roll-out, then taxiing at 10 kt:

    >>> t = np.arange(8.0) * 4
    >>> roll_signature(t, np.array([130, 100, 70, 40, 10, 10, 11, 10.0]), 50.0).roll.tolist()
    [True, True, True, True, False, False, False, False]

    Taxiing at 10 kt, then accelerating at 4 kt/s from t = 13 s:

    >>> gs = np.where(t > 13.0, 10.0 + 4.0 * (t - 13.0), 10.0)
    >>> sig = roll_signature(t, gs, 50.0)
    >>> sig.roll.tolist(), round(sig.takeoff_start_t, 1)
    ([False, False, False, False, True, True, True, True], 13.0)
    """
    roll = np.zeros(len(t), bool)
    if len(t) < 3 or not np.isfinite(gs_kt).any():
        return RollSignature(roll, None)
    step = np.diff(t)
    gap = np.r_[gaps(t), True]  # gap[i]: after report i
    rev_gap = np.r_[gap[:-1][::-1], True]
    landing = _run(t, gs_kt, gap, roll_kt)
    takeoff = _run(-t[::-1], gs_kt[::-1], rev_gap, roll_kt)
    roll[:landing + 1] = True
    if takeoff >= 0:
        roll[len(t) - 1 - takeoff:] = True
    start = None
    if takeoff >= 0:
        start = _takeoff_start(t, gs_kt, gap, len(t) - 1 - takeoff, roll_kt,
                               max(FIT_S, 3.0 * float(np.median(step))))
    return RollSignature(roll, start)


def _run(t: np.ndarray, gs: np.ndarray, gap: np.ndarray, roll_kt: float) -> int:
    """Last index of the leading run of roll reports, slowing down (-1: none)."""
    if not gs[0] > roll_kt:
        return -1
    j = 0
    while j + 1 < len(t) and not gap[j] and (gs[j + 1] > roll_kt or _falls(t, gs, gap, j + 1)):
        j += 1
    return j


def _falls(t: np.ndarray, gs: np.ndarray, gap: np.ndarray, i: int) -> bool:
    """Whether the speed falls by more than :data:`CHANGE_KT` from report ``i`` over the
    next :data:`LOOK_S` seconds (at least to the next report), no gap crossed."""
    later = np.arange(i + 1, _before_gap(gap, i) + 1)
    later = later[((t[later] <= t[i] + LOOK_S) | (later == i + 1)) & np.isfinite(gs[later])]
    return bool(len(later)) and bool(gs[i] > gs[later].min() + CHANGE_KT)


def _before_gap(gap: np.ndarray, i: int) -> int:
    """Last index reachable from ``i`` without crossing a gap."""
    return i + int(np.flatnonzero(gap[i:])[0])


def _takeoff_start(t: np.ndarray, gs: np.ndarray, gap: np.ndarray, first: int,
                   roll_kt: float, reach_s: float) -> float | None:
    """The kink of the two-phase fit of the speeds from ``reach_s`` before the take-off
    roll's ``first`` report to its first report faster than ``roll_kt``."""
    fast = first
    while fast < len(t) - 1 and not gs[fast] > roll_kt:
        fast += 1
    lo = first
    while (lo > 1 and not gap[lo - 2] and t[first] - t[lo - 2] <= reach_s
           and abs(gs[lo - 2] - gs[first - 1]) <= CHANGE_KT):  # one taxi speed before it
        lo -= 1
    lo = max(lo - 1, 0) if first > 0 and not gap[first - 1] else first
    tw, vw = t[lo:fast + 1], gs[lo:fast + 1]
    if len(tw) < 4 or not np.isfinite(vw).all():
        return None
    kinks = np.arange(tw[0], tw[-1], FIT_STEP_S)
    x = np.clip(tw[None, :] - kinks[:, None], 0.0, None)  # [kink, report]
    xc = x - x.mean(axis=1, keepdims=True)
    slope = (xc * (vw - vw.mean())).sum(axis=1) / np.maximum((xc * xc).sum(axis=1), 1e-12)
    fitted = vw.mean() + slope[:, None] * xc
    sse = ((vw[None, :] - fitted) ** 2).sum(axis=1)
    ok = (slope > 0) & ((tw[None, :] <= kinks[:, None]).sum(axis=1) >= 2)
    if not ok.any():
        return None
    return float(kinks[np.flatnonzero(ok)[np.argmin(sse[ok])]])
