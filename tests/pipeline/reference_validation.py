"""The validation of one airport as it was before issue 14's batching, kept as a reference.

A copy of ``pipeline.validate.validate_airport`` and its three route passes at commit
5a86459, written one scenario at a time: every route priced by
:func:`pipeline.router.make_route` alone, the plain baseline from one scipy Dijkstra per
*origin* (the tree rooted at the departure), the agent run through
:func:`pipeline.rl.policy.rollout` on tables with the full hop counts (its own step
limits and its own optimal rollout). ``tests/pipeline/test_validate_reference.py``
holds the batched stage to it, figure for figure.
"""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pandas as pd
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from pipeline.config import Config
from pipeline.cost_model import StateGraph
from pipeline.rl.policy import Policy, rollout
from pipeline.rl.scenarios import build_tables
from pipeline.router import follow_table, make_route
from pipeline.validate import Scenarios, _pair_columns, _segment_ids, draw_scenarios, score


def reference_validate_airport(label: str, graph: StateGraph, policy: Policy,
                               config: Config) -> pd.DataFrame:
    """``validate_airport`` (random pairs) the way it was computed before."""
    cfg = config.validate
    net = graph.net
    scenarios = draw_scenarios(graph, label, cfg.scenarios, cfg.seed, policy.slots_for(graph),
                               cfg.destination_pool)
    pairs = scenarios.pairs
    optimal = _optimal_routes(graph, scenarios)
    agent = _agent_routes(graph, policy, scenarios, label=label, greedy=cfg.greedy,
                          alpha=cfg.step_limit_alpha, seed=cfg.seed)
    frame = pd.concat([_pair_columns(label, net, pairs), optimal, agent], axis=1)
    frame = pd.concat([frame, _plain_routes(graph, pairs)], axis=1)
    frame["agent_segment_ids"] = _segment_ids(net, frame["agent_states"])
    frame["optimal_segment_ids"] = _segment_ids(net, frame["optimal_states"])
    return score(frame)


def _optimal_routes(graph: StateGraph, scenarios: Scenarios) -> pd.DataFrame:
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


def _agent_routes(graph: StateGraph, policy: Policy, scenarios: Scenarios, *, label: str,
                  greedy: bool, alpha: float, seed: int) -> pd.DataFrame:
    ctg = scenarios.ctg.astype(np.float32)
    tables = build_tables([(label, graph)], policy.slots_for(graph),
                          destinations=[scenarios.destinations], departures_per_destination=0,
                          ctg_fn=lambda _graph, _dest: ctg)
    raw = rollout(policy, tables, scenarios.pairs, greedy=greedy, alpha=alpha, seed=seed,
                  label=label)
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


def _plain_routes(graph: StateGraph, pairs: np.ndarray) -> pd.DataFrame:
    """Shortest paths by length from one Dijkstra per origin, priced one by one."""
    net = graph.net
    g = nx.Graph()
    g.add_nodes_from(range(net.n_nodes))
    for k in np.argsort(-net.length_m, kind="stable"):  # longest first: the shortest wins
        u, v = int(net.seg_u[k]), int(net.seg_v[k])
        if u != v:
            g.add_edge(u, v, length_m=float(net.length_m[k]), segment=int(k))
    edges = list(g.edges(data="segment"))
    u = np.array([e[0] for e in edges], np.int64)
    v = np.array([e[1] for e in edges], np.int64)
    seg = np.array([e[2] for e in edges], np.int64)
    n = net.n_nodes
    adj = csr_matrix((np.concatenate([net.length_m[seg], net.length_m[seg]]),
                      (np.concatenate([u, v]), np.concatenate([v, u]))), shape=(n, n))
    seg_of = dict(zip(zip(u.tolist(), v.tolist(), strict=True), seg.tolist(), strict=True))
    seg_of.update(zip(zip(v.tolist(), u.tolist(), strict=True), seg.tolist(), strict=True))
    origins = np.unique(pairs[:, 0])
    _, pred = dijkstra(adj, directed=False, indices=origins, return_predecessors=True)
    pred = np.atleast_2d(pred)
    row_of = {int(o): i for i, o in enumerate(origins)}
    limit = graph.params.max_turn_deg
    rows = []
    for o, d in pairs.tolist():
        p = pred[row_of[o]]
        if o == d or p[d] < 0:
            rows.append({"n_plain": 0, "cost_plain_s": math.inf, "length_plain_m": math.inf,
                         "taxi_time_plain_s": math.inf, "max_turn_plain_deg": math.nan,
                         "sharp_turns_plain": 0, "sharp_turn_plain": False})
            continue
        path = [d]
        while path[-1] != o:
            path.append(int(p[path[-1]]))
        path.reverse()
        states = []
        for a, b in zip(path, path[1:], strict=False):
            k = seg_of[(a, b)]
            states.append(2 * k + (0 if net.seg_u[k] == a else 1))
        route = make_route(graph, states, allow_forbidden=True)
        turns = int(np.sum((route.theta_deg[1:] > limit + 1e-9) & route.turn_limited[1:]))
        rows.append({"n_plain": route.n_nodes, "cost_plain_s": route.cost_s,
                     "length_plain_m": route.length_m, "taxi_time_plain_s": route.taxi_time_s,
                     "max_turn_plain_deg": float(route.theta_deg[1:].max(initial=0.0)),
                     "sharp_turns_plain": turns, "sharp_turn_plain": turns > 0})
    return pd.DataFrame(rows)
