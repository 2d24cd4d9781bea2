"""``build-graph``: OSM extract -> movement network, repairs, junction graph (docs/design.md §3).

Steps, in order, each counted in the summary:

1. validate the ways (missing nodes, no taxiway) and collect every problem;
2. merge duplicate nodes (same coordinates within ``duplicate_tolerance_m``,
   same level);
3. find crossings that share no node: same-level ones are reported (and
   connected when ``connect_crossings``), different ``layer``/``bridge``/
   ``tunnel`` ones are kept apart;
4. connected components: reported, the largest kept unless ``keep_components=all``;
5. attach holding positions, stands (``parking_position`` ways and nodes) and
   gates, recording the snap distance;
6. contract degree-2 shape points into polylines; junctions, dead ends,
   holding positions, stand attachments, crossings and changes of way type,
   ref, name, oneway or level stay nodes.

Node ids are OSM ids; nodes airground creates (snap points, connected
crossings) get negative ids ``-1, -2, ...`` in a deterministic order.
"""

from __future__ import annotations

import itertools
import logging
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from pipeline import geo, spatial
from pipeline.artifacts import (
    MANIFEST,
    Artifact,
    ArtifactStore,
    ArtifactWriter,
    StageResult,
    sha256_file,
)
from pipeline.config import BuildGraphConfig, Config, section_dict
from pipeline.errors import ArtifactError, InputDataError
from pipeline.paths import check_input_file
from pipeline.progress import ProgressCallback, no_progress
from pipeline.stages import BUILD_GRAPH, FETCH_OSM
from pipeline.tables import frame_table, numeric, strings, system_pool, value_counts

if TYPE_CHECKING:
    import pandas as pd

    from pipeline.osm_reader import OsmData

log = logging.getLogger(__name__)

MOVEMENT = ("taxiway", "taxilane", "runway")
STAND_LINK = "stand_link"
_STEP_M = 10.0  # sample spacing of the spatial searches (crossings, snapping)
_ON_VERTEX_M = 1.0  # a snap this close to a vertex attaches to the vertex


@dataclass
class BuiltGraph:
    """The junction graph before annotation, and what the build counted.

    The tables are Arrow (as written); ``nodes`` and ``dropped`` give them as pandas
    frames for callers that want those.
    """

    node_table: pa.Table
    segments: pa.Table
    dropped_table: pa.Table
    summary: dict[str, Any]
    problems: list[str] = field(default_factory=list)

    @property
    def nodes(self) -> pd.DataFrame:
        return self.node_table.to_pandas()

    @property
    def dropped(self) -> pd.DataFrame:
        return self.dropped_table.to_pandas()


@dataclass
class _Net:
    """Working state: node arrays (index = row), the fine edge list, node attributes."""

    osm_id: NDArray[np.int64]
    lat: NDArray[np.float64]
    lon: NDArray[np.float64]
    xy: NDArray[np.float64]
    frame_lat: float  # origin of the local metric frame ``xy``
    frame_lon: float
    ea: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    eb: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    ew: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    next_id: int = -1
    attrs: dict[int, dict[str, Any]] = field(default_factory=lambda: defaultdict(dict))
    must_stay: set[int] = field(default_factory=set)

    new: list[tuple[int, NDArray]] = field(default_factory=list)  # made, not yet in arrays

    def add_node(self, xy: NDArray, osm_id: int | None = None) -> int:
        """A node at local ``xy`` (a synthetic negative id unless one is given): its row.

        The arrays hold it after :meth:`flush`.
        """
        if osm_id is None:
            osm_id, self.next_id = self.next_id, self.next_id - 1
        self.new.append((osm_id, xy))
        return len(self.osm_id) + len(self.new) - 1

    def flush(self) -> None:
        """Append the nodes :meth:`add_node` made to the node arrays."""
        if not self.new:
            return
        k = np.pi / 180.0 * geo.EARTH_RADIUS_M
        xy = np.array([p for _, p in self.new], dtype=float).reshape(-1, 2)
        self.osm_id = np.concatenate([self.osm_id, [i for i, _ in self.new]]).astype(np.int64)
        self.lat = np.concatenate([self.lat, self.frame_lat + xy[:, 1] / k])
        self.lon = np.concatenate([self.lon, self.frame_lon
                                   + xy[:, 0] / (k * np.cos(np.radians(self.frame_lat)))])
        self.xy = np.vstack([self.xy, xy])
        self.new = []


@dataclass
class _Ways:
    """Per-way attributes of the OSM ways kept (row = index into ``OsmData``)."""

    aeroway: NDArray[np.str_]
    level: NDArray[np.int64]
    code: NDArray[np.int64]
    oneway: NDArray[np.int8]
    movement: NDArray[np.bool_]
    stand: NDArray[np.bool_]


# --------------------------------------------------------------------------- entry points


def build_graph(osm: OsmData, cfg: BuildGraphConfig | None = None,
                progress: ProgressCallback = no_progress) -> BuiltGraph:
    """Build the junction graph of one extract.

    Parameters
    ----------
    osm
        What :func:`pipeline.osm_reader.read_osm` read.
    cfg
        The ``build_graph`` config section (defaults when ``None``).
    progress
        Called after each step.

    Raises
    ------
    InputDataError
        No taxiway, or every movement way references nodes the file lacks.
    """
    cfg = cfg or BuildGraphConfig()
    counts: dict[str, Any] = {}
    problems: list[str] = []
    ways = _classify_ways(osm, cfg)
    _validate(osm, ways, counts, problems)
    steps = ["nodes", "crossings", "components", "attach", "contract"]
    progress("build-graph", 0, len(steps), step="validate")
    net, vertex_node, tagged_node = _make_nodes(osm, ways)
    _merge_duplicates(net, osm, ways, vertex_node, tagged_node, cfg, counts)
    _fine_edges(net, osm, ways, vertex_node, counts)
    progress("build-graph", 1, len(steps), step="crossings")
    _crossings(net, osm, ways, cfg, counts, problems)
    progress("build-graph", 2, len(steps), step="components")
    dropped = _components(net, osm, ways, cfg, counts, problems)
    progress("build-graph", 3, len(steps), step="attach")
    links = _attach(net, osm, ways, vertex_node, tagged_node, cfg, counts)
    progress("build-graph", 4, len(steps), step="contract")
    nodes, segments = _contract(net, osm, ways, links, counts)
    progress("build-graph", 5, len(steps), step="done")
    log.info("Built graph with %s junctions and %s segments (%s components, %s dropped)",
             f"{nodes.num_rows:,}", f"{segments.num_rows:,}", counts["components"],
             counts["components_dropped"])
    return BuiltGraph(nodes, segments, dropped, counts, problems)


def run_build_graph(store: ArtifactStore, cfg: Config, source: str | Path,
                    *, force: bool = False,
                    progress: ProgressCallback = no_progress) -> StageResult:
    """Read a path or a fetched ICAO extract, build the graph, write the artifact.

    Reads the ``build_graph`` section of ``cfg``.

    Raises
    ------
    ArtifactError
        ``source`` is neither a file nor an ICAO code with a fetch-osm artifact.
    InputDataError
        The extract cannot make a graph (see :func:`build_graph`).
    """
    from pipeline.osm_reader import read_osm  # osmium: only here (annotate-segments needs none)

    path, label, inputs, extra = _resolve_source(store, source)
    writer, done = store.begin(BUILD_GRAPH, label, config=section_dict(cfg.build_graph),
                               inputs=inputs, extra_inputs=extra, force=force)
    if done is not None:
        return done
    built = build_graph(read_osm(path), cfg.build_graph, progress)
    with writer:
        write_arrow(writer, "nodes.parquet", built.node_table)
        write_arrow(writer, "segments.parquet", built.segments)
        write_arrow(writer, "dropped.parquet", built.dropped_table)
        writer.write_json("report.json", {"problems": built.problems, "source": str(path),
                                          "counts": built.summary})
        return store.finish(writer, built.summary)


def write_arrow(writer: ArtifactWriter, name: str, table: pa.Table) -> None:
    """Write an Arrow table as Parquet into an artifact writer (keeps nested list types)."""
    with system_pool() as pool:
        pq.write_table(table, writer.path / name, memory_pool=pool)
    writer.record_rows(name, table.num_rows)


def _resolve_source(store: ArtifactStore, source: str | Path
                    ) -> tuple[Path, str, list[Artifact], dict[str, str]]:
    path = Path(source)
    if path.is_file():
        return path, path.name.split(".")[0].upper(), [], {path.name: sha256_file(path)}
    if path.is_dir() and (path / MANIFEST).is_file():
        # a fetch-osm artifact folder (fan-out workers never read "latest")
        fetched = store.resolve(FETCH_OSM, str(path))
        return fetched.file("extract.osm"), fetched.label, [fetched], {}
    icao = str(source).strip().upper()
    # a label of any length: a fetched file's label is its name (LELYSTAD for lelystad.osm)
    if path.is_dir() or path.suffix or "/" in str(source) or \
            not icao.replace("-", "").replace("_", "").isalnum():
        check_input_file(path, "OSM file", "pass an existing .osm file or an ICAO code "
                                           "fetched with `airground fetch-osm`")
    try:
        fetched = store.resolve(FETCH_OSM, label=icao)
    except ArtifactError as exc:
        if "no artifact" in str(exc):
            raise ArtifactError(f"no fetched extract for {icao} in {store.root}; run "
                                f"`airground fetch-osm {icao}` first, or pass a .osm file.") \
                from None
        raise
    return fetched.file("extract.osm"), icao, [fetched], {}


# --------------------------------------------------------------------------- validation


def _classify_ways(osm: OsmData, cfg: BuildGraphConfig) -> _Ways:
    tags = osm.way_tags
    aeroway = np.array([t.get("aeroway", "") for t in tags], dtype=str)
    area = np.array([t.get("area") == "yes" for t in tags], dtype=bool)
    sizes = np.diff(osm.offsets)
    allowed = [a for a in MOVEMENT if cfg.include_runways or a != "runway"]
    movement = np.isin(aeroway, allowed) & ~area & (sizes >= 2)
    stand = (aeroway == "parking_position") & ~area & (sizes >= 2)
    level = np.array([_level(t) for t in tags], dtype=np.int64)
    oneway = np.array([_oneway(t) for t in tags], dtype=np.int8)
    keys = [(a, t.get("ref"), t.get("name"), int(o), int(lv))
            for a, t, o, lv in zip(aeroway, tags, oneway, level, strict=True)]
    codes: dict[tuple, int] = {}
    code = np.array([codes.setdefault(k, len(codes)) for k in keys], dtype=np.int64)
    return _Ways(aeroway, level, code, oneway, movement, stand)


def _level(tags: dict[str, str]) -> int:
    """One integer per vertical level: layer, then bridge above / tunnel below it."""
    try:
        layer = int(float(tags.get("layer", "0")))
    except ValueError:
        layer = 0
    bridge = tags.get("bridge", "no") not in ("no", "")
    tunnel = tags.get("tunnel", "no") not in ("no", "")
    return 3 * layer + (1 if bridge else 0) - (1 if tunnel else 0)


def _oneway(tags: dict[str, str]) -> int:
    value = tags.get("oneway", "no")
    return 1 if value in ("yes", "true", "1") else (-1 if value == "-1" else 0)


def _validate(osm: OsmData, ways: _Ways, counts: dict[str, Any], problems: list[str]) -> None:
    sizes = np.diff(osm.offsets)
    way_of_vertex = np.repeat(np.arange(osm.n_ways), sizes)
    missing = np.bincount(way_of_vertex, weights=np.isnan(osm.lat), minlength=osm.n_ways) > 0
    taxi = np.isin(ways.aeroway, ("taxiway", "taxilane")) & ways.movement
    found = {a: int((ways.aeroway == a).sum()) for a in (*MOVEMENT, "parking_position")}
    if not taxi.any():
        raise InputDataError(
            f"{osm.source} has no aeroway=taxiway or taxilane ways (found "
            + ", ".join(f"{n} {a}" for a, n in found.items())
            + "); pass an extract of an airport's movement area.")
    broken = missing & (ways.movement | ways.stand)
    counts.update(movement_ways=int(ways.movement.sum()), stand_ways=int(ways.stand.sum()),
                  ways_missing_nodes=int(broken.sum()))
    if not broken.any():
        return
    bad_vertex = np.isnan(osm.lat) & broken[way_of_vertex]
    examples = [f"way {osm.way_id[w]} -> node {osm.ref[i]}"
                for w, i in zip(way_of_vertex[bad_vertex][:3], np.flatnonzero(bad_vertex)[:3],
                                strict=True)]
    if not (taxi & ~broken).any():
        raise InputDataError(
            f"{osm.source}: all {int((broken & ways.movement).sum())} movement ways reference "
            f"nodes missing from the file (e.g. {'; '.join(examples)}); the extract is "
            "incomplete: re-fetch it with `airground fetch-osm ICAO --force`.")
    message = (f"dropped {int(broken.sum())} ways that reference nodes missing from the file "
               f"(e.g. {'; '.join(examples)})")
    problems.append(message)
    log.warning(message)
    ways.movement &= ~broken
    ways.stand &= ~broken


# --------------------------------------------------------------------------- repairs


def _make_nodes(osm: OsmData, ways: _Ways) -> tuple[_Net, NDArray, NDArray]:
    """Unique nodes of the kept ways and the tagged nodes; vertex/tagged -> node row."""
    used = np.repeat(ways.movement | ways.stand, np.diff(osm.offsets))
    ids = np.concatenate([osm.ref, osm.node_id])
    lat = np.concatenate([osm.lat, osm.node_lat])
    lon = np.concatenate([osm.lon, osm.node_lon])
    keep = np.concatenate([used, np.ones(len(osm.node_id), bool)])
    uniq, first, inverse = np.unique(ids[keep], return_index=True, return_inverse=True)
    node_of = np.full(len(ids), -1, dtype=np.int64)
    node_of[keep] = inverse
    lat_u, lon_u = lat[keep][first], lon[keep][first]
    lat0, lon0 = float(np.nanmean(lat_u)), float(np.nanmean(lon_u))
    net = _Net(uniq.astype(np.int64), lat_u, lon_u, geo.local_xy(lat_u, lon_u, lat0, lon0),
               lat0, lon0)
    return net, node_of[: len(osm.ref)], node_of[len(osm.ref):]


def _merge_duplicates(net: _Net, osm: OsmData, ways: _Ways, vertex_node: NDArray,
                      tagged_node: NDArray, cfg: BuildGraphConfig, counts: dict[str, Any]) -> None:
    """Fold nodes at the same place (and level) into one; tagged nodes win."""
    counts["repeated_node_entries"] = osm.repeated_nodes
    counts["duplicate_nodes_merged"] = 0
    pairs = spatial.close_pairs(net.xy, cfg.duplicate_tolerance_m)
    if len(pairs) == 0:
        return
    level = np.full(len(net.osm_id), -(10**6), dtype=np.int64)
    way_of_vertex = np.repeat(np.arange(osm.n_ways), np.diff(osm.offsets))
    used = vertex_node >= 0
    level[vertex_node[used][::-1]] = ways.level[way_of_vertex[used]][::-1]
    free = -(10**6)
    same = (level[pairs[:, 0]] == level[pairs[:, 1]]) | (level[pairs[:, 0]] == free) | (
        level[pairs[:, 1]] == free)
    pairs = pairs[same]
    n = len(net.osm_id)
    n_groups, label = spatial.components(n, pairs[:, 0], pairs[:, 1])
    tagged = np.zeros(n, dtype=bool)
    tagged[tagged_node] = True
    order = np.lexsort((net.osm_id, ~tagged))  # tagged first, then smallest id
    rep_of_label = np.empty(n_groups, dtype=np.int64)
    rep_of_label[label[order[::-1]]] = order[::-1]
    rep = rep_of_label[label]
    counts["duplicate_nodes_merged"] = int(n - n_groups)
    vertex_node[used] = rep[vertex_node[used]]
    tagged_node[:] = rep[tagged_node]


def _fine_edges(net: _Net, osm: OsmData, ways: _Ways, vertex_node: NDArray,
                counts: dict[str, Any]) -> None:
    """One edge per consecutive vertex pair of each movement way (zero-length pieces dropped)."""
    way_of_vertex = np.repeat(np.arange(osm.n_ways), np.diff(osm.offsets))
    same_way = way_of_vertex[:-1] == way_of_vertex[1:]
    ok = same_way & ways.movement[way_of_vertex[:-1]]
    a, b = vertex_node[:-1][ok], vertex_node[1:][ok]
    counts["zero_length_pieces"] = int((a == b).sum())
    keep = a != b
    net.ea, net.eb, net.ew = a[keep], b[keep], way_of_vertex[:-1][ok][keep]


def _crossings(net: _Net, osm: OsmData, ways: _Ways, cfg: BuildGraphConfig,
               counts: dict[str, Any], problems: list[str]) -> None:
    """Count (and optionally connect) movement edges that cross without a shared node."""
    e1, e2, t1, t2 = _crossing_pairs(net)
    same = ways.level[net.ew[e1]] == ways.level[net.ew[e2]]
    if same.any():
        a, b = net.ea[e1[same]], net.eb[e1[same]]
        t = t1[same]
        lat = net.lat[a] + t * (net.lat[b] - net.lat[a])
        lon = net.lon[a] + t * (net.lon[b] - net.lon[a])
        where = [f"way {osm.way_id[net.ew[i]]} x way {osm.way_id[net.ew[j]]} at "
                 f"{y:.6f},{x:.6f}" for i, j, y, x in zip(e1[same][:5], e2[same][:5], lat[:5],
                                                           lon[:5], strict=True)]
        action = "connected" if cfg.connect_crossings else (
            "not connected (build_graph.connect_crossings=true connects them)")
        problems.append(f"{int(same.sum())} crossings without a shared node, {action}: "
                        + "; ".join(where))
    runway = ways.aeroway[net.ew] == "runway"
    rwy_twy = runway[e1] != runway[e2]
    counts.update(crossings_without_node=int(same.sum()),
                  runway_crossings_without_node=int((same & rwy_twy).sum()),
                  level_crossings_kept_apart=int((~same).sum()), crossings_connected=0)
    if cfg.connect_crossings and same.any():
        e1, e2, t1, t2 = e1[same], e2[same], t1[same], t2[same]
        a, b = net.xy[net.ea[e1]], net.xy[net.eb[e1]]
        created = [net.add_node(p) for p in a + t1[:, None] * (b - a)]
        for node in created:
            net.must_stay.add(node)
            net.attrs[node]["kind"] = "crossing"
        cuts = [(int(e), float(t), n) for e, t, n in zip(e1, t1, created, strict=True)]
        cuts += [(int(e), float(t), n) for e, t, n in zip(e2, t2, created, strict=True)]
        _split_edges(net, cuts)
        net.flush()
        counts["crossings_connected"] = len(created)
    if counts["crossings_without_node"]:
        log.info("Found %d crossings without a shared node (%s)",
                 counts["crossings_without_node"],
                 "connected" if cfg.connect_crossings else "not connected")


def _crossing_pairs(net: _Net) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Edge pairs that cross properly and share no endpoint, with the crossing fractions."""
    empty = np.zeros(0, np.int64)
    if len(net.ea) < 2:
        return empty, empty, np.zeros(0), np.zeros(0)
    pa_, pb = net.xy[net.ea], net.xy[net.eb]
    # Every pair that meets has overlapping boxes (the pairs with samples within _STEP_M
    # of each other, as this was found before, hold the same crossings).
    pairs = spatial.box_pairs(pa_, pb, 4 * _STEP_M)
    e1, e2 = pairs[:, 0], pairs[:, 1]
    shared = ((net.ea[e1] == net.ea[e2]) | (net.ea[e1] == net.eb[e2])
              | (net.eb[e1] == net.ea[e2]) | (net.eb[e1] == net.eb[e2]))
    e1, e2 = e1[~shared], e2[~shared]
    hit, t, u = geo.segment_intersections(pa_[e1], pb[e1], pa_[e2], pb[e2])
    return e1[hit], e2[hit], t[hit], u[hit]


def _split_edges(net: _Net, cuts: list[tuple[int, float, int]]) -> None:
    """Replace each cut edge by a chain through its cut nodes (ordered along the edge)."""
    by_edge: dict[int, list[tuple[float, int]]] = defaultdict(list)
    for edge, t, node in cuts:
        by_edge[edge].append((t, node))
    keep = np.ones(len(net.ea), dtype=bool)
    new_a, new_b, new_w = [], [], []
    for edge in sorted(by_edge):
        keep[edge] = False
        chain = [int(net.ea[edge])]
        chain += [n for _, n in sorted(by_edge[edge]) if n != chain[-1]]
        chain.append(int(net.eb[edge]))
        for a, b in zip(chain[:-1], chain[1:], strict=True):
            if a != b:
                new_a.append(a)
                new_b.append(b)
                new_w.append(int(net.ew[edge]))
    net.ea = np.concatenate([net.ea[keep], np.asarray(new_a, np.int64)])
    net.eb = np.concatenate([net.eb[keep], np.asarray(new_b, np.int64)])
    net.ew = np.concatenate([net.ew[keep], np.asarray(new_w, np.int64)])


def _components(net: _Net, osm: OsmData, ways: _Ways, cfg: BuildGraphConfig,
                counts: dict[str, Any], problems: list[str]) -> pa.Table:
    """Label connected components; keep the largest (by nodes) unless ``keep_components=all``."""
    _, label = spatial.components(len(net.osm_id), net.ea, net.eb)
    edge_comp = label[net.ea]
    comps, edges_per = np.unique(edge_comp, return_counts=True)
    on_net = np.unique(np.concatenate([net.ea, net.eb]))
    nodes_per = np.bincount(label[on_net], minlength=label.max() + 1)[comps]
    order = np.lexsort((comps, -edges_per, -nodes_per))
    kept = comps if cfg.keep_components == "all" else comps[order[:1]]
    drop = ~np.isin(edge_comp, kept)
    rank = np.empty(label.max() + 1, dtype=np.int64)
    rank[comps[order]] = np.arange(len(comps))
    a, b = net.ea[drop], net.eb[drop]
    dropped = frame_table({
        "component": rank[edge_comp[drop]], "aeroway": ways.aeroway[net.ew[drop]],
        "way_id": osm.way_id[net.ew[drop]],
        "a_lon": net.lon[a], "a_lat": net.lat[a], "b_lon": net.lon[b], "b_lat": net.lat[b]})
    counts.update(components=len(comps), components_dropped=len(comps) - len(kept),
                  nodes_dropped=int(nodes_per[~np.isin(comps, kept)].sum()),
                  component_nodes=[int(x) for x in nodes_per[order]])
    if len(comps) > len(kept):
        problems.append(f"dropped {len(comps) - len(kept)} of {len(comps)} components "
                        f"({counts['nodes_dropped']} nodes); keep_components=all keeps them")
    net.ea, net.eb, net.ew = net.ea[~drop], net.eb[~drop], net.ew[~drop]
    return dropped


# --------------------------------------------------------------------------- attachment


@dataclass
class _Link:
    """A stand segment: node rows along it (attachment first), aeroway, tags, way id."""

    chain: list[int]
    aeroway: str
    tags: dict[str, str]
    way_id: int


def _attach(net: _Net, osm: OsmData, ways: _Ways, vertex_node: NDArray, tagged_node: NDArray,
            cfg: BuildGraphConfig, counts: dict[str, Any]) -> list[_Link]:
    """Attach holding positions, stand ways, stand nodes and gates to the kept network."""
    snapper = _Snapper(net, cfg.snap_max_m)
    links: list[_Link] = []
    stand_ends: dict[int, int] = {}
    _attach_holding(net, osm, tagged_node, snapper, counts)
    _attach_stand_ways(net, osm, ways, vertex_node, snapper, links, stand_ends, counts)
    _attach_stand_nodes(net, osm, tagged_node, snapper, links, stand_ends, counts)
    snapper.apply()
    net.flush()
    return links


class _Snapper:
    """Nearest points on the kept network; cuts are applied to the edges at the end."""

    def __init__(self, net: _Net, max_m: float):
        self.net, self.max_m = net, max_m
        self.on_net = np.zeros(len(net.osm_id), dtype=bool)
        self.on_net[net.ea] = True
        self.on_net[net.eb] = True
        self.a, self.b = net.xy[net.ea], net.xy[net.eb]
        self.length = np.hypot(*(self.b - self.a).T).tolist()
        # net.ea < net.eb: the tie rule of spatial.PieceIndex
        self.index = spatial.PieceIndex(self.a, self.b, net.ea < net.eb, _STEP_M, max_m)
        self.cuts: dict[tuple[int, int], int] = {}
        self.cut_t: dict[int, tuple[int, float]] = {}

    def nearest(self, xy: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """(edge, t, distance in m) of the nearest network point to each row of ``xy``.

        Exact within ``max_m`` (inf distance beyond it); see
        :class:`pipeline.spatial.PieceIndex` for the search and its tie rule.
        """
        return self.index.nearest(xy)

    def attach(self, edge: int, t: float, dist: float,
               osm_id: int | None = None) -> tuple[int, float] | None:
        """The node row at a network point (made when needed), or None beyond ``max_m``."""
        if dist > self.max_m:
            return None
        net = self.net
        length = self.length[edge]
        if t * length <= _ON_VERTEX_M:
            return int(net.ea[edge]), dist
        if (1 - t) * length <= _ON_VERTEX_M:
            return int(net.eb[edge]), dist
        key = (edge, round(t * length))
        if key not in self.cuts or osm_id is not None:
            point = self.a[edge] + t * (self.b[edge] - self.a[edge])
            self.cuts[key] = net.add_node(point, osm_id)
            self.cut_t[self.cuts[key]] = (edge, t)
        return self.cuts[key], dist

    def attach_many(self, xy: NDArray, osm_ids: list[int | None] | None = None
                    ) -> list[tuple[int, float] | None]:
        """:meth:`attach` at the nearest network point of each row of ``xy``."""
        if len(xy) == 0:
            return []
        edge, t, dist = self.nearest(xy)
        ids = osm_ids or [None] * len(edge)
        return [self.attach(int(e), float(f), float(d), i)
                for e, f, d, i in zip(edge, t, dist, ids, strict=True)]

    def apply(self) -> None:
        """Split the network edges at the snap points made."""
        if self.cut_t:
            _split_edges(self.net, [(e, t, n) for n, (e, t) in self.cut_t.items()])


def _attach_holding(net: _Net, osm: OsmData, tagged_node: NDArray, snapper: _Snapper,
                    counts: dict[str, Any]) -> None:
    rows = [i for i, tags in enumerate(osm.node_tags)
            if tags.get("aeroway") == "holding_position"]
    off = [i for i in rows if not snapper.on_net[tagged_node[i]]]
    snaps = dict(zip(off, snapper.attach_many(net.xy[tagged_node[off]],
                                              [int(osm.node_id[i]) for i in off]),
                     strict=True))
    attached = 0
    for i in rows:
        found = snaps.get(i, (int(tagged_node[i]), 0.0))
        if found is None:
            continue
        node, dist = found
        tags = osm.node_tags[i]
        attached += 1
        net.must_stay.add(node)
        net.attrs[node].update(kind="holding_position", ref=tags.get("ref"),
                               name=tags.get("name"), snap_m=dist,
                               holding_type=tags.get("holding_position:type"))
    counts.update(holding_positions=attached,
                  holding_positions_snapped=sum(v is not None for v in snaps.values()),
                  holding_positions_dropped=sum(v is None for v in snaps.values()))


def _attach_stand_ways(net: _Net, osm: OsmData, ways: _Ways, vertex_node: NDArray,
                       snapper: _Snapper, links: list[_Link], stand_ends: dict[int, int],
                       counts: dict[str, Any]) -> None:
    chains: dict[int, tuple[list[int], float | None]] = {}
    off: list[int] = []
    stand = np.flatnonzero(ways.stand)
    # the first vertex of each stand way that is on the network (-1: none is)
    on_rows = np.flatnonzero(snapper.on_net[np.maximum(vertex_node, 0)] & (vertex_node >= 0))
    at = np.searchsorted(on_rows, osm.offsets[stand])
    hit = on_rows[np.minimum(at, len(on_rows) - 1)] if len(on_rows) else at
    first_on = np.where((at < len(on_rows)) & (hit < osm.offsets[stand + 1]),
                        hit - osm.offsets[stand], -1)
    vertices = vertex_node.tolist()
    for w, k, lo, hi in zip(stand.tolist(), first_on.tolist(), osm.offsets[stand].tolist(),
                            osm.offsets[stand + 1].tolist(), strict=True):
        chain = vertices[lo:hi]
        if k >= 0:
            chains[w] = (chain[k:] if k <= len(chain) - 1 - k else chain[k::-1], 0.0)
        else:
            chains[w] = (chain, None)
            off.append(w)
    if off:  # snap the end of each stand line that is nearer the network
        ends = [chains[w][0][0] for w in off] + [chains[w][0][-1] for w in off]
        edge, t, near = (x.reshape(2, -1) for x in snapper.nearest(net.xy[ends]))
        flips = (near[1] < near[0]).tolist()
        for k, (w, flip) in enumerate(zip(off, flips, strict=True)):
            end = int(flip)
            snap = snapper.attach(int(edge[end, k]), float(t[end, k]), float(near[end, k]))
            chain = chains[w][0][::-1] if flip else chains[w][0]
            chains[w] = ([snap[0], *chain], snap[1]) if snap else ([], None)
    attached = dropped = 0
    for w, (chain, dist) in chains.items():
        chain = [n for j, n in enumerate(chain) if j == 0 or n != chain[j - 1]]
        if len(chain) < 2 or dist is None:
            dropped += 1
            continue
        attached += 1
        tags = osm.way_tags[w]
        net.must_stay.add(chain[0])
        net.attrs[chain[0]].setdefault("kind", "stand_attachment")
        net.attrs[chain[-1]].update(kind="stand", ref=tags.get("ref"), name=tags.get("name"),
                                    snap_m=dist, osm_way_id=int(osm.way_id[w]))
        stand_ends[chain[-1]] = len(links)
        links.append(_Link(chain, "parking_position", tags, int(osm.way_id[w])))
    counts.update(stand_ways_attached=attached, stand_ways_snapped=len(off) - dropped,
                  stand_ways_dropped=dropped)


def _attach_stand_nodes(net: _Net, osm: OsmData, tagged_node: NDArray, snapper: _Snapper,
                        links: list[_Link], stand_ends: dict[int, int],
                        counts: dict[str, Any]) -> None:
    figures = {"stand_nodes": [0, 0, 0], "gates": [0, 0, 0]}  # attached, snapped, dropped
    rows = [i for i, tags in enumerate(osm.node_tags)
            if tags.get("aeroway") in ("parking_position", "gate")]
    off = [i for i in rows if int(tagged_node[i]) not in stand_ends
           and not snapper.on_net[tagged_node[i]]]
    snaps = dict(zip(off, snapper.attach_many(net.xy[tagged_node[off]]), strict=True))
    for i in rows:
        tags = osm.node_tags[i]
        key, kind = ("gates", "gate") if tags["aeroway"] == "gate" else ("stand_nodes", "stand")
        node = int(tagged_node[i])
        info = {"kind": kind, "ref": tags.get("ref"), "name": tags.get("name")}
        if node in stand_ends:  # the end of a parking_position way: one stand
            attrs = net.attrs[node]
            attrs.update({k: v for k, v in info.items() if attrs.get(k) is None})
        elif i not in snaps:  # a vertex of the network
            net.must_stay.add(node)
            net.attrs[node].update(info, snap_m=0.0)
        elif (hit := snaps[i]) is None:
            figures[key][2] += 1
            continue
        else:
            attach, dist = hit
            net.must_stay.add(attach)
            net.attrs[attach].setdefault("kind", "stand_attachment")
            net.attrs[node].update(info, snap_m=dist)
            links.append(_Link([attach, node], STAND_LINK, tags, -1))
            figures[key][1] += 1
        figures[key][0] += 1
    for key, (att, snap, drop) in figures.items():
        counts.update({f"{key}_attached": att, f"{key}_snapped": snap, f"{key}_dropped": drop})
    counts["stands_attached"] = counts["stand_ways_attached"] + sum(
        1 for n, a in net.attrs.items() if a.get("kind") == "stand" and n not in stand_ends)


# --------------------------------------------------------------------------- contraction


def _contract(net: _Net, osm: OsmData, ways: _Ways, links: list[_Link],
              counts: dict[str, Any]) -> tuple[pa.Table, pa.Table]:
    """Walk degree-2 chains between the nodes that stay; add the stand segments."""
    n_nodes, n_edges = len(net.osm_id), len(net.ea)
    half_node = np.concatenate([net.ea, net.eb])
    half_edge = np.concatenate([np.arange(n_edges), np.arange(n_edges)])
    order = np.argsort(half_node, kind="stable")
    start = np.searchsorted(half_node[order], np.arange(n_nodes + 1))
    inc_edge = half_edge[order]
    degree = np.diff(start)
    keeper = _keepers(net, ways, degree, start, inc_edge)
    chains, chain_edges = _walk(net, keeper, start, inc_edge)
    first_edge = np.array([e[0] for e in chain_edges], dtype=np.int64)
    way = net.ew[first_edge]
    # Oneway segments run in the way's direction (reversed for oneway=-1); way_forward
    # records whether u -> v is the direction the (first) OSM way is drawn in.
    ends = np.array([c[:2] for c in chains], dtype=np.int64).reshape(-1, 2)
    forward = (net.ea[first_edge] == ends[:, 0]) & (net.eb[first_edge] == ends[:, 1])
    sign = ways.oneway[way]
    turn = (sign != 0) & (forward != (sign > 0))
    for i in np.flatnonzero(turn).tolist():
        chains[i] = chains[i][::-1]
    way_forward = (forward ^ turn).tolist()
    seg_way = way.tolist()
    seg_aeroway = ways.aeroway[way].tolist()
    seg_tags = [osm.way_tags[w] for w in seg_way]
    seg_wayid = osm.way_id[way].tolist()
    seg_oneway = (sign != 0).tolist()
    for link in links:
        chains.append(link.chain)
        seg_aeroway.append(link.aeroway)
        seg_tags.append(link.tags)
        seg_wayid.append(link.way_id)
        seg_oneway.append(False)
        way_forward.append(True)
    segments = _segment_table(net, chains, seg_aeroway, seg_tags, seg_wayid, seg_oneway)
    segments = segments.append_column("way_forward", numeric(np.array(way_forward, bool)))
    nodes = _node_table(net, ways, chains, seg_aeroway)
    counts.update(junctions=nodes.num_rows, segments=segments.num_rows,
                  loops=int(sum(c[0] == c[-1] for c in chains)),
                  kinds=value_counts(nodes.column("kind").to_pylist()))
    return nodes, segments


def _keepers(net: _Net, ways: _Ways, degree: NDArray, start: NDArray,
             inc_edge: NDArray) -> NDArray[np.bool_]:
    keeper = (degree != 2) & (degree > 0)
    keeper[list(net.must_stay)] = True
    two = np.flatnonzero(degree == 2)
    e1, e2 = inc_edge[start[two]], inc_edge[start[two] + 1]
    w1, w2 = net.ew[e1], net.ew[e2]
    change = ways.code[w1] != ways.code[w2]
    # Two oneway pieces meeting head to head (or tail to tail) cannot be one segment.
    ends_here = (net.eb[e1] == two) == (net.eb[e2] == two)
    change |= (ways.oneway[w1] != 0) & ends_here & (e1 != e2)
    keeper[two[change]] = True
    return keeper


def _walk(net: _Net, keeper: NDArray, start: NDArray,
          inc_edge: NDArray) -> tuple[list[list[int]], list[list[int]]]:
    ea, eb = net.ea.tolist(), net.eb.tolist()
    starts, inc = start.tolist(), inc_edge.tolist()
    keep = keeper.tolist()
    seen = [False] * len(ea)
    chains: list[list[int]] = []
    chain_edges: list[list[int]] = []

    def walk_from(node: int) -> None:
        for j in range(starts[node], starts[node + 1]):
            edge = inc[j]
            if seen[edge]:
                continue
            chain, edges, cur = [node], [], node
            while True:
                seen[edge] = True
                edges.append(edge)
                cur = eb[edge] if ea[edge] == cur else ea[edge]
                chain.append(cur)
                if keep[cur]:
                    break
                a, b = inc[starts[cur]], inc[starts[cur] + 1]
                edge = b if a == edge else a
            chains.append(chain)
            chain_edges.append(edges)

    for node in np.flatnonzero(keeper).tolist():
        walk_from(node)
    for edge in range(len(ea)):  # rings of shape points: anchor each at its first edge
        if not seen[edge]:
            anchor = ea[edge]
            keep[anchor] = True
            net.attrs[anchor].setdefault("kind", "loop_anchor")
            walk_from(anchor)
    return chains, chain_edges


def _segment_table(net: _Net, chains: list[list[int]], aeroway: list[str],
                   tags: list[dict[str, str]], way_id: list[int], oneway: list[bool]) -> pa.Table:
    flat = np.fromiter(itertools.chain.from_iterable(chains), dtype=np.int64)
    sizes = np.fromiter(map(len, chains), dtype=np.int64, count=len(chains))
    offsets = np.zeros(len(chains) + 1, dtype=np.int32)
    np.cumsum(sizes, out=offsets[1:])
    starts = offsets[:-1]
    u, v = net.osm_id[flat[starts]], net.osm_id[flat[offsets[1:] - 1]]
    return pa.table({
        "segment_id": numeric(np.arange(len(chains), dtype=np.int64)),
        "u": numeric(u), "v": numeric(v),
        "aeroway": strings(aeroway),
        "ref": strings([t.get("ref") for t in tags]),
        "name": strings([t.get("name") for t in tags]),
        "oneway": numeric(np.array(oneway, bool)),
        "way_id": numeric(np.asarray(way_id, dtype=np.int64)),
        "geometry": geometry_array(net.lon[flat], net.lat[flat], offsets),
    })


def geometry_array(lon: NDArray, lat: NDArray, offsets: NDArray) -> pa.ListArray:
    """``list<list<double>>`` of ``[lon, lat]`` pairs from flat coordinates and row offsets."""
    pairs = np.column_stack([lon, lat]).ravel()
    inner = pa.ListArray.from_arrays(numeric(np.arange(0, len(pairs) + 1, 2, dtype=np.int32)),
                                     numeric(pairs.astype(np.float64)))
    return pa.ListArray.from_arrays(numeric(np.asarray(offsets, dtype=np.int32)), inner)


def _node_table(net: _Net, ways: _Ways, chains: list[list[int]],
                seg_aeroway: list[str]) -> pa.Table:
    ends = np.array([[c[0], c[-1]] for c in chains], dtype=np.int64).reshape(-1, 2)
    rows = np.unique(ends)
    degree = np.bincount(ends.ravel(), minlength=len(net.osm_id))[rows]
    runway_only = np.ones(len(net.osm_id), dtype=bool)
    runway_only[ends[np.asarray(seg_aeroway) != "runway"].ravel()] = False
    kind = np.where(degree >= 3, "junction", np.where(degree == 1, "dead_end", "type_change"))
    kind = np.where((degree == 1) & runway_only[rows], "runway_end", kind).astype(object)
    columns: dict[str, list[Any]] = {k: [None] * len(rows) for k in
                                     ("ref", "name", "holding_type")}
    snap = np.full(len(rows), np.nan)
    way = np.full(len(rows), -1, dtype=np.int64)
    position = np.full(len(net.osm_id), -1)
    position[rows] = np.arange(len(rows))
    for node, attrs in net.attrs.items():
        i = int(position[node])
        if i < 0:
            continue
        given = attrs.get("kind")
        if given in ("holding_position", "stand", "gate") or (
                given is not None and kind[i] == "type_change"):
            kind[i] = given
        for key in columns:
            columns[key][i] = attrs.get(key)
        snap[i] = attrs.get("snap_m", np.nan)
        way[i] = attrs.get("osm_way_id", -1)
    return frame_table({
        "node_id": net.osm_id[rows].astype(np.int64), "lat": net.lat[rows],
        "lon": net.lon[rows], "kind": kind.astype(str),
        "ref": columns["ref"], "holding_type": columns["holding_type"],
        "name": columns["name"], "degree": degree.astype(np.int64), "snap_m": snap,
        "osm_way_id": way,
    })

