"""The traffic env's fast paths against the env as it was (traffic_env_before.py, frozen).

Training (``observe_all``) must see bit-identical observations, masks and rewards; flying
(``skip_forced``: forced decisions taken inside the env, only the decisions with a choice
observed, predicted paths made when read, a committed chain's legs moved one aircraft at
a time) must fly the same legs, at the same times, and show the policy the same
observation at every decision with a choice. Both envs are stepped side by side on
seeded scenarios with several aircraft, the shield off and on.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.config import NoiseConfig, SimulateConfig, TrafficConfig
from pipeline.router import RouteTable
from pipeline.traffic import traffic_env as new
from pipeline.traffic.experiment import Traffic, draw_traffic
from pipeline.traffic.multi_env import AGENTS
from pipeline.traffic.operations import ARRIVAL, DEPARTURE, NONE
from pipeline.traffic.traffic_train import TrafficActor, fly
from pipeline.traffic.zones import ConflictZones
from tests.pipeline.traffic import traffic_env_before as old
from tests.pipeline.traffic.test_shield_review import mid_grid
from tests.pipeline.traffic.test_traffic_env import N_MAX, Best, _dense, _graph

FIELDS = ("observation", "action_mask", "global_obs", "deciding", "episode_reward", "done",
          "terminated", "truncated")


@pytest.fixture(autouse=True)
def _one_thread():
    from pipeline.rl.policy import one_thread

    with one_thread():
        yield


def _worlds(graph, traffic: Traffic, sim: SimulateConfig, noise: NoiseConfig):
    zones = ConflictZones.build(graph, sim.separation_m)
    out = []
    for mod in (new, old):
        world = mod.World.build("FAST", graph, zones, traffic.destination.ravel(),
                                traffic.refs, sim, N_MAX)
        pool = mod.Pool.of(traffic, graph.net.n_segments, noise.start_delay_mean_s,
                           noise.speed_deviation, noise.seed)
        out.append((world, pool))
    return out


def _grid_case(seed: int) -> tuple:
    graph = mid_grid()
    sim = SimulateConfig(pairs="random", horizon_s=240.0)
    traffic = draw_traffic(RouteTable(graph), 12, 3, sim, seed=seed)
    return graph, traffic, sim, NoiseConfig(start_delay_mean_s=20.0, speed_deviation=0.15,
                                            seed=seed)


def _runway_case(seed: int) -> tuple:
    # runway W(1) - Y(11) - X(2) - E(3), its exit X to the junction J(4), a crossing
    # N(9) - Q(12) - Y - Z(10), a gate G(8) south of W: arrivals from X, departures to W
    nodes = {1: (-1500.0, 0.0), 11: (-700.0, 0.0), 2: (0.0, 0.0), 3: (1500.0, 0.0),
             4: (0.0, -200.0), 5: (0.0, -600.0), 6: (-200.0, -200.0), 7: (400.0, -200.0),
             9: (-700.0, 400.0), 12: (-700.0, 100.0), 10: (-700.0, -400.0),
             8: (-1500.0, -150.0)}
    graph = _graph(nodes, [(1, 11), (11, 2), (2, 3), (2, 4), (4, 5), (6, 4), (4, 7), (9, 12),
                           (12, 11), (11, 10), (8, 1)], runway=(0, 1, 2))
    rng = np.random.default_rng(seed)
    flights = [(5, 1, DEPARTURE), (2, 6, ARRIVAL), (7, 1, DEPARTURE), (2, 5, ARRIVAL),
               (9, 10, NONE), (10, 9, NONE), (2, 7, ARRIVAL)]
    o = np.array([[_dense(graph, a) for a, _, _ in flights]] * 2)
    d = np.array([[_dense(graph, b) for _, b, _ in flights]] * 2)
    t = np.sort(rng.uniform(0.0, 160.0, (2, len(flights))), axis=1)
    role = np.array([[r for _, _, r in flights]] * 2, np.int8)
    traffic = Traffic(o, d, t, role, np.zeros_like(o), ("09/27",), ("09/27",))
    sim = SimulateConfig(pairs="random", horizon_s=200.0)
    return graph, traffic, sim, NoiseConfig(start_delay_mean_s=15.0, speed_deviation=0.1,
                                            seed=seed)


MAX_TAXI_S = 300.0  # some aircraft are cut (their claims released)


def _case(name: str, seed: int) -> tuple:
    return _grid_case(seed) if name == "grid" else _runway_case(seed)


def _actor(seed: int) -> TrafficActor:
    """An untrained traffic actor whose go, slow and hold heads are random (it holds and
    slows, so that flights have choices the shield does not force)."""
    torch.manual_seed(seed)
    actor = TrafficActor(Best(), N_MAX, 16)
    for head in (actor.slot, actor.hold):
        torch.nn.init.normal_(head[-1].weight, std=2.0)
    return actor.eval()


@pytest.mark.parametrize(("name", "seed", "shield"), [("grid", 0, "off"), ("grid", 0, "book"),
                                                     ("runway", 2, "book")])
def test_training_steps_are_bit_identical_to_the_reference_env(name, seed, shield) -> None:
    """observe_all (training): every output of every step equals the reference env's,
    under the same seeded random actions (go, slow and hold)."""
    graph, traffic, sim, noise = _case(name, seed)
    (w_new, p_new), (w_old, p_old) = _worlds(graph, traffic, sim, noise)
    cfg = TrafficConfig(shield=shield, max_taxi_s=MAX_TAXI_S)
    envs = [new.TrafficEnv(w_new, [p_new], cfg, 2, seed=seed),
            old.TrafficEnv(w_old, [p_old], cfg, 2, seed=seed)]
    tds = [env.reset() for env in envs]
    gen = torch.Generator().manual_seed(seed)
    steps = 0
    while not bool(tds[1]["done"].all()) and steps < 2000:
        for field in FIELDS:
            assert torch.equal(tds[0][AGENTS, field], tds[1][AGENTS, field]), (steps, field)
        mask = tds[1][AGENTS, "action_mask"]
        flat = torch.multinomial(mask.reshape(-1, mask.shape[-1]).float(), 1, generator=gen)
        action = flat.reshape(mask.shape[:-1])
        tds = [env.step(td.set((AGENTS, "action"), action))["next"]
               for env, td in zip(envs, tds, strict=True)]
        assert torch.equal(tds[0][AGENTS, "reward"], tds[1][AGENTS, "reward"]), steps
        steps += 1
    assert bool(tds[0]["done"].all()) and bool(tds[1]["done"].all())
    assert steps > 20
    for name_ in ("encounters", "stops", "decisions", "choices", "deadlocked"):
        assert torch.equal(getattr(envs[0], name_), getattr(envs[1], name_)), name_


def _choices(env, actor) -> tuple[dict, int]:
    """Fly greedily (as traffic_train.fly); the observation at every decision with a
    choice, keyed by (episode, aircraft, its decision count), and the policy's calls."""
    seen, calls = {}, 0
    with torch.no_grad():
        env.start_samples(torch.ones(env.batch_size[0], dtype=torch.bool),
                          torch.arange(env.batch_size[0]))
        td = env._out(None)
        while not bool(td["done"].all()):
            obs, mask = td[AGENTS, "observation"], td[AGENTS, "action_mask"]
            for e, i in torch.nonzero(mask.sum(-1) > 1).tolist():
                seen[(e, i, int(env.decisions[e, i]))] = obs[e, i].clone()
            logits = actor(obs).masked_fill(~mask, float("-inf"))
            td = env.step(td.set((AGENTS, "action"), logits.argmax(-1)))["next"]
            calls += 1
    return seen, calls


@pytest.mark.parametrize(("name", "seed", "shield"), [
    ("grid", 0, "stretch"), ("grid", 0, "chain"), ("grid", 0, "book"), ("runway", 2, "off"),
    ("runway", 2, "book")])
def test_flying_skips_forced_decisions_and_flies_the_same(name, seed, shield) -> None:
    """skip_forced (flying): the same legs, waits and speed factors, the same counters, and
    bit-identical observations at every decision with a choice, with fewer policy calls
    (the forced decisions are taken inside the env); traffic_train.fly flies so, also
    without the env's own separation check (count_losses=False: no encounter counted)."""
    graph, traffic, sim, noise = _case(name, seed)
    (w_new, p_new), (w_old, p_old) = _worlds(graph, traffic, sim, noise)
    cfg = TrafficConfig(shield=shield, max_taxi_s=MAX_TAXI_S)
    actor = _actor(seed)
    n = traffic.n_samples
    fast = new.TrafficEnv(w_new, [p_new], cfg, n, record=True, observe_all=False,
                          skip_forced=True)
    slow = old.TrafficEnv(w_old, [p_old], cfg, n, record=True, observe_all=False)
    seen_fast, calls_fast = _choices(fast, actor)
    seen_slow, calls_slow = _choices(slow, actor)
    assert seen_fast.keys() == seen_slow.keys()
    assert len(seen_slow) > 5
    for key, obs in seen_slow.items():
        assert torch.equal(seen_fast[key], obs), key
    flown, env, _ = fly(actor, w_new, p_new, cfg, np.arange(n), count_losses=False)
    assert env.skip_forced and int(env.encounters.sum()) == 0
    for e in range(n):
        a, b, c = fast.trajectories(e, e), slow.trajectories(e, e), flown[e]
        for field in ("state", "wait_s", "speed_m_s", "t_enter", "t_exit", "destination",
                      "n_legs"):
            want = np.asarray(getattr(b, field))
            assert np.array_equal(np.asarray(getattr(a, field)), want, equal_nan=True), field
            assert np.array_equal(np.asarray(getattr(c, field)), want, equal_nan=True), field
    for name_ in ("stops", "decisions", "choices", "deadlocked", "terminated", "truncated",
                  "clock", "arrived_at", "last_t", "leg_state", "leg_wait", "leg_factor",
                  "n_legs", "state", "speed", "held", "occ_lo", "occ_hi"):
        want = getattr(slow, name_).numpy()
        assert np.array_equal(getattr(fast, name_).numpy(), want, equal_nan=True), name_
        assert np.array_equal(getattr(env, name_).numpy(), want, equal_nan=True), name_
    assert int(slow.decisions.sum()) >= calls_slow >= calls_fast
    if shield != "off":  # inside a committed stretch every decision is forced
        assert calls_fast < calls_slow
