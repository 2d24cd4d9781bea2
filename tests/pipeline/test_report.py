"""The report stage: sections, tables behind the figures, provenance, and a real headless browser.

The browser test serves the page from 127.0.0.1 and loads it in Debian's
chromium (``--dump-dom``); the page's own ``load`` handler records how many
images it has and which failed to decode. Under CI=true a missing chromium is
a failure (``.ci/run`` installs it), elsewhere the test skips.
"""

from __future__ import annotations

import functools
import http.server
import re
import shutil
import subprocess
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.artifacts import Artifact, ArtifactStore
from pipeline.config import load_config
from pipeline.errors import ArtifactError
from pipeline.report import run_report
from pipeline.report.build import FUEL_SOURCE
from pipeline.report.figures import AGENT, OPTIMAL, PLAIN
from pipeline.validate import run_validate
from tests.browser import chromium, dump_dom, svg_paths
from tests.figures import assert_drawn
from tests.policies import (
    DETOUR_NODES,
    DETOUR_SEGMENTS,
    hand_policy,
    write_graph,
)
from tests.policies import A as A_NODE

BLUE, ORANGE = "#1f77b4", "#ff7f0e"
# Least pixels of each drawn colour per figure of the DTR report (dpi 110). In a route map the
# legend swatches and the destination square alone give about 510 optimal-green and 20
# agent-red pixels; the drawn routes about 1000 and 170.
FIGURE_COLOURS = {
    "map_DTR": {OPTIMAL: 700, AGENT: 100},
    "taxi_fuel": {AGENT: 10_000, OPTIMAL: 10_000},
    "delta_hist_DTR": {BLUE: 10_000},
    "cross_airport": {ORANGE: 10_000},  # DTR is the training airport: an orange bar
    "delta_DTR": {BLUE: 300},
    "training_curves": {BLUE: 500, ORANGE: 200},
    "models": {BLUE: 300},
    "plain_baseline": {PLAIN: 100},
}


@pytest.fixture(scope="module")
def validated(tmp_path_factory: pytest.TempPathFactory) -> tuple[ArtifactStore, Artifact]:
    store = ArtifactStore(tmp_path_factory.mktemp("report") / "artifacts")
    graph = write_graph(store, "DTR", DETOUR_NODES, DETOUR_SEGMENTS)
    policy = hand_policy(store, "worst", label="DTR")
    result = run_validate(store, load_config(overrides=["validate.scenarios=40"]),
                          str(policy.path), [str(graph.path)])
    return store, result.artifact


@pytest.fixture(scope="module")
def report(validated: tuple[ArtifactStore, Artifact]) -> Artifact:
    store, _ = validated
    return run_report(store, load_config(overrides=["report.route_maps=2"])).artifact


def test_every_section_and_figure_is_written(report: Artifact) -> None:
    sections = report.summary["sections"]
    assert sections == {"training": "ok", "scenarios": "ok", "maps": "ok", "airports": "ok",
                        "baseline": "ok", "fuel": "ok", "models": "ok", "simulation": "missing"}
    pngs = sorted(p.name for p in (report.path / "figures").glob("*.png"))
    assert pngs == ["cross_airport.png", "delta_DTR.png", "delta_hist_DTR.png",
                    *sorted(n for n in pngs if n.startswith("map_DTR_")), "models.png",
                    "plain_baseline.png", "taxi_fuel.png", "training_curves.png"]
    assert len([n for n in pngs if n.startswith("map_")]) == 2
    for png in (report.path / "figures").glob("*.png"):
        assert_drawn(png, FIGURE_COLOURS[png.stem.rsplit("_", 1)[0]
                                          if png.stem.startswith("map_") else png.stem])
    assert report.summary["figures"] == len(pngs)


def test_page_names_inputs_and_attribution(validated: tuple[ArtifactStore, Artifact],
                                           report: Artifact) -> None:
    _, validation = validated
    page = (report.path / "index.html").read_text(encoding="utf-8")
    assert "© OpenStreetMap contributors, ODbL" in page
    for ref in report.manifest["inputs"]:  # every input by id and fingerprint
        assert ref["artifact_id"] in page and ref["fingerprint"] in page
    assert validation.id in {r["artifact_id"] for r in report.manifest["inputs"]}
    assert "No simulate artifact yet" in page
    assert page.count("<img ") == report.summary["figures"]
    assert "ICAO Aircraft Engine Emissions Databank" in page and FUEL_SOURCE[:40] in page


def test_tables_are_the_figures_numbers(validated: tuple[ArtifactStore, Artifact],
                                        report: Artifact) -> None:
    _, validation = validated
    summary = validation.read_table("summary.parquet")
    scenarios = validation.read_table("scenarios.parquet")
    cross = pd.read_csv(report.path / "tables" / "cross_airport.csv")
    assert cross["delta_mean"].tolist() == pytest.approx(summary["delta_mean"].tolist())
    fuel = pd.read_csv(report.path / "tables" / "taxi_fuel.csv").iloc[0]
    reached = scenarios[scenarios["reached"]]
    # 2 engines x 0.10 kg/s each, CO2 3.16 kg per kg of fuel
    assert fuel["fuel_agent_kg"] == pytest.approx(reached["taxi_time_agent_s"].mean() * 0.2)
    assert fuel["co2_optimal_kg"] == pytest.approx(
        reached["taxi_time_optimal_s"].mean() * 0.2 * 3.16)
    assert fuel["fuel_agent_kg"] >= fuel["fuel_optimal_kg"]
    rows = pd.read_csv(report.path / "tables" / "scenarios.csv")
    assert len(rows) == len(scenarios) and "delta" in rows


def test_fuel_figures_are_configurable(validated: tuple[ArtifactStore, Artifact]) -> None:
    store, _ = validated
    cfg = load_config(overrides=["report.engines=4", "report.fuel_flow_kg_s_per_engine=0.25",
                                 "report.route_maps=0"])
    art = run_report(store, cfg).artifact
    fuel = pd.read_csv(art.path / "tables" / "taxi_fuel.csv").iloc[0]
    assert fuel["fuel_optimal_kg"] == pytest.approx(fuel["taxi_optimal_s"] * 1.0)
    assert art.summary["sections"]["maps"] == "missing"


def test_reused_when_up_to_date(validated: tuple[ArtifactStore, Artifact],
                                report: Artifact) -> None:
    store, _ = validated
    again = run_report(store, load_config(overrides=["report.route_maps=2"]))
    assert again.reused and again.artifact.id == report.id


def test_only_a_policy_degrades_gracefully(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path)
    hand_policy(store, "oracle")
    result = run_report(store, load_config())
    assert result.sections["training"] == "ok"
    assert result.sections["validation"] == "missing"
    page = result.page.read_text(encoding="utf-8")
    assert "No validate artifact yet" in page and "No simulate artifact yet" in page


def test_nothing_to_report(tmp_path: Path) -> None:
    with pytest.raises(ArtifactError, match=r"nothing to report.*airground train"):
        run_report(ArtifactStore(tmp_path), load_config())


def test_a_named_artifact_that_does_not_exist(validated: tuple[ArtifactStore, Artifact]) -> None:
    store, _ = validated
    with pytest.raises(ArtifactError, match=r"no artifact 'NOPE' of stage validate"):
        run_report(store, load_config(), validation_ref="NOPE")


# ---------------------------------------------------------------------- headless browser


@pytest.fixture
def served(report: Artifact) -> Iterator[str]:
    yield from _serve(report.path)


def _serve(folder: Path) -> Iterator[str]:
    handler = functools.partial(_QuietHandler, directory=str(folder))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/index.html"
    finally:
        server.shutdown()
        server.server_close()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: object) -> None:
        pass


def load_in_browser(url: str, profile: Path) -> dict[str, str]:
    """The ``data-*`` attributes the page's load handler set on <body>."""
    out = subprocess.run(
        [chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
         "--no-first-run", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", f"--user-data-dir={profile}", "--virtual-time-budget=10000",
         "--dump-dom", url],
        capture_output=True, text=True, timeout=120, check=False)
    body = re.search(r"<body([^>]*)>", out.stdout)
    assert body, f"chromium printed no page (exit {out.returncode}): {out.stderr[-500:]}"
    return dict(re.findall(r'data-([a-z-]+)="([^"]*)"', body.group(1)))


def test_every_figure_loads_in_a_real_browser(report: Artifact, served: str,
                                              tmp_path: Path) -> None:
    marks = load_in_browser(served, tmp_path / "profile")
    assert marks.get("checked") == "yes"
    assert int(marks["images-total"]) == report.summary["figures"] > 5
    assert marks["images-broken"] == ""


def test_the_browser_check_sees_a_broken_figure(report: Artifact, tmp_path: Path) -> None:
    copy = tmp_path / "page"
    shutil.copytree(report.path, copy)
    page = (copy / "index.html").read_text(encoding="utf-8")
    page = page.replace('data-name="taxi_fuel" alt="taxi_fuel" src="data:image/png;base64,',
                        'data-name="taxi_fuel" alt="taxi_fuel" src="data:image/png;base64,AAAA', 1)
    (copy / "index.html").write_text(page, encoding="utf-8")
    for url in _serve(copy):
        marks = load_in_browser(url, tmp_path / "profile")
        assert marks["images-broken"] == "taxi_fuel"


def test_simulation_section_uses_the_traffic_figures(tmp_path: Path) -> None:
    from pipeline.traffic.simulate import run_simulate

    store = ArtifactStore(tmp_path)
    graph = write_graph(store, "DTR", DETOUR_NODES, DETOUR_SEGMENTS)
    run_simulate(store, load_config(overrides=["simulate.pairs=random"]), "router",
                 str(graph.path), n_aircraft=3)
    result = run_report(store, load_config())
    assert result.sections["simulation"] == "ok"
    assert result.sections["validation"] == "missing" and result.sections["training"] == "missing"
    names = {p.name for p in (result.artifact.path / "figures").glob("sim_*.png")}
    assert names == {"sim_aircraft_routes.png", "sim_time_distance.png"}
    for name in names:
        assert_drawn(result.artifact.path / "figures" / name)
    assert "Many aircraft" in result.page.read_text(encoding="utf-8")


def test_provenance_states(validated: tuple[ArtifactStore, Artifact]) -> None:
    from pipeline.report.build import artifact_state

    store, validation = validated
    assert artifact_state(store, validation) == "ok"
    # A graph rebuilt since (same label, new fingerprint) supersedes the validation's input.
    write_graph(store, "DTR", DETOUR_NODES, [*DETOUR_SEGMENTS, (A_NODE, 5)], version=2)
    assert artifact_state(store, validation) == "input superseded"



# ------------------------------------------------------------------- the interactive maps


def test_report_map_draws_the_graph_and_the_routes(report: Artifact, served: str,
                                                   tmp_path: Path) -> None:
    dom = dump_dom(served, tmp_path / "profile")
    segments = svg_paths(dom, "ag-segment")
    assert len(segments) == len(DETOUR_SEGMENTS)  # every segment of the DTR graph
    assert len(svg_paths(dom, "ag-route")) == 2 * 2  # optimal + agent of report.route_maps=2
    assert len(svg_paths(dom, "ag-point")) == 2 * 2  # their departures and destinations
    xs = [v for d in segments for v in d[0::2]]
    ys = [v for d in segments for v in d[1::2]]
    assert all(len(d) >= 4 for d in segments)  # drawn lines, not empty paths
    assert max(ys) - min(ys) > 300  # fitted to the map: the 300 m graph spans the view
    assert max(xs) - min(xs) > 20   # the detour D stands 30 m east of the line
    assert 'data-ready="yes"' in dom and "leaflet-tooltip-pane" in dom


HOVER = """<script>window.addEventListener("load", function () {
  var path = document.querySelector("path.ag-segment"), box = path.getBoundingClientRect();
  path.dispatchEvent(new MouseEvent("mouseover", {bubbles: true, clientX: box.x + box.width / 2,
                                                  clientY: box.y + box.height / 2}));
});</script></body>"""


def test_hovering_a_segment_shows_its_taxiway_ref(report: Artifact, tmp_path: Path) -> None:
    copy = tmp_path / "page"
    shutil.copytree(report.path, copy)
    page = copy / "index.html"  # the test adds a mouse-over on the first segment (id 0)
    page.write_text(page.read_text(encoding="utf-8").replace("</body>", HOVER), encoding="utf-8")
    for url in _serve(copy):
        dom = dump_dom(url, tmp_path / "profile")
    tips = re.findall(r'<div class="leaflet-tooltip[^>]*>([^<]*)', dom)
    assert tips == ["T0 · taxiway · 100 m"]  # segment 0 of DTR: ref T0, A to B, 100 m


def test_simulation_map_slider_moves_the_aircraft(tmp_path: Path) -> None:
    from pipeline.traffic.simulate import run_simulate

    store = ArtifactStore(tmp_path / "artifacts")
    graph = write_graph(store, "DTR", DETOUR_NODES, DETOUR_SEGMENTS)
    cfg = load_config(overrides=["simulate.horizon_s=20", "simulate.pairs=random"])
    sim = run_simulate(store, cfg, "router", str(graph.path), n_aircraft=3, seed=1).artifact
    page = run_report(store, cfg).artifact
    tracks = sim.read_table("tracks.parquet")
    spans = tracks[tracks["method"] == "shared"].groupby("flight_id")["t_s"].agg(["min", "max"])

    def moving(t: float) -> int:  # counted from the samples, apart from the page's own code
        return int(((spans["min"] <= t) & (spans["max"] >= t)).sum())

    t1 = float(spans["min"].max())  # every aircraft has entered by then (if still moving)
    t2 = t1 + 3.0
    seen = {}
    for t in (t1, t2):
        for url in _serve(page.path):
            dom = dump_dom(f"{url}#t={t:g}", tmp_path / f"profile-{t}")
        shown = re.search(r'data-aircraft-shown="(\d+)"', dom)
        assert shown and int(shown.group(1)) == moving(t) >= 1
        seen[t] = svg_paths(dom, "ag-aircraft")
        assert len(seen[t]) == moving(t)
        assert len(svg_paths(dom, "ag-segment")) == len(DETOUR_SEGMENTS)
        assert 'class="ag-slider"' in dom
    assert seen[t1] != seen[t2]  # the markers moved between the two times


def test_training_curves_plot_the_held_back_eval(tmp_path: Path) -> None:
    from matplotlib.image import imread

    from pipeline.report.figures import training_curves

    frames = np.arange(1, 11) * 1000.0
    curves = pd.DataFrame({"frames": frames, "train/episode_length": np.linspace(5, 30, 10),
                           "train/episode_reward": np.linspace(-20, -8, 10),
                           "train/alpha": np.linspace(10, 1, 10),
                           "eval/delta_mean": [np.nan, 60, np.nan, 80, np.nan, 90, np.nan,
                                               95, np.nan, 99]})

    def green(frame: pd.DataFrame, name: str) -> int:
        pixels = imread(training_curves(frame, "t", tmp_path / f"{name}.png", 60))[..., :3]
        right = pixels[:, 2 * pixels.shape[1] // 3:]  # panel (c)
        return int((np.abs(right - np.array([44, 160, 44]) / 255).max(axis=2) < 0.08).sum())

    with_eval = green(curves, "with")
    without = green(curves.assign(**{"eval/delta_mean": np.nan}), "without")
    assert with_eval > 200 and without == 0


def test_report_tables_print_integers_as_integers() -> None:
    from pipeline.report.build import _key_values, _table

    last = {"frames": 49152.0, "train/alpha": 1.0, "eval/delta_mean": 97.25}
    page = _table(_key_values(last, ("last batch", "value")))
    assert re.search(r"<td>frames</td>\s*<td>49152</td>", page)  # not 49,152.000
    assert re.search(r"<td>eval/delta_mean</td>\s*<td>97.25", page)
    counts = _table(pd.DataFrame({"scenarios": [400.0, 40.0], "delta": [99.5, 100.0]}))
    assert "<td>400</td>" in counts and "<td>100.000</td>" in counts


def test_report_doctests() -> None:
    import doctest

    from pipeline.report import build, webmap

    for module in (build, webmap):
        result = doctest.testmod(module)
        assert result.attempted >= 1 and result.failed == 0, module.__name__
