"""``airground fetch-osm`` through typer's CliRunner: exit codes, one-line errors, no leftovers."""

from __future__ import annotations

import json
import traceback
from pathlib import Path

import pytest

from pipeline.artifacts import sha256_file
from pipeline.errors import FetchError
from tests.osm_data import EMPTY_OSM, HTML, LFPO_BASE, NO_TAXIWAY, TINY
from tests.overpass_server import OverpassServer, Reply


@pytest.fixture(autouse=True)
def _no_env_mirror(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("AIRGROUND_OSM_MIRROR", raising=False)


@pytest.fixture
def command() -> list[str]:
    return ["fetch-osm"]


def overpass_opts(url: str, timeout_s: float = 2.0) -> list[str]:
    return ["--set", f"fetch_osm.endpoint={url}", "--set", "fetch_osm.retries=2",
            "--set", "fetch_osm.backoff_s=0.01", "--set", f"fetch_osm.timeout_s={timeout_s}"]


def test_help_names_the_argument_and_options(airground) -> None:
    result = airground("fetch-osm", "--help")
    assert result.exit_code == 0
    for word in ("ICAO_OR_PATH", "--mirror", "--config", "--set", "--json", "--force"):
        assert word in result.output


def test_mirror_json_prints_only_the_artifact_and_summary(osm_mirror: Path, tmp_path: Path,
                                                          invoke) -> None:
    result = invoke(tmp_path, "LFPO", "--mirror", str(osm_mirror), "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert Path(data["artifact"]).parent == tmp_path / "fetch-osm"
    assert data["reused"] is False
    assert data["summary"]["osm_base"] == LFPO_BASE
    assert data["summary"]["sha256"] == sha256_file(osm_mirror / "LFPO.osm")
    again = json.loads(invoke(tmp_path, "LFPO", "--mirror", str(osm_mirror), "--json").stdout)
    assert again["reused"] is True and again["artifact"] == data["artifact"]


def test_table_shows_source_base_and_counts(tmp_path: Path, invoke) -> None:
    path = tmp_path / "cyul.osm"
    path.write_bytes(TINY)
    result = invoke(tmp_path / "artifacts", str(path))
    assert result.exit_code == 0, result.output
    for text in ("CYUL", "file", "2024-01-02T03:04:05Z", "taxiways"):
        assert text in result.stdout


def test_env_mirror_is_used_when_nothing_else_is_set(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch,
                                                     invoke) -> None:
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "ABCD.osm").write_bytes(TINY)
    monkeypatch.setenv("AIRGROUND_OSM_MIRROR", str(tmp_path / "m"))
    result = invoke(tmp_path / "artifacts", "abcd", "--json")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["summary"]["source_kind"] == "mirror"


def test_429_then_200_succeeds(tmp_path: Path, invoke) -> None:
    script = [Reply(429, b"", {"Retry-After": "0"}), Reply(200, TINY)]
    with OverpassServer(script) as server:
        result = invoke(tmp_path, "ABCD", *overpass_opts(server.url), "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)["summary"]
    assert (summary["source_kind"], summary["source"]) == ("overpass", server.url)
    assert len(server.requests) == 2


@pytest.mark.parametrize(("content", "code", "fragment"), [
    (b"", 1, "is empty (0 bytes)"),
    (b"not, osm\n", 1, "is not OSM XML"),
    (NO_TAXIWAY, 1, "holds no aeroway=taxiway way"),
])
def test_bad_files(tmp_path: Path, content: bytes, code: int, fragment: str, invoke,
                   failed_cleanly) -> None:
    path = tmp_path / "bad.osm"
    path.write_bytes(content)
    root = tmp_path / "artifacts"
    failed_cleanly(invoke(root, str(path)), root, code, fragment)


def test_bad_code_and_unknown_code(osm_mirror: Path, tmp_path: Path, invoke,
                                   failed_cleanly) -> None:
    failed_cleanly(invoke(tmp_path, "L/F"), tmp_path, 1, "does not exist")
    failed_cleanly(invoke(tmp_path, "TOOLONG"), tmp_path, 2, "neither an existing file")
    failed_cleanly(invoke(tmp_path, "LFPX", "--mirror", str(osm_mirror)), tmp_path, 1,
                   "has no LFPX.osm; close matches: LFPO")


@pytest.mark.parametrize(("reply", "timeout_s", "fragment"), [
    (Reply(504, b"Gateway Timeout"), 2.0, "failed after 3 attempt(s): HTTP 504"),
    (Reply(200, TINY, delay_s=5.0), 0.2, "failed after 3 attempt(s): timeout after 0.2 s"),
    (Reply(200, EMPTY_OSM), 2.0, "no aerodrome with ICAO code ZZZZ on http://127.0.0.1:"),
    (Reply(200, HTML), 2.0, "is not OSM XML"),
    (Reply(200, NO_TAXIWAY), 2.0, "holds no aeroway=taxiway way"),
])
def test_overpass_failures(tmp_path: Path, reply: Reply, timeout_s: float, fragment: str,
                           invoke, failed_cleanly) -> None:
    with OverpassServer([reply]) as server:
        result = invoke(tmp_path, "ZZZZ", *overpass_opts(server.url, timeout_s))
    failed_cleanly(result, tmp_path, 1, fragment)
    assert server.url in result.stderr


def test_debug_lets_the_error_through_with_its_traceback(tmp_path: Path, airground) -> None:
    with OverpassServer([Reply(200, EMPTY_OSM)]) as server:
        result = airground("--artifacts", tmp_path, "--debug", "fetch-osm", "ZZZZ",
                           *overpass_opts(server.url))
    assert isinstance(result.exception, FetchError)
    assert result.exc_info is not None
    frames = traceback.extract_tb(result.exc_info[2])
    assert any(Path(f.filename).match("cli/main.py") for f in frames)  # through the handler
    assert Path(frames[-1].filename).match("pipeline/*.py")  # raised in the library
    assert "no aerodrome with ICAO code ZZZZ" in str(result.exception)
    assert "error:" not in result.stderr  # not turned into the one-line message
    assert not (tmp_path / "fetch-osm").exists()
