"""osm_reader: reading through pyosmium's wrapped C++ objects gives what its public API gives."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from pipeline import osm_reader
from tests.osm_data import TINY


def _same(a: osm_reader.OsmData, b: osm_reader.OsmData) -> None:
    for f in fields(osm_reader.OsmData):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert np.array_equal(x, y, equal_nan=True), f.name
        else:
            assert x == y, f.name


@pytest.mark.parametrize("icao", ["LFPO", "EGCC"])
def test_direct_reading_matches_the_public_wrappers(icao: str, osm_mirror: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    direct = osm_reader.read_osm(osm_mirror / f"{icao}.osm")
    monkeypatch.setattr(osm_reader, "_DIRECT", False)
    public = osm_reader.read_osm(osm_mirror / f"{icao}.osm")
    _same(direct, public)
    assert direct.n_ways > 100 and len(direct.node_id) > 10
    assert any(len(t) > 2 for t in direct.way_tags)


def test_tags_and_vertices_of_a_snippet(tmp_path: Path) -> None:
    path = tmp_path / "tiny.osm"
    path.write_bytes(TINY)
    osm = osm_reader.read_osm(path)
    assert osm.way_tags == [{"aeroway": "taxiway", "ref": "A"}, {"aeroway": "taxilane"}]
    assert osm.ref.tolist() == [1, 2, 2, 3] and osm.offsets.tolist() == [0, 2, 4]
    assert osm.lon.tolist() == [0.0, 0.001, 0.001, 0.001]
    assert osm.node_tags == [{"aeroway": "holding_position"}]
