"""The ``validate`` stage: a policy against the router on seeded scenarios (docs/design.md §7).

For each airport (an annotate-segments artifact) the stage

1. draws ``validate.scenarios`` reachable (departure, destination) pairs from
   ``validate.seed`` (:func:`draw_scenarios`: the RL sampler's population,
   departures whose moves fit the policy's ``n_max`` only);
2. routes every pair optimally: one float64 reverse Dijkstra per destination
   over the router's reversed line graph, then
   :func:`pipeline.router.follow_table` (exact, equal to ``astar``);
3. runs the policy on all pairs at once (:func:`pipeline.rl.policy.run_pairs`,
   greedy by default), an episode failing after
   ``ceil(validate.step_limit_alpha * N_optimal)`` steps, and routes the
   plain baseline (:func:`pipeline.plain_route.plain_paths`);
4. scores each scenario with :mod:`pipeline.metrics` (delta, cost ratio, exact
   match; every route's cost and taxi time recomputed from its states with the
   cost model, one batch per pass: :func:`pipeline.router.price_routes`) and
   summarises per airport.

The artifact (stage ``validate``) records the policy and graph artifacts as
inputs and holds ``scenarios.parquet`` (one row per scenario) and
``summary.parquet`` (one row per airport); the manifest's ``summary`` has the
per-airport figures and the thresholds missed. Thresholds are checked *after*
the artifact is written, so a failed CI gate still leaves its evidence:
:func:`check_thresholds` raises :class:`~pipeline.errors.ValidationFailed`
(exit 1) naming the airport and the figure.

Each airport is one task of :func:`pipeline.execution.map_tasks` (this process,
or a Ray task with ``execution.engine: ray``; docs/ray.md): :func:`validate_one`
builds or reuses its graph and writes that airport's own validation artifact
(the one a validation of that airport alone writes, so a re-run reuses it);
the driver gathers them, in order, into the artifact of all airports. An
airport that fails is a row of ``failed.parquet`` (``airport``, ``error``; the
manifest summary's ``failed``), is shown after the others in
:attr:`ValidationResult.table`, and misses the gate (``failed: <error>``);
``summary.parquet`` keeps only the airports that were validated.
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
from pipeline.artifacts import Artifact, ArtifactStore, ArtifactWriter, StageResult
from pipeline.config import Config, section_dict
from pipeline.cost_model import StateGraph
from pipeline.errors import AirgroundError, GraphError, ValidationFailed
from pipeline.execution import Outcome, map_tasks
from pipeline.network import Network, load_network
from pipeline.operational import operational_pairs
from pipeline.plain_route import plain_paths, sharp_turns_batch
from pipeline.progress import ProgressCallback, no_progress
from pipeline.rl import slots
from pipeline.router import cost_to_go_table, follow_table, price_routes
from pipeline.stages import ANNOTATE_SEGMENTS, TRAIN, VALIDATE

if TYPE_CHECKING:
    from pipeline.rl.policy import Policy

log = logging.getLogger(__name__)

FAILED_FILE = "failed.parquet"  # airports that could not be validated: airport, error



@dataclass(frozen=True)
class ValidationResult(StageResult):
    """What :func:`run_validate` wrote (or found up to date): a stage result plus its table.

    Attributes
    ----------
    table : DataFrame
        One row per airport (the figures of :func:`pipeline.metrics.summarize`), then
        one per airport that failed (its ``error``; the other figures empty).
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
    found = follow_table(graph, scenarios.ctg, scenarios.row, scenarios.pairs[:, 0],
                         scenarios.pairs[:, 1])
    batch = price_routes(graph, found)
    return pd.DataFrame({"n_optimal": batch.n_nodes, "cost_optimal_s": batch.cost_s,
                         "taxi_time_optimal_s": batch.taxi_time_s,
                         "length_optimal_m": batch.length_m,
                         "optimal_nodes": batch.node_lists(),
                         "optimal_states": batch.state_lists()})


def plain_routes(graph: StateGraph, pairs: np.ndarray) -> pd.DataFrame:
    """The plain shortest path (by length, turns ignored) of every pair, priced by the model.

    Columns: ``n_plain``, ``cost_plain_s`` (U-turns and sharp turns priced too),
    ``length_plain_m``, ``taxi_time_plain_s``, ``max_turn_plain_deg``,
    ``sharp_turns_plain`` (turns over ``max_turn_deg``) and ``sharp_turn_plain`` (at
    least one). A pair without a path: 0 nodes, inf figures, no turn.
    """
    paths = plain_paths(graph, pairs[:, 0], pairs[:, 1])
    found = np.array([len(p) > 0 for p in paths], bool)
    batch = price_routes(graph, [p for p in paths if len(p)], allow_forbidden=True)
    turn = np.where(batch.first, 0.0, batch.theta_deg)  # the first move's 0 is not a turn
    columns = {
        "n_plain": (batch.n_nodes, 0), "cost_plain_s": (batch.cost_s, math.inf),
        "length_plain_m": (batch.length_m, math.inf),
        "taxi_time_plain_s": (batch.taxi_time_s, math.inf),
        "max_turn_plain_deg": ((np.maximum.reduceat(turn, batch.start[:-1]) if len(batch)
                                else np.zeros(0)), math.nan),
        "sharp_turns_plain": (sharp_turns_batch(batch, graph.params.max_turn_deg), 0),
    }
    frame = {}
    for name, (values, missing) in columns.items():
        full = np.full(len(paths), missing, values.dtype)
        full[found] = values
        frame[name] = full
    frame["sharp_turn_plain"] = frame["sharp_turns_plain"] > 0
    return pd.DataFrame(frame)


# ------------------------------------------------------------------------------ the agent


def agent_routes(graph: StateGraph, policy: Policy, scenarios: Scenarios, *, label: str,
                 greedy: bool, alpha: float, seed: int,
                 optimal: pd.DataFrame | None = None, n_max: int | None = None) -> pd.DataFrame:
    """Run the policy on every scenario at once and price each route with the cost model.

    The env tables are built for the scenarios' destinations from their exact
    cost-to-go (no second Dijkstra), then :func:`pipeline.rl.policy.run_pairs`.
    With ``optimal`` (:func:`optimal_routes` of the scenarios) the tables skip
    the hop counts of every state and the cost-to-go of every departure state
    but the scenarios' own: the step limits are then the tables' counts walked
    for the scenarios' departures only (:func:`pipeline.rl.scenarios.walk_hops`).
    Without it both come from the full tables (the same numbers).

    ``n_max`` is ``policy.slots_for(graph)`` when the caller has it already.

    Columns: ``reached``, ``steps``, ``invalid_actions``, ``n_agent``,
    ``cost_agent_s`` (inf when not reached), ``taxi_time_agent_s``,
    ``length_agent_m``, ``agent_nodes``, ``agent_states``, ``reward``.
    """
    import torch

    from pipeline.rl.policy import run_pairs
    from pipeline.rl.scenarios import build_tables

    ctg = scenarios.ctg.astype(np.float32)
    pairs = scenarios.pairs
    known = optimal is not None
    tables = build_tables([(label, graph)], n_max or policy.slots_for(graph),
                          destinations=[scenarios.destinations], departures_per_destination=0,
                          ctg_fn=lambda _graph, _dest: ctg, hops=not known,
                          departures=([np.stack([scenarios.row, pairs[:, 0]], 1)] if known
                                      else None))
    policy.check_compatible(tables, label)
    ap = tables.airports[0]
    n_optimal = None
    if known:  # the step limits from the tables' counts, as without it
        n_optimal = tables.sp_nodes(torch.as_tensor(ap.dest_offset + scenarios.row),
                                    torch.as_tensor(ap.departure_state(pairs[:, 0]))).numpy()
    run = run_pairs(policy, tables, pairs, greedy=greedy, alpha=alpha, seed=seed,
                    n_optimal=n_optimal)
    moved = run.moved >= 0
    counts = moved.sum(axis=1)
    states = run.moved[moved] - ap.state_offset  # row by row, in order
    state_lists = np.split(states, np.cumsum(counts)[:-1])
    starts = np.cumsum(counts) - counts
    nodes = np.insert(graph.head[states], starts, pairs[:, 0])
    node_lists = np.split(nodes, (starts + counts + np.arange(1, len(pairs) + 1))[:-1])
    reached = run.reached.astype(bool)
    priced = reached & (counts > 0)
    batch = price_routes(graph, [state_lists[i] for i in np.flatnonzero(priced)])
    figures = {}
    for name, values in (("cost_agent_s", batch.cost_s),
                         ("taxi_time_agent_s", batch.taxi_time_s),
                         ("length_agent_m", batch.length_m)):
        figures[name] = np.full(len(pairs), math.inf)
        figures[name][priced] = values
    return pd.DataFrame({
        "reached": reached, "steps": run.steps.astype(np.int64),
        "invalid_actions": run.invalid.astype(np.int64),
        "n_agent": (counts + 1).astype(np.int64), **figures,
        "agent_nodes": [a.tolist() for a in node_lists],
        "agent_states": [a.tolist() for a in state_lists],
        "reward": run.reward.astype(np.float64)})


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
    n_max = policy.slots_for(graph)
    if cfg.pairs == "operational":  # stand/gate <-> runway (pipeline/operational.py)
        pairs, _ = operational_pairs(graph, label, cfg.scenarios, cfg.seed, cfg.departure_share,
                                     slots.departure_ok(graph, n_max))
        scenarios = Scenarios.of_pairs(graph, pairs)
    else:
        scenarios = draw_scenarios(graph, label, cfg.scenarios, cfg.seed, n_max,
                                   cfg.destination_pool)
    pairs = scenarios.pairs
    progress("validate", 0, 3, airport=label, step="optimal routes")
    optimal = optimal_routes(graph, scenarios)
    progress("validate", 1, 3, airport=label, step="agent")
    agent = agent_routes(graph, policy, scenarios, label=label, greedy=cfg.greedy,
                         alpha=cfg.step_limit_alpha, seed=cfg.seed, optimal=optimal, n_max=n_max)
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


@dataclass(frozen=True)
class AirportJob:
    """One airport of a validation: a graph artifact folder, or a target to build first.

    ``build``: ``ref`` is an ICAO code or an ``.osm`` path, fetched, built and annotated
    (each stage reused when up to date) by the task itself. ``label`` names the airport
    in the table (until its graph is known, for a target).
    """

    ref: str
    label: str
    build: bool = False

    @classmethod
    def target(cls, target: str) -> AirportJob:
        """A job that builds ``target`` (labelled by the file's stem or the code)."""
        path = Path(target)
        return cls(target, (path.stem if path.suffix else path.name).upper(), build=True)


@dataclass(frozen=True)
class _Shared:
    """What every airport task reads: by artifact folder, never by ``latest``."""

    root: str
    config: Config
    policy: str
    mirror: str | None
    force: bool


def run_validate(store: ArtifactStore, config: Config, policy_ref: str = "latest",
                 graph_refs: Sequence[str] = (), *, targets: Sequence[str] = (),
                 mirror: str | Path | None = None, force: bool = False,
                 progress: ProgressCallback = no_progress) -> ValidationResult:
    """Validate a policy on one or more airports and write the validation artifact.

    Each airport is one task of :func:`pipeline.execution.map_tasks` (local or Ray, from
    ``execution``): its graph built or reused, then its own one-airport validation
    artifact (reused by a re-run); the driver gathers them into the one artifact. An
    airport that fails is a row of the summary with its ``error`` (and a missed
    threshold) when another airport succeeded; when every airport fails, the first
    error is raised.

    Parameters
    ----------
    store
        The artifact store.
    config
        Reads ``validate``, ``route`` (the cost model), ``env.n_max`` (fallback) and
        ``execution``.
    policy_ref
        A train artifact: ``latest``, id (prefix) or folder.
    graph_refs
        Annotate-segments artifacts, one per airport (``latest``, id, folder); ``latest``
        when neither these nor ``targets`` are given.
    targets
        ICAO codes or ``.osm`` paths whose graphs the tasks fetch, build and annotate.
    mirror
        A folder of ``<ICAO>.osm`` files for ``targets``.

    Raises
    ------
    ArtifactError
        A missing, corrupt or stale policy or graph artifact (checked in the driver).
    AirgroundError
        Every airport failed: the first one's error, e.g. ``TrainingError`` (the
        policy's signature does not fit the graph) or ``GraphError`` (no scenario).
    """
    from pipeline.rl.policy import load_policy

    policy = load_policy(store, policy_ref)
    assert policy.artifact is not None  # a policy loaded from the store has its artifact
    if section_dict(config.route) != policy.signature.get("cost_model"):
        log.warning("validating with route %s, the policy was trained with %s",
                    section_dict(config.route), policy.signature.get("cost_model"))
    jobs = _jobs(store, graph_refs if graph_refs or targets else ("latest",), targets)
    shared = _Shared(str(store.root), config, str(policy.artifact.path),
                     None if mirror is None else str(mirror), force)
    outcomes = map_tasks(validate_one, jobs, config.execution, context=shared,
                         on_done=lambda k, n: progress("validate", k, n, step="airports"))
    if not any(o.ok for o in outcomes):
        first = outcomes[0]
        if first.exception is not None:
            raise first.exception
        raise AirgroundError(f"{jobs[0].label}: {first.error}; no airport could be validated.")
    if len(jobs) == 1:
        path, _, reused = outcomes[0].get()
        return _result(store.resolve(VALIDATE, path), config, reused=reused)
    return _gather(store, config, policy.artifact, jobs, outcomes, force)


def validate_one(shared: _Shared, job: AirportJob) -> tuple[str, str, bool]:
    """One airport's validation artifact, its graph built or reused first.

    Returns ``(validation folder, graph folder, reused)``.

    The task of :func:`run_validate`; reads the policy and graph by artifact folder.
    """
    from pipeline.rl.policy import load_policy

    store, config = ArtifactStore(shared.root), shared.config
    graph_ref = (build_target(store, config, job.ref, mirror=shared.mirror) if job.build
                 else job.ref)
    policy = load_policy(store, shared.policy)
    assert policy.artifact is not None
    net, art = load_network(store, graph_ref)
    writer, done = store.begin(VALIDATE, art.label, config=_config_read(config),
                               inputs=[policy.artifact, art], force=shared.force)
    if done is not None:
        return str(done.artifact.path), str(art.path), True
    graph = policy.prepare_graph(net, config.route, art.label)
    policy.check_compatible(graph, label=art.label)
    frame = validate_airport(art.label, graph, policy, config)
    summary = pd.DataFrame([summarize_airport(art.label, frame)])
    written = _commit(store, writer, config, policy.artifact.id, frame, summary)
    return str(written.path), str(art.path), False


def _jobs(store: ArtifactStore, graph_refs: Sequence[str], targets: Sequence[str]
          ) -> list[AirportJob]:
    """Graph refs resolved to folders in the driver (and deduplicated), then the targets."""
    jobs, seen = [], set()
    for ref in graph_refs:
        art = store.require_fresh(store.resolve(ANNOTATE_SEGMENTS, ref))
        if art.id not in seen:
            seen.add(art.id)
            jobs.append(AirportJob(str(art.path), art.label))
    jobs += [AirportJob.target(t) for t in dict.fromkeys(targets)]
    return jobs


def _gather(store: ArtifactStore, config: Config, policy: Artifact, jobs: list[AirportJob],
            outcomes: list[Outcome], force: bool) -> ValidationResult:
    """The one artifact of several airports from their one-airport artifacts, in order."""
    parts = [store.resolve(VALIDATE, o.get()[0]) if o.ok else None for o in outcomes]
    graphs = [store.resolve(ANNOTATE_SEGMENTS, o.get()[1]) for o in outcomes if o.ok]
    labels = [job.label if p is None else p.label for job, p in zip(jobs, parts, strict=True)]
    errors = {label: o.error for label, o in zip(labels, outcomes, strict=True) if not o.ok}
    read = _config_read(config)
    if errors:
        read["failed"] = dict(sorted(errors.items()))
    writer, done = store.begin(VALIDATE, _label(labels), config=read,
                               inputs=[policy, *graphs], force=force)
    if done is not None:
        return _result(done.artifact, config, reused=True)
    done_parts = [p for p in parts if p is not None]
    scenarios = pd.concat([p.read_table("scenarios.parquet") for p in done_parts],
                          ignore_index=True)
    summary = pd.concat([p.read_table("summary.parquet") for p in done_parts],
                        ignore_index=True)
    failed = pd.DataFrame({"airport": list(errors), "error": list(errors.values())})
    return _result(_commit(store, writer, config, policy.id, scenarios, summary, failed),
                   config, reused=False)


def _commit(store: ArtifactStore, writer: ArtifactWriter, config: Config, policy_id: str,
            scenarios: pd.DataFrame, summary: pd.DataFrame,
            failed: pd.DataFrame | None = None) -> Artifact:
    """Write the tables (``failed.parquet`` only when an airport failed) and the manifest."""
    with writer:
        writer.write_table("scenarios.parquet", scenarios)
        writer.write_table("summary.parquet", summary)
        errors: dict[str, str] = {}
        if failed is not None and len(failed):
            writer.write_table(FAILED_FILE, failed)
            errors = dict(zip(failed["airport"], failed["error"], strict=True))
        records = summary.set_index("airport").to_dict("index")
        table = _with_failed(summary, failed)
        return store.finish(writer, {"airports": _plain_records(records), "failed": errors,
                                     "missed": _missed(table, config), "policy": policy_id,
                                     "greedy": config.validate.greedy}).artifact


def _with_failed(summary: pd.DataFrame, failed: pd.DataFrame | None) -> pd.DataFrame:
    """The per-airport table with the failed airports' rows (``error``) after the others."""
    if failed is None or not len(failed):
        return summary
    return pd.concat([summary, failed], ignore_index=True)


def _plain_records(records: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per-airport figures as plain JSON values (lists, not the arrays a table read gives)."""
    return {airport: {k: _plain(v) for k, v in row.items()} for airport, row in records.items()}


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value.item() if isinstance(value, np.generic) else value


def check_thresholds(result: ValidationResult) -> None:
    """Raise :class:`ValidationFailed` (exit 1) when an airport missed a threshold.

    Call it after :func:`run_validate`: the artifact is already written.
    """
    if not any(result.missed.values()):
        return
    parts = [f"{airport}: {', '.join(figs)}" for airport, figs in result.missed.items() if figs]
    failed = any(f.startswith("failed: ") for figs in result.missed.values() for f in figs)
    fix = ("Fix or drop the failed airports; retrain or adjust validate.thresholds for the "
           "others." if failed else "Retrain or adjust validate.thresholds.")
    raise ValidationFailed(f"validation thresholds missed ({'; '.join(parts)}); evidence in "
                           f"{result.artifact.path}. {fix}")


def _config_read(config: Config) -> dict[str, Any]:
    return {"validate": section_dict(config.validate), "route": section_dict(config.route)}


def _label(labels: list[str]) -> str:
    return "_".join(labels) if len(labels) <= 4 else f"{len(labels)}_AIRPORTS"


def _missed(summary: pd.DataFrame, config: Config) -> dict[str, list[str]]:
    """Thresholds missed per airport; an airport that failed misses with its error."""
    return {row["airport"]: [f"failed: {row['error']}"] if isinstance(row.get("error"), str)
            else metrics.missed_thresholds(row, config.validate.minimums(row["airport"]))
            for row in summary.to_dict("records")}


def _result(art: Artifact, config: Config, *, reused: bool) -> ValidationResult:
    failed = art.read_table(FAILED_FILE) if FAILED_FILE in art.manifest["outputs"] else None
    table = _with_failed(art.read_table("summary.parquet"), failed)
    return ValidationResult(art, reused, table, _missed(table, config))


def load_validation(store: ArtifactStore, ref: str = "latest") -> Artifact:
    """A validation artifact by ``latest``, id or folder (checked)."""
    return store.resolve(VALIDATE, ref)


def build_target(store: ArtifactStore, config: Config, target: str, *,
                 mirror: str | Path | None = None,
                 progress: ProgressCallback = no_progress) -> str:
    """The graph artifact folder of an ICAO code or OSM path: fetch, build, annotate (reusing).

    Each stage is skipped when its artifact is up to date, so this is cheap on a second
    run; each stage reads the previous one by artifact folder.
    """
    from pipeline.annotate_segments import run_annotate_segments
    from pipeline.build_graph import run_build_graph
    from pipeline.fetch_osm import run_fetch_osm

    fetched = run_fetch_osm(store, config, target, mirror=mirror).artifact
    built = run_build_graph(store, config, str(fetched.path), progress=progress).artifact
    return str(run_annotate_segments(store, config, str(built.path), progress=progress)
               .artifact.path)


def graph_targets(store: ArtifactStore, config: Config, targets: Sequence[str], *,
                  mirror: str | Path | None = None,
                  progress: ProgressCallback = no_progress) -> list[str]:
    """Graph artifact folders for ICAO codes or OSM paths (:func:`build_target`, in order)."""
    return [build_target(store, config, t, mirror=mirror, progress=progress) for t in targets]


__all__ = ["AirportJob", "Scenarios", "ValidationResult", "agent_routes", "build_target",
           "check_thresholds", "draw_scenarios", "graph_targets", "load_validation",
           "optimal_routes", "run_validate", "score", "summarize_airport", "validate_airport",
           "validate_one"]
