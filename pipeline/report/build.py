"""The ``report`` stage: one HTML page with PNG figures and CSV tables, from the artifacts.

Reads (each optional, but at least one must exist):

- a ``validate`` artifact (``latest`` by default): per-scenario delta and its
  histogram, route maps, the cross-airport table, the plain-shortest-path
  comparison, taxi time with fuel and CO2; its graph inputs for the maps;
- a ``train`` artifact (the validation's policy, else ``latest``): training curves;
- the latest ``train`` artifact of each ``model.kind`` (paper MLP, candidate scorer)
  and the latest validation of each: the model comparison;
- a ``simulate`` artifact (``latest``): the many-aircraft section.

A section whose artifact does not exist says so; with none at all the stage
fails (:class:`~pipeline.errors.ArtifactError`). The artifact (stage
``report``) holds ``index.html`` (PNGs embedded as data URIs, so the page is
one self-contained file), ``figures/*.png`` and ``tables/*.csv``; its inputs
are every artifact used, and the page lists their ids and fingerprints.

Fuel and CO2: taxi time x ``report.fuel_flow_kg_s_per_engine`` x ``report.engines``
(default 0.10 kg/s per engine: ICAO Aircraft Engine Emissions Databank idle
fuel flow, 7 % thrust, CFM56-5B family on the A320), CO2 = 3.16 kg per kg of
fuel (ICAO Carbon Emissions Calculator methodology). All configurable.
"""

from __future__ import annotations

import base64
import datetime as dt
import html
import logging
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from string import Template
from typing import Any

import numpy as np
import pandas as pd

from pipeline import __version__
from pipeline.artifacts import Artifact, ArtifactStore, StageResult, trained_airports
from pipeline.config import Config, ReportConfig, section_dict
from pipeline.errors import ArtifactError
from pipeline.progress import ProgressCallback, no_progress
from pipeline.report import figures, webmap
from pipeline.stages import ANNOTATE_SEGMENTS, MATCH, REPORT, SIMULATE, TRAIN, VALIDATE, Stage

log = logging.getLogger(__name__)

MODEL_KINDS = ("paper_mlp", "candidate_scorer")
FUEL_SOURCE = ("ICAO Aircraft Engine Emissions Databank (idle, 7 % thrust); default "
               "0.10 kg/s per engine for a CFM56-5B (A320 class). CO2: 3.16 kg per kg of fuel "
               "(ICAO). Set report.fuel_flow_kg_s_per_engine, report.engines and "
               "report.co2_kg_per_kg_fuel for another aircraft.")


@dataclass
class Section:
    """One part of the page: its HTML, figures and tables (written by the stage)."""

    key: str
    title: str
    parts: list[str] = field(default_factory=list)
    figures: dict[str, Path] = field(default_factory=dict)
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)

    def missing(self, what: str) -> Section:
        self.parts.append(f'<p class="missing">{html.escape(what)}</p>')
        return self


@dataclass(frozen=True)
class ReportInputs:
    """The artifacts a report is made from (None: not there)."""

    validation: Artifact | None
    policy: Artifact | None
    simulation: Artifact | None
    models: dict[str, Artifact]
    model_validations: dict[str, Artifact]
    graphs: dict[str, Artifact]
    simulation_graph: Artifact | None = None
    match: Artifact | None = None

    def all(self) -> list[Artifact]:
        found = [self.validation, self.policy, self.simulation, self.match,
                 *self.models.values(), *self.model_validations.values(),
                 *self.graphs.values(), self.simulation_graph]
        unique: dict[str, Artifact] = {}
        for art in found:
            if art is not None:
                unique.setdefault(f"{art.stage}/{art.id}", art)
        return list(unique.values())


@dataclass(frozen=True)
class ReportResult(StageResult):
    """The report artifact, whether it was reused, and the status of each section."""

    sections: dict[str, str]

    @property
    def page(self) -> Path:
        return self.artifact.path / "index.html"


# ------------------------------------------------------------------------------- inputs


def collect_inputs(store: ArtifactStore, *, validation_ref: str = "latest",
                   policy_ref: str = "latest", simulation_ref: str = "latest",
                   airport: str | None = None) -> ReportInputs:
    """Resolve the artifacts to report on; an explicit ref that fails is an error.

    ``airport`` restricts ``latest`` (or an id prefix) of the validation and the
    simulation to that airport's label.

    Raises
    ------
    ArtifactError
        A named artifact is missing or corrupt, or there is nothing at all to report.
    """
    validation = _optional(store, VALIDATE, validation_ref, label=airport)
    policy = None
    if policy_ref == "latest" and validation is not None:
        policy = _input_of(store, validation, TRAIN)
    if policy is None:
        policy = _optional(store, TRAIN, policy_ref)
    simulation = _optional(store, SIMULATE, simulation_ref, label=airport)
    match = _optional(store, MATCH, "latest", quiet=True)
    if validation is None and policy is None and simulation is None and match is None:
        raise ArtifactError(f"nothing to report in {store.root}: no validate, train or simulate "
                            "artifact; run `airground train` and `airground validate` first.")
    models = _latest_per_kind(store)
    model_validations = {kind: v for kind, art in models.items()
                         if (v := _validation_of(store, art)) is not None}
    graphs = {}
    if validation is not None:
        for ref in validation.manifest.get("inputs", []):
            if ref["stage"] == ANNOTATE_SEGMENTS.name:
                art = _optional(store, ANNOTATE_SEGMENTS, ref["artifact_id"], quiet=True)
                if art is not None:
                    graphs[art.label] = art
    sim_graph = (_input_of(store, simulation, ANNOTATE_SEGMENTS) if simulation is not None
                 else None)
    if match is not None and match.label not in graphs:  # the graph its paths are drawn on
        graph = _input_of(store, match, ANNOTATE_SEGMENTS)
        if graph is not None:
            graphs[graph.label] = graph
    return ReportInputs(validation, policy, simulation, models, model_validations, graphs,
                        sim_graph, match)


def _optional(store: ArtifactStore, stage: Stage, ref: str, quiet: bool = False,
              label: str | None = None) -> Artifact | None:
    try:
        return store.require_fresh(store.resolve(stage, ref, label=label))
    except ArtifactError as exc:
        if ref == "latest" and "no artifact" in str(exc):
            return None
        if quiet:
            log.warning("report: %s", exc)
            return None
        raise


def _input_of(store: ArtifactStore, art: Artifact, stage: Stage) -> Artifact | None:
    for ref in art.manifest.get("inputs", []):
        if ref["stage"] == stage.name:
            return _optional(store, stage, ref["artifact_id"], quiet=True)
    return None


def _latest_per_kind(store: ArtifactStore) -> dict[str, Artifact]:
    found: dict[str, Artifact] = {}
    for art in store.list(TRAIN.name):  # oldest first: later ones win
        try:
            kind = art.read_json("signature.json")["model"]["kind"]
        except (ArtifactError, KeyError, OSError, ValueError):
            continue
        found[kind] = art
    return {k: found[k] for k in MODEL_KINDS if k in found}


def _validation_of(store: ArtifactStore, policy: Artifact) -> Artifact | None:
    hits = [v for v in store.list(VALIDATE.name)
            if any(r["artifact_id"] == policy.id for r in v.manifest.get("inputs", []))]
    return hits[-1] if hits else None


# ----------------------------------------------------------------------------- sections


def training_section(inputs: ReportInputs, out: Path, cfg: ReportConfig) -> Section:
    """Training curves of the policy (paper Fig. 6 in kind)."""
    sec = Section("training", "Training curves")
    if inputs.policy is None:
        return sec.missing("No train artifact yet: run `airground train configs/ppo.yaml`.")
    curves = inputs.policy.read_table("curves.parquet")
    kind = _model_kind(inputs.policy)
    sec.figures["training_curves"] = figures.training_curves(
        curves, f"{inputs.policy.id} ({kind})", out / "figures" / "training_curves.png", cfg.dpi)
    sec.tables["training_curves"] = curves
    last = curves.iloc[-1].to_dict() if len(curves) else {}
    shown = {k: v for k, v in last.items() if isinstance(v, float | int) and np.isfinite(v)
             and (k.startswith(("train/", "eval/")) or k in ("frames", "time/wall_s"))}
    sec.parts.append(f"<p>Policy <code>{html.escape(inputs.policy.id)}</code>, model "
                     f"<code>{html.escape(kind)}</code>, {len(curves)} PPO batches. Episode "
                     "length and total reward per episode against training steps (paper Fig. 6), "
                     "with the difficulty coefficient alpha (dashed). Every aircraft starts at "
                     "step 0, so the first batches only hold the episodes short enough to end "
                     "inside them: their mean length first grows with the batch horizon "
                     "(frames per batch / aircraft) whatever the policy does. The held-back "
                     "greedy evaluation (<code>eval/delta_mean</code> below, and the models "
                     "section) is the measure of learning.</p>")
    sec.parts.append(_table(_key_values(shown, ("last batch", "value"))))
    return sec


def scenario_section(inputs: ReportInputs, scenarios: pd.DataFrame, summary: pd.DataFrame,
                     out: Path, cfg: ReportConfig) -> Section:
    """Delta per scenario and its histogram (paper Fig. 8), training and worst airport."""
    sec = Section("scenarios", "Success coefficient per scenario")
    trained = _trained_here(inputs.policy)
    worst = str(summary.sort_values("delta_mean").iloc[0]["airport"])
    shown = [a for a in [*trained, worst] if a in set(summary["airport"])]
    shown = list(dict.fromkeys(shown or [worst]))
    sec.parts.append("<p>delta = min(100, 100 N_optimal / N_agent), 0 for a failed episode "
                     "(paper eq. 1), over the validation's seeded scenarios; N counts the "
                     "route's nodes, departure and destination included.</p>")
    for airport in shown:
        rows = scenarios[scenarios["airport"] == airport]
        info = summary.set_index("airport").loc[airport]
        tag = "trained here" if airport in trained else "zero-shot, worst airport"
        name = f"delta_{airport}"
        sec.figures[name] = figures.success_per_scenario(
            rows["delta"].to_numpy(), f"{airport} ({tag}): {len(rows)} scenarios",
            out / "figures" / f"{name}.png", cfg.dpi)
        hist = f"delta_hist_{airport}"
        sec.figures[hist] = figures.delta_histogram(
            rows["delta"].to_numpy(), f"{airport}: histogram of delta (mean "
            f"{info['delta_mean']:.2f} %)", out / "figures" / f"{hist}.png", cfg.dpi)
    sec.tables["scenarios"] = scenarios.drop(
        columns=[c for c in scenarios.columns if c.endswith(("_nodes", "_states", "_ids"))])
    return sec


def route_map_section(inputs: ReportInputs, scenarios: pd.DataFrame, out: Path,
                      cfg: ReportConfig) -> Section:
    """Route maps: agent against optimal for the worst scenarios (ties: longest routes)."""
    sec = Section("maps", "Route maps")
    if cfg.route_maps == 0:
        return sec.missing("report.route_maps is 0: no maps drawn.")
    usable = scenarios[scenarios["airport"].isin(inputs.graphs)]
    if usable.empty:
        return sec.missing("The validation's graph artifacts are gone; re-run "
                           "`airground annotate-segments` and `airground validate`.")
    picks = usable.sort_values(["delta", "n_optimal"], ascending=[True, False]).head(
        cfg.route_maps)
    sec.parts.append("<p>Green: the optimal route (router); red dashed: the agent's route; "
                     "orange square: departure; green square: destination (as paper Fig. 7). "
                     "Scenarios with the lowest delta first, then the longest routes.</p>")
    sec.parts.extend(webmap.validation_maps(inputs.graphs, picks))
    cache: dict[str, tuple[pd.DataFrame, list[np.ndarray]]] = {}
    for row in picks.to_dict("records"):
        airport = row["airport"]
        if airport not in cache:
            cache[airport] = _graph_geometry(inputs.graphs[airport])
        nodes, geometry = cache[airport]
        name = f"map_{airport}_{int(row['scenario'])}"
        title = (f"{airport} scenario {int(row['scenario'])}: {row['departure_id']} -> "
                 f"{row['destination_id']}\ndelta {row['delta']:.1f} %, N agent "
                 f"{row['n_agent']} / optimal {row['n_optimal']}, cost {row['cost_agent_s']:.0f}"
                 f" s / {row['cost_optimal_s']:.0f} s")
        sec.figures[name] = figures.route_map(
            nodes, geometry, row["agent_segment_ids"], row["optimal_segment_ids"],
            int(row["departure"]), int(row["destination"]), title,
            out / "figures" / f"{name}.png", cfg.dpi)
    return sec


def cross_airport_section(inputs: ReportInputs, summary: pd.DataFrame, out: Path,
                          cfg: ReportConfig) -> Section:
    """The per-airport validation table and figure."""
    sec = Section("airports", "Across airports")
    missed = inputs.validation.summary.get("missed", {}) if inputs.validation else {}
    table = summary.drop(columns=["delta_hist", "delta_hist_edges"]).copy()
    table["thresholds"] = [", ".join(missed.get(a, [])) or "ok" for a in table["airport"]]
    table = table.sort_values("delta_mean")
    sec.tables["cross_airport"] = table
    sec.figures["cross_airport"] = figures.cross_airport(
        summary, _trained_here(inputs.policy), out / "figures" / "cross_airport.png", cfg.dpi)
    worst = table.iloc[0]
    sec.parts.append(f"<p>{len(table)} airports, {int(table['scenarios'].sum()):,} scenarios. "
                     f"Worst mean delta: <b>{html.escape(str(worst['airport']))}</b> "
                     f"({worst['delta_mean']:.2f} %). Rates and delta in percent; cost ratio = "
                     "100 x optimal cost / agent cost (0 when not reached).</p>")
    sec.parts.append(_table(table))
    return sec


def baseline_section(scenarios: pd.DataFrame, out: Path, cfg: ReportConfig) -> Section:
    """Plain shortest path (by length) against the turn-constrained optimum."""
    sec = Section("baseline", "Plain shortest path against the turn-constrained optimum")
    if "sharp_turn_plain" not in scenarios:
        return sec.missing("This validation artifact has no plain-shortest-path columns.")
    ok = scenarios[np.isfinite(scenarios["cost_plain_s"])]
    frame = ok.groupby("airport").apply(_baseline_row, include_groups=False).reset_index()
    sec.tables["plain_baseline"] = frame
    sec.figures["plain_baseline"] = figures.plain_comparison(
        frame, out / "figures" / "plain_baseline.png", cfg.dpi)
    sec.parts.append("<p>The plain route is the shortest path by length (networkx/scipy "
                     "Dijkstra, turns and one-way flags ignored), priced with the same cost "
                     "model. <i>sharp turn rate</i>: share of plain routes with a heading change "
                     "over max_turn_deg; <i>optimal extra length</i>: how much longer the "
                     "turn-constrained optimum is; <i>plain cost / optimal cost</i>: the plain "
                     "route priced with its forbidden turns.</p>")
    sec.parts.append(_table(frame))
    return sec


def _baseline_row(rows: pd.DataFrame) -> pd.Series:
    return pd.Series({
        "scenarios": len(rows),
        "plain_sharp_turn_rate": 100.0 * rows["sharp_turn_plain"].mean(),
        "plain_sharp_turns_mean": rows["sharp_turns_plain"].mean(),
        "optimal_extra_length_pct": 100.0 * (rows["length_optimal_m"].sum()
                                             / rows["length_plain_m"].sum() - 1.0),
        "plain_cost_over_optimal_pct": 100.0 * (rows["cost_plain_s"] / rows["cost_optimal_s"]
                                                ).mean(),
    })


def fuel_section(scenarios: pd.DataFrame, out: Path, cfg: ReportConfig) -> Section:
    """Taxi time per airport (agent, optimal, plain) with a fuel and CO2 estimate."""
    sec = Section("fuel", "Taxi time, fuel and CO2")
    kg_s = cfg.fuel_flow_kg_s_per_engine * cfg.engines
    reached = scenarios[scenarios["reached"]]
    rows = []
    for airport, group in reached.groupby("airport", sort=False):
        row: dict[str, Any] = {"airport": airport, "scenarios_reached": len(group)}
        for who in ("agent", "optimal", "plain"):
            column = f"taxi_time_{who}_s"
            if column in group:
                taxi = group[column][np.isfinite(group[column])]
                row[f"taxi_{who}_s"] = float(taxi.mean())
                row[f"fuel_{who}_kg"] = float(taxi.mean()) * kg_s
                row[f"co2_{who}_kg"] = row[f"fuel_{who}_kg"] * cfg.co2_kg_per_kg_fuel
        rows.append(row)
    if not rows:
        return sec.missing("No scenario reached its destination: no taxi time to report.")
    frame = pd.DataFrame(rows)
    sec.tables["taxi_fuel"] = frame
    sec.figures["taxi_fuel"] = figures.taxi_fuel(frame, out / "figures" / "taxi_fuel.png",
                                                 cfg.dpi)
    sec.parts.append(f"<p>Mean per taxi over the reached scenarios. Aircraft: "
                     f"{html.escape(cfg.aircraft)}; fuel = taxi time x "
                     f"{cfg.fuel_flow_kg_s_per_engine:g} kg/s x {cfg.engines} engines; CO2 = "
                     f"fuel x {cfg.co2_kg_per_kg_fuel:g}. Source: {html.escape(FUEL_SOURCE)} Taxi "
                     "time is the cost model's driving time (30 kt straight, 10 kt turning), "
                     "without the turn penalty, stops or engine start-up.</p>")
    sec.parts.append(_table(frame))
    return sec


def models_section(inputs: ReportInputs, out: Path, cfg: ReportConfig) -> Section:
    """Paper model (5-15-5 MLP) against the candidate scorer: curves and validation."""
    sec = Section("models", "Paper model against candidate scorer")
    if not inputs.models:
        return sec.missing("No train artifact yet.")
    rows, runs = [], []
    for kind, art in inputs.models.items():
        curves = art.read_table("curves.parquet")
        runs.append((f"{kind} ({art.id})", curves))
        row: dict[str, Any] = {"model": kind, "policy": art.id,
                               "frames": art.summary.get("env_steps", art.summary.get("frames")),
                               "wall_s": art.summary.get("wall_s"),
                               "eval_delta_mean": art.summary.get("eval_delta_mean")}
        val = inputs.model_validations.get(kind)
        if val is not None:
            airports = val.summary.get("airports", {})
            row["validation"] = val.id
            row["airports"] = len(airports)
            row["delta_mean_all"] = float(np.mean([a["delta_mean"] for a in airports.values()]))
            row["delta_mean_worst"] = float(min(a["delta_mean"] for a in airports.values()))
        rows.append(row)
    frame = pd.DataFrame(rows)
    sec.tables["models"] = frame
    sec.figures["models"] = figures.learning_progress(runs, out / "figures" / "models.png",
                                                      cfg.dpi)
    absent = [k for k in MODEL_KINDS if k not in inputs.models]
    if absent:
        sec.parts.append(f'<p class="missing">No train artifact of model.kind '
                         f'{", ".join(absent)} yet: train it (e.g. `airground train '
                         'configs/paper.yaml`) to compare.</p>')
    sec.parts.append("<p>Latest train artifact of each model kind; eval delta is the train "
                     "stage's held-back evaluation, delta_mean_all / worst come from the latest "
                     "validation of that policy.</p>")
    sec.parts.append(_table(frame))
    return sec


def simulation_section(inputs: ReportInputs, out: Path, cfg: ReportConfig) -> Section:
    """Many aircraft with one policy: the simulate stage's summary (and figures if offered)."""
    sec = Section("simulation", "Many aircraft")
    art = inputs.simulation
    if art is None:
        return sec.missing("No simulate artifact yet: run `airground simulate` for the "
                           "many-aircraft section.")
    summary = {k: v for k, v in art.summary.items() if not isinstance(v, dict | list)}
    sec.tables["simulation_summary"] = pd.DataFrame([summary])
    sec.parts.append(f"<p>Simulation <code>{html.escape(art.id)}</code>.</p>")
    sec.parts.append(_table(_key_values(summary, ("figure", "value"))))
    if inputs.simulation_graph is not None:
        sec.parts.append(webmap.simulation_map(inputs.simulation_graph, art))
    for name, path in _traffic_figures(art, out, cfg).items():
        sec.figures[name] = path
    return sec


def match_section(inputs: ReportInputs, out: Path, cfg: ReportConfig) -> Section:
    """Real surface movements: map of real vs optimal paths, additional time, per group."""
    from pipeline.match import figures as match_figures

    sec = Section("match", "Real ground tracks")
    art = inputs.match
    if art is None:
        return sec.missing("No match artifact yet: run `airground match TRACKS...` for real "
                           "against optimal taxi paths.")
    flights, groups = art.read_table("flights.parquet"), art.read_table("groups.parquet")
    summary = {k: v for k, v in art.summary.items() if not isinstance(v, dict | list)}
    sec.tables["match_groups"] = groups
    sec.parts.append(f"<p>Match <code>{html.escape(art.id)}</code>: {summary.get('matched')} of "
                     f"{summary.get('flights')} flights map-matched; mean delta "
                     f"{summary.get('delta_mean') or 0:.1f} %, median additional taxi time "
                     f"{summary.get('extra_time_median_s') or 0:.0f} s against the optimal "
                     "unimpeded route. Speed calibration: "
                     f"<code>{html.escape(' '.join(art.summary.get('calibration', [])))}</code>"
                     ".</p>")
    graph_art = inputs.graphs.get(art.label)
    geometry = _graph_geometry(graph_art)[1] if graph_art is not None else []
    sec.figures["match_paths"] = match_figures.paths_map(
        geometry, art.read_json("paths.geojson"), f"{art.label}: real (red) and optimal "
        "(green) taxi paths", out / "figures" / "match_paths.png", cfg.dpi)
    sec.figures["match_additional"] = match_figures.additional_time(
        flights, out / "figures" / "match_additional.png", cfg.dpi)
    sec.parts.append(_table(groups))
    return sec


def _traffic_figures(art: Artifact, out: Path, cfg: ReportConfig) -> dict[str, Path]:
    """The traffic helper's figures (route map per aircraft, time-distance), when offered."""
    try:
        from pipeline.traffic import figures as traffic_figures
    except ImportError:
        return {}
    made = {}
    for name in ("aircraft_routes", "time_distance"):
        draw = getattr(traffic_figures, f"{name}_figure", None)
        if draw is None:
            continue
        try:
            made[name] = draw(art, out / "figures" / f"sim_{name}.png", dpi=cfg.dpi)
        except Exception as exc:  # a figure of another stage must not sink the report
            log.warning("report: traffic figure %s failed: %s", name, exc)
    experiment = getattr(traffic_figures, "experiment_figure", None)
    if experiment is not None and "experiment.parquet" in art.manifest["outputs"]:
        made["experiment"] = experiment(art.read_table("experiment.parquet"),
                                        out / "figures" / "sim_experiment.png", dpi=cfg.dpi)
    return made


# -------------------------------------------------------------------------------- stage


def run_report(store: ArtifactStore, config: Config, *, validation_ref: str = "latest",
               policy_ref: str = "latest", simulation_ref: str = "latest", force: bool = False,
               progress: ProgressCallback = no_progress, airport: str | None = None
               ) -> ReportResult:
    """Write the report artifact (skipped when one of the same inputs and config exists).

    ``airport``: the validation and simulation of that airport (:func:`collect_inputs`).

    Raises
    ------
    ArtifactError
        A named artifact is missing or corrupt, or there is nothing to report.
    """
    inputs = collect_inputs(store, validation_ref=validation_ref, policy_ref=policy_ref,
                            simulation_ref=simulation_ref, airport=airport)
    used = inputs.all()
    label = (inputs.validation or inputs.policy or inputs.simulation  # type: ignore[union-attr]
             or inputs.match).label
    writer, done = store.begin(REPORT, label, config=section_dict(config.report), inputs=used,
                               force=force)
    if done is not None:
        return ReportResult(done.artifact, True, done.summary.get("sections", {}))
    with writer:
        sections = _sections(inputs, writer.path, config.report, progress)
        for sec in sections:
            for name, frame in sec.tables.items():
                _write_csv(writer.path / "tables" / f"{name}.csv", frame)
        page = render(sections, inputs, store, label)
        (writer.path / "index.html").write_text(page, encoding="utf-8")
        status = {s.key: ("missing" if any('class="missing"' in p for p in s.parts)
                          and not s.figures else "ok") for s in sections}
        art = store.finish(writer, {"sections": status,
                                    "figures": sum(len(s.figures) for s in sections),
                                    "inputs": [f"{a.stage}/{a.id}" for a in used]}).artifact
    log.info("Wrote report with %d figures: %s", art.summary["figures"], art.path / "index.html")
    return ReportResult(art, False, status)


def _sections(inputs: ReportInputs, out: Path, cfg: ReportConfig,
              progress: ProgressCallback) -> list[Section]:
    sections = [training_section(inputs, out, cfg)]
    progress("report", 1, 8, section="training")
    if inputs.validation is None:
        sections.append(Section("validation", "Validation").missing(
            "No validate artifact yet: run `airground validate` for the scenario, map, "
            "airport, baseline and fuel sections."))
    else:
        scenarios = inputs.validation.read_table("scenarios.parquet")
        summary = inputs.validation.read_table("summary.parquet")
        steps = (("scenarios", lambda: scenario_section(inputs, scenarios, summary, out, cfg)),
                 ("maps", lambda: route_map_section(inputs, scenarios, out, cfg)),
                 ("airports", lambda: cross_airport_section(inputs, summary, out, cfg)),
                 ("baseline", lambda: baseline_section(scenarios, out, cfg)),
                 ("fuel", lambda: fuel_section(scenarios, out, cfg)))
        for k, (name, make) in enumerate(steps, start=2):
            sections.append(make())
            progress("report", k, 8, section=name)
    sections.append(models_section(inputs, out, cfg))
    sections.append(simulation_section(inputs, out, cfg))
    if inputs.match is not None:
        sections.append(match_section(inputs, out, cfg))
    progress("report", 8, 8, section="done")
    return sections


def render(sections: list[Section], inputs: ReportInputs, store: ArtifactStore,
           label: str) -> str:
    """The HTML page: sections with embedded PNGs, then the provenance table."""
    body = []
    for sec in sections:
        body.append(f'<h2 id="{sec.key}">{html.escape(sec.title)}</h2>')
        body.extend(sec.parts)
        if sec.figures:
            body.append('<div class="grid">')
            body.extend(_figure(name, path) for name, path in sec.figures.items())
            body.append("</div>")
        if sec.tables:
            links = ", ".join(f'<a href="tables/{n}.csv">{n}.csv</a>' for n in sec.tables)
            body.append(f'<p class="note">Tables: {links}</p>')
    if any('class="ag-map"' in part for part in body):
        body.insert(0, webmap.assets())  # Leaflet inlined once, before the first map
    template = Template(resources.files("pipeline.report").joinpath("template.html")
                        .read_text(encoding="utf-8"))
    return template.substitute(
        title=html.escape(f"airground report: {label}"), version=__version__,
        generated=dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        body="\n".join(body), provenance=_table(provenance(inputs, store)),
        attribution=html.escape(figures.OSM_ATTRIBUTION))


def provenance(inputs: ReportInputs, store: ArtifactStore) -> pd.DataFrame:
    """Stage, id, fingerprint, creation time and state of every input artifact."""
    return pd.DataFrame([{"stage": a.stage, "artifact": a.id, "fingerprint": a.fingerprint,
                          "created_at": a.manifest.get("created_at"),
                          "state": artifact_state(store, a)} for a in inputs.all()])


def artifact_state(store: ArtifactStore, art: Artifact) -> str:
    """``ok``, ``corrupt``, ``input gone`` or ``input superseded`` (by a newer one of its label).

    Unlike :meth:`ArtifactStore.state` it compares each input with the artifacts of
    the input's own label, so a validation at KJFK of a policy trained at LFPO (or
    one artifact over many airports) is not reported stale; a policy is never
    "superseded" (policies of several configs coexist at one airport).
    """
    if store.state(art) == "corrupt":
        return "corrupt"
    for ref in art.manifest.get("inputs", []):
        if ref["stage"] == "file":
            continue
        same = [a for a in store.list(ref["stage"]) if a.id == ref["artifact_id"]]
        if not same:
            return "input gone"
        if ref["stage"] == TRAIN.name:  # policies of several configs coexist at one airport
            continue
        newest = store.list(ref["stage"], same[0].label)
        if newest and newest[-1].id != ref["artifact_id"]:
            return "input superseded"
    return "ok"


def _figure(name: str, path: Path) -> str:
    raw = path.read_bytes()
    width, height = int.from_bytes(raw[16:20], "big"), int.from_bytes(raw[20:24], "big")
    wide = ' class="wide"' if width > 2 * height else ""  # PNG IHDR: full-width row
    data = base64.b64encode(raw).decode("ascii")
    return (f'<figure{wide}><img data-name="{html.escape(name)}" alt="{html.escape(name)}" '
            f'src="data:image/png;base64,{data}"><figcaption>figures/{html.escape(path.name)}'
            "</figcaption></figure>")


def _table(frame: pd.DataFrame) -> str:
    if frame.empty:
        return '<p class="note">(empty)</p>'
    return _integers(frame).to_html(index=False, border=0, float_format=lambda v: f"{v:,.3f}",
                                    na_rep="", escape=True)


def _key_values(values: dict[str, Any], headers: tuple[str, str]) -> pd.DataFrame:
    """A two-column figure/value table; each value keeps its own type (counts stay integers).

    >>> _key_values({"frames": 49152.0, "delta": 97.5}, ("k", "v"))["v"].tolist()
    [49152, 97.5]
    """
    return _integers(pd.DataFrame({headers[0]: list(values),
                                   headers[1]: pd.Series(list(values.values()), dtype=object)}))


def _integers(frame: pd.DataFrame) -> pd.DataFrame:
    """Whole numbers as integers: float columns holding only whole values, and whole floats
    in mixed (object) columns, so counts read ``49152``, not ``49,152.000``.

    >>> _integers(pd.DataFrame({"n": [1.0, None], "v": [2.0, 0.5], "o": [3.0, "x"]})).to_dict(
    ...     "list")
    {'n': [1, None], 'v': [2.0, 0.5], 'o': [3, 'x']}
    """
    out = frame.copy()
    for column in out.columns:
        values = out[column]
        if pd.api.types.is_float_dtype(values):
            finite = values.dropna()
            if len(finite) and np.isfinite(finite).all() and (finite == finite.round()).all():
                out[column] = values.astype("Int64")
        elif values.dtype == object:
            out[column] = pd.Series([int(v) if isinstance(v, float) and np.isfinite(v)
                                     and v == round(v) else v for v in values],
                                    index=out.index, dtype=object)
    return out


def _write_csv(path: Path, frame: pd.DataFrame) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    frame.to_csv(path, index=False)


def _graph_geometry(art: Artifact) -> tuple[pd.DataFrame, list[np.ndarray]]:
    nodes = art.read_table("nodes.parquet")
    segments = art.read_table("segments.parquet").sort_values("segment_id")
    geometry = [np.asarray([list(p) for p in g], float) for g in segments["geometry"]]
    return nodes, geometry


def _model_kind(art: Artifact) -> str:
    try:
        return str(art.read_json("signature.json")["model"]["kind"])
    except (ArtifactError, KeyError, OSError, ValueError):
        return "?"


def _trained_here(policy: Artifact | None) -> list[str]:
    """The policy's training airports (:func:`pipeline.artifacts.trained_airports`), else its
    own label."""
    return trained_airports(policy) or ([policy.label] if policy is not None else [])
