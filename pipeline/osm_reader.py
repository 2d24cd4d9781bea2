"""Read the airport features of an OSM file with pyosmium into flat arrays.

One streaming pass with pyosmium's location cache and a tag filter: only the
ways the graph needs (aeroway taxiway, taxilane, runway, parking_position)
and the tagged nodes it needs (holding_position, parking_position, gate)
reach Python. Way vertices come out as flat numpy arrays (ids, lat, lon) with
per-way offsets, so no per-node Python objects are kept.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import osmium
from numpy.typing import NDArray
from osmium.filter import TagFilter

from pipeline.errors import InputDataError

log = logging.getLogger(__name__)

NODE_AEROWAYS = ("holding_position", "parking_position", "gate")
WAY_AEROWAYS = ("taxiway", "taxilane", "runway", "parking_position")
_FORMATS = {".osm": "osm", ".xml": "osm", ".pbf": "pbf", ".opl": "opl"}
_UNDEFINED = 2147483647  # osmium's undefined coordinate (a node the file does not hold)


@dataclass
class OsmData:
    """The relevant ways (flat vertex arrays) and tagged nodes of one extract.

    Way ``i`` has vertices ``ref[offsets[i]:offsets[i+1]]`` in way order, with
    ``lat``/``lon`` NaN where the file lacks the referenced node.
    """

    way_id: NDArray[np.int64]
    way_tags: list[dict[str, str]]
    offsets: NDArray[np.int64]
    ref: NDArray[np.int64]
    lat: NDArray[np.float64]
    lon: NDArray[np.float64]
    node_id: NDArray[np.int64]
    node_lat: NDArray[np.float64]
    node_lon: NDArray[np.float64]
    node_tags: list[dict[str, str]]
    repeated_nodes: int
    source: str

    @property
    def n_ways(self) -> int:
        return len(self.way_id)


def osm_file(path: str | Path) -> osmium.io.File:
    """An ``osmium.io.File`` with the format taken from the suffix (OSM XML otherwise)."""
    path = Path(path)
    if path.name.lower().endswith((".osm.gz", ".osm.bz2", ".osm.pbf")):
        return osmium.io.File(str(path))
    return osmium.io.File(str(path), _FORMATS.get(path.suffix.lower(), "osm"))


def read_osm(path: str | Path) -> OsmData:
    """Read the airport ways and tagged airport nodes of an OSM file.

    A tagged node listed twice (Overpass exports may list a node with and
    without tags) keeps the union of its tags; the repeats are counted.

    Raises
    ------
    InputDataError
        The file is missing, empty, not OSM, or truncated.
    """
    path = Path(path)
    if not path.is_file():
        raise InputDataError(f"OSM file {path} does not exist; pass an existing .osm file "
                             "or an ICAO code fetched with `airground fetch-osm`.")
    if path.stat().st_size == 0:
        raise InputDataError(f"OSM file {path} is empty; pass a non-empty OSM XML extract "
                             "(re-fetch it with `airground fetch-osm ICAO --force`).")
    try:
        return _read(path)
    except RuntimeError as exc:
        raise InputDataError(f"{path} is not a readable OSM file ({exc}); pass an OSM XML "
                             "extract or re-fetch it with `airground fetch-osm ICAO --force`.") \
            from None


def _read(path: Path) -> OsmData:
    wanted = [("aeroway", v) for v in (*WAY_AEROWAYS, *NODE_AEROWAYS)]
    processor = (osmium.FileProcessor(osm_file(path), osmium.osm.NODE | osmium.osm.WAY)
                 .with_locations().with_filter(TagFilter(*wanted)))
    way_ids: list[int] = []
    way_tags: list[dict[str, str]] = []
    sizes: list[int] = []
    verts: list[int] = []  # ref, x, y of each way vertex
    nodes: dict[int, tuple[float, float, dict[str, str]]] = {}
    repeated = 0
    for obj in processor:
        tags = _tags(obj)
        aeroway = tags.get("aeroway")
        if isinstance(obj, osmium.osm.Node):
            if aeroway not in NODE_AEROWAYS or not obj.location.valid():
                continue
            if obj.id in nodes:
                repeated += 1
                tags = {**nodes[obj.id][2], **tags}
            nodes[obj.id] = (obj.location.lat, obj.location.lon, tags)
        elif isinstance(obj, osmium.osm.Way) and aeroway in WAY_AEROWAYS:
            way_ids.append(obj.id)
            way_tags.append(tags)
            before = len(verts)
            _vertices(obj, verts)
            sizes.append((len(verts) - before) // 3)
    return _assemble(path, way_ids, way_tags, sizes, verts, nodes, repeated)


# pyosmium 4 wraps each C++ object in Python classes whose iterators cost more than the
# parse itself; where the wrapped object is there (``_pyosmium_data``), tags and way nodes
# are read from it directly, else (or with _DIRECT off) through the public wrappers.
_DIRECT = True


def _tags(obj: Any) -> dict[str, str]:
    """All tags of an object as a dict."""
    data = getattr(obj, "_pyosmium_data", None) if _DIRECT else None
    if data is None or not hasattr(data, "tags_next"):
        return dict(obj.tags)
    step, it = data.tags_next, data.tags_begin()
    return dict([step(it) for _ in range(data.tags_size())])


def _vertices(way: osmium.osm.Way, out: list[int]) -> None:
    """Append ref, x, y (fixed-point location) of each node of a way to ``out``."""
    data = getattr(way, "_pyosmium_data", None) if _DIRECT else None
    refs = data.nodes() if data is not None and hasattr(data, "nodes") else None
    if refs is None or not hasattr(refs, "get"):
        for n in way.nodes:
            out.extend((n.ref, n.x, n.y))
        return
    get, append = refs.get, out.append
    for i in range(refs.size(data)):
        node = get(data, i)
        location = node.location
        append(node.ref)
        append(location.x)
        append(location.y)


def _assemble(path: Path, way_ids: list[int], way_tags: list[dict[str, str]], sizes: list[int],
              verts: list[int],
              nodes: dict[int, tuple[float, float, dict[str, str]]], repeated: int) -> OsmData:
    flat = np.array(verts, dtype=np.int64).reshape(-1, 3)
    missing = flat[:, 1] == _UNDEFINED
    lon = np.where(missing, np.nan, flat[:, 1] / 1e7)
    lat = np.where(missing, np.nan, flat[:, 2] / 1e7)
    offsets = np.zeros(len(sizes) + 1, dtype=np.int64)
    np.cumsum(sizes, out=offsets[1:])
    node_id = np.fromiter(nodes, dtype=np.int64, count=len(nodes))
    node_lat = np.array([v[0] for v in nodes.values()], dtype=np.float64)
    node_lon = np.array([v[1] for v in nodes.values()], dtype=np.float64)
    data = OsmData(np.asarray(way_ids, dtype=np.int64), way_tags, offsets, flat[:, 0], lat, lon,
                   node_id, node_lat, node_lon, [v[2] for v in nodes.values()], repeated,
                   str(path))
    log.info("Read %s airport ways (%s vertices) and %s tagged airport nodes from %s",
             f"{len(way_ids):,}", f"{len(flat):,}", f"{len(nodes):,}", path.name)
    return data
