"""Validated configuration: YAML files and ``--set`` overrides into typed models.

One section per stage, in the order the data flows. Every model forbids
unknown keys, so a typo (``optim.lerning_rate``) fails loudly with the file,
the key path and the allowed keys.

>>> cfg = load_config(overrides=["route.max_turn_deg=75"])
>>> cfg.route.max_turn_deg
75.0
"""

from __future__ import annotations

import difflib
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar, Literal, TypeVar

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from pipeline.errors import ConfigError
from pipeline.paths import check_input_file, utf8_problem

ModelT = TypeVar("ModelT", bound=BaseModel)


class Section(BaseModel):
    """Base of every config section: unknown keys are errors, values are frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class FetchOsmConfig(Section):
    """``fetch-osm``: where OSM data comes from."""

    endpoint: str = Field("https://overpass-api.de/api/interpreter",
                          description="Overpass API URL.")
    timeout_s: float = Field(180.0, gt=0, description="Per-request timeout (socket and server).")
    retries: int = Field(4, ge=0, le=20, description="Retries on 429, 5xx and timeouts.")
    backoff_s: float = Field(2.0, ge=0, description="First retry delay; doubles each retry.")
    mirror: str | None = Field(None, description="Folder with <ICAO>.osm files read instead.")


class BuildGraphConfig(Section):
    """``build-graph``: movement network, repairs and the junction graph."""

    include_runways: bool = Field(True, description="Keep aeroway=runway ways in the network.")
    connect_crossings: bool = Field(
        False, description="Connect runway/taxiway crossings that share no OSM node."
    )
    keep_components: str = Field(
        "largest", pattern="^(largest|all)$", description="Which connected components to keep."
    )
    duplicate_tolerance_m: float = Field(
        0.05, ge=0, le=5, description="Nodes closer than this are merged as duplicates."
    )
    snap_max_m: float = Field(
        250.0, gt=0, description="Stands/gates farther than this from the network are dropped."
    )


class AnnotateSegmentsConfig(Section):
    """``annotate-segments``: speed limits and the turning-segment rule."""

    taxiway_speed_kt: float = Field(30.0, gt=0, description="Speed limit on taxiways.")
    taxilane_speed_kt: float = Field(15.0, gt=0, description="Speed limit on taxilanes.")
    runway_speed_kt: float = Field(30.0, gt=0, description="Taxi speed limit on runways.")
    stand_speed_kt: float = Field(
        5.0, gt=0, description="Speed limit on stand segments (parking_position, stand_link)."
    )
    turning_curvature_deg: float = Field(
        30.0, ge=0, le=360, description="A segment curving more than this is a turning segment."
    )


class RouteConfig(Section):
    """Cost model of the optimal router (docs/design.md §4)."""

    max_turn_deg: float = Field(90.0, gt=0, le=180, description="Largest allowed heading change.")
    turn_threshold_deg: float = Field(
        30.0, ge=0, le=180, description="Above this heading change or curvature: turn speed."
    )
    straight_speed_kt: float = Field(30.0, gt=0, le=100, description="Speed on straight segments.")
    turn_speed_kt: float = Field(10.0, gt=0, le=100, description="Speed on turning segments.")
    turn_penalty_s_per_deg: float = Field(
        0.1, ge=0, le=10, description="Seconds of cost per degree of heading change."
    )
    free_turns_at_stands: bool = Field(
        True, description="Pushback off a stand and the turn onto it ignore max_turn_deg "
        "(apron manoeuvres; their heading change is still priced)."
    )
    runway_backtrack: Literal["forbid", "penalize", "allow"] = Field(
        "forbid", description="Taxiing along a runway (two runway segments in a row, or one "
        "longer than runway_crossing_max_m): forbid, penalize (runway_backtrack_s_per_m) or "
        "allow (for airports without a parallel taxiway)."
    )
    runway_backtrack_s_per_m: float = Field(
        0.5, ge=0, le=100, description="penalize: seconds of cost per metre taxied along a "
        "runway."
    )
    runway_crossing_max_m: float = Field(
        100.0, ge=0, le=1000, description="A single runway segment at most this long between "
        "two taxiways is a crossing link (the runway is crossed, not taxied along)."
    )
    lineup_max_from_threshold_m: float = Field(
        600.0, ge=0, le=5000, description="A departure lines up at a runway entry at most this "
        "far from the threshold of its designator."
    )
    closed: list[str] = Field(
        [], description="Taxiway (or runway) refs closed to traffic: no segment of these refs "
        "is driven (`route --avoid` adds to it)."
    )
    oneway: dict[str, Literal["forward", "backward"]] = Field(
        {}, description="One-way overrides by ref: forward (only in the direction its OSM way "
        "is drawn, as oneway=yes) or backward (as oneway=-1); replaces the OSM oneway tag."
    )

    # section_dict leaves these out while empty (their default), so that records made before
    # they existed (fingerprints, cached route tables, policy signatures) still match
    omit_when_default: ClassVar[tuple[str, ...]] = ("closed", "oneway")


# --- train (issue 4): one section per component, in build order (env, model, collector,
# loss, optim, curriculum, train), like TorchRL's sota-implementations/ppo YAML. ---

class EnvConfig(Section):
    """``train``: the single-aircraft taxi environment (docs/design.md §5)."""

    airports: list[str] = Field(
        ["LFPO"], min_length=1,
        description="ICAO labels of the graphs to train on (latest annotate-segments each).")
    n_max: int = Field(5, ge=2, le=16, description="Candidate slots per step (paper: 5).")
    obs_power: float = Field(
        1.0, ge=1, le=100, description="Observation sharpening: obs = (ctg(a) / q_i) ** power "
                                       "(1: the plain ratio; optimal slots stay 1.0).")
    masked: bool = Field(
        False, description="Mask invalid slots (MaskedCategorical); false = paper mode (-5).")
    oversize: Literal["error", "drop"] = Field(
        "error", description="A node with more than n_max candidates: error, or drop its "
                             "segments (its stands become unreachable; logged).")
    num_aircraft: int = Field(1024, ge=1, le=65536,
                              description="Aircraft stepped together (batch size of the env).")
    destinations_per_airport: int = Field(
        1024, ge=1, description="Destinations sampled per airport (cost-to-go rows kept).")
    departures_per_destination: int = Field(
        64, ge=1, description="Training departures drawn per destination (the pair pool).")
    reward_optimal: float = Field(-0.5, description="Reward for the optimal slot (Table 1).")
    reward_viable: float = Field(-1.0, description="Reward for a viable sub-optimal slot.")
    reward_worst: float = Field(-1.5, description="Reward for the worst of >= 2 viable slots.")
    reward_invalid: float = Field(-5.0, description="Reward for an invalid slot (paper mode).")


class ModelConfig(Section):
    """``train``: actor and critic networks (docs/design.md §6)."""

    kind: Literal["paper_mlp", "candidate_scorer"] = Field(
        "paper_mlp", description="paper_mlp: n_max-hidden-n_max MLP; candidate_scorer: one "
                                 "MLP per slot (permutation-equivariant).")
    hidden: int = Field(15, ge=1, le=1024, description="Hidden units of each network.")
    shuffle_slots: bool = Field(
        False, description="Training augmentation for paper_mlp: the actor sees the slots in a "
                           "random order each step (mapped back); greedy use is unshuffled.")


class CollectorConfig(Section):
    """``train``: TorchRL Collector budget."""

    frames_per_batch: int = Field(12000, ge=1, description="Aircraft-steps per PPO update.")
    total_frames: int = Field(600_000, ge=1, description="Aircraft-steps in the whole run.")


class LossConfig(Section):
    """``train``: GAE and ClipPPOLoss."""

    gamma: float = Field(0.99, ge=0, le=1, description="Discount factor (0: myopic).")
    lmbda: float = Field(0.95, ge=0, le=1, description="GAE lambda.")
    clip_epsilon: float = Field(0.2, gt=0, le=1, description="PPO ratio clip.")
    entropy_coef: float = Field(0.01, ge=0, description="Entropy bonus coefficient.")
    critic_coef: float = Field(0.5, ge=0, description="Critic loss coefficient.")
    critic_loss: Literal["l2", "smooth_l1"] = Field("smooth_l1",
                                                    description="Critic loss type.")
    normalize_advantage: bool = Field(True, description="Standardise advantages per minibatch.")
    ppo_epochs: int = Field(4, ge=1, le=100, description="Passes over each batch.")
    mini_batch_size: int = Field(6000, ge=1,
                                 description="Minibatch (sampled without replacement).")


class OptimConfig(Section):
    """``train``: Adam optimiser."""

    lr_actor: float = Field(4e-5, gt=0, le=1, description="Actor learning rate (paper 4e-5).")
    lr_critic: float = Field(4e-5, gt=0, le=1, description="Critic learning rate (paper 4e-5).")
    max_grad_norm: float = Field(0.5, gt=0, description="Gradient norm clip.")
    anneal_lr: bool = Field(False, description="Decay learning rates linearly to 0.")


class CurriculumConfig(Section):
    """``train``: the difficulty coefficient alpha (episode limit = ceil(alpha * SP_nodes))."""

    kind: Literal["linear", "exponential", "performance", "constant"] = Field(
        "performance", description="Schedule by frames (linear, exponential), on success "
                                   "rate (performance), or fixed at alpha_start.")
    alpha_start: float = Field(10.0, ge=1, description="Alpha at the start (paper: 10).")
    alpha_end: float = Field(1.0, ge=1, description="Alpha at the end (paper: 1).")
    decay_frames: int = Field(300_000, ge=1,
                              description="Schedules: frames to go from start to end.")
    window: int = Field(500, ge=1, description="Performance: finished episodes in the window.")
    threshold: float = Field(0.95, gt=0, le=1,
                             description="Performance: success rate that lowers alpha.")
    factor: float = Field(0.7, gt=0, lt=1,
                          description="Performance: alpha <- max(end, alpha * factor).")

    @model_validator(mode="after")
    def _alpha_decreases(self) -> CurriculumConfig:
        if self.kind != "constant" and self.alpha_start < self.alpha_end:
            raise ValueError(f"alpha_start {self.alpha_start:g} < alpha_end {self.alpha_end:g}: "
                             "alpha decreases from start to end; swap them, or use "
                             "kind: constant")
        return self


class TrainConfig(Section):
    """``train``: seeds, evaluation, early stop and checkpoints."""

    seed: int = Field(0, ge=0, description="Seed of torch, numpy and the env's scenario draws.")
    task: Literal["single", "traffic"] = Field(
        "single", description="single: the single-aircraft taxi agent; traffic: continue "
        "traffic.policy as a traffic-aware agent (go / slow / hold, the traffic section).")
    torch_threads: int = Field(1, ge=1, le=64, description="torch.set_num_threads (determinism).")
    eval_interval_frames: int = Field(
        60_000, ge=0, description="Greedy evaluation every this many frames (0: at the end).")
    eval_pairs: int = Field(400, ge=1, description="Held-back pairs per evaluation (total).")
    eval_seed: int = Field(1, ge=0, description="Seed of the held-back evaluation pairs.")
    stop_at_eval_delta: float | None = Field(
        None, gt=0, le=100, description="Stop once alpha is at its end and the eval delta mean "
                                         "reaches this (%; null: never).")
    checkpoint_interval_batches: int = Field(10, ge=1,
                                             description="Save a checkpoint every N batches.")


class NoiseConfig(Section):
    """``simulate.noise``: execution noise, drawn per (seed, sample, aircraft) (docs/noise.md)."""

    start_delay_mean_s: float = Field(
        0.0, ge=0, description="Mean of the exponential pushback/start delay added to every "
        "aircraft's start; 0: none.")
    speed_deviation: float = Field(
        0.0, ge=0, lt=1, description="Each segment's speed is multiplied by U(1 - d, 1 + d), "
        "one factor per (aircraft, segment) whatever the route; 0: none.")
    seed: int = Field(0, ge=0, description="Seed of the noise draws (independent of "
                      "simulate.seed, so one traffic can be flown under several noises).")


class SimulateConfig(Section):
    """``simulate``: many aircraft in time, conflict detection and the reservation baseline."""

    n_aircraft: int = Field(5, ge=1, le=10_000, description="Aircraft per traffic sample.")
    horizon_s: float = Field(
        3600.0, ge=0, description="Schedule window: start times are drawn uniformly in "
        "[0, horizon_s); 0 starts every aircraft at t = 0 (the study).")
    pairs: Literal["random", "operational"] = Field(
        "operational", description="operational: half departures (stand or gate to the "
        "line-up entry of a departure runway), half arrivals (a runway exit to a stand or "
        "gate), with runway occupancy; random: uniform over reachable node pairs "
        "(validation instead draws a destination pool first).")
    departure_runways: list[str] | None = Field(
        None, description="Designators departures line up on (e.g. [24]); null: "
        "segregated by length (longest for departures, next for arrivals, in pairs; one "
        "runway: both), in the direction of the first designator of each ref.")
    arrival_runways: list[str] | None = Field(
        None, description="Designators arrivals land on; null: as departure_runways' default.")
    exit_min_m: float = Field(
        1500.0, ge=0, description="An arrival vacates at an exit drawn uniformly among those "
        "at least this far from the threshold (the farthest one if none is).")
    takeoff_s: float = Field(
        40.0, ge=0, description="A departure occupies its runway this long from reaching "
        "the line-up entry (line-up and take-off roll).")
    landing_s: float = Field(
        50.0, ge=0, description="An arrival occupies its runway this long before it leaves "
        "its exit (touchdown to vacating); its scheduled start is when it leaves the exit.")
    final_approach_s: float = Field(
        60.0, ge=0, description="No line-up or crossing of a runway this long before an "
        "arrival's touchdown on it (>= takeoff_s keeps a departure clear of the landing).")
    seed: int = Field(0, ge=0, description="Seed of the traffic draws (pairs and start times).")
    separation_m: float = Field(
        60.0, gt=0, description="Ground separation (Nottingham benchmark: 60 m), straight-line "
        "distance between two aircraft anywhere on the movement area (conflict zones).")
    turn_delay_s: float = Field(
        0.0, ge=0, description="Seconds spent at a node before a turn over "
        "route.turn_threshold_deg (Nottingham uses 5); 0 keeps taxi time = cost-model time.")
    step_limit_alpha: float = Field(
        3.0, ge=1, le=100, description="A policy's aircraft stops after ceil(alpha * "
        "N_optimal) moves (as validate.step_limit_alpha); it then counts as not reached.")
    planner: Literal["fcfs", "sipp", "best_of_k", "pbs"] = Field(
        "fcfs", description="The planner simulate flies beside the shared routes: fcfs "
        "(zone reservations on the fastest routes, first come first served), sipp "
        "(safe-interval search, routes free), best_of_k (priority orders), pbs "
        "(priority-based search; past zones.pbs_time_limit_s it falls back to best_of_k).")
    samples: int = Field(200, ge=1, description="Traffic samples per size (experiment).")
    sizes: list[int] = Field([35, 70], min_length=1,
                             description="Aircraft per sample in the experiment table (per "
                             "hour with the default horizon_s).")
    methods: list[Literal["shared", "fcfs", "sipp", "best_of_k", "pbs", "fcfs_open_loop",
                          "reactive", "reactive_chain", "reactive_book", "traffic_policy",
                          "traffic_policy_noise",
                          "traffic_policy_shield", "traffic_policy_shield_noise"]] = Field(
        ["shared", "fcfs", "sipp"], min_length=1,
        description="Ways of flying each sample in the experiment table (best_of_k and pbs "
        "cost 8x and more; fcfs_open_loop, reactive[_chain|_book] and traffic_policy*_noise fly "
        "under "
        "simulate.noise; traffic_policy* need --policy a traffic policy, all four added when "
        "none is listed; *_shield: its moves through the reactive layer's claims; see "
        "docs/results.md).")
    shield: Literal["stretch", "chain", "book"] = Field(
        "chain", description="The traffic.shield of the traffic_policy_shield* rows "
        "(book: each move books its whole chain; see docs/traffic_agents.md).")
    noise: NoiseConfig = Field(NoiseConfig(), description="Execution noise (open loop and "
                               "reactive layer).")


# --- validate and report (issue 5) ---

THRESHOLD_FIGURES = ("delta_mean", "delta_min", "success_rate", "exact_match_rate",
                     "cost_ratio_mean")


class ThresholdsConfig(Section):
    """``validate``: minimums per airport (percent); null: not checked."""

    delta_mean: float | None = Field(99.0, ge=0, le=100,
                                     description="Minimum mean success coefficient (%).")
    delta_min: float | None = Field(None, ge=0, le=100,
                                    description="Minimum success coefficient of any scenario.")
    success_rate: float | None = Field(99.0, ge=0, le=100,
                                       description="Minimum share of scenarios reached (%).")
    exact_match_rate: float | None = Field(
        None, ge=0, le=100, description="Minimum share of routes as cheap as the optimum (%).")
    cost_ratio_mean: float | None = Field(
        98.0, ge=0, le=100, description="Minimum mean of 100 * optimal cost / agent cost.")


class ValidateConfig(Section):
    """``validate``: seeded scenarios against the optimal router, and the CI thresholds."""

    scenarios: int = Field(400, ge=1, le=1_000_000,
                           description="Scenarios (departure, destination) per airport.")
    seed: int = Field(2024, ge=0,
                      description="Seed of the scenario draws (and of sampled actions).")
    destination_pool: int | None = Field(
        100, ge=1, description="Distinct destinations the scenarios share, drawn first (like "
        "the RL sampler's pool; bounds the tables the rollout builds); null: one per scenario.")
    greedy: bool = Field(True, description="Greedy actions (arg-max); false: sampled.")
    step_limit_alpha: float = Field(
        3.0, ge=1, le=100, description="An episode fails after ceil(alpha * N_optimal) steps.")
    pairs: Literal["random", "operational"] = Field(
        "random", description="Scenarios: random reachable node pairs, or operational ones "
        "(stand/gate to a runway entry, runway exit to stand/gate; pipeline/operational.py).")
    departure_share: float = Field(
        0.5, ge=0, le=1, description="operational: the share of departures (the rest arrive).")
    thresholds: ThresholdsConfig = Field(ThresholdsConfig(),
                                         description="Minimums every airport must meet.")
    airport_thresholds: dict[str, dict[str, float | None]] = Field(
        {"LFPO": {"delta_mean": 99.5}},
        description="Per-ICAO overrides of some thresholds (e.g. the training airport).")

    @field_validator("airport_thresholds")
    @classmethod
    def _known_figures(cls, value: dict[str, dict[str, float | None]]
                       ) -> dict[str, dict[str, float | None]]:
        for icao, figures in value.items():
            unknown = sorted(set(figures) - set(THRESHOLD_FIGURES))
            if unknown:
                raise ValueError(f"{icao}: unknown figure(s) {unknown}; allowed: "
                                 f"{', '.join(THRESHOLD_FIGURES)}")
            for name, minimum in figures.items():  # percentages, as in ThresholdsConfig
                if minimum is not None and not 0 <= minimum <= 100:
                    raise ValueError(f"{icao}.{name} = {minimum:g}: expected a percentage in "
                                     "[0, 100] (or null: not checked)")
        return {k.upper(): v for k, v in value.items()}

    def minimums(self, airport: str) -> dict[str, float | None]:
        """Thresholds of one airport: the defaults with its overrides applied."""
        merged = self.thresholds.model_dump()
        merged.update(self.airport_thresholds.get(airport.upper(), {}))
        return merged


class ExecutionConfig(Section):
    """``execution``: where fan-out work runs (validate airports, experiment samples, seeds).

    Not part of any artifact's fingerprint: the local and the Ray engine write the same
    artifacts (same ids, same tables) from the same config and inputs.
    """

    engine: Literal["local", "ray"] = Field(
        "local", description="local: one process, in order (no Ray needed); ray: one task per "
        "airport / sample chunk / seed (`pip install -e '.[ray]'`).")
    address: str | None = Field(
        None, description="Ray only. null: start a local Ray on this machine; \"auto\": join "
        "the cluster this machine belongs to; \"ray://HOST:10001\": a Ray client address.")
    num_cpus: int | None = Field(None, ge=1, le=100_000,
                                 description="CPUs of a local Ray (null: all of this machine).")
    max_retries: int = Field(1, ge=0, le=10, description="Ray only: retries of a task whose "
                             "worker died (a task that raised is never retried).")
    chunk_samples: int = Field(
        25, ge=1, description="Traffic samples per experiment task, on either engine (the "
        "table's floats may differ in their last bits with another value, not by engine).")
    fetch_interval_s: float = Field(
        1.0, ge=0, description="fetch-osm --airports: seconds between two Overpass requests "
        "(one request at a time per endpoint; mirrors and files are not throttled).")


class ReportConfig(Section):
    """``report``: figures and the taxi fuel / CO2 estimate."""

    route_maps: int = Field(4, ge=0, le=50,
                            description="Scenarios drawn as route maps (worst delta first).")
    fuel_flow_kg_s_per_engine: float = Field(
        0.10, gt=0, le=5, description="Idle (7 % thrust) fuel flow per engine; default: ICAO "
        "Engine Emissions Databank, CFM56-5B (A320 class), about 0.1 kg/s.")
    engines: int = Field(2, ge=1, le=8, description="Engines running while taxiing.")
    co2_kg_per_kg_fuel: float = Field(3.16, gt=0, le=10,
                                      description="CO2 per kg of jet fuel burnt (ICAO: 3.16).")
    aircraft: str = Field("A320-class, 2 x CFM56-5B",
                          description="Aircraft the fuel figures stand for (shown in the report).")
    dpi: int = Field(110, ge=50, le=400, description="Resolution of the PNG figures.")


# The section is called `validate` like its command; pydantic warns that the name shadows
# the deprecated BaseModel.validate classmethod, which airground never calls.
warnings.filterwarnings("ignore", message='Field name "validate" in "Config" shadows',
                        category=UserWarning)

class MultiConfig(Section):
    """``multi``: continue a single-aircraft policy's PPO in the multi-aircraft env (the study).

    PPO itself reads the ``loss``, ``optim``, ``env`` (rewards, masked) and
    ``train`` (seed, eval) sections; ``collector.frames_per_batch`` sets the
    aircraft-steps per update.
    """

    policy: str = Field("latest", description="Single-aircraft train artifact to start from.")
    n_agents: int = Field(5, ge=1, le=1024, description="Aircraft per episode (study: 5).")
    num_envs: int = Field(64, ge=1, le=65536, description="Episodes stepped together.")
    total_frames: int = Field(120_000, ge=1,
                              description="Aircraft-steps of continued training (done "
                                          "aircraft waiting for the others included).")
    alpha: float = Field(1.0, ge=1, description="Difficulty coefficient (step budget "
                                                "ceil(alpha * SP_nodes) per aircraft).")
    other_airport: bool = Field(
        False, description="Continue a policy on a graph of an airport it was not trained "
        "on (refused by default: latest may be another airport's graph).")


class TrafficStage(Section):
    """One stage of the traffic curriculum: density and noise, for some frames."""

    frames: int = Field(50_000, ge=1, description="Aircraft-steps spent at this stage.")
    per_hour: float = Field(40.0, gt=0, le=1000, description="Movements per hour (an "
                            "episode's n_agents start times are spread over "
                            "n_agents * 3600 / per_hour seconds).")
    start_delay_mean_s: float = Field(0.0, ge=0, description="Execution noise: mean start "
                                      "delay (simulate.noise.start_delay_mean_s).")
    speed_deviation: float = Field(0.0, ge=0, lt=1, description="Execution noise: speed "
                                   "factor U(1 - d, 1 + d) per segment.")


class TargetTimeConfig(Section):
    """``traffic.target``: a target time at the destination (the study's "time of arrival
    at a destination node"; for a departure, its target take-off time at the line-up).

    Aircraft of ``roles`` get ``target = scheduled + free-flow taxi + U(slack_s)``, drawn
    per (seed, sample, aircraft) so that every method meets the same targets. The agent
    sees whether it has one and its spare time; arriving more than ``tolerance_s`` early
    or late costs ``reward_per_min`` per minute outside (paid as it grows); time at the
    gate before its last on-time off-block is not charged (holding there is what the
    target asks).
    See docs/traffic_agents.md.
    """

    enabled: bool = Field(False, description="Give aircraft a target time (changes the "
                          "observation: two more own features).")
    roles: Literal["departures", "all"] = Field(
        "departures", description="departures: target take-off times only; all: also the "
        "arrivals' in-block times (and every aircraft of traffic without roles).")
    slack_s: tuple[float, float] = Field(
        (0.0, 300.0), description="Spare seconds beyond the free-flow taxi, uniform in "
        "[low, high].")
    tolerance_s: float = Field(60.0, ge=0, description="No penalty within this many "
                               "seconds of the target.")
    reward_per_min: float = Field(2.0, ge=0, description="Penalty per minute early or late "
                                  "beyond the tolerance, paid as the arrival it would make "
                                  "unimpeded from each step moves away from the target.")
    seed: int = Field(0, ge=0, description="Seed of the slack draws.")

    @model_validator(mode="after")
    def _slack_order(self) -> TargetTimeConfig:
        lo, hi = self.slack_s
        if not 0 <= lo <= hi:
            raise ValueError(f"traffic.target.slack_s is {list(self.slack_s)}; give "
                             "[low, high] with 0 <= low <= high.")
        return self


class TrafficConfig(Section):
    """``traffic``: traffic-aware agents (issue 11): go / slow / hold, traffic in the view.

    ``airground train configs/traffic.yaml`` continues the single-aircraft policy
    ``traffic.policy`` in :class:`pipeline.traffic.traffic_env.TrafficEnv` with
    multi-agent PPO (shared parameters; ``critic: ippo`` per aircraft, ``mappo``
    centralised). PPO reads ``loss``, ``optim`` and ``train.seed``;
    ``collector.frames_per_batch`` sets the aircraft-steps per update.
    """

    policy: str = Field("latest", description="Single-aircraft train artifact to continue.")
    n_agents: int = Field(8, ge=1, le=256, description="Aircraft per episode.")
    num_envs: int = Field(32, ge=1, le=4096, description="Episodes stepped together.")
    hold_s: float = Field(5.0, gt=0, le=120, description="Seconds of one hold action.")
    slow_fraction: float = Field(0.5, gt=0, lt=1, description="Speed of the slow action as "
                                 "a fraction of the cost model's.")
    horizon_s: list[float] = Field(
        [0.0, 2.5, 5.0, 7.5, 10.0, 12.5, 15.0, 17.5, 20.0, 22.5, 25.0, 27.5, 30.0, 35.0, 40.0,
         45.0, 50.0, 55.0, 60.0, 75.0, 90.0, 105.0, 120.0], min_length=1,
        description="Look-ahead times of the traffic features (own and others' predicted "
        "positions; up to 15 s counts as near).")
    runway_lookahead_s: float = Field(
        30.0, ge=0, description="A move into a runway's blocked area is masked while the runway "
        "is occupied (take-off roll, landing window) within its drive time plus this.")
    max_taxi_s: float = Field(1800.0, gt=0, description="An aircraft not arrived this many "
                              "seconds after it was ready is truncated.")
    pool_samples: int = Field(128, ge=1, description="Traffic samples drawn per stage.")
    shield: Literal["off", "stretch", "chain", "book"] = Field(
        "off", description="Filter the agent's moves with the reactive layer's claims: at a "
        "waiting point a move is allowed only when the stretch to the next one is free "
        "(chain: or that driven on through the next waiting points; the longest free one "
        "is committed; book: a move at go speed books its whole chain to the destination "
        "from the earliest time it is free, the aircraft holding until then), and the "
        "agent then drives it (see docs/traffic_agents.md).")
    critic: Literal["ippo", "mappo"] = Field(
        "ippo", description="ippo: the value sees the aircraft's own observation; mappo: "
        "also the episode's (mean of every aircraft's own features).")
    reward_time_per_min: float = Field(1.0, ge=0, description="Penalty per minute an aircraft "
                                       "is ready and not arrived, less its cost-to-go gain.")
    reward_loss: float = Field(10.0, ge=0, description="Penalty per loss of separation "
                               "(each aircraft of the pair, when it starts).")
    reward_stop: float = Field(0.1, ge=0, description="Penalty per stop (a hold en route "
                               "after moving).")
    reward_arrival: float = Field(1.0, description="Reward on arrival.")
    stages: list[TrafficStage] = Field(
        default_factory=lambda: [TrafficStage(frames=60_000, per_hour=30.0),
                                 TrafficStage(frames=60_000, per_hour=60.0),
                                 TrafficStage(frames=80_000, per_hour=70.0,
                                              start_delay_mean_s=30.0, speed_deviation=0.1)],
        min_length=1, description="Curriculum over traffic density and noise, in order.")
    eval_samples: int = Field(16, ge=1, description="Held-out samples of the last stage "
                              "flown greedily at the end of training.")
    other_airport: bool = Field(False, description="Continue a policy trained at another "
                                "airport (refused by default).")
    target: TargetTimeConfig = Field(default_factory=TargetTimeConfig,
                                     description="Target times at the destination.")

    # section_dict leaves it out while default: the records of trainings before it match
    omit_when_default: ClassVar[tuple[str, ...]] = ("target",)


# --- interop (issue 13): TorchRL loggers for train, traffic-style tracks for simulate ---

class LoggerConfig(Section):
    """``logger``: where ``train`` also logs each batch's metrics (besides curves.parquet).

    Through ``torchrl.record.loggers.get_logger``; not part of the policy's
    fingerprint (logging does not change what is trained).
    """

    backend: Literal["none", "csv", "tensorboard", "wandb", "mlflow"] = Field(
        "none", description="none, csv, tensorboard (pip install tensorboard), wandb or mlflow "
        "(pip install wandb / mlflow).")
    log_dir: str | None = Field(
        None, description="Folder of the logs (null: <artifacts>/logs); mlflow: its "
        "tracking folder.")
    exp_name: str | None = Field(
        None, description="Experiment name (null: train-<airports>-<fingerprint prefix>).")
    options: dict[str, Any] = Field(
        {}, description="Extra keyword arguments of the backend (wandb_kwargs / mlflow_kwargs, "
        "e.g. {project: taxi} for wandb).")


class TracksConfig(Section):
    """``tracks``: simulate's position samples (``tracks.parquet``, the layout of ``traffic``)."""

    rate_s: float = Field(1.0, gt=0, le=600, description="Seconds between position samples.")
    start: str = Field("2026-01-01T00:00:00Z",
                       description="UTC date-time of simulation time 0 (ISO 8601).")
    callsign_prefix: str = Field("AGD", min_length=1, max_length=8,
                                 description="Callsigns of drawn traffic: prefix + aircraft "
                                             "number (a schedule's callsign column wins).")

    @field_validator("start", mode="before")
    @classmethod
    def _utc(cls, value: Any) -> str:
        from datetime import datetime

        if isinstance(value, datetime):  # YAML reads an unquoted date-time as one
            value = value.isoformat()
        if not isinstance(value, str):
            raise ValueError(f"{value!r} is not an ISO 8601 date-time")
        try:
            stamp = datetime.fromisoformat(value.replace("Z", "+00:00"))
        except ValueError:
            raise ValueError(f"{value!r} is not an ISO 8601 date-time "
                             "(e.g. 2026-01-01T06:00:00Z)") from None
        if stamp.utcoffset() is None:
            raise ValueError(f"{value!r} has no time zone; end it with Z (UTC)")
        return value


class MatchConfig(Section):
    """``match``: map-matching surface tracks onto the graph and comparing with the optimum."""

    flight_gap_s: float = Field(
        900.0, gt=0, description="A gap longer than this between two reports of one "
        "(icao24, callsign) starts a new flight.")
    min_points: int = Field(10, ge=2, description="Flights with fewer ground reports are "
                                                  "skipped.")
    radius_m: float = Field(40.0, gt=0, le=500,
                            description="Candidate segments lie within this distance of a "
                                        "report.")
    max_candidates: int = Field(8, ge=1, le=64,
                                description="Nearest candidate segments kept per report.")
    sigma_m: float = Field(10.0, gt=0, le=200,
                           description="Position noise of the emission model (Gaussian).")
    beta_m: float = Field(
        15.0, gt=0, le=500, description="Scale of the transition model: exp(-|route "
        "distance - straight distance| / beta) (Newson & Krumm).")
    max_speed_kt: float = Field(
        200.0, gt=0, le=400, description="A transition faster than this (plus 2 radius of "
        "noise) is impossible (covers the runway roll).")
    turn_m_per_deg: float = Field(
        0.2, ge=0, le=10, description="Route distance added per degree of heading change "
        "between segments (apron manoeuvres excepted): of two near-parallel ways, the "
        "straighter one is more likely.")
    stand_prior: float = Field(
        3.0, ge=0, le=50, description="Log-odds that a track starts (ends) at a stand: bonus "
        "of the first (last) report's candidates leaving (reaching) a stand node.")
    runway_prior: float = Field(
        3.0, ge=0, le=50, description="Log-odds that a report faster than roll_speed_kt is "
        "on a runway: its candidates off runways lose this much.")
    heading_sigma_deg: float = Field(
        15.0, ge=0, le=180, description="Spread of the reported ground track (track column) "
        "about a candidate segment's driving direction (von Mises emission; 0: tracks "
        "unused). Reports under 3 kt and stationary periods are left out.")
    backward_m: float = Field(
        15.0, ge=0, le=200, description="Backward jitter along one segment tolerated at no "
        "extra cost (stationary noise).")
    roll_speed_kt: float = Field(
        50.0, gt=0, le=200, description="A run of straight runway segments at the start "
        "(arrival) or end (departure) of a flight, reached faster than this, is the runway "
        "roll; taxi time stops (starts) at its runway entry (exit).")
    stop_radius_m: float = Field(
        10.0, gt=0, le=100, description="A stop: moving less than this along the path for at "
        "least stop_min_s.")
    stop_min_s: float = Field(15.0, gt=0, description="Shortest stop (see stop_radius_m).")
    within_m: float = Field(20.0, gt=0, description="Match quality: share of reports within "
                                                    "this distance of the matched path.")
    calibration_min_m: float = Field(
        40.0, ge=0, description="Segments shorter than this do not enter the speed "
        "calibration (their timing is too coarse at 1-10 s sampling).")
    unimpeded_percentile: float = Field(
        20.0, ge=0, le=100, description="Statistical unimpeded taxi time of a stand group "
        "and runway: this percentile of its real taxi times (performance-review style).")
class ZonesConfig(Section):
    """``zones``: geometric conflict zones, waiting rules and the zone planners (issue 10)."""

    piece_m: float = Field(
        10.0, gt=0, le=100, description="Longest straight piece the polylines are cut into; "
        "zone intervals and planner reservations are exact to about one piece.")
    strip_half_width_m: float = Field(
        75.0, ge=0, description="Runway strip half-width from the centreline: no waiting "
        "inside (holding positions stand 88 m or more from the centrelines at LFPO and LFPG).")
    best_of_k: int = Field(8, ge=1, le=1000, description="Priority orders tried by the "
                           "prioritised planner (fcfs, shortest/longest first, then seeded "
                           "random orders); the plan with the least total delay is kept.")
    max_expansions: int = Field(
        20_000, ge=100, description="Labels one aircraft's route-free search may expand; past "
        "it the aircraft is planned on its fastest route (waits only; counted as a fallback).")
    pbs_time_limit_s: float = Field(
        30.0, gt=0, description="Wall-clock limit of the priority-based search (coordinated "
        "planner) per sample; past it the sample gets no PBS plan.")


class Config(Section):
    """The whole configuration, one section per stage."""

    fetch_osm: FetchOsmConfig = FetchOsmConfig()
    build_graph: BuildGraphConfig = BuildGraphConfig()
    annotate_segments: AnnotateSegmentsConfig = AnnotateSegmentsConfig()
    route: RouteConfig = RouteConfig()
    env: EnvConfig = EnvConfig()
    model: ModelConfig = ModelConfig()
    collector: CollectorConfig = CollectorConfig()
    loss: LossConfig = LossConfig()
    optim: OptimConfig = OptimConfig()
    curriculum: CurriculumConfig = CurriculumConfig()
    train: TrainConfig = TrainConfig()
    logger: LoggerConfig = LoggerConfig()
    simulate: SimulateConfig = SimulateConfig()
    tracks: TracksConfig = TracksConfig()
    multi: MultiConfig = MultiConfig()
    validate: ValidateConfig = ValidateConfig()  # type: ignore[assignment]  # shadows, see above
    report: ReportConfig = ReportConfig()
    match: MatchConfig = MatchConfig()
    zones: ZonesConfig = ZonesConfig()
    traffic: TrafficConfig = TrafficConfig()
    execution: ExecutionConfig = ExecutionConfig()


def load_config(path: str | Path | None = None, overrides: list[str] | None = None) -> Config:
    """Load a YAML file over the defaults, then apply ``section.key=value`` overrides.

    Parameters
    ----------
    path
        YAML file with any subset of the sections; ``None`` for the defaults.
    overrides
        ``section.key=value`` strings; values are parsed as YAML scalars.

    Raises
    ------
    ConfigError
        Unreadable file, unknown key or invalid value, naming the file and key path.
    """
    data: dict[str, Any] = _read_yaml(Path(path)) if path is not None else {}
    if path is not None:
        validate_config(Config, data, str(path))  # blame the file for its own mistakes
    for item in overrides or []:
        _apply_override(data, item)
    return validate_config(Config, data, "--set" if overrides else "defaults")


def validate_config(model: type[ModelT], data: Mapping[str, Any], source: str) -> ModelT:
    """``model.model_validate(data)``, with errors as one ConfigError line naming ``source``."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_describe(exc, source)) from None


def section_dict(section: BaseModel) -> dict[str, Any]:
    """The JSON-ready values of one section, as recorded in artifact manifests.

    Fields a section names in ``omit_when_default`` are left out while they have their
    default value (fields added later: records made before still match).
    """
    data = section.model_dump(mode="json")
    omit = getattr(section, "omit_when_default", ())
    if omit:
        default = type(section)().model_dump(mode="json")
        for name in omit:
            if name in data and data[name] == default[name]:
                data.pop(name)
    return data


class _UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a key given twice in one mapping."""


def _unique_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    first: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        if isinstance(key, str | int | float | bool) and key in first:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r} (first given at line {first[key]})",
                key_node.start_mark)
        first.setdefault(key, key_node.start_mark.line + 1)
    return loader.construct_mapping(node, deep=True)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def _read_yaml(path: Path) -> dict[str, Any]:
    check_input_file(path, "config file", "pass an existing YAML file", error=ConfigError)
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"config file {path} is not UTF-8 text ({utf8_problem(path)}); "
                          "save it as UTF-8.") from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader: no object tags
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or type(exc).__name__
        raise ConfigError(f"{path}: not valid YAML{where} ({problem}); fix the syntax.") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of sections, got {type(data).__name__}.")
    return data


def _apply_override(data: dict[str, Any], item: str) -> None:
    key, sep, raw = item.partition("=")
    if not sep or "." not in key:
        raise ConfigError(f"override {item!r} is not of the form section.key=value.")
    *parents, leaf = key.strip().split(".")
    node = data
    for part in parents:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(f"override {item!r}: {part!r} is not a section.")
    try:
        node[leaf] = yaml.load(raw, Loader=_UniqueKeyLoader) if raw.strip() else None
    except yaml.YAMLError as exc:
        problem = getattr(exc, "problem", None) or type(exc).__name__
        raise ConfigError(f"override {item!r}: the value is not valid YAML ({problem}).") from None


def _describe(exc: ValidationError, source: str) -> str:
    problems = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"])
        if err["type"] == "extra_forbidden":
            problems.append(_unknown_key(err["loc"], loc))
        else:
            value = err.get("input")
            problems.append(f"{loc}: {err['msg']} (got {value!r})")
    return f"{source}: " + "; ".join(problems)


def _unknown_key(loc: tuple[Any, ...], dotted: str) -> str:
    model: type[BaseModel] = Config
    for part in loc[:-1]:
        field = model.model_fields.get(str(part))
        annotation = field.annotation if field else None
        if not (isinstance(annotation, type) and issubclass(annotation, BaseModel)):
            break
        model = annotation
    allowed = sorted(model.model_fields)
    close = difflib.get_close_matches(str(loc[-1]), allowed, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    where = ".".join(str(p) for p in loc[:-1]) or "the top level"
    return f"unknown key {dotted!r}{hint}; allowed keys in {where}: {', '.join(allowed)}"


def to_yaml(config: BaseModel, *, comments: bool = True) -> str:
    """YAML of a config, one block per section, each key with its description as a comment.

    ``configs/default.yaml`` is ``to_yaml(Config())``; a test keeps it current.
    """
    lines: list[str] = [
        "# airground configuration: every section with its defaults.",
        "# configs/default.yaml is generated from pipeline/config.py by `make configs`.",
        "",
    ] if comments else []
    _emit(config, 0, lines, comments)
    return "\n".join(lines) + "\n"


def _emit(model: BaseModel, indent: int, lines: list[str], comments: bool) -> None:
    pad = "  " * indent
    for name, field in type(model).model_fields.items():
        value = getattr(model, name)
        note = f"  # {field.description}" if comments and field.description else ""
        if isinstance(value, BaseModel):
            if indent == 0 and lines and lines[-1]:
                lines.append("")
            doc = (type(value).__doc__ or "").strip().splitlines()
            if comments and indent == 0 and doc:
                lines.append("# " + doc[0].replace("``", ""))
            lines.append(f"{pad}{name}:{note}")
            _emit(value, indent + 1, lines, comments)
        else:
            dumped = yaml.safe_dump(_plain(value), default_flow_style=True, width=10_000,
                                    sort_keys=False).strip()
            dumped = dumped.removesuffix("\n...").removesuffix("...").strip()
            lines.append(f"{pad}{name}: {dumped}{note}")


def _plain(value: Any) -> Any:
    if isinstance(value, BaseModel):
        return value.model_dump(mode="json")
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, Path):
        return str(value)
    return value
