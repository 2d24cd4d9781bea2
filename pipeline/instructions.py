"""A route in a controller's words: taxi via, hold short, cross, line up, enter the stand.

From a :class:`~pipeline.router.Route` and its graph:

- ``via``: the taxiway refs of the segments driven, in order, consecutive
  duplicates merged; an unnamed piece is folded into the named one before it
  (or after it, at the start), stand links and stand ways are not taxiways and
  are left out, a route with no named taxiway at all is ``["unnamed link"]``;
- ``hold_short``: every holding position the route passes (its ref, the runway
  after ``@`` in the ref when there is one, node, distance from the start);
- ``runway_crossings``: every runway crossed (:func:`pipeline.runways.crossed_runways`);
- ``instructions``: the steps a controller would say, ordered by distance:
  ``taxi`` (one per via ref), ``hold_short``, ``cross``, then ``line_up``
  (destination a runway) or ``enter_stand`` (destination a stand or gate);
- ``text``: the same as one line, e.g. ``"taxi via W2 W1, hold short 06/24 at
  W42, line up 06"``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.cost_model import StateGraph
from pipeline.router import Route
from pipeline.runways import crossed_runways

NOT_TAXIWAYS = ("stand_link", "parking_position")
UNNAMED = "unnamed link"


@dataclass(frozen=True)
class Instructions:
    """What :func:`describe` says about one route (see the module doc)."""

    via: list[str]
    hold_short: list[dict[str, Any]]
    runway_crossings: list[dict[str, Any]]
    steps: list[dict[str, Any]] = field(default_factory=list)

    @property
    def text(self) -> str:
        """The route as one line of a clearance."""
        parts: list[str] = []
        for step in self.steps:
            kind, ref = step["kind"], step["ref"]
            if kind == "taxi":
                if parts and parts[-1].startswith("taxi via"):
                    parts[-1] += f" {ref}"
                else:
                    parts.append(f"taxi via {ref}")
            elif kind == "hold_short":
                runway = step.get("runway")
                parts.append(f"hold short {runway} at {ref}" if runway else f"hold at {ref}")
            elif kind == "cross":
                parts.append(f"cross {ref}")
            elif kind == "line_up":
                parts.append(f"line up {ref}")
            elif kind == "enter_stand":
                parts.append(f"enter stand {ref}")
        return ", ".join(parts)

    def to_dict(self) -> dict[str, Any]:
        return {"via": self.via, "hold_short": self.hold_short,
                "runway_crossings": self.runway_crossings, "instructions": self.steps,
                "text": self.text}


def describe(graph: StateGraph, route: Route, *, line_up: str | None = None) -> Instructions:
    """The controller's description of ``route`` (``line_up``: the runway it lines up on)."""
    net = graph.net
    seg = net.segments
    k = route.segment_ids
    dist = np.concatenate([[0.0], np.cumsum(graph.length_m[route.states])])  # at each node
    refs = _column(seg, "ref", k)
    aeroway = _column(seg, "aeroway", k)
    steps: list[dict[str, Any]] = []
    via: list[str] = []
    pending_unnamed = False
    for i, (ref, kind) in enumerate(zip(refs, aeroway, strict=True)):
        if kind in NOT_TAXIWAYS or kind == "runway":
            continue
        if not ref:
            pending_unnamed = pending_unnamed or not via
            continue
        if via and via[-1] == ref:
            continue
        via.append(ref)
        steps.append(_step("taxi", ref, route, i, dist))
    if not via and (pending_unnamed or len(k)):
        via = [UNNAMED]
        steps.insert(0, _step("taxi", UNNAMED, route, 0, dist))
    holds = _holds(graph, route, dist)
    crossings = [{"ref": ref, "node": int(route.node_ids[i]), "distance_m": float(dist[i])}
                 for i, ref in crossed_runways(graph, route.states)]
    steps += [{"kind": "hold_short", **h} for h in holds]
    steps += [{"kind": "cross", **c} for c in crossings]
    steps.sort(key=lambda s: (s["distance_m"], _ORDER[s["kind"]]))
    last = int(route.nodes[-1])
    if line_up is not None:
        steps.append({"kind": "line_up", "ref": line_up, "node": int(route.node_ids[-1]),
                      "distance_m": float(dist[-1])})
    elif "kind" in net.nodes and net.nodes["kind"].iloc[last] in ("stand", "gate"):
        stand = net.nodes["ref"].iloc[last] if "ref" in net.nodes else None
        steps.append({"kind": "enter_stand", "ref": stand if isinstance(stand, str) else
                      str(int(route.node_ids[-1])), "node": int(route.node_ids[-1]),
                      "distance_m": float(dist[-1])})
    return Instructions(via, holds, crossings, [_typed(s) for s in steps])


_ORDER = {"hold_short": 0, "cross": 1, "taxi": 2, "line_up": 3, "enter_stand": 4}


def _step(kind: str, ref: str, route: Route, i: int, dist: np.ndarray) -> dict[str, Any]:
    return {"kind": kind, "ref": ref, "node": int(route.node_ids[i]),
            "distance_m": float(dist[i])}


def _typed(step: dict[str, Any]) -> dict[str, Any]:
    """Every step with the same keys and types (``runway`` empty when it has none)."""
    return {"kind": str(step["kind"]), "ref": str(step["ref"]), "node": int(step["node"]),
            "distance_m": round(float(step["distance_m"]), 1),
            "runway": str(step.get("runway") or "")}


def _holds(graph: StateGraph, route: Route, dist: np.ndarray) -> list[dict[str, Any]]:
    nodes = graph.net.nodes
    if "kind" not in nodes:
        return []
    kind = nodes["kind"].to_numpy()
    ref = nodes["ref"].to_numpy() if "ref" in nodes else np.full(len(nodes), None)
    typ = (nodes["holding_type"].to_numpy() if "holding_type" in nodes
           else np.full(len(nodes), None))
    out = []
    for i, node in enumerate(route.nodes.tolist()):
        if i == 0 or kind[node] != "holding_position":
            continue
        name = ref[node] if isinstance(ref[node], str) else (
            f"{typ[node]} hold {int(route.node_ids[i])}" if isinstance(typ[node], str)
            else f"hold {int(route.node_ids[i])}")
        runway = name.split("@", 1)[1].strip() if "@" in name else ""
        out.append({"ref": name, "runway": runway, "node": int(route.node_ids[i]),
                    "distance_m": round(float(dist[i]), 1)})
    return out


def _column(seg: Any, name: str, k: np.ndarray) -> list[str]:
    values = seg[name].iloc[k].tolist() if name in seg else [None] * len(k)
    return [v.strip() if isinstance(v, str) and v.strip() else "" for v in values]
