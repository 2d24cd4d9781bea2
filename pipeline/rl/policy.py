"""The trained policy: artifact files, signature checks and the batched greedy rollout.

A ``train`` artifact holds ``policy.pt`` (actor and critic state dicts),
``signature.json`` (observation and action spec, model kind and sizes, masked
flag, cost model), ``curves.parquet`` and the resolved config in its manifest.

Public API (validation, multi-aircraft):

- :func:`load_policy` ``(store, ref="latest") -> Policy``
- :meth:`Policy.prepare_graph` ``(network, route=None) -> StateGraph`` (the policy's cost
  model; the ``env.oversize`` rule for ``paper_mlp`` only, the full graph for the
  slot-free candidate scorer), :meth:`Policy.check_compatible`
  ``(graph | tables | n_max)`` raises TrainingError naming both signatures;
- :func:`rollout` ``(policy, graph_or_tables, pairs [K, 2], greedy=True, alpha=1.0,
  seed=0, optimal=None) -> DataFrame``, all scenarios stepped together; ``optimal``
  (``n_optimal`` and ``cost_optimal_s`` per scenario) spares the cost-to-go batch;
- :func:`run_pairs` ``(policy, tables, pairs, ...) -> Rollout``: the same run on built
  tables, its raw arrays (validation builds its columns from them).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import torch
from pydantic import ValidationError
from torch import nn

from pipeline.artifacts import Artifact, ArtifactStore
from pipeline.config import ModelConfig, RouteConfig
from pipeline.cost_model import StateGraph
from pipeline.errors import ArtifactError, GraphError, RoutingError, TrainingError
from pipeline.network import Network
from pipeline.rl.env import OBS_NORMALISATION, Rewards, observe_slots, transition
from pipeline.rl.episode import Episodes
from pipeline.rl.models import action_logits, greedy_action, make_networks
from pipeline.rl.scenarios import TaxiTables, build_tables
from pipeline.rl.slots import candidates, candidates_needed, fit_graph
from pipeline.stages import TRAIN

SIGNATURE_VERSION = 1
POLICY_FILE = "policy.pt"
SIGNATURE_FILE = "signature.json"
CURVES_FILE = "curves.parquet"


def make_signature(n_max: int, masked: bool, model: ModelConfig, route: dict[str, Any],
                   oversize: str = "error", obs_power: float = 1.0) -> dict[str, Any]:
    """The observation/action signature recorded with a policy (MLmodel-like)."""
    return {
        "signature_version": SIGNATURE_VERSION,
        "observation": {"key": "observation", "shape": [n_max], "dtype": "float32",
                        "normalisation": OBS_NORMALISATION, "power": float(obs_power),
                        "invalid_value": -1.0},
        "action": {"key": "action", "kind": "categorical", "n": n_max, "dtype": "int64"},
        "masked": bool(masked),
        "oversize": oversize,
        "model": {"kind": model.kind, "hidden": model.hidden},
        "cost_model": dict(route),
    }


def describe_signature(sig: dict[str, Any]) -> str:
    obs = sig["observation"]
    return (f"observation {obs['shape']} {obs['normalisation']}, "
            f"{sig['action']['kind']} action of {sig['action']['n']}, "
            f"{'masked' if sig['masked'] else 'unmasked'}, model {sig['model']['kind']}")


@dataclass
class Policy:
    """A loaded policy: the networks, its signature and where it came from."""

    actor_net: nn.Module
    critic_net: nn.Module
    signature: dict[str, Any]
    config: dict[str, Any]
    artifact: Artifact | None = None

    @property
    def n_max(self) -> int:
        return int(self.signature["action"]["n"])

    @property
    def masked(self) -> bool:
        return bool(self.signature["masked"])

    @property
    def obs_power(self) -> float:
        return float(self.signature["observation"].get("power", 1.0))

    @property
    def slot_free(self) -> bool:
        """True for ``candidate_scorer``: the actor scores each slot alone, any n_max works."""
        return self.signature["model"]["kind"] == "candidate_scorer"

    def slots_for(self, graph: StateGraph) -> int:
        """Slots to build observations with on ``graph`` (more than n_max if slot-free)."""
        if self.slot_free:
            return max(self.n_max, int(candidates_needed(graph).max(initial=1)))
        return self.n_max

    def prepare_graph(self, net: Network, route: RouteConfig | None = None,
                      label: str = "the graph") -> StateGraph:
        """The StateGraph this policy runs on, built with its cost model (or ``route``).

        A ``paper_mlp`` policy sees exactly ``n_max`` slots, so its signature's
        ``env.oversize`` rule applies (``drop``: the segments at nodes needing more
        slots are removed, as in training). A slot-free ``candidate_scorer`` does
        not need ``n_max``: it runs on the full graph, with as many slots as the
        graph needs (:meth:`slots_for`), even when it was trained with ``oversize:
        drop`` on the reduced one, so validation covers the stand fans training
        left out.
        """
        route = route or RouteConfig(**self.signature["cost_model"])
        if self.slot_free:
            return StateGraph.build(net, route)
        return fit_graph(net, route, self.n_max, self.signature.get("oversize", "error"), label)

    @property
    def name(self) -> str:
        return f"policy {self.artifact.id}" if self.artifact else "policy"

    def check_compatible(self, target: StateGraph | TaxiTables | int, label: str = "the graph"
                         ) -> None:
        """Refuse a graph (or tables, or an ``n_max``) whose observations differ from ours.

        Raises
        ------
        TrainingError
            Naming both signatures and the next action.
        """
        if self.signature.get("observation", {}).get("normalisation") != OBS_NORMALISATION:
            raise TrainingError(f"{self.name} has {describe_signature(self.signature)}; this "
                                f"airground builds {OBS_NORMALISATION} observations; retrain.")
        if self.slot_free:
            return
        if isinstance(target, TaxiTables):
            target = target.n_max
        if isinstance(target, int):
            if target != self.n_max:
                raise TrainingError(
                    f"{self.name} expects {describe_signature(self.signature)}, the env gives "
                    f"observations [{target}]; use env.n_max={self.n_max} or retrain.")
            return
        try:
            candidates(target, self.n_max)
        except GraphError as exc:
            raise TrainingError(
                f"{self.name} expects {describe_signature(self.signature)}, but {label} does "
                f"not fit: {exc} Retrain with that env.n_max (or env.oversize: drop).") from None

    @torch.no_grad()
    def act(self, obs: torch.Tensor, greedy: bool = True,
            generator: torch.Generator | None = None) -> torch.Tensor:
        """Slot per row of ``obs`` ``[B, n_max]``: arg-max, or a sample of the policy."""
        if greedy:
            return greedy_action(self.actor_net, obs, self.masked)
        probs = torch.softmax(action_logits(self.actor_net, obs, self.masked), dim=-1)
        return torch.multinomial(probs, 1, generator=generator)[:, 0]


def policy_bytes(actor_net: nn.Module, critic_net: nn.Module) -> bytes:
    buffer = io.BytesIO()
    torch.save({"actor": actor_net.state_dict(), "critic": critic_net.state_dict()}, buffer)
    return buffer.getvalue()


def load_policy(store: ArtifactStore, ref: str = "latest", *, label: str | None = None
                ) -> Policy:
    """Load a ``train`` artifact by ``latest``, id or path.

    Raises
    ------
    ArtifactError
        Missing, corrupt (a malformed ``signature.json`` or ``policy.pt``, named), of
        another schema version, or stale (``ArtifactStore.require_fresh``).
    """
    artifact = store.require_fresh(store.resolve(TRAIN, ref, label=label))
    signature = read_signature(artifact)
    path = artifact.file(POLICY_FILE)
    actor: nn.Module
    critic: nn.Module
    if "traffic" in signature:  # a traffic-aware policy (issue 11)
        from pipeline.traffic.traffic_train import traffic_networks

        actor, critic = traffic_networks(signature)
    else:
        actor, critic = make_networks(ModelConfig(**signature["model"]),
                                      int(signature["action"]["n"]))
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        actor.load_state_dict(state["actor"])
        critic.load_state_dict(state["critic"])
    except Exception as exc:  # pickle, zip, missing key, shape mismatch: all mean corrupt
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ArtifactError(f"{path} does not hold the networks its signature describes "
                            f"({reason}); re-run `airground train`.") from None
    actor.eval()
    critic.eval()
    return Policy(actor, critic, signature, artifact.config, artifact)


def read_signature(artifact: Artifact) -> dict[str, Any]:
    """The artifact's ``signature.json``, checked (keys, model and cost-model fields).

    Raises
    ------
    ArtifactError
        Naming the file, what is wrong, and ``re-run `airground train```.
    """
    path = artifact.file(SIGNATURE_FILE)
    try:
        signature = artifact.read_json(SIGNATURE_FILE)
    except (ValueError, UnicodeDecodeError) as exc:
        raise _bad_signature(path, f"not JSON ({exc})") from None
    problem = _signature_problem(signature)
    if problem is not None:
        raise _bad_signature(path, problem)
    return signature


def _bad_signature(path: Any, problem: str) -> ArtifactError:
    return ArtifactError(f"{path} is not a valid policy signature: {problem}; re-run "
                         "`airground train`.")


def _signature_problem(sig: Any) -> str | None:
    if not isinstance(sig, dict):
        return f"expected a JSON object, got {type(sig).__name__}"
    for key, kind in (("observation", dict), ("action", dict), ("masked", bool),
                      ("model", dict), ("cost_model", dict)):
        if key not in sig:
            return f"missing key {key!r}"
        if not isinstance(sig[key], kind):
            return f"{key!r} should be a {kind.__name__}, got {sig[key]!r}"
    if "normalisation" not in sig["observation"]:
        return "missing key 'observation.normalisation'"
    n = sig["action"].get("n")
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        return f"'action.n' should be a positive integer, got {n!r}"
    if not isinstance(sig["observation"].get("power", 1.0), int | float):
        return f"'observation.power' should be a number, got {sig['observation']['power']!r}"
    for key, section in (("model", ModelConfig), ("cost_model", RouteConfig)):
        try:
            section(**sig[key])
        except ValidationError as exc:
            err = exc.errors()[0]
            where = ".".join(str(p) for p in (key, *err["loc"]))
            return f"{where}: {err['msg']}"
    return None


@dataclass
class Rollout:
    """Raw arrays of a batched rollout (global state indices)."""

    moved: np.ndarray      # int64 [K, L]: state entered at each step, -1 when it stayed
    reached: np.ndarray    # bool [K]
    steps: np.ndarray      # int64 [K]
    invalid: np.ndarray    # int64 [K]
    reward: np.ndarray     # float [K]
    sp_nodes: np.ndarray   # int64 [K]
    cost: np.ndarray       # float64 [K]: cost of the moves made (cost model, seconds)
    clock_s: np.ndarray    # float64 [K]: the episode clock (seconds driven)


@torch.no_grad()
def run_batch(act, tables: TaxiTables, states: torch.Tensor, dests: torch.Tensor,
              alpha: float = 1.0, rewards: Rewards | None = None,
              sp_nodes: torch.Tensor | None = None) -> Rollout:
    """Step K aircraft together with ``act(obs) -> actions`` until each ends.

    Each runs at most ``ceil(alpha * sp_nodes)`` steps; ``sp_nodes`` defaults to the
    tables' optimal node counts (``TaxiTables.sp_nodes``).
    """
    rewards = rewards or Rewards()
    k = len(states)
    ep = Episodes.empty((k,))
    ep.start(slice(None), tables, states.clone(), dests, alpha,
             None if sp_nodes is None else torch.as_tensor(sp_nodes, dtype=torch.int64).reshape(-1))
    horizon = int(ep.limit.max()) if k else 0
    moved = torch.full((k, max(horizon, 1)), -1, dtype=torch.int64)
    done = torch.zeros(k, dtype=torch.bool)
    for t in range(horizon):
        live = torch.nonzero(~done)[:, 0]
        if len(live) == 0:
            break
        state = ep.state[live]
        obs, viable = observe_slots(tables, state, ep.dest[live])
        action = act(obs)
        new, reward, valid = transition(tables, state, obs, action, rewards, viable)
        ep.advance(live, tables, action, new, reward, valid)
        moved[live, t] = torch.where(valid, new, -1)
        done[live] = ep.arrived(tables)[live] | ep.out_of_steps()[live]
    return Rollout(moved.numpy(), ep.arrived(tables).numpy(), ep.steps.numpy(),
                   ep.invalid.numpy(), ep.reward.numpy(), ep.sp_nodes.numpy(), ep.cost_s.numpy(),
                   ep.clock_s.numpy())


def oracle_act(obs: torch.Tensor) -> torch.Tensor:
    """The optimal slot (first best observation): follows the cost-to-go."""
    return obs.argmax(dim=-1)


def rollout(policy: Policy, graph_or_tables: StateGraph | TaxiTables, pairs: np.ndarray, *,
            greedy: bool = True, alpha: float = 1.0, seed: int = 0, label: str = "the graph",
            optimal: pd.DataFrame | Mapping[str, Any] | None = None) -> pd.DataFrame:
    """Run the policy on K scenarios of one airport at once (the optimal route's figures beside).

    Parameters
    ----------
    graph_or_tables
        A StateGraph (tables are built for the pairs' destinations), or tables whose first
        airport holds every destination of ``pairs``.
    pairs
        ``[K, 2]`` dense node indices ``(departure, destination)``.
    greedy
        Arg-max actions; else sampled from the policy with ``seed``.
    alpha
        Episode limit ``ceil(alpha * N_optimal)`` steps.
    optimal
        The caller's exact optimal routes, ``K`` values per key: ``n_optimal`` (node
        counts: the step limits and ``N_optimal``) and optionally ``cost_optimal_s``
        (e.g. the frame of :func:`pipeline.validate.optimal_routes`). Without it
        ``N_optimal`` is the tables' optimal hop count + 1, and ``cost_optimal_s`` (when
        not given) comes from a second batch that follows the cost-to-go.

    Returns
    -------
    DataFrame
        One row per scenario: departure, destination (dense) and their OSM ids, reached,
        steps, invalid_actions, node_path (dense), node_ids_path (OSM), state_path,
        N_agent (nodes incl. departure), N_optimal, cost_agent_s (the moves made, priced
        by the cost model in float64; the whole route when reached), cost_optimal_s,
        clock_agent_s (the episode clock: seconds driven), reward.

    Raises
    ------
    TrainingError
        The graph does not fit the policy's signature.
    RoutingError
        A departure does not fit n_max, equals its destination, or cannot reach it.
    ValueError
        ``optimal`` lacks ``n_optimal`` or does not hold K values.
    """
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    n_optimal, cost_optimal = _optimal_columns(optimal, len(pairs))
    policy.check_compatible(graph_or_tables, label)
    if isinstance(graph_or_tables, StateGraph):
        tables = build_tables([(label, graph_or_tables)], policy.slots_for(graph_or_tables),
                              destinations=[np.unique(pairs[:, 1])], departures_per_destination=0,
                              obs_power=policy.obs_power)
    else:
        # The policy's observation sharpening applies whatever the tables were built with.
        tables = dataclasses.replace(graph_or_tables, obs_power=policy.obs_power)
    run = run_pairs(policy, tables, pairs, greedy=greedy, alpha=alpha, seed=seed,
                    n_optimal=n_optimal)
    ap = tables.airports[0]
    if cost_optimal is None:
        states, dests = _starts(ap, pairs)
        with one_thread():
            cost_optimal = run_batch(oracle_act, tables, states, dests, 1.0).cost
    return _frame(ap.graph, ap.state_offset, pairs, run, cost_optimal)


def run_pairs(policy: Policy, tables: TaxiTables, pairs: np.ndarray, *, greedy: bool = True,
              alpha: float = 1.0, seed: int = 0, n_optimal: np.ndarray | None = None
              ) -> Rollout:
    """The raw :class:`Rollout` of :func:`rollout` on tables already built (pairs checked).

    ``tables``' first airport holds every destination of ``pairs``; ``n_optimal`` (node
    counts per pair) gives the step limits, else the tables' optimal hop counts do.

    Raises
    ------
    RoutingError
        As :func:`rollout`.
    """
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    # The policy's observation sharpening applies whatever the tables were built with.
    tables = dataclasses.replace(tables, obs_power=policy.obs_power)
    ap = tables.airports[0]
    states, dests = _starts(ap, pairs)
    _check_pairs(tables, ap, pairs, dests.numpy() - ap.dest_offset)
    gen = torch.Generator().manual_seed(seed)
    with one_thread():
        return run_batch(lambda obs: policy.act(obs, greedy, gen), tables, states, dests, alpha,
                         sp_nodes=None if n_optimal is None else torch.as_tensor(n_optimal))


def _starts(ap: Any, pairs: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """Departure states and destination rows of ``pairs`` in one airport's tables."""
    rows = np.searchsorted(ap.destinations, pairs[:, 1])
    rows = np.minimum(rows, len(ap.destinations) - 1)
    if len(pairs) and (ap.destinations[rows] != pairs[:, 1]).any():
        raise RoutingError("the tables lack a destination of the pairs; pass the graph instead.")
    return (torch.as_tensor(ap.departure_state(pairs[:, 0]), dtype=torch.int64),
            torch.as_tensor(ap.dest_offset + rows, dtype=torch.int64))


@contextlib.contextmanager
def one_thread() -> Iterator[None]:
    """Small tensors: one thread is faster and deterministic."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def _optimal_columns(optimal: pd.DataFrame | Mapping[str, Any] | None, k: int
                     ) -> tuple[np.ndarray | None, np.ndarray | None]:
    if optimal is None:
        return None, None
    if "n_optimal" not in optimal:
        raise ValueError("rollout(optimal=...) needs an n_optimal column.")
    n_optimal = np.asarray(optimal["n_optimal"], np.int64).reshape(-1)
    cost = (np.asarray(optimal["cost_optimal_s"], np.float64).reshape(-1)
            if "cost_optimal_s" in optimal else None)
    if len(n_optimal) != k or (cost is not None and len(cost) != k):
        raise ValueError(f"rollout(optimal=...) holds {len(n_optimal)} scenarios, the pairs {k}.")
    return n_optimal, cost


def _check_pairs(tables: TaxiTables, ap: Any, pairs: np.ndarray, rows: np.ndarray) -> None:
    """Refuse the first pair (in order) whose departure does not fit, equals its
    destination, or cannot reach it."""
    if len(pairs) == 0:
        return
    node_ids = ap.graph.net.node_ids
    dep, dest = pairs[:, 0], pairs[:, 1]
    flat = (tables.dest_base.numpy()[ap.dest_offset + rows]
            + ap.departure_state(dep) - ap.state_offset)
    # the tables' hop count is -1 exactly where the cost-to-go is not finite
    bad = [~ap.departure_ok[dep], dep == dest, ~np.isfinite(tables.ctg.numpy()[flat])]
    which = np.flatnonzero(np.logical_or.reduce(bad))
    if len(which) == 0:
        return
    i = int(which[0])
    if bad[0][i]:
        raise RoutingError(f"departure node {node_ids[dep[i]]} has no departure that fits "
                           f"n_max={tables.n_max}; pick another departure.")
    if bad[1][i]:
        raise RoutingError(f"departure and destination are both node {node_ids[dep[i]]}.")
    raise RoutingError(f"node {node_ids[dest[i]]} cannot be reached from node "
                       f"{node_ids[dep[i]]}; pick a reachable pair.")


def _frame(graph: StateGraph, state_offset: int, pairs: np.ndarray, run: Rollout,
           cost_optimal: np.ndarray) -> pd.DataFrame:
    node_ids = graph.net.node_ids
    records = []
    for i, (dep, dest) in enumerate(pairs):
        states = run.moved[i][run.moved[i] >= 0] - state_offset
        nodes = [int(dep), *(int(n) for n in graph.head[states])]
        records.append({
            "departure": int(dep), "destination": int(dest),
            "departure_id": int(node_ids[dep]), "destination_id": int(node_ids[dest]),
            "reached": bool(run.reached[i]), "steps": int(run.steps[i]),
            "invalid_actions": int(run.invalid[i]), "node_path": nodes,
            "node_ids_path": [int(node_ids[n]) for n in nodes],
            "state_path": [int(s) for s in states], "N_agent": len(nodes),
            "N_optimal": int(run.sp_nodes[i]),
            "cost_agent_s": float(run.cost[i]), "cost_optimal_s": float(cost_optimal[i]),
            "clock_agent_s": float(run.clock_s[i]),
            "reward": float(run.reward[i]),
        })
    return pd.DataFrame.from_records(records)
