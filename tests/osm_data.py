"""OSM test data written inline (OPL, one object a line, or small XML), facts about the
mirror's extracts, and build-graph on a snippet.

OPL snippets sit on the equator so that 0.001 degree is 111.195 m both ways
(6,371,008.8 m * pi / 180 / 1000) and bearings are plain compass directions.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.artifacts import ArtifactStore
from pipeline.build_graph import BuiltGraph, build_graph
from pipeline.config import BuildGraphConfig, Config, FetchOsmConfig
from pipeline.osm_reader import read_osm

# Two taxiway vertices, a holding position, a taxiway A and a taxilane.
TINY = b"""<?xml version="1.0" encoding="UTF-8"?>
<osm version="0.6" generator="test">
<meta osm_base="2024-01-02T03:04:05Z"/>
<node id="1" lat="0.0" lon="0.0"/>
<node id="2" lat="0.0" lon="0.001"/>
<node id="3" lat="0.001" lon="0.001"><tag k="aeroway" v="holding_position"/></node>
<way id="10"><nd ref="1"/><nd ref="2"/><tag k="aeroway" v="taxiway"/><tag k="ref" v="A"/></way>
<way id="11"><nd ref="2"/><nd ref="3"/><tag k="aeroway" v="taxilane"/></way>
</osm>
"""
NO_TAXIWAY = TINY.replace(b'v="taxiway"', b'v="runway"')
EMPTY_OSM = (b'<?xml version="1.0"?>\n'
             b'<osm version="0.6"><meta osm_base="2024-01-02T03:04:05Z"/></osm>\n')
HTML = b"<html><body>502 Bad Gateway</body></html>"
LFPO_BASE = "2023-08-17T22:11:29Z"
LFPO_TAXIWAYS = 164  # SOURCES.csv, and pyosmium's count of aeroway=taxiway ways
STEP_M = 111.195  # 0.001 degree on the equator


def build(tmp_path: Path, opl: str, suffix: str = ".opl", **cfg: object) -> BuiltGraph:
    """build-graph on an OPL snippet written to ``tmp_path`` (``cfg``: BuildGraphConfig keys)."""
    path = tmp_path / f"snippet{suffix}"
    lines = [line.strip() for line in opl.splitlines() if line.strip()]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return build_graph(read_osm(path), BuildGraphConfig(**cfg))


# A taxiway A (n1-n2-n3) with a taxiway B branching north at n2.
T_JUNCTION = """
    n1 x0.000 y0.000
    n2 x0.001 y0.000
    n3 x0.002 y0.000
    n4 x0.001 y0.001
    w10 Taeroway=taxiway,ref=A Nn1,n2,n3
    w11 Taeroway=taxiway,ref=B Nn2,n4
"""


def fast(endpoint: str, **changes: object) -> Config:
    """A config whose Overpass fetch has tiny timeouts and backoff (failing tests finish in
    well under a second)."""
    values = {"endpoint": endpoint, "timeout_s": 2.0, "retries": 2, "backoff_s": 0.01}
    return Config(fetch_osm=FetchOsmConfig(**(values | changes)))


def no_artifact_left(store: ArtifactStore) -> bool:
    """No fetch-osm artifact and nothing in ``.tmp``."""
    tmp = store.root / ".tmp"
    return not (store.root / "fetch-osm").exists() and (not tmp.exists() or not any(tmp.iterdir()))
