"""Where the real airport extracts are (a local OSM mirror, ../shared/osm by default), and the
ICAO codes that tests parametrize over; the fixtures that need them are in tests/conftest.py."""

from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SHARED_OSM = Path(os.environ.get("AIRGROUND_OSM_MIRROR", REPO.parent / "shared" / "osm"))
AIRPORTS = sorted(p.stem for p in SHARED_OSM.glob("*.osm")) if SHARED_OSM.is_dir() else []


def airport_params() -> list[str]:
    """ICAO codes to parametrize over; a placeholder keeps the test (and its failure) visible."""
    return AIRPORTS or ["MISSING-MIRROR"]
