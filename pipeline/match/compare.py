"""Real against optimal: per flight, per stand group and runway, and the speed calibration.

Per matched flight, the router's optimal route between the same ends
(:func:`pipeline.router.astar`; after a landing roll, from the exit with the
roll's heading, so the same runway exit; before a take-off roll, to the same
entry with a last move that can line up onto the roll, :func:`lineup_route`)
is set beside the driven taxi path,
priced by the same cost model (:func:`pipeline.router.make_route`, forbidden
moves priced too since real paths may contain them). Scores are validation's
(:mod:`pipeline.metrics`): ``delta = min(100, 100 N_optimal / N_real)``, the
cost ratio and exact match. Extra time is the real taxi time (holding
included) less the optimal route's unimpeded taxi time, so an aircraft that
drove the optimal route at the model's speeds without stopping has delta 100
and extra time 0 (up to the timing error of the reports).

Per (kind, stand group, runway): flights, the median optimal (model
unimpeded) taxi time, the ``unimpeded_percentile`` of real taxi times (the
statistical unimpeded time of performance reviews), and the mean additional
time against each.

Calibration: the median real speed of fully observed taxi segments without a
stop, at least ``calibration_min_m`` long, per cost-model class: straight and
turning (the cost model's rule), and by aeroway: taxilane and stand
(``parking_position``, ``stand_link``). The result names the config keys to
set (``route.straight_speed_kt`` ...).
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
import pandas as pd

from pipeline import metrics
from pipeline.config import MatchConfig
from pipeline.cost_model import STAND_KINDS, StateGraph, heading_change
from pipeline.errors import RoutingError
from pipeline.match.timeline import Timeline
from pipeline.router import Route, astar, make_route, route_between

STAND_AEROWAYS = ("parking_position", "stand_link")
CALIBRATED = {"straight": "route.straight_speed_kt", "turn": "route.turn_speed_kt",
              "taxilane": "annotate_segments.taxilane_speed_kt",
              "stand": "annotate_segments.stand_speed_kt"}


def compare_flight(graph: StateGraph, tl: Timeline, moved: bool = True) -> dict[str, Any]:
    """The optimal route between the flight's taxi ends and the scores against it.

    ``optimal`` is False (and the scores NaN) when the flight did not move, its ends
    coincide, or no legal route joins them.
    """
    states = tl.taxi_states
    origin, destination = int(graph.tail[states[0]]), int(graph.head[states[-1]])
    real = _price(graph, states, tl.heading_deg)
    out = {"origin_id": int(graph.net.node_ids[origin]),
           "destination_id": int(graph.net.node_ids[destination]),
           "n_real": real["n_nodes"], "cost_real_s": real["cost_s"],
           "length_real_m": real["length_m"], "model_time_real_s": real["taxi_time_s"]}
    try:
        if origin == destination or not moved:
            raise RoutingError("nothing to compare")
        best = (lineup_route(graph, origin, int(tl.roll_states[0]))
                if tl.kind == "departure" and len(tl.roll_states)
                else astar(graph, origin, destination, tl.heading_deg))
    except RoutingError:
        return {**out, "optimal": False, "n_optimal": 0, "cost_optimal_s": math.nan,
                "length_optimal_m": math.nan, "taxi_time_optimal_s": math.nan,
                "delta": math.nan, "cost_ratio": math.nan, "exact_match": False,
                "extra_distance_m": math.nan, "extra_time_s": math.nan,
                "share_on_optimal": math.nan, "optimal_states": []}
    on = np.isin(states, best.states)
    lengths = graph.length_m[states]
    return {**out, "optimal": True, "n_optimal": best.n_nodes, "cost_optimal_s": best.cost_s,
            "length_optimal_m": best.length_m, "taxi_time_optimal_s": best.taxi_time_s,
            "delta": float(metrics.success_coefficient(best.n_nodes, real["n_nodes"], True)),
            "cost_ratio": float(metrics.cost_ratio(best.cost_s, real["cost_s"], True)),
            "exact_match": bool(metrics.exact_match(best.cost_s, real["cost_s"], True)),
            "extra_distance_m": real["length_m"] - best.length_m,
            "extra_time_s": tl.figures["taxi_time_s"] - best.taxi_time_s,
            "share_on_optimal": float(lengths[on].sum() / max(lengths.sum(), 1e-9)),
            "optimal_states": best.states.tolist()}


def lineup_route(graph: StateGraph, origin: int, roll: int) -> Route:
    """The optimal route from ``origin`` to the runway entry ``tail(roll)`` that can line
    up onto the take-off roll's first state ``roll`` (:func:`pipeline.router.route_between`
    with the entry's allowed last moves as its ends, the line-up turn priced as in
    :func:`pipeline.runways.lineup_ends`); the route returned is the taxi part alone
    (priced without the line-up turn, like the real path it is compared with).

    Raises
    ------
    RoutingError
        No legal route to the entry that can line up.
    """
    entry = int(graph.tail[roll])
    into = np.flatnonzero((graph.head == entry) & graph.enabled & (np.arange(graph.n_states)
                                                                     != (roll ^ 1)))
    theta = heading_change(graph.bearing_end[into], graph.bearing_start[roll])
    ok = theta <= graph.params.max_turn_deg + 1e-9
    ends = (into[ok], graph.params.turn_penalty_s_per_deg * theta[ok])
    route = route_between(graph, [(origin, None)], ends, f"the runway entry node "
                                                         f"{int(graph.net.node_ids[entry])}")
    return make_route(graph, route.states)


def _price(graph: StateGraph, states: np.ndarray, heading: float | None) -> dict[str, float]:
    """Cost-model figures of a driven path; pieces that do not chain are priced apart."""
    cuts = np.flatnonzero(graph.head[states[:-1]] != graph.tail[states[1:]]) + 1
    total = {"cost_s": 0.0, "taxi_time_s": 0.0, "length_m": 0.0, "n_nodes": 0}
    for k, part in enumerate(np.split(states, cuts)):
        route = make_route(graph, part, heading if k == 0 else None, allow_forbidden=True)
        total["cost_s"] += route.cost_s
        total["taxi_time_s"] += route.taxi_time_s
        total["length_m"] += route.length_m
        total["n_nodes"] += route.n_nodes
    return total


def stand_of(graph: StateGraph, tl: Timeline) -> str:
    """Stand or gate ref (else name, else node id) at the flight's stand end; '' if none."""
    nodes = graph.net.nodes
    if "kind" not in nodes or len(tl.taxi_states) == 0:
        return ""
    ends = ([graph.tail[tl.taxi_states[0]]] if tl.kind == "departure"
            else [graph.head[tl.taxi_states[-1]]] if tl.kind == "arrival"
            else [graph.tail[tl.taxi_states[0]], graph.head[tl.taxi_states[-1]]])
    for node in ends:
        if nodes["kind"].iat[node] in STAND_KINDS:
            for column in ("ref", "name"):
                value = nodes[column].iat[node] if column in nodes else None
                if isinstance(value, str) and value.strip():
                    return value.strip()
            return str(int(graph.net.node_ids[node]))
    return ""


def stand_group(stand: str) -> str:
    """Leading letters of a stand ref (``K30`` -> ``K``), else the ref; '?' when unknown.

    >>> stand_group("K30"), stand_group("F211"), stand_group("12"), stand_group("")
    ('K', 'F', '12', '?')
    """
    if not stand:
        return "?"
    match = re.match(r"[A-Za-z]+", stand)
    return match.group(0).upper() if match else stand


def runway_of(graph: StateGraph, tl: Timeline) -> str:
    """Runway designator of the roll (the ``ref`` part closest to its heading); '' if none.

    ``06/24`` rolled at 062 degrees is ``06``.
    """
    if len(tl.roll_states) == 0 or "ref" not in graph.net.segments:
        return ""
    refs = graph.net.segments["ref"].to_numpy()[tl.roll_states // 2]
    ref = next((r for r in refs if isinstance(r, str) and r.strip()), "")
    parts = [p.strip() for p in ref.split("/") if p.strip()]
    heading = float(graph.bearing_start[tl.roll_states[0]])
    scored = []
    for part in parts:
        digits = re.match(r"\d+", part)
        if digits:
            diff = abs((int(digits.group(0)) * 10 - heading + 180.0) % 360.0 - 180.0)
            scored.append((diff, part))
    return min(scored)[1] if scored else ref


def group_table(flights: pd.DataFrame, cfg: MatchConfig) -> pd.DataFrame:
    """Unimpeded and additional taxi time per (kind, stand group, runway)."""
    optimal = (flights["optimal"].fillna(False).astype(bool) if "optimal" in flights
               else pd.Series(False, index=flights.index))
    ok = flights[flights["matched"].astype(bool) & optimal]
    rows = []
    keys = ["kind", "stand_group", "runway"]
    for (kind, group, runway), part in (ok.groupby(keys, sort=True) if len(ok) else []):
        real = part["taxi_time_s"].to_numpy(float)
        p = float(np.percentile(real, cfg.unimpeded_percentile))
        rows.append({"kind": kind, "stand_group": group, "runway": runway, "flights": len(part),
                     "taxi_time_median_s": float(np.median(real)),
                     "unimpeded_model_s": float(part["taxi_time_optimal_s"].median()),
                     "unimpeded_percentile_s": p,
                     "additional_model_mean_s": float(part["extra_time_s"].mean()),
                     "additional_percentile_mean_s": float(np.mean(real - p))})
    return pd.DataFrame(rows, columns=["kind", "stand_group", "runway", "flights",
                                       "taxi_time_median_s", "unimpeded_model_s",
                                       "unimpeded_percentile_s", "additional_model_mean_s",
                                       "additional_percentile_mean_s"])


def calibration(segments: pd.DataFrame, graph: StateGraph, cfg: MatchConfig
                ) -> dict[str, dict[str, Any]]:
    """Median real speed per cost-model class (see the module doc), with the key to set."""
    usable = segments[segments["in_taxi"] & segments["observed"] & ~segments["stopped"]
                      & (segments["length_m"] >= cfg.calibration_min_m)
                      & np.isfinite(segments["speed_kt"])]
    stand = usable["aeroway"].isin(STAND_AEROWAYS)
    classes = {
        "straight": usable[~usable["turning"] & usable["aeroway"].isin(("taxiway", "runway"))],
        "turn": usable[usable["turning"] & usable["aeroway"].isin(("taxiway", "runway"))],
        "taxilane": usable[usable["aeroway"] == "taxilane"],
        "stand": usable[stand],
    }
    current = {"straight": graph.params.straight_speed_kt, "turn": graph.params.turn_speed_kt}
    out = {}
    for name, rows in classes.items():
        speeds = rows["speed_kt"].to_numpy(float)
        out[name] = {"key": CALIBRATED[name], "segments": len(speeds),
                     "median_kt": float(np.median(speeds)) if len(speeds) else None,
                     "p25_kt": float(np.percentile(speeds, 25)) if len(speeds) else None,
                     "p75_kt": float(np.percentile(speeds, 75)) if len(speeds) else None,
                     "current_kt": current.get(name)}
    return out


def calibration_config(calib: dict[str, dict[str, Any]]) -> dict[str, dict[str, float]]:
    """The calibrated speeds as config sections, to paste into a YAML config.

    >>> calibration_config({"turn": {"key": "route.turn_speed_kt", "median_kt": 11.04}})
    {'route': {'turn_speed_kt': 11.0}}
    """
    out: dict[str, dict[str, float]] = {}
    for c in calib.values():
        if c.get("median_kt") is not None:
            section, key = c["key"].split(".", 1)
            out.setdefault(section, {})[key] = round(float(c["median_kt"]), 1)
    return out


def calibration_overrides(calib: dict[str, dict[str, Any]]) -> list[str]:
    """``--set`` lines a user can apply (classes with a median only).

    >>> calibration_overrides({"turn": {"key": "route.turn_speed_kt", "median_kt": 11.04}})
    ['route.turn_speed_kt=11.0']
    """
    return [f"{c['key']}={c['median_kt']:.1f}" for c in calib.values()
            if c.get("median_kt") is not None]
