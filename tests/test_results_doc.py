"""docs/results.md and the helper the benchmarks write it with (benchmarks/results.py)."""

from __future__ import annotations

import argparse
import doctest
import importlib.util
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
RESULTS_MD = REPO / "docs" / "results.md"
_spec = importlib.util.spec_from_file_location("bench_results", REPO / "benchmarks" / "results.py")
assert _spec is not None and _spec.loader is not None
results = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(results)

PUBLISHED = sorted({(path.name, name) for path in (REPO / "benchmarks").glob("*.py")
                    for name in re.findall(r'publish\(args, "(\w+)"', path.read_text())})


def test_doctests() -> None:
    assert doctest.testmod(results).failed == 0


def test_every_benchmark_that_publishes_has_its_block() -> None:
    text = RESULTS_MD.read_text(encoding="utf-8")
    assert {name for _, name in PUBLISHED} >= {"build_graph", "route", "env", "validate",
                                               "simulate", "traffic"}
    for script, name in PUBLISHED:
        block = results.read_block(text, name)
        assert f"python benchmarks/{script}" in block, f"block {name}: command of {script}"
        assert "Machine:" in block and results.parse_table(block), f"block {name}"


def test_the_validation_tables_have_their_blocks() -> None:
    # benchmarks/validation_table.py writes the block named by --block.
    text = RESULTS_MD.read_text(encoding="utf-8")
    doc = (REPO / "benchmarks" / "validation_table.py").read_text()
    for name in ("validation_ppo", "validation_paper"):
        assert f"--block {name}" in doc
        assert "python benchmarks/validation_table.py" in results.read_block(text, name)


def test_replace_block_keeps_the_rest_and_refuses_missing_or_doubled_markers() -> None:
    text = "a\n<!-- results:x -->\nold\n<!-- /results:x -->\nb <!-- results:y -->\n"
    out = results.replace_block(text, "x", "| n |\n| ---: |\n| 1 |\n")
    assert out == "a\n<!-- results:x -->\n| n |\n| ---: |\n| 1 |\n<!-- /results:x -->\nb " \
                  "<!-- results:y -->\n"
    with pytest.raises(results.ResultsError, match="found 0"):
        results.replace_block(text, "y", "new")
    with pytest.raises(results.ResultsError, match="found 2"):
        results.read_block(text + text, "x")


def _args(write: bool = False, check: bool = False) -> argparse.Namespace:
    return argparse.Namespace(write_results=write, check_results=check)


def test_write_then_check_compares_only_the_stable_columns(tmp_path: Path, capsys) -> None:
    path = tmp_path / "results.md"
    path.write_text("# r\n<!-- results:bench -->\n<!-- /results:bench -->\ntail\n")
    rows = [{"airport": "LFPO", "nodes": 762, "seconds": "0.123"}]
    results.publish(_args(write=True), "bench", rows, ["airport", "nodes", "seconds"],
                    stable=("airport", "nodes"), path=path)
    text = path.read_text()
    assert text.startswith("# r\n") and text.endswith("tail\n")
    block = results.read_block(text, "bench")
    assert "Command: `python " in block and "-core CPU" in block
    assert results.parse_table(block) == [{"airport": "LFPO", "nodes": "762",
                                           "seconds": "0.123"}]
    slower = [{"airport": "LFPO", "nodes": 762, "seconds": "9.999"}]
    results.publish(_args(check=True), "bench", slower, ["airport", "nodes", "seconds"],
                    stable=("airport", "nodes"), path=path)
    assert "agree" in capsys.readouterr().out
    bigger = [{"airport": "LFPO", "nodes": 763, "seconds": "0.123"}]
    with pytest.raises(SystemExit) as exc:
        results.publish(_args(check=True), "bench", bigger, ["airport", "nodes", "seconds"],
                        stable=("airport", "nodes"), path=path)
    assert exc.value.code == 1
    assert "nodes: recorded '762', measured '763'" in capsys.readouterr().err
    assert path.read_text() == text   # checking never writes


def test_no_flag_leaves_the_file_alone(tmp_path: Path) -> None:
    path = tmp_path / "results.md"
    path.write_text("nothing to see\n")
    results.publish(_args(), "absent", [{"a": 1}], ["a"], path=path)
    assert path.read_text() == "nothing to see\n"


def test_command_line_drops_the_flags() -> None:
    line = results.command_line([str(REPO / "benchmarks" / "route.py"), "LFPO",
                                 "--write-results"])
    assert line == "python benchmarks/route.py LFPO"
