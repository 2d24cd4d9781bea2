"""The Overpass timeout bounds the whole answer, not each block (issue 17, item 4); a store
that cannot keep the answer is refused before the download (item 7)."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from pipeline.artifacts import ArtifactStore
from pipeline.errors import FetchError, UsageError
from pipeline.fetch_osm import run_fetch_osm
from tests.osm_data import TINY, fast, no_artifact_left
from tests.overpass_server import OverpassServer, Reply


def test_a_trickling_answer_times_out_at_the_deadline(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path / "artifacts")
    # headers at once, then the body a byte every 50 ms: ~20 s for TINY without a deadline
    outcome: dict[str, BaseException | object] = {}

    def fetch() -> None:
        try:
            outcome["result"] = run_fetch_osm(store, fast(server.url, timeout_s=0.5,
                                                             retries=1), "LFPO", environ={})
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
        result = run_fetch_osm(store, fast(server.url, timeout_s=30, retries=0), "LFPO", environ={})
    assert result.artifact.file("extract.osm").read_bytes() == TINY


def test_a_read_only_store_fails_before_the_download(tmp_path: Path, monkeypatch) -> None:
    import os

    root = tmp_path / "artifacts"
    root.mkdir()
    root.chmod(0o555)
    if os.access(root, os.W_OK):  # root user: the mode bits do not bind, inject the refusal
        real = os.access
        monkeypatch.setattr(os, "access", lambda p, mode, **kw: False if Path(str(p)) == root
                            and mode & os.W_OK else real(p, mode, **kw))
    try:
        with OverpassServer([Reply(200, TINY)]) as server, \
                pytest.raises(UsageError, match="cannot be written"):
            run_fetch_osm(ArtifactStore(root), fast(server.url), "LFPO", environ={})
        assert server.requests == []  # nothing downloaded that could not be kept
    finally:
        root.chmod(0o755)
