"""Validation metrics of docs/design.md §7, as pure array functions (no RL, no I/O).

Per scenario, with ``N`` the number of nodes of a route (departure and
destination included) and costs in seconds of the docs/design.md §4 cost model:

- success coefficient (paper eq. 1): ``delta = min(100, 100 * N_optimal / N_agent)``,
  0 for a failed episode (destination not reached);
- cost ratio: ``100 * cost_optimal / cost_agent``, 0 for a failed episode; never
  above 100 by optimality (up to rounding), so it is *not* capped here: a value
  over 100 would expose a router or rollout bug;
- exact match: reached and ``cost_agent`` equals ``cost_optimal`` within a
  relative tolerance of 1e-6 (an optimal route, even if not the one the router
  printed).

Per airport, :func:`summarize` gives the mean, population standard deviation
(``ddof=0``, as numpy), minimum and histogram of delta, the mean cost ratio and
the exact-match and success rates; :func:`missed_thresholds` compares such a
summary with minimums.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

EXACT_RTOL = 1e-6
# Histogram of delta: 5-point bins from 0 to 100, the last one closed ([95, 100]).
DELTA_BIN_EDGES = tuple(float(x) for x in range(0, 105, 5))
SUMMARY_KEYS = ("scenarios", "delta_mean", "delta_std", "delta_min", "delta_median",
                "cost_ratio_mean", "exact_match_rate", "success_rate")


def success_coefficient(n_optimal: Any, n_agent: Any, reached: Any) -> np.ndarray:
    """Paper eq. 1: ``min(100, 100 * N_optimal / N_agent)``, 0 where not reached.

    >>> success_coefficient([10, 10, 10, 5], [10, 12, 8, 0], [True, True, True, False])
    array([100.        ,  83.33333333, 100.        ,   0.        ])
    """
    n_opt = np.asarray(n_optimal, float)
    n_agent = np.asarray(n_agent, float)
    ok = np.asarray(reached, bool) & (n_agent > 0)
    ratio = np.divide(100.0 * n_opt, n_agent, out=np.zeros_like(n_opt), where=ok)
    return np.where(ok, np.minimum(100.0, ratio), 0.0)


def cost_ratio(cost_optimal: Any, cost_agent: Any, reached: Any) -> np.ndarray:
    """``100 * cost_optimal / cost_agent``, 0 where not reached (100 when both costs are 0).

    >>> cost_ratio([90.0, 90.0, 90.0, 0.0], [90.0, 120.0, np.inf, 0.0], [True, True, False, True])
    array([100.,  75.,   0., 100.])
    """
    c_opt = np.asarray(cost_optimal, float)
    c_agent = np.asarray(cost_agent, float)
    reached = np.asarray(reached, bool)
    positive = reached & (c_agent > 0) & np.isfinite(c_agent)
    ratio = np.divide(100.0 * c_opt, c_agent, out=np.zeros_like(c_opt), where=positive)
    both_zero = reached & (c_agent == 0) & (c_opt == 0)
    return np.where(both_zero, 100.0, ratio)


def exact_match(cost_optimal: Any, cost_agent: Any, reached: Any,
                rtol: float = EXACT_RTOL) -> np.ndarray:
    """Reached, with the agent's cost equal to the optimal cost within ``rtol`` (relative).

    >>> exact_match([100.0, 100.0, 100.0], [100.00005, 100.001, 100.0], [True, True, False])
    array([ True, False, False])
    """
    c_opt = np.asarray(cost_optimal, float)
    c_agent = np.asarray(cost_agent, float)
    with np.errstate(invalid="ignore"):
        close = np.abs(c_agent - c_opt) <= rtol * np.maximum(np.abs(c_opt), 1e-12)
    return np.asarray(reached, bool) & np.isfinite(c_agent) & close


def delta_histogram(delta: Any, edges: tuple[float, ...] = DELTA_BIN_EDGES) -> list[int]:
    """Counts of delta in ``edges`` bins (numpy's rule: the last bin is closed).

    >>> delta_histogram([0.0, 50.0, 97.0, 100.0, 100.0], (0.0, 50.0, 95.0, 100.0))
    [1, 1, 3]
    """
    counts, _ = np.histogram(np.asarray(delta, float), bins=np.asarray(edges, float))
    return [int(c) for c in counts]


def summarize(delta: Any, ratio: Any, exact: Any, reached: Any) -> dict[str, Any]:
    """Per-airport figures of docs/design.md §7 from per-scenario arrays.

    Rates are in percent, like delta and the cost ratio.

    >>> s = summarize([100.0, 80.0, 0.0, 100.0], [100.0, 90.0, 0.0, 100.0],
    ...               [True, False, False, True], [True, True, False, True])
    >>> s["delta_mean"], round(s["delta_std"], 3), s["delta_min"], s["success_rate"]
    (70.0, 41.231, 0.0, 75.0)
    >>> s["cost_ratio_mean"], s["exact_match_rate"], s["scenarios"], s["delta_median"]
    (72.5, 50.0, 4, 90.0)
    """
    delta = np.asarray(delta, float)
    if len(delta) == 0:
        raise ValueError("summarize needs at least one scenario")
    return {
        "scenarios": len(delta),
        # a float mean of equal values can fall an ulp outside them: keep it within
        "delta_mean": float(np.clip(delta.mean(), delta.min(), delta.max())),
        "delta_std": float(delta.std(ddof=0)),
        "delta_min": float(delta.min()),
        "delta_median": float(np.median(delta)),
        "delta_hist": delta_histogram(delta),
        "delta_hist_edges": list(DELTA_BIN_EDGES),
        "cost_ratio_mean": float(np.asarray(ratio, float).mean()),
        "exact_match_rate": 100.0 * float(np.asarray(exact, bool).mean()),
        "success_rate": 100.0 * float(np.asarray(reached, bool).mean()),
    }


def missed_thresholds(summary: Mapping[str, Any],
                      minimums: Mapping[str, float | None]) -> list[str]:
    """Figures of a summary below their minimum, as ``"figure 97.1 < 99"`` strings.

    A minimum of ``None`` is not checked.

    >>> missed_thresholds({"delta_mean": 97.1, "success_rate": 100.0},
    ...                   {"delta_mean": 99.0, "success_rate": 100.0, "delta_min": None})
    ['delta_mean 97.1 < 99']
    """
    missed = []
    for figure, minimum in minimums.items():
        if minimum is None:
            continue
        value = float(summary[figure])
        if value < minimum:
            missed.append(f"{figure} {value:.4g} < {minimum:g}")
    return missed


def sharp_turn_rate(max_turn_deg: Any, limit_deg: float = 90.0) -> float:
    """Percent of routes with a heading change above ``limit_deg`` (the plain baseline).

    >>> sharp_turn_rate([10.0, 95.0, 90.0, 170.0])
    50.0
    """
    turns = np.asarray(max_turn_deg, float)
    return 100.0 * float((turns > limit_deg + 1e-9).mean()) if len(turns) else 0.0
