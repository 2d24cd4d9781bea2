"""Every example of README.md runs: the ```console blocks, in document order.

Each fenced ``console`` or ``bash`` block must be preceded by a marker line:

- ``<!-- example: run -->``: run it; every command exits 0;
- ``<!-- example: run, exit N -->``: run it; every command exits N;
- ``<!-- example: skip: REASON -->``: not run (network, minutes of training),
  the reason says why and what happens instead.

In a block, ``$ `` lines are commands and the other lines expected output: each
must appear in the command's output (whitespace collapsed, ``...`` matches
anything, a line of only ``...`` checks nothing). Commands run in a temporary
folder that looks like a fresh clone (``configs/`` and ``Makefile`` linked,
``../shared/osm`` linking the OSM mirror, an empty ``artifacts/``), all blocks
sharing it in order, as a reader following the README would:

- ``airground ...`` and ``.venv/bin/airground ...`` run the CLI in-process
  (typer's CliRunner) with ``AIRGROUND_ARTIFACTS`` unset;
- ``make TARGET ...`` runs ``make -n`` (the target exists and expands; nothing
  is installed or trained);
- ``python ...`` runs this interpreter (the installed environment);
- anything else runs in ``bash``.

The whole README runs once per session; each block is its own test case.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli.main import app

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
MARKER = re.compile(r"<!--\s*example:\s*(run|skip)\s*(?:,\s*exit\s+(\d+))?\s*(?::\s*(.*?))?\s*-->")
FENCE = re.compile(r"^```(\w*)\s*$")
AIRGROUND = ("airground", ".venv/bin/airground")


@dataclass
class Block:
    """One fenced example block of the README."""

    line: int
    lang: str
    mode: str
    exit_code: int
    reason: str
    commands: list[tuple[str, list[str]]] = field(default_factory=list)


def parse_readme(text: str) -> list[Block]:
    """The console/bash blocks of ``text`` with their markers and expectations.

    >>> blocks = parse_readme("<!-- example: run, exit 2 -->\\n```console\\n$ airground x\\n"
    ...                       "error: y\\n```\\n")
    >>> [(b.mode, b.exit_code, b.commands) for b in blocks]
    [('run', 2, [('airground x', ['error: y'])])]
    """
    lines = text.splitlines()
    blocks: list[Block] = []
    i = 0
    while i < len(lines):
        fence = FENCE.match(lines[i])
        if not fence or not fence.group(1):
            i += 1
            continue
        lang, start = fence.group(1), i
        body = []
        i += 1
        while i < len(lines) and not lines[i].startswith("```"):
            body.append(lines[i])
            i += 1
        i += 1
        if lang not in {"console", "bash"}:
            continue
        marker = MARKER.search(lines[start - 1]) if start else None
        if marker is None:
            blocks.append(Block(start + 1, lang, "unmarked", 0, ""))
            continue
        block = Block(start + 1, lang, marker.group(1), int(marker.group(2) or 0),
                      marker.group(3) or "")
        for row in body:
            if row.startswith("$ "):
                block.commands.append((row[2:].strip(), []))
            elif row.strip() and block.commands:
                block.commands[-1][1].append(row.strip())
        blocks.append(block)
    return blocks


def expected_pattern(line: str) -> re.Pattern[str]:
    """A regex for one expected line: whitespace runs collapse, ``...`` matches anything."""
    parts = [re.escape(" ".join(p.split())) for p in line.split("...")]
    return re.compile(".*?".join(parts), re.DOTALL)


def _collapse(text: str) -> str:
    return " ".join(text.split())


def run_command(command: str, cwd: Path) -> tuple[int, str]:
    """Exit status and output (stdout + stderr) of one README command in ``cwd``."""
    words = shlex.split(command, comments=True)
    if words and words[0] in AIRGROUND:
        result = CliRunner().invoke(app, words[1:], env={"AIRGROUND_ARTIFACTS": None,
                                                         "AIRGROUND_OSM_MIRROR": None})
        if result.exception is not None and not isinstance(result.exception, SystemExit):
            raise result.exception
        return result.exit_code, result.output
    if words and words[0] == "make":
        words = ["make", "-n", "-C", str(REPO), *words[1:]]
        done = subprocess.run(words, capture_output=True, text=True, timeout=60)
        return done.returncode, done.stdout + done.stderr
    if words and words[0] == "python":
        command = shlex.join([sys.executable, *words[1:]])
    done = subprocess.run(["bash", "-c", command], cwd=cwd, capture_output=True, text=True,
                          timeout=60)
    return done.returncode, done.stdout + done.stderr


def run_block(block: Block, cwd: Path) -> list[str]:
    """Problems of one runnable block (empty when every command did what the README says)."""
    problems = []
    for command, expected in block.commands:
        code, output = run_command(command, cwd)
        if code != block.exit_code:
            problems.append(f"`{command}` exited {code}, README expects {block.exit_code}:\n"
                            f"{output[-2000:]}")
            break
        flat = _collapse(output)
        problems += [f"`{command}`: expected {want!r} in its output:\n{output[-2000:]}"
                     for want in expected
                     if want != "..." and not expected_pattern(want).search(flat)]
    return problems


BLOCKS = parse_readme(README.read_text(encoding="utf-8"))


@pytest.fixture(scope="session")
def readme_outcomes(osm_mirror: Path, tmp_path_factory: pytest.TempPathFactory
                    ) -> dict[int, list[str]]:
    """Run every runnable block in order in one fresh folder; problems per block line."""
    root = tmp_path_factory.mktemp("readme")
    clone = root / "airground"
    clone.mkdir()
    (root / "shared").mkdir()
    (root / "shared" / "osm").symlink_to(osm_mirror, target_is_directory=True)
    for name in ("configs", "Makefile", "pyproject.toml"):
        (clone / name).symlink_to(REPO / name)
    outcomes: dict[int, list[str]] = {}
    here = Path.cwd()
    os.chdir(clone)
    try:
        for block in BLOCKS:
            if block.mode == "run":
                outcomes[block.line] = run_block(block, clone)
    finally:
        os.chdir(here)
    return outcomes


def test_every_block_is_marked_and_skips_say_why() -> None:
    unmarked = [b.line for b in BLOCKS if b.mode == "unmarked"]
    assert not unmarked, f"README.md blocks without an <!-- example: ... --> marker at {unmarked}"
    assert all(b.reason for b in BLOCKS if b.mode == "skip"), "a skipped example needs a reason"
    assert all(b.commands for b in BLOCKS), "an example block without a $ command"


def test_first_screen_is_four_commands_to_a_stand_to_runway_route() -> None:
    first = BLOCKS[0]
    assert first.mode == "run"
    commands = [c for c, _ in first.commands]
    assert len(commands) == 4 and commands[0] == "make install"
    assert "route --from K30 --to 06" in commands[-1]  # a stand to a runway, lined up
    head = README.read_text(encoding="utf-8").splitlines()
    assert any(f"$ {commands[-1]}" == line for line in head[:30]), "not on the first screen"


@pytest.mark.parametrize("block", [b for b in BLOCKS if b.mode == "run"],
                         ids=lambda b: f"line{b.line}")
def test_readme_example_runs(readme_outcomes: dict[int, list[str]], block: Block) -> None:
    problems = readme_outcomes[block.line]
    assert not problems, f"README.md line {block.line}:\n" + "\n".join(problems)


def test_expected_output_matching_is_strict() -> None:
    # The matcher must reject output that differs, or every example would pass.
    assert expected_pattern("optimal route stand K30 -> hold ...").search(
        _collapse("optimal  route stand K30 -> hold W4@07/25 (LFPO-1)"))
    assert not expected_pattern("optimal route stand K30 -> hold ...").search(
        "plain shortest path stand K30 -> hold W4")
    assert run_block(Block(1, "console", "run", 0, "", [("true", ["never printed"])]),
                     Path.cwd())
