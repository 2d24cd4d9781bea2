"""The executor on the local engine, and the fan-outs built on it (validate, seeds, lists).

The Ray engine is held against these same functions in tests/test_ray.py.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.artifacts import ArtifactStore
from pipeline.config import Config, ExecutionConfig, FetchOsmConfig, load_config
from pipeline.errors import GraphError, InputDataError, UsageError
from pipeline.execution import connect, map_tasks
from pipeline.fetch_osm import fetch_airports, read_airport_list
from pipeline.train_seeds import parse_seeds
from pipeline.validate import check_thresholds, run_validate
from tests.overpass_server import OverpassServer, Reply
from tests.pipeline.test_fetch_osm import TINY
from tests.policies import DETOUR_NODES, DETOUR_SEGMENTS, hand_policy, write_graph


def _square(ctx: int, x: int) -> int:
    if x < 0:
        raise GraphError(f"airport {x}: no scenario")
    if x == 0:
        raise KeyError("zero")
    return ctx + x * x


def test_results_in_order_and_errors_per_item() -> None:
    out = map_tasks(_square, [3, -1, 2, 0], ExecutionConfig(), context=100)
    assert [o.value for o in out] == [109, None, 104, None]
    assert [o.error for o in out] == [None, "airport -1: no scenario", None, "KeyError: 'zero'"]
    assert isinstance(out[1].exception, GraphError) and out[0].ok and not out[1].ok


def test_progress_counts_every_item() -> None:
    seen: list[tuple[int, int]] = []
    map_tasks(_square, [1, 2, 3], ExecutionConfig(), context=0,
              on_done=lambda k, n: seen.append((k, n)))
    assert seen == [(1, 3), (2, 3), (3, 3)]


def _interrupt(ctx: list[int], x: int) -> int:
    if x == 2:
        raise KeyboardInterrupt
    ctx.append(x)
    return x


def test_ctrl_c_is_not_captured_and_stops_the_rest() -> None:
    ran: list[int] = []
    with pytest.raises(KeyboardInterrupt):
        map_tasks(_interrupt, [1, 2, 3], ExecutionConfig(), context=ran)
    assert ran == [1]


def test_ray_engine_without_ray_says_how_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    import builtins

    real_import = builtins.__import__

    def no_ray(name: str, *args: object, **kwargs: object) -> object:
        if name == "ray":
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(UsageError, match=r"pip install -e '\.\[ray\]'.*engine=local"):
        connect(ExecutionConfig(engine="ray"))


def test_config_section_rejects_an_unknown_engine() -> None:
    from pipeline.errors import ConfigError

    with pytest.raises(ConfigError, match=r"execution\.engine"):
        load_config(overrides=["execution.engine=dask"])
    assert load_config(overrides=["execution.engine=ray"]).execution.engine == "ray"


@pytest.mark.parametrize(("text", "seeds"), [("0-3", [0, 1, 2, 3]), ("4", [4]),
                                             ("1,4,5", [1, 4, 5]), ("0-2,1,9", [0, 1, 2, 9])])
def test_parse_seeds(text: str, seeds: list[int]) -> None:
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize("text", ["", "a", "3-1", "-2", "1-"])
def test_parse_seeds_refuses(text: str) -> None:
    with pytest.raises(UsageError, match="--seeds"):
        parse_seeds(text)


# ------------------------------------------------------------------ validate fans out


def small() -> Config:
    return load_config(overrides=["validate.scenarios=30"])


def test_failing_airport_is_a_row_with_its_error(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path / "artifacts")
    detour = write_graph(store, "DTR", DETOUR_NODES, DETOUR_SEGMENTS)
    loop = write_graph(store, "LOOP", {1: (0, 0)}, [(1, 1, [(50, 50), (100, 0)])])
    square = write_graph(store, "SQR", {1: (0, 0), 2: (0, 100), 3: (100, 100), 4: (100, 0)},
                         [(1, 2), (2, 3), (3, 4), (4, 1)])
    policy = hand_policy(store, "oracle")
    bad = tmp_path / "bad.osm"
    bad.write_text("this is not OSM XML\n")
    result = run_validate(store, small(), str(policy.path),
                          [str(detour.path), str(loop.path), str(square.path)],
                          targets=[str(bad)])
    table = result.table.set_index("airport")
    assert list(table.index) == ["DTR", "SQR", "LOOP", "BAD"]  # the failed ones last
    assert table.loc[["DTR", "SQR"], "delta_mean"].tolist() == [100.0, 100.0]
    assert "LOOP: no validation scenario can be drawn" in table.loc["LOOP", "error"]
    assert "bad.osm" in table.loc["BAD", "error"] and "not" in table.loc["BAD", "error"]
    scenarios = result.artifact.read_table("scenarios.parquet")
    assert scenarios.groupby("airport").size().to_dict() == {"DTR": 30, "SQR": 30}
    assert result.missed["DTR"] == [] and result.missed["LOOP"][0].startswith("failed: LOOP")
    assert sorted(result.artifact.manifest["config"]["failed"]) == ["BAD", "LOOP"]
    assert result.artifact.read_table("summary.parquet")["airport"].tolist() == ["DTR", "SQR"]
    failed = result.artifact.read_table("failed.parquet")
    assert failed["airport"].tolist() == ["LOOP", "BAD"]
    assert sorted(result.artifact.summary["failed"]) == ["BAD", "LOOP"]
    assert sorted(result.artifact.summary["airports"]) == ["DTR", "SQR"]
    with pytest.raises(Exception, match=r"LOOP: failed: LOOP: no validation scenario"):
        check_thresholds(result)
    # the report reads the validated airports only
    from pipeline.report import run_report

    report = run_report(store, small(), validation_ref=str(result.artifact.path))
    sections = report.artifact.summary["sections"]
    assert sections["airports"] == "ok" and sections["scenarios"] == "ok"


def test_rerun_reuses_each_airport_and_the_whole(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path / "artifacts")
    detour = write_graph(store, "DTR", DETOUR_NODES, DETOUR_SEGMENTS)
    square = write_graph(store, "SQR", {1: (0, 0), 2: (0, 100), 3: (100, 100), 4: (100, 0)},
                         [(1, 2), (2, 3), (3, 4), (4, 1)])
    policy = hand_policy(store, "oracle")
    one = run_validate(store, small(), str(policy.path), [str(detour.path)])
    assert not one.reused
    both = run_validate(store, small(), str(policy.path), [str(detour.path), str(square.path)])
    assert not both.reused and both.artifact.label == "DTR_SQR"
    labels = sorted(a.label for a in store.list("validate"))
    assert labels == ["DTR", "DTR_SQR", "SQR"]  # DTR's own artifact was reused, not redone
    again = run_validate(store, small(), str(policy.path), [str(detour.path), str(square.path)])
    assert again.reused and again.artifact.id == both.artifact.id
    merged = both.artifact.read_table("scenarios.parquet")
    alone = one.artifact.read_table("scenarios.parquet")
    assert merged[merged["airport"] == "DTR"].reset_index(drop=True).equals(alone)


def test_every_airport_failing_raises_the_first_error(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path / "artifacts")
    loop = write_graph(store, "LOOP", {1: (0, 0)}, [(1, 1, [(50, 50), (100, 0)])])
    policy = hand_policy(store, "oracle")
    with pytest.raises(GraphError, match="LOOP: no validation scenario"):
        run_validate(store, small(), str(policy.path), [str(loop.path)], targets=["no/such.osm"])
    assert not (store.root / "validate").exists()


# ---------------------------------------------------------------------- airport lists


def test_airport_list_file(tmp_path: Path) -> None:
    listing = tmp_path / "airports.txt"
    listing.write_text("# hubs\nLFPO\n\nkjfk  # New York\nmaps/EHLE.osm\nLFPO\n/abs/X.osm\n")
    assert read_airport_list(listing) == ["LFPO", "kjfk", str(tmp_path / "maps" / "EHLE.osm"),
                                          "/abs/X.osm"]
    (tmp_path / "empty.txt").write_text("# nothing\n\n")
    with pytest.raises(InputDataError, match="names no airport"):
        read_airport_list(tmp_path / "empty.txt")
    with pytest.raises(InputDataError, match="cannot read the airport list"):
        read_airport_list(tmp_path / "missing.txt")


def test_fetch_list_one_request_at_a_time_rate_limited(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path / "artifacts")
    now = [0.0]
    waits: list[float] = []

    def sleep(seconds: float) -> None:
        waits.append(round(seconds, 6))
        now[0] += seconds

    empty = b'<?xml version="1.0"?>\n<osm version="0.6"></osm>\n'
    script = [Reply(200, TINY), Reply(200, empty), Reply(200, TINY)]
    with OverpassServer(script) as server:
        cfg = Config(fetch_osm=FetchOsmConfig(endpoint=server.url, retries=0, timeout_s=5),
                     execution=ExecutionConfig(fetch_interval_s=2.5))
        out = fetch_airports(store, cfg, ["ABCD", "EFGH", "IJKL", "ABCD"], sleep=sleep,
                             clock=lambda: now[0])
        assert len(server.requests) == 3  # the repeated ABCD reused its artifact
    assert [f.target for f in out] == ["ABCD", "EFGH", "IJKL", "ABCD"]
    assert [f.error is None for f in out] == [True, False, True, True]
    assert "no aerodrome with ICAO code EFGH" in str(out[1].error)
    assert out[3].result is not None and out[3].result.reused
    # a wait before each request after the first (the failed one was a request too); the
    # reused ABCD asked nothing and did not wait
    assert waits == [2.5, 2.5]
