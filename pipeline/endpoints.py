"""Departure and destination names -> dense node indices.

An endpoint is given as

- an OSM node id (``123456``, or ``node:123456``);
- a stand or gate ref (``K30``, ``stand:K30``, ``gate:A12``);
- a holding-position ref (``hold:W37@07/25``);
- a runway designator (``06``, ``24``, ``9L``, ``runway:09L``): as a destination
  the route lines up on it at an entry near its threshold, as a departure it
  starts at one of its exits (:mod:`pipeline.runways`); its node is the
  threshold;
- a node name (``name:V06``).

Matching is case-insensitive and ignores spaces; runway designators also
ignore leading zeros (``09L`` = ``9L``). An unprefixed name is looked up in
every category, node ids included: one node is the answer, several are
ambiguous (the message lists the prefixed choices), none is unknown (the
message lists close matches).

The threshold rule is :mod:`pipeline.runways`'.
"""

from __future__ import annotations

import difflib
import re
from collections import defaultdict
from dataclasses import dataclass

import numpy as np
import pandas as pd

from pipeline.cost_model import StateGraph
from pipeline.errors import RoutingError, UsageError
from pipeline.network import Network
from pipeline.runways import (
    Designator,
    designators,
    exit_starts,
    normalise,
    normalise_designator,
)

PREFIXES = {"node": "node", "stand": "stand", "gate": "gate", "hold": "holding_position",
            "holding": "holding_position", "runway": "runway", "rwy": "runway", "name": "name"}
_SHOWN = {"holding_position": "hold"}


@dataclass(frozen=True)
class Endpoint:
    """A resolved endpoint: dense node index, OSM node id and how it was named.

    ``runway`` is the designator when the name is a runway (the route then lines up
    on it, or starts at one of its exits: :mod:`pipeline.runways`).
    """

    node: int
    node_id: int
    label: str
    runway: Designator | None = None


class EndpointIndex:
    """All the names of one network's nodes, for resolving many endpoints fast."""

    def __init__(self, net: Network, where: str = "the graph"):
        self.net = net
        self.where = where  # how errors name the graph ("graph LFPO-0d5c5d1067")
        self.names: dict[str, dict[str, list[int]]] = defaultdict(lambda: defaultdict(list))
        self.shown: dict[tuple[str, str], str] = {}  # (category, key) -> name as in the data
        self._index_nodes()
        self._index_runways()

    def _index_nodes(self) -> None:
        nodes = self.net.nodes
        kinds = nodes["kind"].astype(str).to_numpy() if "kind" in nodes else None
        for column, category in (("ref", None), ("name", "name")):
            if column not in nodes:
                continue
            for i, value in enumerate(nodes[column].to_numpy()):
                if value is None or (isinstance(value, float) and np.isnan(value)):
                    continue
                cat = category or (str(kinds[i]) if kinds is not None else "ref")
                if cat in ("stand", "gate", "holding_position", "name"):
                    self.names[cat][normalise(value)].append(i)
                    self.shown.setdefault((cat, normalise(value)), str(value).strip())

    def _index_runways(self) -> None:
        self.runways = designators(self.net)
        for key, runway in self.runways.items():
            self.names["runway"][key].append(runway.threshold)
            self.shown.setdefault(("runway", key), runway.name)

    def resolve(self, name: str | int, what: str = "endpoint") -> Endpoint:
        """The node an endpoint name means.

        Raises
        ------
        RoutingError
            Unknown (with close matches) or ambiguous (with the choices) names.
        """
        text = str(name).strip()
        prefix, sep, rest = text.partition(":")
        category = PREFIXES.get(prefix.lower()) if sep else None
        if category is None:
            prefix, rest = "", text
        matches = [] if category not in (None, "node") else self._node_id(rest)
        if category == "node" and not matches:
            raise RoutingError(f"{what} {text!r}: node {rest} is not in the graph; "
                               "pass an OSM node id of this graph.")
        if category != "node":
            matches += self._matches(rest, category)
        nodes = sorted({n for _, _, n in matches})
        if len(nodes) == 1:
            cat, key, node = matches[0]
            shown = self.shown.get((cat, key), key)
            runway = self.runways.get(key) if cat == "runway" else None
            return Endpoint(node, int(self.net.node_ids[node]), f"{_SHOWN.get(cat, cat)} {shown}",
                            runway)
        if nodes:
            choices = ", ".join(f"{_SHOWN.get(c, c)}:{k} (node {self.net.node_ids[n]})"
                                for c, k, n in matches[:12])
            raise RoutingError(f"{what} {text!r} is ambiguous: {choices}; pass one of these "
                               "(a prefix or the node id).")
        raise RoutingError(self._unknown(text, rest, category, what))

    def _node_id(self, rest: str) -> list[tuple[str, str, int]]:
        if not re.fullmatch(r"-?\d+", rest.strip()):
            return []
        hits = np.flatnonzero(self.net.node_ids == int(rest))
        return [("node", str(int(rest)), int(hits[0]))] if len(hits) else []

    def _matches(self, rest: str, category: str | None) -> list[tuple[str, str, int]]:
        found = []
        for cat in sorted(self.names):
            if category not in (None, cat):
                continue
            key = normalise_designator(rest) if cat == "runway" else normalise(rest)
            found += [(cat, key, n) for n in self.names[cat].get(key, [])]
        return found

    def _unknown(self, text: str, rest: str, category: str | None, what: str) -> str:
        known = {f"{_SHOWN.get(c, c)}:{k}" if category else k: k
                 for c in sorted(self.names) if category in (None, c) for k in self.names[c]}
        close = difflib.get_close_matches(normalise(rest), list(known.values()), n=6, cutoff=0.5)
        shown = [label for label, k in known.items() if k in close][:6]
        hint = f"close matches: {', '.join(shown)}" if shown else "no close match"
        scope = f" among {category} names" if category else ""
        return (f"{what} {text!r} is not a node id, stand, gate, holding position or runway "
                f"of this graph{scope} ({hint}); looked up in {self.where}: `airground "
                "endpoints` lists the names it accepts (--airport picks the airport).")


def resolve_endpoint(net: Network, name: str | int, what: str = "endpoint") -> Endpoint:
    """Resolve one name (see the module doc); build an :class:`EndpointIndex` for many."""
    return EndpointIndex(net).resolve(name, what)


ENDPOINT_KINDS = ("stand", "gate", "hold", "runway", "exit")
ENDPOINT_COLUMNS = ["name", "kind", "node_id", "runway", "heading_deg", "use"]


def list_endpoints(index: EndpointIndex, graph: StateGraph | None = None,
                   kind: str | None = None) -> pd.DataFrame:
    """The names ``route --from/--to`` accepts, one row each (:data:`ENDPOINT_COLUMNS`).

    ``name`` is the name as in the data, ``use`` the shortest form that resolves to that
    node (the name, else ``prefix:name``, else the node id when several nodes share the
    name); ``runway`` is a holding position's runway (after ``@`` in its ref), a
    designator's runway ref, an exit's designator; ``heading_deg`` a designator's
    take-off bearing and an exit's landing heading. Exits (``kind="exit"``, the nodes
    an arrival may start at, :func:`pipeline.runways.exit_starts`) need ``graph``.

    Raises
    ------
    UsageError
        ``kind`` is not one of :data:`ENDPOINT_KINDS`.
    """
    check_kind(kind)
    rows = []
    for category in ("stand", "gate", "holding_position"):
        shown = _SHOWN.get(category, category)
        if kind not in (None, shown):
            continue
        for key, nodes in sorted(index.names.get(category, {}).items()):
            name = index.shown.get((category, key), key)
            runway = name.partition("@")[2] if category == "holding_position" else ""
            rows += [(name, shown, node, runway, np.nan, _use(index, shown, name, node))
                     for node in sorted(set(nodes))]
    for rwy in sorted(index.runways.values(), key=lambda r: (r.ref, r.name)):
        if kind in (None, "runway"):
            rows.append((rwy.name, "runway", rwy.threshold, rwy.ref, round(rwy.bearing_deg, 1),
                         _use(index, "runway", rwy.name, rwy.threshold)))
        if kind in (None, "exit") and graph is not None:
            rows += [(f"exit of {rwy.name}", "exit", node, rwy.name, round(heading, 1),
                      str(int(index.net.node_ids[node])))
                     for node, heading in exit_starts(graph, rwy)]
    frame = pd.DataFrame(rows, columns=ENDPOINT_COLUMNS)
    frame["node_id"] = index.net.node_ids[frame["node_id"].to_numpy(np.int64)]
    return frame


def check_kind(kind: str | None) -> None:
    """Refuse a ``kind`` that is not one of :data:`ENDPOINT_KINDS` (None: all).

    Raises
    ------
    UsageError
        Naming the kinds there are.
    """
    if kind is not None and kind not in ENDPOINT_KINDS:
        raise UsageError(f"--kind {kind!r} is not one of {', '.join(ENDPOINT_KINDS)}; pass one "
                         "of them or leave it out for all.")


def _use(index: EndpointIndex, prefix: str, name: str, node: int) -> str:
    """The shortest name that resolves to ``node``: bare, prefixed, or the node id."""
    for text in (name, f"{prefix}:{name}"):
        try:
            if index.resolve(text).node == node:
                return text
        except RoutingError:
            continue
    return str(int(index.net.node_ids[node]))
