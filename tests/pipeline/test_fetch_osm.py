"""fetch-osm: mirror, file and Overpass sources; the real HTTP client against a local server."""

from __future__ import annotations

import io
import socket
from pathlib import Path

import pytest

from pipeline.artifacts import ArtifactStore, sha256_file
from pipeline.config import Config, FetchOsmConfig
from pipeline.errors import FetchError, InputDataError, UsageError
from pipeline.fetch_osm import DATA_FILE, resolve_source, run_fetch_osm, scan_osm
from pipeline.overpass import USER_AGENT, RetryPolicy, aerodrome_query, post_query
from tests.osm_data import (
    EMPTY_OSM,
    HTML,
    LFPO_BASE,
    LFPO_TAXIWAYS,
    NO_TAXIWAY,
    TINY,
    fast,
    no_artifact_left,
)
from tests.overpass_server import OverpassServer, Reply


@pytest.fixture
def store(tmp_path: Path) -> ArtifactStore:
    return ArtifactStore(tmp_path / "artifacts")


def write(path: Path, data: bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


# -- the streaming scan --------------------------------------------------------------------------

def test_scan_counts_a_hand_made_extract() -> None:
    scan = scan_osm(io.BytesIO(TINY), "tiny")
    assert (scan.nodes, scan.ways, scan.relations, scan.taxiways) == (3, 2, 0, 1)
    assert scan.osm_base == "2024-01-02T03:04:05Z"
    assert scan.aerodrome is None


@pytest.mark.parametrize(("data", "problem"), [
    (b"this is not xml", "is not OSM XML (syntax error"),
    (HTML, "root element is <html>, expected <osm>"),
    (TINY[: len(TINY) // 2], "is truncated"),
])
def test_scan_refuses_what_is_not_osm(data: bytes, problem: str) -> None:
    with pytest.raises(InputDataError, match="the-file") as info:
        scan_osm(io.BytesIO(data), "the-file")
    assert problem in str(info.value)


# -- mirror and file sources ---------------------------------------------------------------------

def test_mirror_lfpo_records_source_base_and_hash(osm_mirror: Path, store: ArtifactStore) -> None:
    result = run_fetch_osm(store, Config(), "lfpo", mirror=osm_mirror, environ={})
    art, original = result.artifact, osm_mirror / "LFPO.osm"
    assert not result.reused
    assert (art.stage, art.label) == ("fetch-osm", "LFPO")
    assert sorted(art.manifest["outputs"]) == [DATA_FILE]
    assert (art.path / DATA_FILE).read_bytes() == original.read_bytes()
    summary = art.summary
    assert summary["osm_base"] == LFPO_BASE
    assert summary["sha256"] == sha256_file(original)
    assert summary["bytes"] == original.stat().st_size
    assert (summary["source_kind"], summary["source"]) == ("mirror", str(original.resolve()))
    assert summary["taxiways"] == LFPO_TAXIWAYS
    assert summary["query"] is None
    assert art.manifest["schema_version"] == art.manifest["stage_version"] == 1
    assert art.manifest["inputs"] == [{"stage": "file", "artifact_id": str(original.resolve()),
                                       "fingerprint": sha256_file(original)}]
    assert store.resolve("fetch-osm", label="LFPO", schema_version=1).path == art.path


def test_unchanged_file_is_reused_and_changed_file_is_not(tmp_path: Path,
                                                          store: ArtifactStore) -> None:
    mirror = tmp_path / "mirror"
    write(mirror / "ABCD.osm", TINY)
    first = run_fetch_osm(store, Config(), "ABCD", mirror=mirror, environ={})
    again = run_fetch_osm(store, Config(), "ABCD", mirror=mirror, environ={})
    forced = run_fetch_osm(store, Config(), "ABCD", mirror=mirror, force=True, environ={})
    assert (again.reused, again.artifact.path, forced.reused) == (True, first.artifact.path, False)
    write(mirror / "ABCD.osm", TINY.replace(b"2024-01-02", b"2024-02-02"))
    changed = run_fetch_osm(store, Config(), "ABCD", mirror=mirror, environ={})
    assert not changed.reused
    assert changed.artifact.fingerprint != first.artifact.fingerprint
    assert changed.artifact.summary["osm_base"] == "2024-02-02T03:04:05Z"


def test_mirror_finds_lower_case_file_names(tmp_path: Path, store: ArtifactStore) -> None:
    write(tmp_path / "m" / "abcd.osm", TINY)
    art = run_fetch_osm(store, Config(), "ABCD", mirror=tmp_path / "m", environ={}).artifact
    assert art.label == "ABCD" and art.summary["nodes"] == 3


def test_mirror_precedence_option_config_env(tmp_path: Path) -> None:
    for name in ("option", "config", "env"):
        write(tmp_path / name / "ABCD.osm", TINY)
    config = FetchOsmConfig(mirror=str(tmp_path / "config"))
    env = {"AIRGROUND_OSM_MIRROR": str(tmp_path / "env")}

    def folder(cfg: FetchOsmConfig, **kw: object) -> str | None:
        return resolve_source("ABCD", cfg, **kw).mirror  # type: ignore[arg-type]

    assert folder(config, mirror=tmp_path / "option", environ=env) == str(tmp_path / "option")
    assert folder(config, environ=env) == str(tmp_path / "config")
    assert folder(FetchOsmConfig(), environ=env) == str(tmp_path / "env")
    overpass = resolve_source("ABCD", FetchOsmConfig(), environ={})
    assert (overpass.kind, overpass.location) == ("overpass", FetchOsmConfig().endpoint)


def test_existing_path_is_a_file_source_labelled_by_its_stem(tmp_path: Path,
                                                             store: ArtifactStore) -> None:
    path = write(tmp_path / "cyul.osm", TINY)
    art = run_fetch_osm(store, Config(), str(path), mirror=tmp_path, environ={}).artifact
    assert (art.label, art.summary["icao"], art.summary["source_kind"]) == ("CYUL", "CYUL", "file")
    assert art.summary["source"] == str(path.resolve())


def test_mirror_without_the_code_lists_close_matches(osm_mirror: Path,
                                                     store: ArtifactStore) -> None:
    with pytest.raises(FetchError, match=r"has no LFPX\.osm; close matches: LFPO") as info:
        run_fetch_osm(store, Config(), "LFPX", mirror=osm_mirror, environ={})
    assert "EDDF" in str(info.value)
    assert no_artifact_left(store)


@pytest.mark.parametrize(("data", "problem"), [
    (b"", "is empty (0 bytes)"),
    (b"ICAO,name\nLFPO,Orly\n", "is not OSM XML"),
    (TINY[:200], "is truncated"),
    (EMPTY_OSM, "holds no OSM elements"),
    (NO_TAXIWAY, "holds no aeroway=taxiway way (3 nodes, 2 ways)"),
])
def test_bad_files_fail_with_the_path_and_leave_no_artifact(
        tmp_path: Path, store: ArtifactStore, data: bytes, problem: str) -> None:
    path = write(tmp_path / "bad.osm", data)
    with pytest.raises(InputDataError) as info:
        run_fetch_osm(store, Config(), str(path), environ={})
    message = str(info.value)
    assert str(path) in message and problem in message and "\n" not in message
    assert no_artifact_left(store)


def test_bad_code_and_missing_path_are_refused(tmp_path: Path, store: ArtifactStore) -> None:
    with pytest.raises(UsageError, match="'LF-PO' is neither an existing file nor an airport"):
        run_fetch_osm(store, Config(), "LF-PO", environ={})
    with pytest.raises(InputDataError, match="does not exist"):
        run_fetch_osm(store, Config(), str(tmp_path / "nope.osm"), environ={})
    with pytest.raises(UsageError, match="is not a folder"):
        run_fetch_osm(store, Config(), "LFPO", mirror=tmp_path / "none", environ={})


# -- Overpass: the real client against a local server --------------------------------------------

def test_query_selects_the_aerodrome_by_icao_or_iata() -> None:
    icao, iata = aerodrome_query("LFPO", 179.5), aerodrome_query("ORY", 60)
    assert icao.startswith("[out:xml][timeout:180];")
    assert '["icao"="LFPO"]' in icao and '["iata"="ORY"]' in iata
    assert 'way["aeroway"~"^(taxiway|taxilane|runway|parking_position)$"](area.inside)' in icao
    assert 'node["aeroway"~"^(gate|holding_position|parking_position)$"](area.inside)' in icao
    assert icao.endswith("(._;>;);\nout body;")


def test_overpass_download_is_recorded_and_reused(osm_mirror: Path, store: ArtifactStore) -> None:
    body = (osm_mirror / "LFPO.osm").read_bytes()
    with OverpassServer([Reply(200, body)]) as server:
        cfg = fast(server.url)
        result = run_fetch_osm(store, cfg, "LFPO", environ={})
        again = run_fetch_osm(store, cfg, "LFPO", environ={})
        assert len(server.requests) == 1  # the second call reused the artifact
        forced = run_fetch_osm(store, cfg, "LFPO", force=True, environ={})
        assert len(server.requests) == 2
    sent = server.requests[0]
    assert sent.method == "POST" and sent.headers["User-Agent"] == USER_AGENT
    assert sent.form["data"] == [aerodrome_query("LFPO", cfg.fetch_osm.timeout_s)]
    art = result.artifact
    assert (art.path / DATA_FILE).read_bytes() == body
    assert art.summary["source_kind"] == "overpass"
    assert (art.summary["source"], art.summary["query"]) == (server.url, sent.form["data"][0])
    assert (art.summary["osm_base"], art.summary["taxiways"]) == (LFPO_BASE, LFPO_TAXIWAYS)
    assert art.config == {"endpoint": server.url, "timeout_s": 2.0, "retries": 2,
                          "backoff_s": 0.01, "mirror": None}
    assert again.reused and again.artifact.path == art.path
    assert not forced.reused and forced.artifact.path == art.path  # same answer, same fingerprint


def test_429_then_200_succeeds(store: ArtifactStore) -> None:
    script = [Reply(429, b"rate limited", {"Retry-After": "0"}), Reply(200, TINY)]
    with OverpassServer(script) as server:
        art = run_fetch_osm(store, fast(server.url), "ABCD", environ={}).artifact
    assert len(server.requests) == 2
    assert (art.path / DATA_FILE).read_bytes() == TINY


def test_retry_after_is_honoured_and_backoff_doubles() -> None:
    waits: list[float] = []
    script = [Reply(429, b"", {"Retry-After": "7"}), Reply(503), Reply(500), Reply(200, TINY)]
    with OverpassServer(script) as server:
        body = post_query(server.url, "q", timeout_s=2, policy=RetryPolicy(3, 0.5),
                          sleep=waits.append)
    assert body == TINY
    assert waits == [7.0, 1.0, 2.0]


def test_504_forever_fails_after_the_retries(store: ArtifactStore) -> None:
    with OverpassServer([Reply(504, b"Gateway Timeout")]) as server, \
            pytest.raises(FetchError) as info:
        run_fetch_osm(store, fast(server.url), "LFPO", environ={})
    assert len(server.requests) == 3
    assert f"{server.url} failed after 3 attempt(s): HTTP 504" in str(info.value)
    assert no_artifact_left(store)


def test_slow_answer_times_out_after_the_retries(store: ArtifactStore) -> None:
    with OverpassServer([Reply(200, TINY, delay_s=5.0)]) as server, \
            pytest.raises(FetchError) as info:
        slow = fast(server.url, timeout_s=0.2, retries=1)
        run_fetch_osm(store, slow, "LFPO", environ={})
    assert len(server.requests) == 2
    assert f"{server.url} failed after 2 attempt(s): timeout after 0.2 s" in str(info.value)
    assert no_artifact_left(store)


def test_unreachable_endpoint_fails_after_the_retries(store: ArtifactStore) -> None:
    with socket.socket() as sock:  # a port nobody listens on
        sock.bind(("127.0.0.1", 0))
        url = f"http://127.0.0.1:{sock.getsockname()[1]}/api/interpreter"
    with pytest.raises(FetchError, match=r"failed after 2 attempt\(s\): connection failed"):
        run_fetch_osm(store, fast(url, retries=1), "LFPO", environ={})


@pytest.mark.parametrize(("reply", "error", "problem"), [
    (Reply(200, EMPTY_OSM), FetchError, "no aerodrome with ICAO code ZZZZ on {url}"),
    (Reply(200, b""), FetchError, "the answer from {url} for ZZZZ is empty"),
    (Reply(200, HTML), FetchError, "the answer from {url} is not OSM XML"),
    (Reply(200, NO_TAXIWAY), InputDataError, "holds no aeroway=taxiway way"),
    (Reply(400, b"Error: line 1: parse error"), FetchError, "refused the query: HTTP 400"),
])
def test_unusable_answers_fail_at_once(store: ArtifactStore, reply: Reply,
                                       error: type[Exception], problem: str) -> None:
    with OverpassServer([reply]) as server, pytest.raises(error) as info:
        run_fetch_osm(store, fast(server.url), "ZZZZ", environ={})
    assert problem.format(url=server.url) in str(info.value)
    assert len(server.requests) == 1
    assert no_artifact_left(store)


def test_three_letter_codes_are_looked_up_as_iata(store: ArtifactStore) -> None:
    with OverpassServer([Reply(200, EMPTY_OSM)]) as server, \
            pytest.raises(FetchError, match=f"no aerodrome with IATA code ORY on {server.url}"):
        run_fetch_osm(store, fast(server.url), "ory", environ={})
    assert '["iata"="ORY"]' in server.requests[0].form["data"][0]


def test_overpass_runtime_error_remark_is_reported(store: ArtifactStore) -> None:
    body = EMPTY_OSM.replace(b"</osm>", b"<remark> runtime error: Query timed out in \"query\" "
                                        b"at line 3 after 2 seconds. </remark></osm>")
    with OverpassServer([Reply(200, body)]) as server, \
            pytest.raises(FetchError, match="runtime error: Query timed out"):
        run_fetch_osm(store, fast(server.url), "LFPO", environ={})


def test_the_same_bytes_by_file_or_mirror_are_one_artifact(osm_mirror: Path,
                                                          store: ArtifactStore) -> None:
    by_mirror = run_fetch_osm(store, Config(), "EHLE", mirror=osm_mirror, environ={})
    by_file = run_fetch_osm(store, Config(), str(osm_mirror / "EHLE.osm"), environ={})
    assert by_file.reused and by_file.artifact.id == by_mirror.artifact.id
    assert len(store.list("fetch-osm")) == 1
