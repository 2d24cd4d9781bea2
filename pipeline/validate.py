"""The ``validate`` stage: a policy against the router on seeded scenarios (docs/design.md §7).

For each airport (an annotate-segments artifact) the stage

1. draws ``validate.scenarios`` reachable (departure, destination) pairs from
   ``validate.seed`` (:func:`draw_scenarios`: the RL sampler's population,
   departures whose moves fit the policy's ``n_max`` only);
2. routes every pair optimally: one float64 reverse Dijkstra per destination
   over the router's reversed line graph, then
   :func:`pipeline.router.follow_table` (exact, equal to ``astar``);
3. runs the policy on all pairs at once (:func:`pipeline.rl.policy.rollout`,
   greedy by default), an episode failing after
   ``ceil(validate.step_limit_alpha * N_optimal)`` steps;
4. scores each scenario with :mod:`pipeline.metrics` (delta, cost ratio, exact
   match; the agent's cost and taxi time recomputed from its states with the
   cost model) and summarises per airport.

The artifact (stage ``validate``) records the policy and graph artifacts as
inputs and holds ``scenarios.parquet`` (one row per scenario) and
``summary.parquet`` (one row per airport); the manifest's ``summary`` has the
per-airport figures and the thresholds missed. Thresholds are checked *after*
the artifact is written, so a failed CI gate still leaves its evidence:
:func:`check_thresholds` raises :class:`~pipeline.errors.ValidationFailed`
(exit 1) naming the airport and the figure.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from pipeline import metrics
from pipeline.artifacts import Artifact, ArtifactStore, StageResult
from pipeline.config import Config, section_dict
from pipeline.cost_model import StateGraph
from pipeline.errors import GraphError, ValidationFailed
from pipeline.network import Network, load_network
from pipeline.plain_route import plain_routes as plain
from pipeline.plain_route import sharp_turns
from pipeline.progress import ProgressCallback, no_progress
from pipeline.rl import slots
from pipeline.router import cost_to_go_table, follow_table, make_route
from pipeline.stages import TRAIN, VALIDATE

if TYPE_CHECKING:
    from pipeline.rl.policy import Policy

log = logging.getLogger(__name__)



@dataclass(frozen=True)
class ValidationResult(StageResult):
    """What :func:`run_validate` wrote (or found up to date): a stage result plus its table.

    Attributes
    ----------
    table : DataFrame
        One row per airport (the figures of :func:`pipeline.metrics.summarize`).
    missed : dict[str, list[str]]
        Per airport, the thresholds it missed (``"delta_mean 98.1 < 99"``).
    """

    table: pd.DataFrame
    missed: dict[str, list[str]]

    @property
    def policy_id(self) -> str | None:
        """Id of the policy (train artifact) that was validated."""
        return next((r["artifact_id"] for r in self.artifact.manifest.get("inputs", [])
                     if r["stage"] == TRAIN.name), None)


# ------------------------------------------------------------------------------- scenarios


@dataclass(frozen=True)
class Scenarios:
    """Seeded scenarios of one airport and the exact cost-to-go to their destinations.

    Attributes
    ----------
    pairs : int64 [K, 2]
        Dense node indices (departure, destination).
    destinations : int64 [D]
        The distinct destinations, sorted.
    row : int64 [K]
        Row of ``ctg`` (and of ``destinations``) of each pair's destination.
    ctg : float64 [D, 2S]
        Cost-to-go of every state to each destination (inf: unreachable).
    """

    pairs: np.ndarray
    destinations: np.ndarray
    row: np.ndarray
    ctg: np.ndarray

    @classmethod
    def of_pairs(cls, graph: StateGraph, pairs: np.ndarray) -> Scenarios:
        """Given ``[K, 2]`` (departure, destination) dense node indices, with their cost-to-go."""
        pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
        destinations, row = np.unique(pairs[:, 1], return_inverse=True)
        ctg = cost_to_go_table(graph, destinations, np.float64)
        return cls(pairs, destinations, row.astype(np.int64), ctg)


def draw_scenarios(graph: StateGraph, label: str, n: int, seed: int, n_max: int,
                   pool_size: int | None = None) -> Scenarios:
    """``n`` reachable (departure, destination) pairs, seeded.

    The population is the RL sampler's (:mod:`pipeline.rl.scenarios`): a
    destination is any node a state arrives at, a departure any node whose
    first moves fit ``n_max`` slots, with a finite cost-to-go and departure !=
    destination. The draw is: a pool of ``pool_size`` destinations (all of
    them when ``None`` or fewer), ``n`` destinations uniformly from it (with
    replacement), one exact float64 reverse Dijkstra per distinct destination
    (the optimal routes need it anyway), then each scenario's departure
    uniformly among the departures that reach its destination. A destination
    that no departure reaches is redrawn (up to 20 rounds). The RL helper's
    ``eval_pairs`` is not used because it builds the env tables (hop counts)
    for a 512-node destination pool first, which alone takes longer than the
    whole validation at the largest airports.

    Raises
    ------
    GraphError
        No scenario can be drawn at this airport.
    """
    rng = np.random.default_rng(seed)
    departure_ok = slots.departure_ok(graph, n_max)
    pool = np.flatnonzero(slots.arrival_ok(graph))
    if len(pool) == 0 or not departure_ok.any():
        raise GraphError(_no_scenario(label, graph, n_max, departure_ok))
    if pool_size is not None and len(pool) > pool_size:
        pool = np.sort(rng.choice(pool, pool_size, replace=False))
    chosen = np.zeros(0, np.int64)
    ctg_of: dict[int, np.ndarray] = {}
    reach_of: dict[int, np.ndarray] = {}
    for _ in range(20):
        need = n - len(chosen)
        if need <= 0:
            break
        draw = rng.choice(pool, need)
        fresh = np.setdiff1d(np.unique(draw), np.fromiter(ctg_of, np.int64, len(ctg_of)))
        if len(fresh):
            rows = cost_to_go_table(graph, fresh, np.float64)
            for d, row in zip(fresh.tolist(), rows, strict=True):
                ctg_of[d] = row
                reach_of[d] = _reaching_departures(graph, row, departure_ok, d)
        chosen = np.concatenate([chosen, draw[[len(reach_of[int(d)]) > 0 for d in draw]]])
    if len(chosen) == 0:
        raise GraphError(_no_scenario(label, graph, n_max, departure_ok))
    chosen = chosen[:n]
    departures = np.array([rng.choice(reach_of[int(d)]) for d in chosen], np.int64)
    destinations, row = np.unique(chosen, return_inverse=True)
    ctg = np.stack([ctg_of[int(d)] for d in destinations])
    if len(chosen) < n:
        log.warning("%s: only %d of %d scenarios could be drawn", label, len(chosen), n)
    return Scenarios(np.stack([departures, chosen], 1), destinations, row.astype(np.int64), ctg)


def _reaching_departures(graph: StateGraph, ctg: np.ndarray, departure_ok: np.ndarray,
                         destination: int) -> np.ndarray:
    """Departure nodes with a finite optimal cost to ``destination`` (itself excluded)."""
    states = graph.out_states
    total = graph.start_cost[states] + ctg[states]
    node = graph.tail[states]
    best = np.full(graph.net.n_nodes, np.inf)
    np.minimum.at(best, node, total)
    ok = departure_ok & np.isfinite(best)
    ok[destination] = False
    return np.flatnonzero(ok)


def _no_scenario(label: str, graph: StateGraph, n_max: int, departure_ok: np.ndarray) -> str:
    return (f"{label}: no validation scenario can be drawn ({graph.net.n_nodes} nodes, "
            f"{int(departure_ok.sum())} usable departures with n_max={n_max}, no reachable "
            "departure/destination pair); check the graph (`airground status`, graph.png) "
            "or validate another airport.")


# --------------------------------------------------------------------------- optimal routes


def optimal_routes(graph: StateGraph, scenarios: Scenarios) -> pd.DataFrame:
    """The optimal route of every scenario (exact, from the float64 cost-to-go).

    Columns: ``n_optimal``, ``cost_optimal_s``, ``taxi_time_optimal_s``,
    ``length_optimal_m``, ``optimal_nodes`` (dense node indices),
    ``optimal_states``.
    """
    rows = []
    found = follow_table(graph, scenarios.ctg, scenarios.row, scenarios.pairs[:, 0],
                         scenarios.pairs[:, 1])
    for states in found:
        route = make_route(graph, states)
        rows.append({"n_optimal": route.n_nodes, "cost_optimal_s": route.cost_s,
                     "taxi_time_optimal_s": route.taxi_time_s,
                     "length_optimal_m": route.length_m,
                     "optimal_nodes": route.nodes.tolist(),
                     "optimal_states": route.states.tolist()})
    return pd.DataFrame(rows)


def plain_routes(graph: StateGraph, pairs: np.ndarray) -> pd.DataFrame:
    """The plain shortest path (by length, turns ignored) of every pair, priced by the model.

    Columns: ``n_plain``, ``cost_plain_s`` (U-turns and sharp turns priced too),
    ``length_plain_m``, ``taxi_time_plain_s``, ``max_turn_plain_deg``,
    ``sharp_turns_plain`` (turns over ``max_turn_deg``) and ``sharp_turn_plain`` (at
    least one).
    """
    limit = graph.params.max_turn_deg
    rows = []
    for route in plain(graph, pairs[:, 0], pairs[:, 1]):
        if route is None:
            rows.append({"n_plain": 0, "cost_plain_s": math.inf, "length_plain_m": math.inf,
                         "taxi_time_plain_s": math.inf, "max_turn_plain_deg": math.nan,
                         "sharp_turns_plain": 0, "sharp_turn_plain": False})
            continue
        turns = sharp_turns(route, limit)
        rows.append({"n_plain": route.n_nodes, "cost_plain_s": route.cost_s,
                     "length_plain_m": route.length_m, "taxi_time_plain_s": route.taxi_time_s,
                     "max_turn_plain_deg": float(route.theta_deg[1:].max(initial=0.0)),
                     "sharp_turns_plain": turns, "sharp_turn_plain": turns > 0})
    return pd.DataFrame(rows)


# ------------------------------------------------------------------------------ the agent


def agent_routes(graph: StateGraph, policy: Policy, scenarios: Scenarios, *, label: str,
                 greedy: bool, alpha: float, seed: int,
                 optimal: pd.DataFrame | None = None) -> pd.DataFrame:
    """Run the policy on every scenario at once and price each route with the cost model.

    The env tables are built for the scenarios' destinations from their exact
    cost-to-go (no second Dijkstra), then :func:`pipeline.rl.policy.rollout`.
    With ``optimal`` (:func:`optimal_routes` of the scenarios) its costs are
    the optimal ones, so the rollout skips its optimal pass, and the tables skip
    the hop counts of every state: the step limits are then the tables' counts
    walked for the scenarios' departures only
    (:func:`pipeline.rl.scenarios.walk_hops`). Without it both come from the
    full tables (the same numbers).

    Columns: ``reached``, ``steps``, ``invalid_actions``, ``n_agent``,
    ``cost_agent_s`` (inf when not reached), ``taxi_time_agent_s``,
    ``length_agent_m``, ``agent_nodes``, ``agent_states``, ``reward``.
    """
    import torch

    from pipeline.rl.policy import rollout
    from pipeline.rl.scenarios import build_tables

    ctg = scenarios.ctg.astype(np.float32)
    tables = build_tables([(label, graph)], policy.slots_for(graph),
                          destinations=[scenarios.destinations], departures_per_destination=0,
                          ctg_fn=lambda _graph, _dest: ctg, hops=optimal is None)
    known = None
    if optimal is not None:  # the step limits from the tables' counts, as without it
        ap = tables.airports[0]
        sp = tables.sp_nodes(torch.as_tensor(ap.dest_offset + scenarios.row),
                             torch.as_tensor(ap.departure_state(scenarios.pairs[:, 0])))
        known = {"n_optimal": sp.numpy(), "cost_optimal_s": optimal["cost_optimal_s"]}
    raw = rollout(policy, tables, scenarios.pairs, greedy=greedy, alpha=alpha, seed=seed,
                  label=label, optimal=known)
    rows = []
    for rec in raw.to_dict("records"):
        states = [int(x) for x in rec["state_path"]]
        reached = bool(rec["reached"])
        cost = taxi = length = math.inf
        if reached and states:
            route = make_route(graph, states)
            cost, taxi, length = route.cost_s, route.taxi_time_s, route.length_m
        rows.append({"reached": reached, "steps": int(rec["steps"]),
                     "invalid_actions": int(rec["invalid_actions"]),
                     "n_agent": int(rec["N_agent"]), "cost_agent_s": cost,
                     "taxi_time_agent_s": taxi, "length_agent_m": length,
                     "agent_nodes": [int(x) for x in rec["node_path"]], "agent_states": states,
                     "reward": float(rec["reward"])})
    return pd.DataFrame(rows)


def score(frame: pd.DataFrame) -> pd.DataFrame:
    """Add ``delta``, ``cost_ratio`` and ``exact_match`` (docs/design.md §7) to a scenario table."""
    out = frame.copy()
    out["delta"] = metrics.success_coefficient(out["n_optimal"], out["n_agent"], out["reached"])
    out["cost_ratio"] = metrics.cost_ratio(out["cost_optimal_s"], out["cost_agent_s"],
                                           out["reached"])
    out["exact_match"] = metrics.exact_match(out["cost_optimal_s"], out["cost_agent_s"],
                                             out["reached"])
    return out


def summarize_airport(label: str, frame: pd.DataFrame) -> dict[str, Any]:
    """Per-airport summary (``airport`` first, then :func:`pipeline.metrics.summarize`)."""
    summary = metrics.summarize(frame["delta"], frame["cost_ratio"], frame["exact_match"],
                                frame["reached"])
    summary["invalid_actions_mean"] = float(frame["invalid_actions"].mean())
    summary["n_optimal_median"] = float(frame["n_optimal"].median())
    if "sharp_turn_plain" in frame:
        summary["plain_sharp_turn_rate"] = 100.0 * float(frame["sharp_turn_plain"].mean())
    return {"airport": label, **summary}


def validate_airport(label: str, graph: StateGraph, policy: Policy, config: Config,
                     progress: ProgressCallback = no_progress) -> pd.DataFrame:
    """All scenarios of one airport, scored: one row per scenario (see the module doc).

    ``graph`` is the one the policy runs on (:meth:`Policy.prepare_graph`).
    """
    cfg = config.validate
    net = graph.net
    scenarios = draw_scenarios(graph, label, cfg.scenarios, cfg.seed, policy.slots_for(graph),
                               cfg.destination_pool)
    pairs = scenarios.pairs
    progress("validate", 0, 3, airport=label, step="optimal routes")
    optimal = optimal_routes(graph, scenarios)
    progress("validate", 1, 3, airport=label, step="agent")
    agent = agent_routes(graph, policy, scenarios, label=label, greedy=cfg.greedy,
                         alpha=cfg.step_limit_alpha, seed=cfg.seed, optimal=optimal)
    progress("validate", 2, 3, airport=label, step="baseline")
    frame = pd.concat([_pair_columns(label, net, pairs), optimal, agent], axis=1)
    frame = pd.concat([frame, plain_routes(graph, pairs)], axis=1)
    frame["agent_segment_ids"] = _segment_ids(net, frame["agent_states"])
    frame["optimal_segment_ids"] = _segment_ids(net, frame["optimal_states"])
    frame = score(frame)
    progress("validate", 3, 3, airport=label, step="done")
    log.info("%s: %d scenarios, delta mean %.2f %%, %d reached", label, len(frame),
             frame["delta"].mean(), int(frame["reached"].sum()))
    return frame


def _segment_ids(net: Network, states: pd.Series) -> list[list[int]]:
    """Segment ids of the graph artifact (``orig_segment_id`` when the policy dropped some)."""
    column = "orig_segment_id" if "orig_segment_id" in net.segments else "segment_id"
    ids = net.segments[column].to_numpy(np.int64)
    return [ids[np.asarray(s, np.int64) // 2].tolist() for s in states]


def _pair_columns(label: str, net: Network, pairs: np.ndarray) -> pd.DataFrame:
    return pd.DataFrame({
        "airport": label, "scenario": np.arange(len(pairs), dtype=np.int64),
        "departure": pairs[:, 0], "destination": pairs[:, 1],
        "departure_id": net.node_ids[pairs[:, 0]], "destination_id": net.node_ids[pairs[:, 1]],
    })


# ---------------------------------------------------------------------------------- stage


def run_validate(store: ArtifactStore, config: Config, policy_ref: str = "latest",
                 graph_refs: Sequence[str] = ("latest",), *, force: bool = False,
                 progress: ProgressCallback = no_progress) -> ValidationResult:
    """Validate a policy on one or more graphs and write the validation artifact.

    Parameters
    ----------
    store
        The artifact store.
    config
        Reads ``validate``, ``route`` (the cost model) and ``env.n_max`` (fallback).
    policy_ref
        A train artifact: ``latest``, id (prefix) or folder.
    graph_refs
        Annotate-segments artifacts, one per airport (``latest``, id, folder).

    Raises
    ------
    ArtifactError
        A missing, corrupt or stale policy or graph artifact.
    TrainingError
        The policy's signature does not fit a graph (from ``Policy.check_compatible``).
    GraphError
        No scenario can be drawn at an airport.
    """
    from pipeline.rl.policy import load_policy

    policy = load_policy(store, policy_ref)
    graphs = _load_graphs(store, graph_refs)
    if section_dict(config.route) != policy.signature.get("cost_model"):
        log.warning("validating with route %s, the policy was trained with %s",
                    section_dict(config.route), policy.signature.get("cost_model"))
    prepared = []
    for label, net, _ in graphs:
        graph = policy.prepare_graph(net, config.route, label)
        policy.check_compatible(graph, label=label)
        prepared.append(graph)
    arts = [art for _, _, art in graphs]
    labels = [label for label, _, _ in graphs]
    writer, done = store.begin(VALIDATE, _label(labels), config=_config_read(config),
                               inputs=[policy.artifact, *arts], force=force)
    if done is not None:
        return _result(done.artifact, config, reused=True)
    frames = [validate_airport(label, graph, policy, config, progress)
              for label, graph in zip(labels, prepared, strict=True)]
    scenarios = pd.concat(frames, ignore_index=True)
    summary = pd.DataFrame([summarize_airport(label, f) for label, f in
                            zip(labels, frames, strict=True)])
    missed = _missed(summary, config)
    with writer:
        writer.write_table("scenarios.parquet", scenarios)
        writer.write_table("summary.parquet", summary)
        done = store.finish(writer, {"airports": summary.set_index("airport").to_dict("index"),
                                     "missed": missed, "policy": policy.artifact.id,
                                     "greedy": config.validate.greedy})
    return ValidationResult(done.artifact, False, summary, missed)


def check_thresholds(result: ValidationResult) -> None:
    """Raise :class:`ValidationFailed` (exit 1) when an airport missed a threshold.

    Call it after :func:`run_validate`: the artifact is already written.
    """
    if not any(result.missed.values()):
        return
    parts = [f"{airport}: {', '.join(figs)}" for airport, figs in result.missed.items() if figs]
    raise ValidationFailed(f"validation thresholds missed ({'; '.join(parts)}); evidence in "
                           f"{result.artifact.path}. Retrain or adjust validate.thresholds.")


def _load_graphs(store: ArtifactStore, refs: Sequence[str]
                 ) -> list[tuple[str, Network, Artifact]]:
    graphs, seen = [], set()
    for ref in refs or ("latest",):
        net, art = load_network(store, ref)
        if art.id in seen:
            continue
        seen.add(art.id)
        graphs.append((art.label, net, art))
    return graphs


def _config_read(config: Config) -> dict[str, Any]:
    return {"validate": section_dict(config.validate), "route": section_dict(config.route)}


def _label(labels: list[str]) -> str:
    return "_".join(labels) if len(labels) <= 4 else f"{len(labels)}_AIRPORTS"


def _missed(summary: pd.DataFrame, config: Config) -> dict[str, list[str]]:
    return {row["airport"]: metrics.missed_thresholds(row, config.validate.minimums(
        row["airport"])) for row in summary.to_dict("records")}


def _result(art: Artifact, config: Config, *, reused: bool) -> ValidationResult:
    summary = art.read_table("summary.parquet")
    return ValidationResult(art, reused, summary, _missed(summary, config))


def load_validation(store: ArtifactStore, ref: str = "latest") -> Artifact:
    """A validation artifact by ``latest``, id or folder (checked)."""
    return store.resolve(VALIDATE, ref)


def graph_targets(store: ArtifactStore, config: Config, targets: Sequence[str], *,
                  mirror: str | Path | None = None,
                  progress: ProgressCallback = no_progress) -> list[str]:
    """Graph artifact ids for ICAO codes or OSM paths: fetch, build, annotate (reusing).

    Each stage is skipped when its artifact is up to date, so this is cheap on
    a second run.
    """
    from pipeline.annotate_segments import run_annotate_segments
    from pipeline.build_graph import run_build_graph
    from pipeline.fetch_osm import run_fetch_osm

    ids = []
    for target in targets:
        fetched = run_fetch_osm(store, config, target, mirror=mirror).artifact
        built = run_build_graph(store, config, fetched.label, progress=progress).artifact
        graph = run_annotate_segments(store, config, built.id, progress=progress).artifact
        ids.append(str(graph.path))
    return ids


__all__ = ["Scenarios", "ValidationResult", "agent_routes", "check_thresholds",
           "draw_scenarios", "graph_targets", "load_validation", "optimal_routes",
           "run_validate", "score", "summarize_airport", "validate_airport"]
