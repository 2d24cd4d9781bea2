"""``airground build-graph`` / ``annotate-segments`` through CliRunner: output, bad input.

Every bad input ends with one ``error:`` line, exit 1 (data) or 2 (config),
no traceback, and no artifact left behind.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.artifacts import ArtifactStore
from pipeline.graph_figure import SEGMENT_STYLE
from tests.figures import assert_drawn
from tests.osm_data import T_JUNCTION

REPO = Path(__file__).resolve().parents[2]

TINY_XML = """<?xml version="1.0" encoding="UTF-8"?>
<osm version="0.6">
  <node id="1" lat="0.0" lon="0.000"/>
  <node id="2" lat="0.0" lon="0.001"/>
  <node id="3" lat="0.0" lon="0.002"/>
  <node id="4" lat="0.001" lon="0.001"/>
  <way id="10"><nd ref="1"/><nd ref="2"/><nd ref="3"/><tag k="aeroway" v="taxiway"/></way>
  <way id="11"><nd ref="2"/><nd ref="4"/><tag k="aeroway" v="taxiway"/></way>
</osm>
"""


def write(tmp_path: Path, name: str, text: str | bytes) -> Path:
    path = tmp_path / name
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return path


def test_build_and_annotate_print_json(tmp_path: Path, invoke) -> None:
    root = tmp_path / "artifacts"
    osm = write(tmp_path, "tiny.osm", TINY_XML)
    built = invoke(root, "build-graph", str(osm), "--json")
    assert built.exit_code == 0, built.output
    figures = json.loads(built.stdout)
    assert figures["junctions"] == 4 and figures["segments"] == 3
    assert Path(figures["artifact"]).parent == root / "build-graph"
    graph = invoke(root, "annotate-segments", "--json")
    assert graph.exit_code == 0, graph.output
    out = json.loads(graph.stdout)
    assert out["segments"] == 3 and out["length_km"] == pytest.approx(0.334, abs=1e-3)
    assert_drawn(Path(out["artifact"]) / "graph.png", {SEGMENT_STYLE["taxiway"][0]: 500})
    again = invoke(root, "build-graph", str(osm), "--json")
    assert json.loads(again.stdout)["reused"] is True


def test_tables_name_the_figures(tmp_path: Path, invoke) -> None:
    root = tmp_path / "artifacts"
    osm = write(tmp_path, "tiny.osm", TINY_XML)
    result = invoke(root, "build-graph", str(osm))
    assert result.exit_code == 0 and "junctions" in result.stdout and "TINY" in result.stdout
    result = invoke(root, "annotate-segments", "--set", "annotate_segments.taxiway_speed_kt=20")
    assert result.exit_code == 0 and "length_km" in result.stdout


def test_icao_without_fetched_extract_says_what_to_run(tmp_path: Path, invoke,
                                                       failed_cleanly) -> None:
    root = tmp_path / "artifacts"
    failed_cleanly(invoke(root, "build-graph", "zzzz"), root, 1,
                   "run `airground fetch-osm ZZZZ` first")


@pytest.mark.parametrize(("name", "content", "fragment"), [
    ("notes.osm", "this is not OSM at all\n", "not a readable OSM file"),
    ("cut.osm", TINY_XML[: len(TINY_XML) // 2], "not a readable OSM file"),
    ("empty.osm", "", "is empty"),
    ("runways.osm", TINY_XML.replace("taxiway", "runway"), "no aeroway=taxiway or taxilane"),
    ("holes.osm", TINY_XML.replace('<node id="2" lat="0.0" lon="0.001"/>', "").replace(
        '<node id="4" lat="0.001" lon="0.001"/>', ""), "reference nodes missing"),
    ("binary.osm", bytes(range(256)), "not a readable OSM file"),
])
def test_bad_osm_input_fails_cleanly(tmp_path: Path, name: str, content: str | bytes,
                                     fragment: str, invoke, failed_cleanly) -> None:
    root = tmp_path / "artifacts"
    failed_cleanly(invoke(root, "build-graph", str(write(tmp_path, name, content))),
                   root, 1, fragment)


def test_missing_file_fails_cleanly(tmp_path: Path, invoke, failed_cleanly) -> None:
    root = tmp_path / "artifacts"
    failed_cleanly(invoke(root, "build-graph", str(tmp_path / "nope.osm")), root, 1,
                   "does not exist")


def test_config_typo_exits_2(tmp_path: Path, invoke, failed_cleanly) -> None:
    root = tmp_path / "artifacts"
    osm = write(tmp_path, "tiny.osm", TINY_XML)
    result = invoke(root, "build-graph", str(osm), "--set", "build_graph.conect_crossings=true")
    failed_cleanly(result, root, 2, "did you mean 'connect_crossings'")
    result = invoke(root, "annotate-segments", "--set", "annotate_segments.taxiway_speed_kt=-3")
    failed_cleanly(result, root, 2, "taxiway_speed_kt", stage="annotate-segments")


def test_corrupted_artifact_byte_is_refused(tmp_path: Path, invoke, failed_cleanly) -> None:
    root = tmp_path / "artifacts"
    osm = write(tmp_path, "tiny.osm", TINY_XML)
    folder = Path(json.loads(invoke(root, "build-graph", str(osm), "--json").stdout)["artifact"])
    table = folder / "segments.parquet"
    data = bytearray(table.read_bytes())
    data[len(data) // 2] ^= 0xFF
    table.write_bytes(bytes(data))
    failed_cleanly(invoke(root, "annotate-segments"), root, 1, "is corrupt",
                   stage="annotate-segments")


def test_annotate_without_graph_says_what_to_run(tmp_path: Path, invoke, failed_cleanly) -> None:
    root = tmp_path / "artifacts"
    failed_cleanly(invoke(root, "annotate-segments"), root, 1,
                   "run `airground build-graph` first", stage="annotate-segments")


def test_debug_shows_the_traceback(tmp_path: Path) -> None:
    """The real process: with --debug, Python's traceback down to the raise in the library."""
    osm = write(tmp_path, "x.osm", "")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])}
    debug = subprocess.run([sys.executable, "-c", "from cli.main import main; main()",
                            "--artifacts", str(tmp_path / "a"), "--debug", "build-graph",
                            str(osm)], capture_output=True, text=True, env=env, timeout=120,
                           check=False)
    assert debug.returncode == 1, debug.stderr
    assert "Traceback (most recent call last):" in debug.stderr
    frames = debug.stderr.split("Traceback (most recent call last):")[-1]
    assert 'cli/main.py", line' in frames and 'pipeline/osm_reader.py", line' in frames
    assert "in read_osm" in frames and "error:" not in debug.stderr
    assert debug.stderr.rstrip().splitlines()[-1].startswith(
        f"pipeline.errors.InputDataError: OSM file {osm} is empty")
    assert not (tmp_path / "a").exists()  # (without --debug: test_bad_osm_input_fails_cleanly)


def test_opl_snippet_by_path(tmp_path: Path, invoke) -> None:
    lines = [line.strip() for line in T_JUNCTION.splitlines() if line.strip()]
    osm = write(tmp_path, "t.opl", "\n".join(lines) + "\n")
    result = invoke(tmp_path / "artifacts", "build-graph", str(osm), "--json")
    assert result.exit_code == 0 and json.loads(result.stdout)["segments"] == 3


def test_icao_reads_the_fetched_extract(tmp_path: Path, invoke) -> None:
    root = tmp_path / "artifacts"
    store = ArtifactStore(root)
    with store.writer("fetch-osm", "ZZZZ", stage_version=1, schema_version=1,
                      config={}) as writer:
        (writer.path / "extract.osm").write_text(TINY_XML, encoding="utf-8")
        fetched = writer.commit()
    result = invoke(root, "build-graph", "zzzz", "--json")
    assert result.exit_code == 0, result.output
    built = store.resolve("build-graph", json.loads(result.stdout)["artifact"])
    assert built.label == "ZZZZ" and built.manifest["inputs"][0]["artifact_id"] == fetched.id


def test_annotate_picks_the_graph_by_id_or_path(tmp_path: Path, invoke) -> None:
    root = tmp_path / "artifacts"
    first = json.loads(invoke(root, "build-graph", str(write(tmp_path, "aaaa.osm", TINY_XML)),
                              "--json").stdout)["artifact"]
    invoke(root, "build-graph", str(write(tmp_path, "bbbb.osm", TINY_XML)), "--json")
    by_id = invoke(root, "annotate-segments", "--graph", Path(first).name, "--json")
    assert by_id.exit_code == 0 and "/AAAA-" in json.loads(by_id.stdout)["artifact"]
    latest = invoke(root, "annotate-segments", "--json")
    assert "/BBBB-" in json.loads(latest.stdout)["artifact"]
    by_path = invoke(root, "annotate-segments", "--graph", first, "--json")
    assert json.loads(by_path.stdout)["reused"] is True


# What the two commands must not import (each costs the command more than its work):
# pandas (pyarrow pulls it in behind pa.array, to_numpy and pq.read_table), scipy,
# pyarrow's dataset and compute layers, and the libraries of later stages.
NOT_AT_START = ("pandas", "scipy", "pyarrow.dataset", "pyarrow.compute", "matplotlib",
                "networkx", "torch")


@pytest.mark.parametrize(("args", "absent"), [
    (["build-graph", "{osm}"], NOT_AT_START),
    (["annotate-segments"], (*NOT_AT_START, "osmium")),
])
def test_graph_commands_import_only_what_the_stage_needs(tmp_path: Path, args: list[str],
                                                         absent: tuple[str, ...]) -> None:
    osm = write(tmp_path, "tiny.osm", TINY_XML)
    env = {**os.environ, "PYTHONPATH": str(REPO), "AIRGROUND_ARTIFACTS": str(tmp_path / "a")}
    if args[0] == "annotate-segments":  # its input first
        subprocess.run([sys.executable, "-c", "from cli.main import main; main()", "-q",
                        "build-graph", str(osm)], env=env, cwd=REPO, check=True,
                       capture_output=True, timeout=120)
    code = ("import json, sys\n"
            "from cli.main import main\n"
            f"sys.argv = ['airground', '-q', *{[a.format(osm=osm) for a in args]!r}]\n"
            "try:\n    main()\n"
            "except SystemExit as exc:\n    assert not exc.code, exc.code\n"
            f"print(json.dumps([m for m in {absent!r} if m in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         cwd=REPO, timeout=120, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []
    assert (tmp_path / "a" / args[0]).is_dir()  # the command did its work
