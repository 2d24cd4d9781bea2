"""Shared fixtures: the real airport extracts in ../shared/osm (a local OSM mirror).

With CI=true a missing mirror fails the tests that need it; on a user's clone
without ``../shared`` they skip with the reason.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.mirror import AIRPORTS, SHARED_OSM


def _need_mirror() -> Path:
    if SHARED_OSM.is_dir() and AIRPORTS:
        return SHARED_OSM
    reason = (f"no OSM mirror at {SHARED_OSM} "
              "(set AIRGROUND_OSM_MIRROR or put ../shared beside the repo)")
    if os.environ.get("CI", "").lower() in {"1", "true", "yes"}:
        pytest.fail(reason)
    pytest.skip(reason)


@pytest.fixture(scope="session")
def osm_mirror() -> Path:
    """Folder of real ``<ICAO>.osm`` extracts (fails under CI when missing)."""
    return _need_mirror()
