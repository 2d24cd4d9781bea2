"""Brute-force runway-occupancy checker: sampled positions against runway centrelines.

Independent of pipeline/traffic/operations.py and zones.py on purpose (do not
"deduplicate" it away): it reads the legs table, the segments table
(``aeroway``, ``ref``, ``geometry``) and the traffic's roles and runways, and
re-derives the occupancy rule from the config's words:

- a departure occupies its runway from the end of its last leg for
  ``takeoff_s``;
- an arrival occupies its runway from ``final_approach_s + landing_s`` before
  its scheduled start until that start;
- during an occupancy, no other aircraft may be within ``separation_m`` of the
  runway's centreline (any of its ``aeroway=runway`` segments with that ref),
  but an arrival of the same runway while it vacates (the approach spaces
  arrivals): from its first position until the first at which it is not within
  ``separation_m`` of that centreline. Once clear, it is an aircraft like any
  other (crossing its runway later, say).

Positions are the sampled checker's (:func:`sampled_positions`, every ``dt``);
distances are point-to-polyline in its projection.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from tests.pipeline.traffic.sampled_separation import Lines, sampled_positions

DEPARTURE, ARRIVAL = 1, 2


def polyline_distance(points: np.ndarray, polylines: list[np.ndarray]) -> np.ndarray:
    """Smallest distance of each point to any edge of the polylines (metres)."""
    best = np.full(len(points), np.inf)
    for line in polylines:
        for p, q in zip(line[:-1], line[1:], strict=True):
            d = q - p
            t = np.clip(((points - p) @ d) / max(float(d @ d), 1e-12), 0.0, 1.0)
            best = np.minimum(best, np.hypot(*(points - (p + t[:, None] * d)).T))
    return best


def runway_violations(legs: pd.DataFrame, segments: pd.DataFrame, role: np.ndarray,
                      runway_ref: list[str | None], scheduled_s: np.ndarray, *,
                      takeoff_s: float, landing_s: float, final_approach_s: float,
                      separation_m: float = 60.0, dt: float = 0.5,
                      tolerance_m: float = 0.05) -> pd.DataFrame:
    """Ticks where an aircraft is within ``separation_m`` of a runway another occupies.

    ``legs``: one sample's legs; ``role``, ``runway_ref``, ``scheduled_s``: per
    aircraft (role 0 none, 1 departure, 2 arrival; the runway's ref as in the OSM
    ``ref``, spaces ignored). Returns ``user, intruder, ref, t_s, distance_m``.
    """
    lines = Lines.from_segments(segments)
    positions = sampled_positions(legs, lines, dt)
    xy = positions[["x", "y"]].to_numpy()
    t = positions["tick"].to_numpy() * dt
    who = positions["aircraft"].to_numpy()
    last_exit = legs.groupby("aircraft")["t_exit_s"].max()
    norm = segments["ref"].astype(str).str.replace(" ", "").str.upper()
    rows = []
    for ref in sorted({r for r in runway_ref if r}):
        key = ref.replace(" ", "").upper()
        mine = segments[(segments["aeroway"] == "runway") & (norm == key)]
        polylines = [lines.projection.xy(*np.asarray([list(p) for p in g], float).T)
                     for g in mine["geometry"]]
        near = polyline_distance(xy, polylines) < separation_m - tolerance_m
        # the same runway's arrivals, from their first position until their first one clear
        vacating = np.zeros(len(t), bool)
        for k in range(len(role)):
            if role[k] == ARRIVAL and runway_ref[k] == ref:
                at = np.flatnonzero(who == k)
                at = at[np.argsort(t[at], kind="stable")]
                clear = np.flatnonzero(~near[at])
                vacating[at[:clear[0]] if len(clear) else at] = True
        for user in range(len(role)):
            if runway_ref[user] != ref or role[user] == 0:
                continue
            if role[user] == DEPARTURE:
                if user not in last_exit.index:
                    continue
                lo = float(last_exit[user])
                hi = lo + takeoff_s
            else:
                hi = float(scheduled_s[user])
                lo = hi - final_approach_s - landing_s
            inside = near & (t > lo + 1e-6) & (t < hi - 1e-6) & (who != user)
            if role[user] == ARRIVAL:
                inside &= ~vacating
            for k in np.flatnonzero(inside):
                rows.append((user, int(who[k]), ref, float(t[k]),
                             float(polyline_distance(xy[k:k + 1], polylines)[0])))
    return pd.DataFrame(rows, columns=["user", "intruder", "ref", "t_s", "distance_m"])
