"""Write or check one benchmark's table in docs/results.md.

Each measurement owns one block of ``docs/results.md`` between the markers
``<!-- results:NAME -->`` and ``<!-- /results:NAME -->``. A benchmark run with
``--write-results`` replaces its block with the command that produced it, the
machine, the date and commit, and a Markdown table; ``--check-results``
recomputes the table and compares the columns that do not depend on timing
(graph sizes, conflict counts, shares), exiting 1 on a difference. Text outside
the markers is left as it is.

    >>> text = "intro\\n<!-- results:demo -->\\nold\\n<!-- /results:demo -->\\nend\\n"
    >>> print(replace_block(text, "demo", "new"), end="")
    intro
    <!-- results:demo -->
    new
    <!-- /results:demo -->
    end
    >>> markdown_table([{"a": 1, "b": 0.5}], ["a", "b"])
    '| a | b |\\n| ---: | ---: |\\n| 1 | 0.5 |'
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import re
import shlex
import shutil
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "docs" / "results.md"


class ResultsError(Exception):
    """A results block is missing, malformed, or differs from a fresh measurement."""


def _pattern(name: str) -> re.Pattern[str]:
    return re.compile(rf"(<!-- results:{re.escape(name)} -->\n)(.*?)(<!-- /results:"
                      rf"{re.escape(name)} -->)", re.DOTALL)


def read_block(text: str, name: str) -> str:
    """The text between the markers of block ``name`` (raises when the markers are missing)."""
    found = _pattern(name).findall(text)
    if len(found) != 1:
        raise ResultsError(f"docs/results.md: expected one block <!-- results:{name} --> ... "
                           f"<!-- /results:{name} -->, found {len(found)}; add the markers")
    return found[0][1]


def replace_block(text: str, name: str, body: str) -> str:
    """``text`` with the block ``name`` replaced by ``body`` (markers kept)."""
    read_block(text, name)
    return _pattern(name).sub(lambda m: m.group(1) + body.rstrip("\n") + "\n" + m.group(3),
                              text)


def markdown_table(rows: Sequence[Mapping[str, object]], columns: Sequence[str]) -> str:
    """A right-aligned Markdown table of ``rows`` (cells formatted with ``str``)."""
    lines = ["| " + " | ".join(columns) + " |", "| " + " | ".join("---:" for _ in columns) + " |"]
    lines += ["| " + " | ".join(str(row[c]) for c in columns) + " |" for row in rows]
    return "\n".join(lines)


def parse_table(block: str) -> list[dict[str, str]]:
    """The rows of the first Markdown table of ``block`` as column -> cell text."""
    lines = [line.strip() for line in block.splitlines() if line.strip().startswith("|")]
    if len(lines) < 2:
        return []
    cells = [[c.strip() for c in line.strip("|").split("|")] for line in lines]
    header = cells[0]
    return [dict(zip(header, row, strict=False)) for row in cells[2:]]


def machine() -> str:
    """The machine in words: cores usable by this process, CPU model, GPU or not."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    gpu = "no GPU"
    torch = sys.modules.get("torch")
    if torch is not None and torch.cuda.is_available():
        gpu = f"GPU {torch.cuda.get_device_name(0)} (not used unless stated)"
    elif torch is None and shutil.which("nvidia-smi"):
        gpu = "an NVIDIA GPU present (not used)"
    return f"{cores}-core CPU ({model}, {platform.system()}), {gpu}"


def _commit() -> str:
    try:
        head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, check=True, timeout=10)
        dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--",
                                "pipeline", "cli", "configs"],
                               capture_output=True, text=True, check=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head.stdout.strip() + (" with local changes" if dirty.stdout.strip() else "")


def command_line(argv: Sequence[str] | None = None) -> str:
    """The command that produced the table: this script and its arguments, flags removed."""
    argv = list(sys.argv if argv is None else argv)
    script = Path(argv[0]).resolve()
    try:
        shown = script.relative_to(REPO).as_posix()
    except ValueError:
        shown = argv[0]
    args, skip = [], False
    for a in argv[1:]:
        if skip or a in {"--write-results", "--check-results"}:
            skip = False
            continue
        if a == "--results-file":
            skip = True
            continue
        if not a.startswith("--results-file="):
            args.append(a)
    return shlex.join(["python", shown, *args])


def block_text(table: str, command: str, note: str = "") -> str:
    """The block body: command, machine, date and commit, the table, an optional note."""
    today = dt.datetime.now(dt.UTC).date().isoformat()
    lines = [f"Command: `{command}`  ", f"Machine: {machine()}; measured {today} at commit "
             f"{_commit()}.", "", table]
    if note:
        lines += ["", note]
    return "\n".join(lines) + "\n"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``--write-results`` and ``--check-results`` flags of every benchmark."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--write-results", action="store_true",
                       help="Replace this benchmark's table in docs/results.md.")
    group.add_argument("--check-results", action="store_true",
                       help="Exit 1 when the timing-free columns differ from docs/results.md.")
    parser.add_argument("--results-file", type=Path, default=RESULTS,
                        help="The results file (default: docs/results.md of this checkout).")


def differences(old: list[dict[str, str]], new: list[dict[str, str]],
                stable: Sequence[str]) -> list[str]:
    """Human-readable differences of the ``stable`` columns between two parsed tables."""
    if len(old) != len(new):
        return [f"{len(old)} rows recorded, {len(new)} measured"]
    problems = []
    for k, (a, b) in enumerate(zip(old, new, strict=True)):
        problems += [f"row {k + 1} {c}: recorded {a.get(c)!r}, measured {b.get(c)!r}"
                     for c in stable if a.get(c) != b.get(c)]
    return problems


def publish(args: argparse.Namespace, name: str, rows: Sequence[Mapping[str, object]],
            columns: Sequence[str], stable: Sequence[str] = (), note: str = "",
            path: Path | None = None) -> None:
    """Write (``--write-results``) or check (``--check-results``) block ``name``; else nothing.

    Parameters
    ----------
    args
        The parsed arguments (with the flags of :func:`add_arguments`).
    name
        The block name in ``docs/results.md``.
    rows, columns
        The table: one mapping per row, cells already formatted as they should read.
    stable
        The columns that ``--check-results`` compares (figures that do not depend on timing).
    note
        A line printed under the table.
    path
        The results file; default ``args.results_file``, else ``docs/results.md``.
    """
    if not (args.write_results or args.check_results):
        return
    path = path or getattr(args, "results_file", None) or RESULTS
    table = markdown_table(rows, columns)
    text = path.read_text(encoding="utf-8")
    if args.write_results:
        path.write_text(replace_block(text, name, block_text(table, command_line(), note)),
                        encoding="utf-8")
        print(f"wrote block '{name}' of {path}")
        return
    new = parse_table(table)
    problems = differences(parse_table(read_block(text, name)), new, stable)
    if problems:
        print(f"{path} block '{name}' differs: " + "; ".join(problems), file=sys.stderr)
        raise SystemExit(1)
    print(f"block '{name}' of {path}: the {', '.join(stable) or 'no'} columns agree")


if TYPE_CHECKING:
    from pipeline.cost_model import StateGraph

# The local OSM mirror the benchmarks read: $AIRGROUND_OSM_MIRROR, else ../shared/osm.
MIRROR = Path(os.environ.get("AIRGROUND_OSM_MIRROR",
                             Path(__file__).resolve().parents[2] / "shared" / "osm"))


def mirror_graph(icao: str) -> StateGraph:
    """The state graph (default route config) of one mirror airport, built in memory."""
    from pipeline.annotate_segments import graph_from_osm
    from pipeline.cost_model import StateGraph

    return StateGraph.build(graph_from_osm(MIRROR / f"{icao}.osm"))
