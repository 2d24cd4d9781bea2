"""Helpers of the CLI tests, as fixtures: run ``airground`` through typer's CliRunner, read
the one ``error:`` line of a failure, and check that a failed command left nothing behind.

A test module sets the words its commands start with by overriding ``command``::

    @pytest.fixture
    def command() -> list[str]:
        return ["fetch-osm"]

so that ``invoke(root, "LFPO")`` runs ``airground --artifacts ROOT fetch-osm LFPO``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from typer.testing import CliRunner, Result

from cli.main import app
from pipeline.artifacts import COMMIT_LOCK, ArtifactStore

Run = Callable[..., Result]


@pytest.fixture
def airground() -> Run:
    """``airground(*args)``: the CLI with exactly these arguments."""
    runner = CliRunner()
    return lambda *args: runner.invoke(app, [str(a) for a in args])


@pytest.fixture
def command() -> list[str]:
    """Words put between ``--artifacts ROOT`` and a test's arguments (a module overrides it)."""
    return []


@pytest.fixture
def invoke(airground: Run, command: list[str]) -> Run:
    """``invoke(root, *args)``: ``airground --artifacts ROOT <command> ARGS``."""
    return lambda root, *args: airground("--artifacts", root, *command, *args)


def error_line(result: Result, code: int | None = None, fragment: str | None = None) -> str:
    """The one ``error:`` line of a failed command (exit ``code``), which holds ``fragment``;
    no traceback."""
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    if code is None:
        assert result.exit_code != 0, result.output
    else:
        assert result.exit_code == code, result.output
    assert len(errors) == 1, result.stderr
    assert "Traceback" not in result.output
    if fragment is not None:
        assert fragment in errors[0], result.stderr
    return errors[0]


def assert_no_artifact_left(root: Path, stage: str | None = None) -> None:
    """No file under ``root`` at all; with ``stage``: no artifact of that stage, ``.tmp``
    empty, and no file outside the committed artifacts (of the other stages). The store's
    commit lock (``.commit.lock``, an empty file that serialises commits) is no artifact."""
    if not root.exists():
        return
    if stage is None:
        files = [p for p in root.rglob("*") if p.is_file() and p != root / COMMIT_LOCK]
        assert files == [], f"a failed command left files: {files}"
        return
    store = ArtifactStore(root)
    if stage is not None:
        assert store.list(stage) == [], f"a {stage} artifact was written"
    tmp = root / ".tmp"
    assert not tmp.exists() or sorted(tmp.iterdir()) == [], f"left in .tmp: {list(tmp.iterdir())}"
    committed = [a.path for s in store.stages() for a in store.list(s)]
    stray = [p for p in root.rglob("*") if p.is_file() and p != root / COMMIT_LOCK
             and not any(p.is_relative_to(c) for c in committed)]
    assert stray == [], f"files outside the committed artifacts: {stray}"


@pytest.fixture
def one_error() -> Callable[..., str]:
    """``one_error(result, code=None, fragment=None)``: see :func:`error_line`."""
    return error_line


@pytest.fixture
def failed_cleanly() -> Callable[..., None]:
    """``failed_cleanly(result, root, code, fragment, stage=None)``: one error line, exit
    ``code``, nothing on stdout, and no artifact left (see :func:`assert_no_artifact_left`)."""
    def check(result: Result, root: Path, code: int, fragment: str,
              stage: str | None = None) -> None:
        error_line(result, code, fragment)
        assert result.stdout == "", result.stdout
        assert_no_artifact_left(root, stage)
    return check


@pytest.fixture
def no_artifact_left() -> Callable[..., None]:
    """``no_artifact_left(root, stage=None)``: see :func:`assert_no_artifact_left`."""
    return assert_no_artifact_left
