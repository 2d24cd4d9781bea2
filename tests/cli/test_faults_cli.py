"""Bad input and broken state through the CLI: one error line, no traceback (issue 17)."""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from typer.testing import CliRunner, Result

from cli.main import app
from pipeline.artifacts import ArtifactStore
from pipeline.errors import ArtifactError
from tests.mirror import REPO
from tests.policies import DETOUR_NODES, DETOUR_SEGMENTS, hand_policy, write_graph

runner = CliRunner()


def invoke(root: Path, *args: str) -> Result:
    return runner.invoke(app, ["--artifacts", str(root), *args])


def one_error(result: Result) -> str:
    """The single ``error:`` line of a failed command (and no traceback)."""
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, result.output
    assert "Traceback" not in result.output
    return errors[0]


# ------------------------------------------------------------ 1. a stale policy is refused

@pytest.fixture
def stale_policy_root(tmp_path: Path) -> Path:
    """A policy trained on EHLE, whose graph is then removed; a DTR graph is latest."""
    root = tmp_path / "artifacts"
    store = ArtifactStore(root)
    ehle = write_graph(store, "EHLE", DETOUR_NODES, DETOUR_SEGMENTS)
    hand_policy(store, "oracle", inputs=(ehle,))
    shutil.rmtree(ehle.path)
    write_graph(store, "DTR", DETOUR_NODES, DETOUR_SEGMENTS)
    return root


@pytest.mark.parametrize("command", [
    ["validate", "--graph", "latest", "--set", "validate.scenarios=5"],
    ["simulate", "--policy", "latest", "--aircraft", "2", "--set", "simulate.pairs=random"],
    ["report"],
])
def test_a_stale_latest_policy_is_refused(stale_policy_root: Path, command: list[str]) -> None:
    result = invoke(stale_policy_root, *command)
    assert result.exit_code == 1, result.output
    line = one_error(result)
    assert "stale" in line and "re-run `airground train`" in line
    stage = command[0]
    assert not (stale_policy_root / stage).exists()  # nothing written from the stale policy


# --------------------------------------- 7. operating-system errors: one line, disk left clean

def _leftovers(root: Path) -> list[Path]:
    tmp = root / ".tmp"
    return sorted(tmp.iterdir()) if tmp.is_dir() else []


def _deny_read(monkeypatch: pytest.MonkeyPatch, path: Path) -> None:
    """Take away read permission; as root (who reads anyway) inject the refusal instead."""
    path.chmod(0)
    if os.access(path, os.R_OK):  # root: chmod cannot cause it, so inject it
        real_open = Path.open

        def refuse(self: Path, *args: object, **kwargs: object):
            if self == path:
                raise PermissionError(errno.EACCES, "Permission denied", str(self))
            return real_open(self, *args, **kwargs)

        monkeypatch.setattr(Path, "open", refuse)
        monkeypatch.setattr(Path, "read_bytes",
                            lambda self: refuse(self).read() if self == path else
                            real_open(self, "rb").read())


def _read_only(monkeypatch: pytest.MonkeyPatch, folder: Path) -> None:
    """Make a folder read-only; as root (who writes anyway) make os.access say so."""
    folder.mkdir(parents=True, exist_ok=True)
    folder.chmod(0o555)
    if os.access(folder, os.W_OK):  # root: the mode bits do not bind, inject the refusal
        real_access = os.access

        def access(path: object, mode: int, **kwargs: object) -> bool:
            if Path(str(path)).resolve() == folder.resolve() and mode & os.W_OK:
                return False
            return real_access(path, mode, **kwargs)

        monkeypatch.setattr(os, "access", access)


@pytest.fixture
def route_root(tmp_path: Path) -> Path:
    from tests.policies import write_detour_graph as write_route_graph
    root = tmp_path / "artifacts"
    write_route_graph(root)
    return root


def test_an_unreadable_osm_file_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                            osm_mirror: Path) -> None:
    osm = tmp_path / "ehle.osm"
    osm.write_bytes((osm_mirror / "EHLE.osm").read_bytes())
    _deny_read(monkeypatch, osm)
    root = tmp_path / "artifacts"
    result = invoke(root, "build-graph", str(osm))
    assert result.exit_code == 1, result.output
    line = one_error(result)
    assert "Permission denied" in line and str(osm) in line and "permissions" in line
    assert not (root / "build-graph").exists() and not _leftovers(root)


def test_an_unreadable_config_is_one_line(route_root: Path, tmp_path: Path,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("route: {}\n", encoding="utf-8")
    _deny_read(monkeypatch, cfg)
    result = invoke(route_root, "route", "--config", str(cfg), "--from", "1", "--to", "S1")
    assert result.exit_code == 1, result.output
    assert str(cfg) in one_error(result) and "Permission denied" in one_error(result)


def test_a_read_only_artifacts_folder_fails_before_training(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = tmp_path / "artifacts"
    write_graph(ArtifactStore(root), "DTR", DETOUR_NODES, DETOUR_SEGMENTS)
    _read_only(monkeypatch, root)

    def no_work(*args: object, **kwargs: object) -> None:
        raise AssertionError("training started in a folder that cannot keep its result")

    monkeypatch.setattr("pipeline.rl.train.train_loop", no_work)
    monkeypatch.setattr("pipeline.rl.train.make_tables", no_work)
    try:
        result = invoke(root, "train", "--set", "env.airports=[DTR]")
    finally:
        root.chmod(0o755)
    assert result.exit_code == 2, result.output
    line = one_error(result)
    assert f"artifacts folder {root} cannot be written" in line and "--artifacts" in line


def test_a_full_disk_is_one_line_and_leaves_nothing(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    from tests.policies import grid_root
    root = grid_root(tmp_path)

    def full(self: object, path: object, *args: object, **kwargs: object) -> None:
        Path(str(path)).write_bytes(b"PAR1")  # a first block got out, then the disk filled
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr("pandas.DataFrame.to_parquet", full)
    result = invoke(root, "simulate", "--policy", "router", "--aircraft", "3",
                    "--set", "simulate.pairs=random")
    assert result.exit_code == 1, result.output
    line = one_error(result)
    assert "No space left on device" in line and "free space" in line and str(root) in line
    assert not (root / "simulate").exists() and not _leftovers(root)


@pytest.mark.parametrize("value", ["file", ""])
def test_an_artifacts_folder_that_is_a_file_or_empty(tmp_path: Path, value: str) -> None:
    target = tmp_path / "a-file"
    target.write_text("x", encoding="utf-8")
    if value:
        result = runner.invoke(app, ["status"], env={"AIRGROUND_ARTIFACTS": str(target)})
        assert "is a file, not a folder" in one_error(result) and str(target) in one_error(result)
    else:
        result = runner.invoke(app, ["--artifacts", "", "status"])
        assert "--artifacts is empty" in one_error(result)
    assert result.exit_code == 2


@pytest.mark.parametrize("case", ["directory", "under a file", "read-only"])
def test_route_out_is_checked_before_routing(route_root: Path, tmp_path: Path, case: str,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    pairs = tmp_path / "pairs.csv"
    pairs.write_text("from,to\n1,S1\n", encoding="utf-8")
    if case == "directory":
        out = tmp_path / "out.parquet"
        out.mkdir()
        expected = "is a directory"
    elif case == "under a file":
        (tmp_path / "plain").write_text("x", encoding="utf-8")
        out = tmp_path / "plain" / "out.parquet"
        expected = "which is a file, not a folder"
    else:
        folder = tmp_path / "locked"
        _read_only(monkeypatch, folder)
        out = folder / "out.parquet"
        expected = "is not writable"

    def no_work(*args: object, **kwargs: object) -> None:
        raise AssertionError("routed before checking the output")

    monkeypatch.setattr("pipeline.route.route_pairs", no_work)  # the command imports them
    monkeypatch.setattr("pipeline.route.load_router", no_work)  # when it runs
    result = invoke(route_root, "route", "--pairs", str(pairs), "--out", str(out))
    assert result.exit_code == 2, result.output
    line = one_error(result)
    assert expected in line and str(out) in line


def test_a_non_utf8_config_names_the_real_offset(route_root: Path, tmp_path: Path) -> None:
    data = b"route:\n  max_turn_deg: 90\n" + b"# " + b"x" * 70_000 + b" caf\xe9\n"
    cfg = tmp_path / "latin1.yaml"
    cfg.write_bytes(data)
    result = invoke(route_root, "route", "--config", str(cfg), "--from", "1", "--to", "S1")
    assert result.exit_code == 2, result.output
    line = one_error(result)
    offset = data.index(b"\xe9")
    assert f"byte 0xe9 at offset {offset} (line 3)" in line and "UTF-8" in line


def test_a_non_number_start_time_names_the_row(tmp_path: Path) -> None:
    from tests.policies import grid_root
    root = grid_root(tmp_path)
    schedule = tmp_path / "s.csv"
    schedule.write_text("departure,destination,start_s\n1,2,0\n1,2,abc\n", encoding="utf-8")
    result = invoke(root, "simulate", "--policy", "router", "--schedule", str(schedule))
    assert result.exit_code == 1, result.output
    line = one_error(result)
    assert "row 2" in line and "'abc'" in line and "start_s" in line
    assert not (root / "simulate").exists()


def test_ctrl_c_while_importing_is_one_line(tmp_path: Path) -> None:
    # SIGINT arrives exactly while cli.main imports rich (the first ~2 s of a real start)
    code = textwrap.dedent("""
        import builtins, os, signal
        import cli
        real = builtins.__import__
        def interrupting(name, *args, **kwargs):
            if name == "rich.console":
                builtins.__import__ = real
                os.kill(os.getpid(), signal.SIGINT)
            return real(name, *args, **kwargs)
        builtins.__import__ = interrupting
        from cli.main import main
        main()
    """)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run([sys.executable, "-c", code, "status"], capture_output=True, text=True,
                          env=env, cwd=tmp_path, timeout=120, check=False)
    assert done.returncode == 130, done.stderr
    assert "Traceback" not in done.stderr and "KeyboardInterrupt" not in done.stderr
    assert done.stderr.strip().splitlines() == ["interrupted while starting: nothing was done."]


# ------------------------------------------------------------------ 9. messages that mislead

def test_a_schedule_row_error_names_the_row(tmp_path: Path) -> None:
    from tests.policies import grid_root
    root = grid_root(tmp_path)
    schedule = tmp_path / "s.csv"
    schedule.write_text("departure,destination\n1,2\n1,2\n1,12345\n", encoding="utf-8")
    result = invoke(root, "simulate", "--policy", "router", "--schedule", str(schedule))
    assert result.exit_code == 1, result.output
    line = one_error(result)
    assert f"schedule {schedule}, row 3 (line 4):" in line and "12345" in line


@pytest.mark.parametrize("command", [
    ["build-graph", "{dir}"],
    ["route", "--config", "{dir}", "--from", "1", "--to", "S1"],
    ["route", "--pairs", "{dir}"],
])  # simulate --schedule DIR: typer's own usage error ("is a directory", exit 2)
def test_a_directory_given_as_input_says_so(route_root: Path, tmp_path: Path,
                                            command: list[str]) -> None:
    folder = tmp_path / "inputs.osm"
    folder.mkdir()
    result = invoke(route_root, *[part.format(dir=folder) for part in command])
    assert result.exit_code in (1, 2), result.output
    line = one_error(result)
    assert f"{folder} is a directory" in line and "does not exist" not in line


@pytest.mark.parametrize("heading", ["nan", "400", "-1"])
def test_a_heading_that_is_no_compass_heading_is_a_usage_error(route_root: Path,
                                                              heading: str) -> None:
    result = invoke(route_root, "route", "--from", "1", "--to", "S1", "--heading", heading)
    assert result.exit_code == 2, result.output
    assert f"--heading {heading}" in one_error(result)


def test_duplicate_yaml_keys_are_errors(route_root: Path, tmp_path: Path) -> None:
    cfg = tmp_path / "dup.yaml"
    cfg.write_text("route:\n  max_turn_deg: 90\n  max_turn_deg: 30\n", encoding="utf-8")
    result = invoke(route_root, "route", "--config", str(cfg), "--from", "1", "--to", "S1")
    assert result.exit_code == 2, result.output
    line = one_error(result)
    assert "duplicate key 'max_turn_deg' (first given at line 2)" in line and "line 3" in line
    dup_set = invoke(route_root, "route", "--set", "route.x={a: 1, a: 2}", "--from", "1",
                     "--to", "S1")
    assert dup_set.exit_code == 2 and "duplicate key 'a'" in one_error(dup_set)


def test_an_ambiguous_id_prefix_lists_the_matches(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    made = [write_graph(store, "DTR", DETOUR_NODES, DETOUR_SEGMENTS, version=v)
            for v in range(40)]  # 40 ids: two of them share a first hex digit
    by_digit: dict[str, list[str]] = {}
    for art in made:
        by_digit.setdefault(art.id[:5], []).append(art.id)
    prefix, ids = next((k, v) for k, v in by_digit.items() if len(v) > 1)
    with pytest.raises(ArtifactError) as caught:
        store.resolve("annotate-segments", prefix)
    message = str(caught.value)
    assert f"{prefix!r} matches {len(ids)}" in message and all(i in message for i in ids)
    assert store.resolve("annotate-segments", ids[0]).id == ids[0]  # a full id still works


# ------------------------------------------------------------------- 8. status tells the truth

def test_status_lists_unreadable_broken_and_leftovers_and_cleans(tmp_path: Path) -> None:
    import json
    import time

    root = tmp_path / "artifacts"
    store = ArtifactStore(root)
    write_graph(store, "DTR", DETOUR_NODES, DETOUR_SEGMENTS)
    writer = store.writer("build-graph", "NEW", stage_version=1, schema_version=7, config={})
    with writer:
        writer.write_json("x.json", {})
        future = writer.commit()
    (root / "annotate-segments" / "HALF-0123456789").mkdir()  # no manifest
    (root / "cache").mkdir()
    (root / "cache" / "route-table-x.npy").write_bytes(b"x")
    (root / ".tmp" / "fetch-osm-LFPO-1-2").mkdir(parents=True)
    (root / ".tmp" / "fetch-osm-LFPO-1-2" / "extract.osm").write_bytes(b"x" * 5000)
    (root / ".tmp" / "old-feedbeef").mkdir()
    (root / ".tmp" / "build-graph-OLD-3-4").mkdir()
    then = time.time() - 2 * 86_400
    os.utime(root / ".tmp" / "build-graph-OLD-3-4", (then, then))

    out = json.loads(invoke(root, "status", "--json").stdout)  # a start: > 1 day old goes
    states = {(r["stage"], r["artifact"]): r["state"] for r in out["artifacts"]}
    assert states[("build-graph", future.id)] == "unreadable"
    assert states[("annotate-segments", "HALF-0123456789")] == "broken"
    assert "cache" not in {r["stage"] for r in out["artifacts"]}
    left = {Path(x["path"]).name: (x["kind"], x["bytes"]) for x in out["leftovers"]}
    assert left == {"fetch-osm-LFPO-1-2": ("unfinished", 5000), "old-feedbeef": ("old copy", 0)}
    assert not (root / ".tmp" / "build-graph-OLD-3-4").exists()
    table = invoke(root, "status")
    assert "unreadable" in table.stdout and "broken" in table.stdout
    assert "fetch-osm-LFPO-1-2" in table.stdout and "--clean" in table.stdout
    cleaned = invoke(root, "status", "--clean")
    assert cleaned.exit_code == 0 and "removed 2 leftover(s)" in cleaned.stdout
    assert not any((root / ".tmp").iterdir())
    assert (root / "cache" / "route-table-x.npy").exists()  # a cache is not a leftover


# --------------------------------------------------- 6. validate FILE.osm with a long name

def test_graph_targets_take_an_osm_file_of_any_name(tmp_path: Path, osm_mirror: Path) -> None:
    from pipeline.config import load_config
    from pipeline.validate import graph_targets

    osm = tmp_path / "lelystad.osm"
    osm.write_bytes((osm_mirror / "EHLE.osm").read_bytes())
    store = ArtifactStore(tmp_path / "artifacts")
    [graph] = graph_targets(store, load_config(), [str(osm)])
    art = store.resolve("annotate-segments", graph)
    assert art.label == "LELYSTAD"
    fetched = store.list("fetch-osm")
    built = store.resolve("build-graph", art.manifest["inputs"][0]["artifact_id"])
    assert [a.label for a in fetched] == ["LELYSTAD"]
    assert built.manifest["inputs"][0]["artifact_id"] == fetched[0].id  # built from that file


# ------------------------------------------------------ 5. progress lines without a terminal

def test_simulate_prints_progress_lines_without_a_tty(tmp_path: Path) -> None:
    from tests.policies import grid_root
    root = grid_root(tmp_path)
    result = invoke(root, "simulate", "--policy", "router", "--aircraft", "4",
                    "--set", "simulate.pairs=random")
    assert result.exit_code == 0, result.output
    lines = [line for line in result.stderr.splitlines() if line.startswith("simulate ")]
    steps = [line.split("step ")[1].split()[0] for line in lines]
    assert steps == ["routes", "trajectories", "planning", "encounters", "writing", "done"]
    assert lines[-1].startswith("simulate 3/3")


def test_line_progress_is_rate_limited() -> None:
    import io

    from rich.console import Console

    from cli.common import LineProgress
    out = io.StringIO()
    now = [0.0]
    lines = LineProgress(Console(file=out, width=200), every_s=10.0, clock=lambda: now[0])
    for frame in range(0, 1001):  # a train loop: 1001 updates within 5 s
        now[0] = frame * 0.005
        lines("train", frame, 1000, alpha=1.0)
    shown = out.getvalue().splitlines()
    assert shown[0].startswith("train 0/1000") and shown[-1].startswith("train 1000/1000")
    assert "eta 0:00:00" in shown[-1] and "eta" not in shown[0]  # the rate seen so far
    assert len(shown) == 11  # the start, then every tenth of the total (the end included)
    now[0] += 60.0
    lines("train", 1000, None)
    assert out.getvalue().splitlines()[-1] == "train 1000"


@pytest.mark.parametrize("command", ["route", "simulate"])
def test_a_non_utf8_table_names_the_real_offset(tmp_path: Path, command: str) -> None:
    from tests.policies import grid_root
    root = grid_root(tmp_path)
    header = b"from,to\n" if command == "route" else b"departure,destination\n"
    data = header + b"1,2\n" * 200_000 + b"1,caf\xe9\n"  # past pandas' first read buffer
    table = tmp_path / "t.csv"
    table.write_bytes(data)
    args = (["route", "--pairs", str(table)] if command == "route"
            else ["simulate", "--policy", "router", "--schedule", str(table)])
    result = invoke(root, *args)
    assert result.exit_code == 1, result.output
    line = one_error(result)
    offset = data.index(b"\xe9")
    assert f"byte 0xe9 at offset {offset} (line 200002)" in line
