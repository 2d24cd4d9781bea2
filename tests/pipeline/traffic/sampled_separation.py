"""Brute-force separation checker: aircraft positions sampled every ``dt`` seconds, all pairs.

Deliberately independent of pipeline/traffic/zones.py and separation.py (and of
pipeline.geo / trajectory.Polylines): it reads only the legs table and the
segment polylines and shares no code with the detector it checks — do not
"deduplicate" it away.

Inputs
------
- ``legs``: the legs table of a simulate artifact (``trajectories.parquet``,
  :meth:`pipeline.traffic.trajectory.Trajectories.legs_frame`): one row per
  driven segment with ``sample, aircraft, leg, segment_id, forward, t_enter_s,
  t_exit_s`` (and ``method`` in an artifact; pairs are only looked for within
  one sample of one method).
- ``segments``: the segments table of an annotate-segments artifact
  (``segment_id`` and ``geometry``, a list of ``[lon, lat]`` points from ``u``
  to ``v``).

Model
-----
- Projection: equirectangular around the centre of the polylines' bounding box
  (x east, y north, metres on a sphere of radius 6,371,008.8 m); over an airport
  (a few km) distances are right to well under 0.1 %.
- An aircraft is on the movement area from the ``t_enter_s`` of its first leg to
  the ``t_exit_s`` of its last leg, both included (a gate delay before the first
  leg and the time after arrival do not count). On a leg it moves at constant
  speed along the polyline (fraction of arc length = fraction of the leg's
  time); between two legs it waits at the node that joins them.
- Sample times are ``tick * dt`` for integer ticks (one clock for everybody).
  At every tick, every unordered pair of present aircraft of the same sample
  closer than ``separation_m`` (straight-line distance) is a close sample; the
  close samples of one pair at consecutive ticks form one encounter. An
  encounter's true start lies in ``(start_s - dt, start_s]`` and its true end in
  ``[end_s, end_s + dt)``.
- To avoid comparing every pair at every tick, positions are binned in square
  cells of side ``separation_m``: two points closer than that are in the same or
  in neighbouring cells, so only those are compared (exact, not a heuristic).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

RADIUS_M = 6_371_008.8
LEG_COLUMNS = ("sample", "aircraft", "leg", "segment_id", "forward", "t_enter_s", "t_exit_s")
ENCOUNTER_COLUMNS = ["sample", "a", "b", "start_s", "end_s", "min_distance_m", "t_min_s",
                     "segment_a", "segment_b", "moving_a", "moving_b", "x_m", "y_m",
                     "lon", "lat", "n_samples"]


@dataclass(frozen=True)
class Projection:
    """Equirectangular metres around ``(lat0, lon0)`` (x east, y north)."""

    lat0: float
    lon0: float

    def xy(self, lon: np.ndarray, lat: np.ndarray) -> np.ndarray:
        """Metres ``[n, 2]`` of points given in degrees."""
        metres_per_degree = np.pi / 180.0 * RADIUS_M
        x = (np.asarray(lon, float) - self.lon0) * metres_per_degree * np.cos(
            np.radians(self.lat0))
        y = (np.asarray(lat, float) - self.lat0) * metres_per_degree
        return np.column_stack([x, y])

    def lonlat(self, xy: np.ndarray) -> np.ndarray:
        """Degrees ``[n, 2]`` (lon, lat) of points given in metres (the inverse of :meth:`xy`)."""
        metres_per_degree = np.pi / 180.0 * RADIUS_M
        lat = self.lat0 + xy[:, 1] / metres_per_degree
        lon = self.lon0 + xy[:, 0] / (metres_per_degree * np.cos(np.radians(self.lat0)))
        return np.column_stack([lon, lat])


@dataclass(frozen=True)
class Lines:
    """Every segment's polyline in metres, with arc length, for points along segments.

    The points of all segments (rows of the table, in its order) are concatenated
    in ``xy``. ``key`` puts every point on one increasing axis: the points of row
    ``r`` sit at ``base[r] + (arc length from u)``, and rows are separated by a
    gap of 1 m, so interpolating ``key -> x, y`` at ``base[r] + s`` with
    ``0 <= s <= length[r]`` (polyline length) only ever uses points of row ``r``.
    """

    projection: Projection
    segment_ids: pd.Index
    xy: np.ndarray
    key: np.ndarray
    base: np.ndarray
    length: np.ndarray

    @classmethod
    def from_segments(cls, segments: pd.DataFrame,
                      centre: tuple[float, float] | None = None) -> Lines:
        """From a segments table (``segment_id``, ``geometry``).

        Parameters
        ----------
        centre
            ``(lat, lon)`` of the projection; default the middle of the bounding box.
        """
        lines = [np.asarray([list(p) for p in g], float).reshape(-1, 2)
                 for g in segments["geometry"]]
        if any(len(line) == 0 for line in lines):
            raise ValueError("a segment has an empty geometry")
        lonlat = np.concatenate(lines)
        if centre is None:
            lo, hi = lonlat.min(axis=0), lonlat.max(axis=0)
            centre = (float(lo[1] + hi[1]) / 2, float(lo[0] + hi[0]) / 2)
        projection = Projection(*centre)
        xy = projection.xy(lonlat[:, 0], lonlat[:, 1])
        keys, bases, lengths, at = [], [], [], 0.0
        start = 0
        for line in lines:
            pts = xy[start:start + len(line)]
            start += len(line)
            arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
            keys.append(at + arc)
            bases.append(at)
            lengths.append(arc[-1])
            at += arc[-1] + 1.0
        return cls(projection, pd.Index(segments["segment_id"].to_numpy(np.int64)), xy,
                   np.concatenate(keys), np.array(bases), np.array(lengths))

    def rows(self, segment_ids: np.ndarray) -> np.ndarray:
        """Row of each segment id; ValueError naming an id the table lacks."""
        rows = self.segment_ids.get_indexer(np.asarray(segment_ids, np.int64))
        if (rows < 0).any():
            raise ValueError(f"segment {int(np.asarray(segment_ids)[rows < 0][0])} is not in "
                             "the segments table")
        return rows

    def point(self, rows: np.ndarray, fraction: np.ndarray) -> np.ndarray:
        """Metres ``[n, 2]`` at ``fraction`` of the arc length from u (0) to v (1) of each row."""
        key = self.base[rows] + np.clip(fraction, 0.0, 1.0) * self.length[rows]
        return np.column_stack([np.interp(key, self.key, self.xy[:, 0]),
                                np.interp(key, self.key, self.xy[:, 1])])


def group_columns(legs: pd.DataFrame) -> list[str]:
    """Columns that separate independent runs: ``sample``, and ``method`` when present."""
    return (["method"] if "method" in legs else []) + ["sample"]


def sampled_positions(legs: pd.DataFrame, lines: Lines, dt: float = 0.1) -> pd.DataFrame:
    """Every aircraft's position at every tick it is on the movement area.

    Returns one row per (aircraft, tick): the group columns, ``aircraft``,
    ``tick``, ``t_s``, ``x``, ``y``, ``segment_id`` (of the leg driven or about to
    be entered) and ``moving`` (False while waiting at a node).
    """
    missing = [c for c in LEG_COLUMNS if c not in legs]
    if missing:
        raise ValueError(f"legs table lacks {missing}")
    groups = group_columns(legs)
    legs = legs.sort_values([*groups, "aircraft", "leg"])
    parts = []
    for key, one in legs.groupby([*groups, "aircraft"], sort=False):
        parts.append(_aircraft_positions(one, lines, dt).assign(
            **dict(zip([*groups, "aircraft"], key, strict=True))))
    if not parts:
        return pd.DataFrame(columns=[*groups, "aircraft", "tick", "t_s", "x", "y",
                                     "segment_id", "moving"])
    return pd.concat(parts, ignore_index=True)


def _aircraft_positions(one: pd.DataFrame, lines: Lines, dt: float) -> pd.DataFrame:
    """Positions of one aircraft (its legs in order) at the ticks between its first and last."""
    t_in, t_out = one["t_enter_s"].to_numpy(float), one["t_exit_s"].to_numpy(float)
    if (t_out < t_in).any() or (t_in[1:] < t_out[:-1] - 1e-9).any():
        raise ValueError(f"legs of aircraft {one['aircraft'].iloc[0]} are not in time order")
    ticks = np.arange(np.ceil(t_in[0] / dt), np.floor(t_out[-1] / dt) + 1).astype(np.int64)
    t = ticks * dt
    # the leg at time t: the first one not yet left (t <= t_exit); before its
    # t_enter the aircraft waits at its tail, which the clip to 0 below gives
    k = np.minimum(np.searchsorted(t_out, t, side="left"), len(one) - 1)
    duration = t_out[k] - t_in[k]
    along = np.clip((t - t_in[k]) / np.where(duration > 0, duration, 1.0), 0.0, 1.0)
    forward = one["forward"].to_numpy(bool)[k]
    segment = one["segment_id"].to_numpy(np.int64)[k]
    xy = lines.point(lines.rows(segment), np.where(forward, along, 1.0 - along))
    return pd.DataFrame({"tick": ticks, "t_s": t, "x": xy[:, 0], "y": xy[:, 1],
                         "segment_id": segment, "moving": t >= t_in[k]})


def equal_pairs(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every ``(i, j)`` with ``left[i] == right[j]`` (a join on integer keys).

    >>> [x.tolist() for x in equal_pairs(np.array([5, 7, 5]), np.array([7, 5, 5]))]
    [[0, 0, 1, 2, 2], [1, 2, 0, 1, 2]]
    """
    order = np.argsort(right, kind="stable")
    ordered = right[order]
    lo = np.searchsorted(ordered, left, side="left")
    count = np.searchsorted(ordered, left, side="right") - lo
    i = np.repeat(np.arange(len(left)), count)
    within = np.arange(len(i)) - np.repeat(np.cumsum(count) - count, count)
    return i, order[np.repeat(lo, count) + within]


def close_samples(positions: pd.DataFrame, separation_m: float) -> pd.DataFrame:
    """Every (tick, unordered pair ``a < b``) of one group closer than ``separation_m``.

    Each position is binned in a square cell of side ``separation_m`` and compared
    with the positions of the same group and tick in its own and the 8
    neighbouring cells. Returns the group columns, ``tick``, ``t_s``, ``a``, ``b``,
    the two positions' other columns (suffixes ``_a``, ``_b``) and ``distance_m``.
    """
    groups = [c for c in ("method", "sample") if c in positions]
    positions = positions.reset_index(drop=True)
    aircraft, x, y = (positions[c].to_numpy() for c in ("aircraft", "x", "y"))
    cell, height = _cell_codes(positions, groups, separation_m)
    row_a, row_b = [], []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            a, b = equal_pairs(cell + dx * height + dy, cell)
            close = (aircraft[a] < aircraft[b]) & (np.hypot(x[a] - x[b], y[a] - y[b])
                                                   < separation_m)
            row_a.append(a[close])
            row_b.append(b[close])
    a, b = np.concatenate(row_a), np.concatenate(row_b)
    side_a = positions.iloc[a].drop(columns=[*groups, "tick"]).reset_index(drop=True)
    side_b = positions.iloc[b].drop(columns=[*groups, "tick", "t_s"]).reset_index(drop=True)
    close = pd.concat([positions.iloc[a][[*groups, "tick"]].reset_index(drop=True),
                       side_a.add_suffix("_a"), side_b.add_suffix("_b")], axis=1)
    close = close.rename(columns={"aircraft_a": "a", "aircraft_b": "b", "t_s_a": "t_s"})
    close["distance_m"] = np.hypot(x[a] - x[b], y[a] - y[b])
    return close.sort_values([*groups, "a", "b", "tick"], ignore_index=True)


def _cell_codes(positions: pd.DataFrame, groups: list[str], separation_m: float
                ) -> tuple[np.ndarray, int]:
    """One int64 per (group, tick, cell column, cell row), with room for shifts by one cell.

    Returns the codes and the stride of one cell column (a shift of ``dx`` columns
    and ``dy`` rows adds ``dx * stride + dy``).
    """
    if positions.empty:
        return np.zeros(0, np.int64), 1
    cx = np.floor(positions["x"].to_numpy(float) / separation_m).astype(np.int64)
    cy = np.floor(positions["y"].to_numpy(float) / separation_m).astype(np.int64)
    cx, cy = cx - cx.min() + 1, cy - cy.min() + 1  # 1 .. max: shifted by one, 0 .. max + 1
    width, height = int(cx.max()) + 2, int(cy.max()) + 2
    run = positions.groupby(groups, sort=False).ngroup().to_numpy(np.int64)
    tick = positions["tick"].to_numpy(np.int64)
    slot = run * (tick.max() - tick.min() + 1) + tick - tick.min()
    return (slot * width + cx) * height + cy, height


def sampled_encounters(legs: pd.DataFrame, segments: pd.DataFrame, separation_m: float = 60.0,
                       dt: float = 0.1, centre: tuple[float, float] | None = None
                       ) -> pd.DataFrame:
    """Encounters closer than ``separation_m``, found by sampling every ``dt`` seconds.

    Returns one row per encounter (consecutive close ticks of one pair): the group
    columns (``method`` when the legs have it, ``sample``), ``a < b`` (aircraft),
    ``start_s``, ``end_s`` (first and last close tick), ``min_distance_m``, and
    where the minimum is: ``t_min_s``, ``segment_a``, ``segment_b``, ``moving_a``,
    ``moving_b``, the midpoint of the two aircraft ``x_m, y_m`` (local metres) and
    ``lon, lat``; ``n_samples`` is the number of close ticks.
    """
    lines = Lines.from_segments(segments, centre)
    groups = group_columns(legs)
    close = close_samples(sampled_positions(legs, lines, dt), separation_m)
    columns = [*groups[:-1], *ENCOUNTER_COLUMNS]
    if close.empty:
        return pd.DataFrame(columns=columns)
    pair = close[[*groups, "a", "b"]]
    new = (pair.ne(pair.shift()).any(axis=1) | close["tick"].diff().ne(1)).to_numpy()
    close["encounter"] = np.cumsum(new)
    at_min = close.loc[close.groupby("encounter")["distance_m"].idxmin()].set_index("encounter")
    span = close.groupby("encounter")["tick"].agg(["min", "max", "size"])
    mid = np.column_stack([at_min["x_a"] + at_min["x_b"], at_min["y_a"] + at_min["y_b"]]) / 2
    lonlat = lines.projection.lonlat(mid)
    out = at_min[[*groups, "a", "b"]].assign(
        start_s=span["min"] * dt, end_s=span["max"] * dt,
        min_distance_m=at_min["distance_m"], t_min_s=at_min["t_s"],
        segment_a=at_min["segment_id_a"], segment_b=at_min["segment_id_b"],
        moving_a=at_min["moving_a"], moving_b=at_min["moving_b"],
        x_m=mid[:, 0], y_m=mid[:, 1], lon=lonlat[:, 0], lat=lonlat[:, 1],
        n_samples=span["size"])
    return out[columns].reset_index(drop=True)


def pair_summary(found: pd.DataFrame) -> dict[str, int]:
    """Counts of a :func:`sampled_encounters` table: encounters and distinct unordered pairs.

    ``pairs_under_30_m`` / ``pairs_under_10_m``: distinct pairs whose closest
    encounter is under 30 m / 10 m.
    """
    keys = [c for c in ("method", "sample") if c in found] + ["a", "b"]
    closest = found.groupby(keys)["min_distance_m"].min()
    return {"encounters": len(found), "pairs": len(closest),
            "pairs_under_30_m": int((closest < 30.0).sum()),
            "pairs_under_10_m": int((closest < 10.0).sum())}
