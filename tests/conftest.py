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


@pytest.fixture(scope="session")
def local_ray():
    """A local Ray (2 CPUs, no dashboard), started once per test session.

    :func:`pipeline.execution.connect` uses a Ray already initialised as it is, so
    every ``execution.engine: ray`` call of the session runs on this one. The node is
    asked for 127.0.0.1, but Ray 2.60 maps a loopback node address to the machine's
    reachable one (``services.resolve_ip_for_localhost``) and its servers listen on
    every interface, guarded by Ray's token authentication.
    """
    ray = pytest.importorskip("ray") if not os.environ.get("CI") else __import__("ray")
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1",
             configure_logging=False, log_to_driver=False)
    yield ray
    ray.shutdown()
