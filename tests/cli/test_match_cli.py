"""``airground match`` through typer's CliRunner: a user's file end to end, and bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner, Result

from cli.main import app
from pipeline.annotate_segments import run_annotate_segments
from pipeline.artifacts import ArtifactStore
from pipeline.build_graph import run_build_graph
from pipeline.config import Config
from pipeline.cost_model import StateGraph
from pipeline.fetch_osm import run_fetch_osm
from pipeline.match.synthetic import generate_tracks
from pipeline.network import load_network
from pipeline.report.build import run_report

pytestmark = pytest.mark.airports
runner = CliRunner()


@pytest.fixture(scope="module")
def lfpo_cli(osm_mirror: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """An LFPO graph store and 12 synthetic flights written as a user's gzip CSV."""
    folder = tmp_path_factory.mktemp("match-cli")
    root = folder / "artifacts"
    store, cfg = ArtifactStore(root), Config()
    run_fetch_osm(store, cfg, "LFPO", mirror=osm_mirror, environ={})
    run_build_graph(store, cfg, "LFPO")
    run_annotate_segments(store, cfg, "latest")
    net, _ = load_network(store)
    tracks, _ = generate_tracks(StateGraph.build(net), 12, seed=2)
    path = folder / "lfpo-surface.csv.gz"
    tracks.assign(timestamp=tracks["timestamp"].dt.strftime("%Y-%m-%d %H:%M:%S.%f")
                  ).to_csv(path, index=False)
    return root, path


def invoke(root: Path, *args: str) -> Result:
    return runner.invoke(app, ["--artifacts", str(root), "match", *args])


def one_error(result: Result) -> str:
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, result.stderr
    assert "Traceback" not in result.output
    return errors[0]


def test_match_a_user_file_end_to_end(lfpo_cli, tmp_path: Path):
    src, tracks = lfpo_cli
    root = tmp_path / "artifacts"
    shutil.copytree(src, root)
    result = invoke(root, str(tracks), "--json")
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    summary = out["summary"]
    assert not out["reused"] and summary["flights"] == summary["matched"] == 12
    assert summary["departures"] == summary["arrivals"] == 6
    assert summary["delta_mean"] > 95.0 and summary["within_share_mean"] > 0.9
    assert {g["kind"] for g in out["groups"]} == {"departure", "arrival"}
    art = ArtifactStore(root).resolve("match", "latest")
    assert set(art.manifest["outputs"]) >= {"flights.parquet", "segments.parquet",
                                            "stops.parquet", "points.parquet",
                                            "groups.parquet", "calibration.json",
                                            "paths.geojson"}
    calib = art.read_json("calibration.json")
    assert 25.0 < calib["config"]["route"]["straight_speed_kt"] < 35.0  # simulated at 30 kt
    assert calib["overrides"][0].startswith("route.straight_speed_kt=")
    geo = art.read_json("paths.geojson")
    kinds = [f["properties"]["path"] for f in geo["features"]]
    assert kinds.count("real") == 12 and kinds.count("optimal") == 12
    assert all(len(f["geometry"]["coordinates"]) >= 2 for f in geo["features"])
    inputs = {i["stage"] for i in art.manifest["inputs"]}
    assert inputs == {"annotate-segments", "file"}
    again = invoke(root, str(tracks))  # same file, same graph, same config: reused
    assert again.exit_code == 0 and "up to date" in again.stdout
    report = run_report(ArtifactStore(root), Config())  # the report's section
    assert report.sections == {"training": "missing", "validation": "missing",
                               "models": "missing", "simulation": "missing", "match": "ok"}
    page = report.page.read_text(encoding="utf-8")
    assert "Real ground tracks" in page and "route.straight_speed_kt=" in page
    for name in ("match_paths.png", "match_additional.png"):
        png = report.artifact.path / "figures" / name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000


def test_match_table_output_names_calibration(lfpo_cli, tmp_path: Path):
    src, tracks = lfpo_cli
    root = tmp_path / "artifacts"
    shutil.copytree(src, root)
    result = invoke(root, str(tracks))
    assert result.exit_code == 0, result.output
    assert "taxi time per stand group and runway" in result.stdout
    assert "--set route.straight_speed_kt=" in result.stdout


def test_bad_tracks_give_one_line_and_no_artifact(lfpo_cli, tmp_path: Path):
    src, _ = lfpo_cli
    root = tmp_path / "artifacts"
    shutil.copytree(src, root)
    bad = tmp_path / "bad.csv"
    bad.write_text("time,lat\n1,2\n")
    result = invoke(root, str(bad))
    assert result.exit_code == 1
    assert "lacks column(s) icao24, longitude" in one_error(result)
    empty = tmp_path / "empty.jsonl"
    empty.write_text("")
    assert "is empty" in one_error(invoke(root, str(empty)))
    far = tmp_path / "far.csv"
    far.write_text("timestamp,icao24,callsign,latitude,longitude\n"
                   + "".join(f"2024-05-01T10:00:{k:02d}Z,abc,X,10.0,10.0\n" for k in range(20)))
    message = one_error(invoke(root, str(far)))
    assert "none of the 1 flights comes within" in message and "LFPO" in message
    assert ArtifactStore(root).list("match") == []


def test_match_has_help():
    result = runner.invoke(app, ["match", "--help"])
    assert result.exit_code == 0 and "TRACKS" in result.stdout and "--graph" in result.stdout
