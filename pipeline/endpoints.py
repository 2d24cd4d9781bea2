"""Departure and destination names -> dense node indices.

An endpoint is given as

- an OSM node id (``123456``, or ``node:123456``);
- a stand or gate ref (``K30``, ``stand:K30``, ``gate:A12``);
- a holding-position ref (``hold:W37@07/25``);
- a runway designator (``06``, ``24``, ``9L``, ``runway:09L``): the threshold
  end node where aircraft enter to depart on that designator;
- a node name (``name:V06``).

Matching is case-insensitive and ignores spaces; runway designators also
ignore leading zeros (``09L`` = ``9L``). An unprefixed name is looked up in
every category, node ids included: one node is the answer, several are
ambiguous (the message lists the prefixed choices), none is unknown (the
message lists close matches).

Runway threshold rule. The runway segments whose ``ref`` (``"06/24"``,
``"05L / 23R"``) has the designator as one of its ``/`` parts form the
runway; its two ends are the two of their nodes farthest apart. The threshold
of designator ``NN`` is the end from which the runway runs closest to heading
``NN x 10`` degrees (so ``06`` is the south-west end of ``06/24``: departing
on 06 rolls towards 060). Magnetic variation never flips this choice.
"""

from __future__ import annotations

import difflib
import re
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from pipeline.cost_model import heading_change
from pipeline.errors import RoutingError
from pipeline.geo import haversine_m
from pipeline.network import Network

PREFIXES = {"node": "node", "stand": "stand", "gate": "gate", "hold": "holding_position",
            "holding": "holding_position", "runway": "runway", "rwy": "runway", "name": "name"}
_SHOWN = {"holding_position": "hold"}


@dataclass(frozen=True)
class Endpoint:
    """A resolved endpoint: dense node index, OSM node id and how it was named."""

    node: int
    node_id: int
    label: str


def normalise(text: str) -> str:
    """Case- and space-insensitive form of a name.

    >>> normalise(" 05L / 23r ")
    '05L/23R'
    """
    return re.sub(r"\s+", "", str(text)).upper()


def normalise_designator(text: str) -> str:
    """A runway designator without leading zeros.

    >>> normalise_designator("09l"), normalise_designator("27")
    ('9L', '27')
    """
    text = normalise(text)
    return text.lstrip("0") or "0"


class EndpointIndex:
    """All the names of one network's nodes, for resolving many endpoints fast."""

    def __init__(self, net: Network):
        self.net = net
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
        segments = self.net.segments
        if "aeroway" not in segments or "ref" not in segments:
            return
        runway = segments["aeroway"].to_numpy() == "runway"
        by_ref: dict[str, list[int]] = defaultdict(list)
        for k in np.flatnonzero(runway):
            ref = segments["ref"].iloc[k]
            if isinstance(ref, str) and ref.strip():
                by_ref[normalise(ref)].append(int(k))
        for ref, seg in sorted(by_ref.items()):
            ends = self._runway_ends(np.array(seg))
            for part in ref.split("/"):
                threshold = self._threshold(part, ends)
                if threshold is not None:
                    self.names["runway"][normalise_designator(part)].append(threshold)
                    self.shown.setdefault(("runway", normalise_designator(part)), part)

    def _runway_ends(self, seg: np.ndarray) -> tuple[int, int]:
        net = self.net
        nodes = np.unique(np.concatenate([net.seg_u[seg], net.seg_v[seg]]))
        lat, lon = net.lat[nodes], net.lon[nodes]
        dist = haversine_m(lat[:, None], lon[:, None], lat[None, :], lon[None, :])
        i, j = np.unravel_index(np.argmax(dist), dist.shape)
        a, b = sorted((int(nodes[i]), int(nodes[j])))
        return a, b

    def _threshold(self, designator: str, ends: tuple[int, int]) -> int | None:
        match = re.match(r"^0*(\d{1,2})[LRCG]?$", designator)
        if match is None or ends[0] == ends[1]:
            return None
        heading = int(match.group(1)) * 10.0
        net = self.net
        a, b = ends
        lat, lon = np.radians(net.lat[[a, b]]), np.radians(net.lon[[a, b]])
        bearing_ab = _bearing(lat[0], lon[0], lat[1], lon[1])
        bearing_ba = _bearing(lat[1], lon[1], lat[0], lon[0])
        return a if heading_change(heading, bearing_ab) <= heading_change(heading,
                                                                          bearing_ba) else b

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
            return Endpoint(node, int(self.net.node_ids[node]), f"{_SHOWN.get(cat, cat)} {shown}")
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
                f"of this graph{scope} ({hint}); pass a name listed there or an OSM node id.")


def _bearing(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    dl = lon2 - lon1
    x = np.sin(dl) * np.cos(lat2)
    y = np.cos(lat1) * np.sin(lat2) - np.sin(lat1) * np.cos(lat2) * np.cos(dl)
    return float(np.degrees(np.arctan2(x, y)) % 360.0)


def resolve_endpoint(net: Network, name: str | int, what: str = "endpoint") -> Endpoint:
    """Resolve one name (see the module doc); build an :class:`EndpointIndex` for many."""
    return EndpointIndex(net).resolve(name, what)
