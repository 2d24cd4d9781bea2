"""``route``: load the graph, resolve endpoints, route one pair or a batch of pairs.

One pair uses A* (:func:`pipeline.router.astar`); a batch groups pairs by
destination and follows rows of a cost-to-go table cached under
``<artifacts>/cache/`` (:func:`pipeline.router.cached_cost_to_go_table`).
``plain=True`` gives the plain shortest path by length instead (:mod:`pipeline.plain_route`).
Batch outputs record the graph artifact and the ``route`` config they were
computed with (Parquet key-value metadata ``airground``, or a ``.json``
sidecar next to a CSV).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.artifacts import Artifact, ArtifactStore
from pipeline.config import RouteConfig, section_dict
from pipeline.cost_model import StateGraph
from pipeline.endpoints import Endpoint, EndpointIndex
from pipeline.errors import InputDataError, RoutingError, UsageError
from pipeline.instructions import Instructions, describe
from pipeline.network import Network, load_network
from pipeline.paths import check_input_file, check_writable, utf8_problem
from pipeline.plain_route import plain_route, plain_routes, sharp_turns, wrong_way
from pipeline.progress import ProgressCallback, no_progress
from pipeline.router import (
    Route,
    astar,
    cached_cost_to_go_table,
    follow_table,
    make_route,
    no_route_reason,
    node_ends,
    route_between,
    route_via,
)
from pipeline.runways import exit_starts, lineup_ends

log = logging.getLogger(__name__)

ROUTE_COLUMNS = ["from", "to", "from_node", "to_node", "nodes", "segments", "cost_s",
                 "taxi_time_s", "length_m", "n_nodes", "max_turn_deg", "sharp_turns",
                 "wrong_way", "error"]


@dataclass
class Router:
    """One graph ready for routing: network, state graph, endpoint names, its artifact."""

    net: Network
    graph: StateGraph
    artifact: Artifact
    cache_dir: Path
    endpoints: EndpointIndex = field(init=False)

    def __post_init__(self) -> None:
        self.endpoints = EndpointIndex(self.net, f"graph {self.artifact.id}")

    def table(self, destinations: np.ndarray) -> np.ndarray:
        """Cost-to-go table float32 [D, 2S] to these dense node indices, cached on disk."""
        return cached_cost_to_go_table(self.graph, destinations, self.cache_dir,
                                       self.artifact.fingerprint)

    @property
    def meta(self) -> dict[str, Any]:
        """What results depend on: the graph artifact and the route config."""
        return {"graph_artifact": self.artifact.id, "graph_fingerprint": self.artifact.fingerprint,
                "route": section_dict(self.graph.params)}


@dataclass(frozen=True)
class RouteResult:
    """A routed pair: the endpoints as resolved and the route (optimal or plain)."""

    origin: Endpoint
    destination: Endpoint
    route: Route
    plain: bool
    sharp_turns: int
    wrong_way: int
    said: Instructions

    def to_dict(self) -> dict[str, Any]:
        return {**self.route.to_dict(), "from": self.origin.label, "to": self.destination.label,
                "plain": self.plain, "sharp_turns": self.sharp_turns,
                "wrong_way": self.wrong_way, **self.said.to_dict()}


def load_router(store: ArtifactStore, graph_ref: str = "latest", cfg: RouteConfig | None = None,
                *, airport: str | None = None) -> Router:
    """Load the graph artifact (``latest`` of ``airport``, an id or a folder) for routing.

    Raises
    ------
    ArtifactError
        No such graph, corrupt, stale, or written with another schema version.
    """
    net, artifact = load_network(store, graph_ref, label=airport)
    graph = StateGraph.build(net, cfg or RouteConfig())
    log.info("Loaded graph %s: %s nodes, %s states, %s allowed transitions", artifact.id,
             f"{net.n_nodes:,}", f"{graph.n_states:,}", f"{len(graph.trans_dst):,}")
    return Router(net, graph, artifact, store.root / "cache")


def route_pair(router: Router, origin: str, destination: str, *,
               heading_deg: float | None = None, plain: bool = False,
               via: list[str] | None = None) -> RouteResult:
    """Route one pair of endpoint names (see :mod:`pipeline.endpoints`).

    ``via``: taxiway refs the route must drive in that order
    (:func:`pipeline.router.route_via`; not with ``plain``).

    Raises
    ------
    RoutingError
        Unknown or ambiguous names, the same node twice, or no legal route (says why).
    UsageError
        ``via`` with ``plain``.
    """
    if via and plain:
        raise UsageError("--via constrains the optimal route; drop --plain or --via.")
    a = router.endpoints.resolve(origin, "departure")
    b = router.endpoints.resolve(destination, "destination")
    if a.node == b.node:
        raise RoutingError(f"departure {origin!r} and destination {destination!r} are the same "
                           f"node {a.node_id}; pick two different ends.")
    graph = router.graph
    line_up = None
    if plain:
        route = plain_route(graph, a.node, b.node)
    elif a.runway is None and b.runway is None and not via:
        route = astar(graph, a.node, b.node, heading_deg)
    else:
        origins: list[tuple[int, float | None]] = (
            list(exit_starts(graph, a.runway)) if a.runway is not None
            else [(a.node, heading_deg)])
        ends = lineup_ends(graph, b.runway) if b.runway is not None else node_ends(graph, b.node)
        route = (route_via(graph, origins, ends, via, b.label) if via
                 else route_between(graph, origins, ends, b.label))
        line_up = b.runway.name if b.runway is not None else None
    return RouteResult(a, b, route, plain, sharp_turns(route, graph.params.max_turn_deg),
                       wrong_way(graph, route), describe(graph, route, line_up=line_up))


def route_steps(router: Router, route: Route) -> pd.DataFrame:
    """One row per segment driven: refs, names, heading change, speed, seconds."""
    seg = router.net.segments
    k = route.segment_ids

    def column(name: str) -> list[str]:
        values = seg[name].iloc[k].tolist() if name in seg else [None] * len(k)
        return [v if isinstance(v, str) else "" for v in values]

    return pd.DataFrame({
        "step": np.arange(1, len(k) + 1), "segment": k, "ref": column("ref"),
        "name": column("name"), "aeroway": column("aeroway"),
        "from": route.node_ids[:-1], "to": route.node_ids[1:],
        "turn_deg": np.round(route.theta_deg, 1), "speed_kt": route.speed_kt,
        "length_m": np.round(router.graph.length_m[route.states], 1),
        "seconds": np.round(route.seconds, 2),
    })


def route_geojson(router: Router, result: RouteResult) -> dict[str, Any]:
    """A FeatureCollection: the whole route as one LineString, then one feature per segment."""
    geometry = router.net.segments["geometry"]
    lines = []
    for k, forward in zip(result.route.segment_ids, result.route.forward, strict=True):
        line = [list(map(float, p)) for p in geometry.iloc[int(k)]]
        lines.append(line if forward else line[::-1])
    whole = [p for i, line in enumerate(lines) for p in (line if i == 0 else line[1:])]
    steps = route_steps(router, result.route).astype(object)
    summary = {k: v for k, v in result.to_dict().items()
               if k not in ("nodes", "segments", "instructions", "hold_short", "runway_crossings")}
    summary["via"] = " ".join(result.said.via)
    features = [{"type": "Feature", "geometry": {"type": "LineString", "coordinates": whole},
                 "properties": summary}]
    for props, line in zip(steps.to_dict("records"), lines, strict=True):
        features.append({"type": "Feature", "properties": _plain_values(props),
                         "geometry": {"type": "LineString", "coordinates": line}})
    features += _points(router, result)
    return {"type": "FeatureCollection", "attribution": "© OpenStreetMap contributors",
            "meta": router.meta, "features": features}


def _points(router: Router, result: RouteResult) -> list[dict[str, Any]]:
    """Point features: departure, holding positions, crossings, destination (same keys)."""
    net, route = router.net, result.route
    where = {int(i): (float(lon), float(lat))
             for i, lon, lat in zip(net.node_ids, net.lon, net.lat, strict=True)}
    length = float(route.length_m)
    points: list[dict[str, Any]] = [
        {"kind": "departure", "ref": result.origin.label, "node": int(route.node_ids[0]),
         "distance_m": 0.0, "runway": ""}]
    points += [s for s in result.said.steps if s["kind"] in ("hold_short", "cross")]
    points.append({"kind": "destination", "ref": result.destination.label,
                   "node": int(route.node_ids[-1]), "distance_m": round(length, 1),
                   "runway": result.destination.runway.ref
                   if result.destination.runway is not None else ""})
    return [{"type": "Feature", "properties": dict(p),
             "geometry": {"type": "Point", "coordinates": list(where[int(p["node"])])}}
            for p in points]


def _plain_values(props: dict[str, Any]) -> dict[str, Any]:
    return {k: (v.item() if hasattr(v, "item") else v) for k, v in props.items()}


# --------------------------------------------------------------------------------- batches


def read_pairs(path: str | Path) -> pd.DataFrame:
    """The ``from,to`` columns of a CSV file (values kept as text).

    Raises
    ------
    InputDataError
        Missing, empty, non-UTF-8 or unparsable file, or missing columns.
    """
    path = check_input_file(path, "pairs file", "pass a CSV with columns from,to")
    try:
        frame = pd.read_csv(path, dtype=str, keep_default_na=False, encoding="utf-8")
    except pd.errors.EmptyDataError:
        raise InputDataError(f"pairs file {path} is empty; pass a CSV with a header line "
                             "from,to and one pair per line.") from None
    except UnicodeDecodeError:  # pandas' offset is within a buffer: find the file's own
        raise InputDataError(f"pairs file {path} is not UTF-8 text ({utf8_problem(path)}); "
                             "save it as a UTF-8 CSV with columns from,to.") from None
    except pd.errors.ParserError as exc:
        reason = str(exc).strip().splitlines()[-1] if str(exc).strip() else "parse error"
        raise InputDataError(f"pairs file {path} is not a readable CSV ({reason}); pass a CSV "
                             "with columns from,to.") from None
    missing = [c for c in ("from", "to") if c not in frame.columns]
    if missing:
        raise InputDataError(f"pairs file {path} lacks column(s) {', '.join(missing)} (has "
                             f"{', '.join(frame.columns) or 'none'}); add a header from,to.")
    return frame[["from", "to"]]


def route_pairs(router: Router, pairs: pd.DataFrame, *, plain: bool = False,
                progress: ProgressCallback = no_progress) -> pd.DataFrame:
    """Route every ``from,to`` pair; one row each with the :data:`ROUTE_COLUMNS`.

    Names are resolved first and all unknown ones reported at once. Pairs with
    no legal route (or the same node twice) get their reason in ``error`` and
    NaN figures instead of stopping the batch.

    Raises
    ------
    InputDataError
        Some names are unknown or ambiguous (lists up to ten).
    """
    origins, destinations, runway_rows = _resolve_all(router, pairs)
    results: list[Route | str] = (_plain_batch(router, origins, destinations) if plain else
                                  _optimal_batch(router, origins, destinations, progress))
    if not plain:  # a runway end lines up / starts at an exit: routed pair by pair
        for i in runway_rows:
            try:
                results[i] = route_pair(router, str(pairs["from"].iloc[i]),
                                        str(pairs["to"].iloc[i])).route
            except RoutingError as exc:
                results[i] = str(exc)
    rows = [_row(router, f, t, o, d, r) for f, t, o, d, r in
            zip(pairs["from"], pairs["to"], origins, destinations, results, strict=True)]
    frame = pd.DataFrame(rows, columns=ROUTE_COLUMNS).astype(
        {"n_nodes": "Int64", "sharp_turns": "Int64", "wrong_way": "Int64", "cost_s": float,
         "taxi_time_s": float, "length_m": float, "max_turn_deg": float})
    failed = int(frame["error"].notna().sum())
    log.info("Routed %s pairs (%s without a route)", f"{len(frame):,}", f"{failed:,}")
    return frame


def batch_summary(routes: pd.DataFrame) -> dict[str, Any]:
    """Headline figures of a :func:`route_pairs` table (what ``route --pairs`` prints)."""
    ok = routes["error"].isna()
    return {"pairs": len(routes), "routed": int(ok.sum()), "without_route": int((~ok).sum()),
            "mean_cost_s": float(routes.loc[ok, "cost_s"].mean()) if ok.any() else None,
            "with_sharp_turns": int((routes.loc[ok, "sharp_turns"] > 0).sum())}


def _resolve_all(router: Router, pairs: pd.DataFrame
                 ) -> tuple[np.ndarray, np.ndarray, list[int]]:
    names = pd.unique(pd.concat([pairs["from"], pairs["to"]]).astype(str))
    node_of: dict[str, int] = {}
    runway: set[str] = set()
    problems = []
    for name in names:
        try:
            end = router.endpoints.resolve(name)
        except RoutingError as exc:
            problems.append(str(exc))
            continue
        node_of[name] = end.node
        if end.runway is not None:
            runway.add(name)
    if problems:
        more = f" (and {len(problems) - 10} more)" if len(problems) > 10 else ""
        raise InputDataError(f"{len(problems)} endpoint name(s) in the pairs cannot be used: "
                             + " | ".join(problems[:10]) + more)
    rows = [i for i, (f, t) in enumerate(zip(pairs["from"].astype(str), pairs["to"].astype(str),
                                              strict=True)) if f in runway or t in runway]
    return (np.array([node_of[str(n)] for n in pairs["from"]], np.int64),
            np.array([node_of[str(n)] for n in pairs["to"]], np.int64), rows)


def _optimal_batch(router: Router, origins: np.ndarray, destinations: np.ndarray,
                   progress: ProgressCallback) -> list[Route | str]:
    unique, rows = np.unique(destinations, return_inverse=True)
    graph = router.graph
    found = follow_table(graph, router.table(unique), rows, origins, destinations)
    results: list[Route | str] = []
    for i, (o, d, states) in enumerate(zip(origins.tolist(), destinations.tolist(), found,
                                           strict=True)):
        results.append(make_route(graph, states) if len(states)
                       else no_route_reason(graph, o, d))
        if i % 500 == 0 or i == len(origins) - 1:
            progress("route", i + 1, len(origins))
    return results


def _plain_batch(router: Router, origins: np.ndarray, destinations: np.ndarray
                 ) -> list[Route | str]:
    routes = plain_routes(router.graph, origins, destinations)
    return [r if r is not None else ("departure and destination are the same node" if o == d
                                     else "no path at all: different connected components")
            for r, o, d in zip(routes, origins, destinations, strict=True)]


def _row(router: Router, name_from: str, name_to: str, o: int, d: int,
         result: Route | str) -> dict[str, Any]:
    ids = router.net.node_ids
    row: dict[str, Any] = {"from": name_from, "to": name_to, "from_node": int(ids[o]),
                           "to_node": int(ids[d])}
    if isinstance(result, str):
        return {**row, "nodes": [], "segments": [], "error": result}
    data = result.to_dict()
    return {**row, **data, "sharp_turns": sharp_turns(result, router.graph.params.max_turn_deg),
            "wrong_way": wrong_way(router.graph, result), "error": None}


OUTPUT_SUFFIXES = (".parquet", ".csv")


def check_output(path: str | Path) -> Path:
    """The batch output path, checked before any routing is done.

    Raises
    ------
    UsageError
        The file name ends in neither ``.parquet`` nor ``.csv``, or it cannot be written
        (a directory, under a file, a read-only folder).
    """
    path = Path(path)
    if path.suffix not in OUTPUT_SUFFIXES:
        raise UsageError(f"output {path} must end in .parquet or .csv (got "
                         f"{path.suffix or 'no suffix'}); pass --out FILE.parquet or FILE.csv.")
    return check_writable(path, "output", fix="pass --out FILE.parquet in a writable folder")


def write_routes(frame: pd.DataFrame, path: str | Path, meta: dict[str, Any]) -> Path:
    """Write a batch as Parquet (nested lists) or CSV (lists as JSON text, ``.json`` sidecar).

    Each file is written to a temporary file in the same folder and then renamed
    over the target (``os.replace``), so a reader never sees a half-written
    file and an interrupted run leaves the previous output intact.

    Raises
    ------
    UsageError
        The file name ends in neither ``.parquet`` nor ``.csv``.
    """
    path = check_output(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".parquet":
        table = pa.Table.from_pandas(frame, schema=_schema(), preserve_index=False)
        table = table.replace_schema_metadata({"airground": json.dumps(meta, sort_keys=True)})
        with _atomic(path) as tmp:
            pq.write_table(table, tmp)
    else:
        out = frame.copy()
        for column in ("nodes", "segments"):
            out[column] = [json.dumps(v) for v in out[column]]
        with _atomic(path) as tmp:
            out.to_csv(tmp, index=False)
        with _atomic(Path(f"{path}.json")) as tmp:
            tmp.write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return path


@contextlib.contextmanager
def _atomic(path: Path) -> Iterator[Path]:
    """A temporary path next to ``path``, renamed onto it on success, removed on failure."""
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _schema() -> pa.Schema:
    segment = pa.struct([("segment_id", pa.int64()), ("forward", pa.bool_())])
    return pa.schema([("from", pa.string()), ("to", pa.string()), ("from_node", pa.int64()),
                      ("to_node", pa.int64()), ("nodes", pa.list_(pa.int64())),
                      ("segments", pa.list_(segment)), ("cost_s", pa.float64()),
                      ("taxi_time_s", pa.float64()), ("length_m", pa.float64()),
                      ("n_nodes", pa.int64()), ("max_turn_deg", pa.float64()),
                      ("sharp_turns", pa.int64()), ("wrong_way", pa.int64()),
                      ("error", pa.string())])
