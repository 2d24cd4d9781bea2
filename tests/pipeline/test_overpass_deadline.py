"""The Overpass timeout bounds the whole answer, not each block (issue 17, item 4)."""

from __future__ import annotations

import threading
from pathlib import Path

from pipeline.artifacts import ArtifactStore
from pipeline.errors import FetchError
from pipeline.fetch_osm import fetch_osm
from tests.overpass_server import OverpassServer, Reply
from tests.pipeline.test_fetch_osm import TINY, fast, no_artifact_left


def test_a_trickling_answer_times_out_at_the_deadline(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path / "artifacts")
    # headers at once, then the body a byte every 50 ms: ~20 s for TINY without a deadline
    outcome: dict[str, BaseException | object] = {}

    def fetch() -> None:
        try:
            outcome["result"] = fetch_osm("LFPO", store, fast(server.url, timeout_s=0.5,
                                                             retries=1), environ={})
        except BaseException as exc:  # handed to the test thread
            outcome["error"] = exc

    with OverpassServer([Reply(200, TINY, trickle_s=0.05)]) as server:
        worker = threading.Thread(target=fetch, daemon=True)
        worker.start()
        worker.join(timeout=15)  # a hang guard (the answer would take ~20 s per attempt)
        assert not worker.is_alive(), "fetch-osm did not honour fetch_osm.timeout_s"
    error = outcome.get("error")
    assert isinstance(error, FetchError), outcome
    assert "failed after 2 attempt(s): timeout after 0.5 s" in str(error)
    assert len(server.requests) == 2 and no_artifact_left(store)


def test_a_slow_but_steady_answer_within_the_deadline_arrives(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path / "artifacts")
    with OverpassServer([Reply(200, TINY, trickle_s=0.0005)]) as server:
        result = fetch_osm("LFPO", store, fast(server.url, timeout_s=30, retries=0),
                           environ={})
    assert result.artifact.file("extract.osm").read_bytes() == TINY
