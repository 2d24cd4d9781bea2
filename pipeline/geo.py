"""Small spherical-geometry helpers, vectorised over numpy arrays.

Bearings are compass degrees (0 = north, clockwise) in [0, 360); distances are
metres on a sphere of radius :data:`EARTH_RADIUS_M`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

EARTH_RADIUS_M = 6_371_008.8


def haversine_m(lat1: ArrayLike, lon1: ArrayLike, lat2: ArrayLike, lon2: ArrayLike) -> NDArray:
    """Great-circle distance in metres.

    >>> round(float(haversine_m(0.0, 0.0, 0.0, 1.0)))
    111195
    """
    p1, p2 = np.radians(lat1), np.radians(lat2)
    dp, dl = p2 - p1, np.radians(np.subtract(lon2, lon1))
    h = np.sin(dp / 2) ** 2 + np.cos(p1) * np.cos(p2) * np.sin(dl / 2) ** 2
    return 2 * EARTH_RADIUS_M * np.arcsin(np.sqrt(np.clip(h, 0.0, 1.0)))


def initial_bearing_deg(lat1: ArrayLike, lon1: ArrayLike, lat2: ArrayLike,
                        lon2: ArrayLike) -> NDArray:
    """Initial great-circle bearing from point 1 to point 2, compass degrees in [0, 360).

    >>> [float(initial_bearing_deg(0, 0, *p)) for p in [(1, 0), (0, 1), (-1, 0), (0, -1)]]
    [0.0, 90.0, 180.0, 270.0]
    """
    p1, p2 = np.radians(lat1), np.radians(lat2)
    dl = np.radians(np.subtract(lon2, lon1))
    x = np.sin(dl) * np.cos(p2)
    y = np.cos(p1) * np.sin(p2) - np.sin(p1) * np.cos(p2) * np.cos(dl)
    return np.mod(np.degrees(np.arctan2(x, y)), 360.0)


def heading_change_deg(a: ArrayLike, b: ArrayLike) -> NDArray:
    """Signed smallest turn from bearing ``a`` to bearing ``b``, in [-180, 180).

    >>> float(heading_change_deg(350.0, 10.0)), float(heading_change_deg(10.0, 350.0))
    (20.0, -20.0)
    """
    return np.mod(np.subtract(b, a) + 180.0, 360.0) - 180.0


def local_xy(lat: ArrayLike, lon: ArrayLike, lat0: float, lon0: float) -> NDArray:
    """Equirectangular metres around ``(lat0, lon0)``; shape ``(n, 2)`` (x east, y north).

    Accurate to well under 0.1 % over an airport (a few km), which is all the
    snapping and crossing searches need; lengths and bearings use the sphere.
    """
    k = np.pi / 180.0 * EARTH_RADIUS_M
    x = (np.asarray(lon, dtype=float) - lon0) * k * np.cos(np.radians(lat0))
    y = (np.asarray(lat, dtype=float) - lat0) * k
    return np.column_stack([x, y])


def densify(a_xy: NDArray, b_xy: NDArray, step_m: float) -> tuple[NDArray, NDArray]:
    """Points every ``step_m`` or less along each segment ``a -> b`` (ends included).

    Returns the points ``(m, 2)`` and, for each, the index of its segment.
    """
    length = np.hypot(*(b_xy - a_xy).T)
    counts = np.ceil(length / step_m).astype(np.int64) + 1
    seg = np.repeat(np.arange(len(a_xy)), counts)
    starts = np.cumsum(counts) - counts
    k = np.arange(len(seg)) - starts[seg]
    t = k / np.maximum(counts - 1, 1)[seg]
    return a_xy[seg] + t[:, None] * (b_xy - a_xy)[seg], seg


def segment_intersections(p1: NDArray, p2: NDArray, q1: NDArray,
                          q2: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Proper crossings of segment pairs ``p1p2`` x ``q1q2`` (touching ends excluded).

    Returns ``(hit, t, u)``: a mask and the fractions along ``p`` and ``q``.

    >>> z = np.zeros((1, 2)); hit, t, u = segment_intersections(
    ...     z, np.array([[2.0, 0]]), np.array([[1.0, -1]]), np.array([[1.0, 1]]))
    >>> bool(hit[0]), float(t[0]), float(u[0])
    (True, 0.5, 0.5)
    """
    r, s, qp = p2 - p1, q2 - q1, q1 - p1
    den = r[:, 0] * s[:, 1] - r[:, 1] * s[:, 0]
    ok = np.abs(den) > 1e-12
    den = np.where(ok, den, 1.0)
    t = (qp[:, 0] * s[:, 1] - qp[:, 1] * s[:, 0]) / den
    u = (qp[:, 0] * r[:, 1] - qp[:, 1] * r[:, 0]) / den
    eps = 1e-9
    hit = ok & (t > eps) & (t < 1 - eps) & (u > eps) & (u < 1 - eps)
    return hit, t, u


def project_on_segments(point: NDArray, a_xy: NDArray, b_xy: NDArray) -> tuple[NDArray, NDArray]:
    """Fraction ``t`` in [0, 1] of the nearest point on each segment, and its distance.

    Broadcasts over leading axes (the last axis holds x, y).

    >>> t, d = project_on_segments(np.array([1.0, 1.0]), np.zeros((1, 2)), np.array([[2.0, 0]]))
    >>> float(t[0]), float(d[0])
    (0.5, 1.0)
    """
    # x and y apart: the same sums as over the last axis, without reductions over 2 values
    px, py = point[..., 0], point[..., 1]
    ax, ay = a_xy[..., 0], a_xy[..., 1]
    abx, aby = b_xy[..., 0] - ax, b_xy[..., 1] - ay
    denom = np.maximum(abx * abx + aby * aby, 1e-18)
    t = np.clip(((px - ax) * abx + (py - ay) * aby) / denom, 0.0, 1.0)
    return t, np.hypot(px - (ax + t * abx), py - (ay + t * aby))
