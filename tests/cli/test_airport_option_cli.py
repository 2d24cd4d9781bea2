"""``--airport`` on validate, simulate and report: "latest" is per airport.

The store holds two graphs, DTR (the detour) then GRID (the street grid, so the latest
graph overall is GRID's): ``--airport DTR`` must pick DTR's graph, validation and
simulation, and every title names the graph's id.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.artifacts import ArtifactStore
from tests.pipeline.traffic.layouts import GRID_NODES, GRID_SEGMENTS
from tests.policies import DETOUR_NODES, DETOUR_SEGMENTS, hand_policy, write_graph

SMALL = ["--set", "validate.scenarios=20"]


@pytest.fixture
def root(tmp_path: Path) -> Path:
    store = ArtifactStore(tmp_path)
    dtr = write_graph(store, "DTR", DETOUR_NODES, DETOUR_SEGMENTS)
    grid = write_graph(store, "GRID", GRID_NODES, GRID_SEGMENTS)
    assert store.resolve("annotate-segments", "latest").id == grid.id != dtr.id
    hand_policy(store, "oracle", label="DTR")
    return tmp_path


def _graphs(artifact: dict) -> list[str]:
    return [i.split("/")[1] for i in artifact if i.startswith("annotate-segments/")]


def test_validate_on_one_airport(root: Path, invoke, one_error) -> None:
    out = json.loads(invoke(root, "-q", "validate", *SMALL, "--airport", "DTR", "--json").stdout)
    assert list(out["airports"]) == ["DTR"]
    latest = json.loads(invoke(root, "-q", "validate", *SMALL, "--json").stdout)
    assert list(latest["airports"]) == ["GRID"]  # without --airport: the latest graph
    table = invoke(root, "-q", "validate", *SMALL, "--airport", "dtr")
    assert table.exit_code == 0, table.output
    assert "on graph DTR-" in table.stdout.splitlines()[0]
    one_error(invoke(root, "-q", "validate", "--airport", "EDDF"), 1,
              "no artifact of stage annotate-segments for EDDF")
    one_error(invoke(root, "-q", "validate", "LFPO", "--airport", "DTR"), 2,
              "--airport picks among built graphs")


def test_simulate_on_one_airport(root: Path, invoke) -> None:
    args = ["-q", "simulate", "--policy", "router", "--aircraft", "2", "--seed", "1",
            "--set", "simulate.pairs=random"]  # the grids have no runway
    out = json.loads(invoke(root, *args, "--airport", "DTR", "--json").stdout)
    assert Path(out["artifact"]).name.startswith("DTR-")
    table = invoke(root, *args, "--airport", "DTR")
    assert table.exit_code == 0, table.output
    assert "simulate DTR on graph DTR-" in table.stdout
    other = json.loads(invoke(root, *args, "--json").stdout)
    assert Path(other["artifact"]).name.startswith("GRID-")


def test_report_on_one_airport(root: Path, invoke) -> None:
    assert invoke(root, "-q", "validate", *SMALL, "--airport", "DTR").exit_code == 0
    assert invoke(root, "-q", "simulate", "--policy", "router", "--set", "simulate.pairs=random",
                  "--aircraft", "2",
                  "--airport", "GRID").exit_code == 0
    result = invoke(root, "-q", "report", "--airport", "DTR", "--json",
                    "--set", "report.route_maps=1")
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert any(i.startswith("validate/DTR-") for i in out["inputs"])
    assert out["sections"]["simulation"] == "missing"  # GRID's simulation is not DTR's
    other = json.loads(invoke(root, "-q", "report", "--airport", "EDDF", "--json").stdout)
    assert other["sections"]["validation"] == other["sections"]["simulation"] == "missing"
    table = invoke(root, "-q", "report", "--airport", "DTR", "--set", "report.route_maps=1")
    assert table.exit_code == 0 and "report DTR: up to date" in table.stdout
