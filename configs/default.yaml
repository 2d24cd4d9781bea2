# airground configuration: every section with its defaults.
# configs/default.yaml is generated from pipeline/config.py by `make configs`.

# fetch-osm: where OSM data comes from.
fetch_osm:
  endpoint: https://overpass-api.de/api/interpreter  # Overpass API URL.
  timeout_s: 180.0  # Per-request timeout (socket and server).
  retries: 4  # Retries on 429, 5xx and timeouts.
  backoff_s: 2.0  # First retry delay; doubles each retry.
  mirror: null  # Folder with <ICAO>.osm files read instead.

# build-graph: movement network, repairs and the junction graph.
build_graph:
  include_runways: true  # Keep aeroway=runway ways in the network.
  connect_crossings: false  # Connect runway/taxiway crossings that share no OSM node.
  keep_components: largest  # Which connected components to keep.
  duplicate_tolerance_m: 0.05  # Nodes closer than this are merged as duplicates.
  snap_max_m: 250.0  # Stands/gates farther than this from the network are dropped.

# annotate-segments: speed limits and the turning-segment rule.
annotate_segments:
  taxiway_speed_kt: 30.0  # Speed limit on taxiways.
  taxilane_speed_kt: 15.0  # Speed limit on taxilanes.
  runway_speed_kt: 30.0  # Taxi speed limit on runways.
  stand_speed_kt: 5.0  # Speed limit on stand segments (parking_position, stand_link).
  turning_curvature_deg: 30.0  # A segment curving more than this is a turning segment.

# Cost model of the optimal router (docs/design.md §4).
route:
  max_turn_deg: 90.0  # Largest allowed heading change.
  turn_threshold_deg: 30.0  # Above this heading change or curvature: turn speed.
  straight_speed_kt: 30.0  # Speed on straight segments.
  turn_speed_kt: 10.0  # Speed on turning segments.
  turn_penalty_s_per_deg: 0.1  # Seconds of cost per degree of heading change.
  free_turns_at_stands: true  # Pushback off a stand and the turn onto it ignore max_turn_deg (apron manoeuvres; their heading change is still priced).
  runway_backtrack: forbid  # Taxiing along a runway (two runway segments in a row, or one longer than runway_crossing_max_m): forbid, penalize (runway_backtrack_s_per_m) or allow (for airports without a parallel taxiway).
  runway_backtrack_s_per_m: 0.5  # penalize: seconds of cost per metre taxied along a runway.
  runway_crossing_max_m: 100.0  # A single runway segment at most this long between two taxiways is a crossing link (the runway is crossed, not taxied along).
  lineup_max_from_threshold_m: 600.0  # A departure lines up at a runway entry at most this far from the threshold of its designator.
  closed: []  # Taxiway (or runway) refs closed to traffic: no segment of these refs is driven (`route --avoid` adds to it).
  oneway: {}  # One-way overrides by ref: forward (only in the direction its OSM way is drawn, as oneway=yes) or backward (as oneway=-1); replaces the OSM oneway tag.

# train: the single-aircraft taxi environment (docs/design.md §5).
env:
  airports: [LFPO]  # ICAO labels of the graphs to train on (latest annotate-segments each).
  n_max: 5  # Candidate slots per step (paper: 5).
  obs_power: 1.0  # Observation sharpening: obs = (ctg(a) / q_i) ** power (1: the plain ratio; optimal slots stay 1.0).
  masked: false  # Mask invalid slots (MaskedCategorical); false = paper mode (-5).
  oversize: error  # A node with more than n_max candidates: error, or drop its segments (its stands become unreachable; logged).
  num_aircraft: 1024  # Aircraft stepped together (batch size of the env).
  destinations_per_airport: 1024  # Destinations sampled per airport (cost-to-go rows kept).
  departures_per_destination: 64  # Training departures drawn per destination (the pair pool).
  reward_optimal: -0.5  # Reward for the optimal slot (Table 1).
  reward_viable: -1.0  # Reward for a viable sub-optimal slot.
  reward_worst: -1.5  # Reward for the worst of >= 2 viable slots.
  reward_invalid: -5.0  # Reward for an invalid slot (paper mode).

# train: actor and critic networks (docs/design.md §6).
model:
  kind: paper_mlp  # paper_mlp: n_max-hidden-n_max MLP; candidate_scorer: one MLP per slot (permutation-equivariant).
  hidden: 15  # Hidden units of each network.
  shuffle_slots: false  # Training augmentation for paper_mlp: the actor sees the slots in a random order each step (mapped back); greedy use is unshuffled.

# train: TorchRL Collector budget.
collector:
  frames_per_batch: 12000  # Aircraft-steps per PPO update.
  total_frames: 600000  # Aircraft-steps in the whole run.

# train: GAE and ClipPPOLoss.
loss:
  gamma: 0.99  # Discount factor (0: myopic).
  lmbda: 0.95  # GAE lambda.
  clip_epsilon: 0.2  # PPO ratio clip.
  entropy_coef: 0.01  # Entropy bonus coefficient.
  critic_coef: 0.5  # Critic loss coefficient.
  critic_loss: smooth_l1  # Critic loss type.
  normalize_advantage: true  # Standardise advantages per minibatch.
  ppo_epochs: 4  # Passes over each batch.
  mini_batch_size: 6000  # Minibatch (sampled without replacement).

# train: Adam optimiser.
optim:
  lr_actor: 4.0e-05  # Actor learning rate (paper 4e-5).
  lr_critic: 4.0e-05  # Critic learning rate (paper 4e-5).
  max_grad_norm: 0.5  # Gradient norm clip.
  anneal_lr: false  # Decay learning rates linearly to 0.

# train: the difficulty coefficient alpha (episode limit = ceil(alpha * SP_nodes)).
curriculum:
  kind: performance  # Schedule by frames (linear, exponential), on success rate (performance), or fixed at alpha_start.
  alpha_start: 10.0  # Alpha at the start (paper: 10).
  alpha_end: 1.0  # Alpha at the end (paper: 1).
  decay_frames: 300000  # Schedules: frames to go from start to end.
  window: 500  # Performance: finished episodes in the window.
  threshold: 0.95  # Performance: success rate that lowers alpha.
  factor: 0.7  # Performance: alpha <- max(end, alpha * factor).

# train: seeds, evaluation, early stop and checkpoints.
train:
  seed: 0  # Seed of torch, numpy and the env's scenario draws.
  task: single  # single: the single-aircraft taxi agent; traffic: continue traffic.policy as a traffic-aware agent (go / slow / hold, the traffic section).
  torch_threads: 1  # torch.set_num_threads (determinism).
  eval_interval_frames: 60000  # Greedy evaluation every this many frames (0: at the end).
  eval_pairs: 400  # Held-back pairs per evaluation (total).
  eval_seed: 1  # Seed of the held-back evaluation pairs.
  stop_at_eval_delta: null  # Stop once alpha is at its end and the eval delta mean reaches this (%; null: never).
  checkpoint_interval_batches: 10  # Save a checkpoint every N batches.

# logger: where train also logs each batch's metrics (besides curves.parquet).
logger:
  backend: none  # none, csv, tensorboard (pip install tensorboard), wandb or mlflow (pip install wandb / mlflow).
  log_dir: null  # Folder of the logs (null: <artifacts>/logs); mlflow: its tracking folder.
  exp_name: null  # Experiment name (null: train-<airports>-<fingerprint prefix>).
  options: {}  # Extra keyword arguments of the backend (wandb_kwargs / mlflow_kwargs, e.g. {project: taxi} for wandb).

# simulate: many aircraft in time, conflict detection and the reservation baseline.
simulate:
  n_aircraft: 5  # Aircraft per traffic sample.
  horizon_s: 3600.0  # Schedule window: start times are drawn uniformly in [0, horizon_s); 0 starts every aircraft at t = 0 (the study).
  pairs: operational  # operational: half departures (stand or gate to the line-up entry of a departure runway), half arrivals (a runway exit to a stand or gate), with runway occupancy; random: uniform over reachable node pairs (validation instead draws a destination pool first).
  departure_runways: null  # Designators departures line up on (e.g. [24]); null: segregated by length (longest for departures, next for arrivals, in pairs; one runway: both), in the direction of the first designator of each ref.
  arrival_runways: null  # Designators arrivals land on; null: as departure_runways' default.
  exit_min_m: 1500.0  # An arrival vacates at an exit drawn uniformly among those at least this far from the threshold (the farthest one if none is).
  takeoff_s: 40.0  # A departure occupies its runway this long from reaching the line-up entry (line-up and take-off roll).
  landing_s: 50.0  # An arrival occupies its runway this long before it leaves its exit (touchdown to vacating); its scheduled start is when it leaves the exit.
  final_approach_s: 60.0  # No line-up or crossing of a runway this long before an arrival's touchdown on it (>= takeoff_s keeps a departure clear of the landing).
  seed: 0  # Seed of the traffic draws (pairs and start times).
  separation_m: 60.0  # Ground separation (Nottingham benchmark: 60 m), straight-line distance between two aircraft anywhere on the movement area (conflict zones).
  turn_delay_s: 0.0  # Seconds spent at a node before a turn over route.turn_threshold_deg (Nottingham uses 5); 0 keeps taxi time = cost-model time.
  step_limit_alpha: 3.0  # A policy's aircraft stops after ceil(alpha * N_optimal) moves (as validate.step_limit_alpha); it then counts as not reached.
  planner: fcfs  # The planner simulate flies beside the shared routes: fcfs (zone reservations on the fastest routes, first come first served), sipp (safe-interval search, routes free), best_of_k (priority orders), pbs (priority-based search; past zones.pbs_time_limit_s it falls back to best_of_k).
  samples: 200  # Traffic samples per size (experiment).
  sizes: [35, 70]  # Aircraft per sample in the experiment table (per hour with the default horizon_s).
  methods: [shared, fcfs, sipp]  # Ways of flying each sample in the experiment table (best_of_k and pbs cost 8x and more; fcfs_open_loop, reactive[_chain|_book] and traffic_policy*_noise fly under simulate.noise; traffic_policy* need --policy a traffic policy, all four added when none is listed; *_shield: its moves through the reactive layer's claims; see docs/results.md).
  shield: chain  # The traffic.shield of the traffic_policy_shield* rows (book: each move books its whole chain; see docs/traffic_agents.md).
  noise:  # Execution noise (open loop and reactive layer).
    start_delay_mean_s: 0.0  # Mean of the exponential pushback/start delay added to every aircraft's start; 0: none.
    speed_deviation: 0.0  # Each segment's speed is multiplied by U(1 - d, 1 + d), one factor per (aircraft, segment) whatever the route; 0: none.
    seed: 0  # Seed of the noise draws (independent of simulate.seed, so one traffic can be flown under several noises).

# tracks: simulate's position samples (tracks.parquet, the layout of traffic).
tracks:
  rate_s: 1.0  # Seconds between position samples.
  start: '2026-01-01T00:00:00Z'  # UTC date-time of simulation time 0 (ISO 8601).
  callsign_prefix: AGD  # Callsigns of drawn traffic: prefix + aircraft number (a schedule's callsign column wins).

# multi: continue a single-aircraft policy's PPO in the multi-aircraft env (the study).
multi:
  policy: latest  # Single-aircraft train artifact to start from.
  n_agents: 5  # Aircraft per episode (study: 5).
  num_envs: 64  # Episodes stepped together.
  total_frames: 120000  # Aircraft-steps of continued training (done aircraft waiting for the others included).
  alpha: 1.0  # Difficulty coefficient (step budget ceil(alpha * SP_nodes) per aircraft).
  other_airport: false  # Continue a policy on a graph of an airport it was not trained on (refused by default: latest may be another airport's graph).

# validate: seeded scenarios against the optimal router, and the CI thresholds.
validate:
  scenarios: 400  # Scenarios (departure, destination) per airport.
  seed: 2024  # Seed of the scenario draws (and of sampled actions).
  destination_pool: 100  # Distinct destinations the scenarios share, drawn first (like the RL sampler's pool; bounds the tables the rollout builds); null: one per scenario.
  greedy: true  # Greedy actions (arg-max); false: sampled.
  step_limit_alpha: 3.0  # An episode fails after ceil(alpha * N_optimal) steps.
  pairs: random  # Scenarios: random reachable node pairs, or operational ones (stand/gate to a runway entry, runway exit to stand/gate; pipeline/operational.py).
  departure_share: 0.5  # operational: the share of departures (the rest arrive).
  thresholds:  # Minimums every airport must meet.
    delta_mean: 99.0  # Minimum mean success coefficient (%).
    delta_min: null  # Minimum success coefficient of any scenario.
    success_rate: 99.0  # Minimum share of scenarios reached (%).
    exact_match_rate: null  # Minimum share of routes as cheap as the optimum (%).
    cost_ratio_mean: 98.0  # Minimum mean of 100 * optimal cost / agent cost.
  airport_thresholds: {LFPO: {delta_mean: 99.5}}  # Per-ICAO overrides of some thresholds (e.g. the training airport).

# report: figures and the taxi fuel / CO2 estimate.
report:
  route_maps: 4  # Scenarios drawn as route maps (worst delta first).
  fuel_flow_kg_s_per_engine: 0.1  # Idle (7 % thrust) fuel flow per engine; default: ICAO Engine Emissions Databank, CFM56-5B (A320 class), about 0.1 kg/s.
  engines: 2  # Engines running while taxiing.
  co2_kg_per_kg_fuel: 3.16  # CO2 per kg of jet fuel burnt (ICAO: 3.16).
  aircraft: A320-class, 2 x CFM56-5B  # Aircraft the fuel figures stand for (shown in the report).
  dpi: 110  # Resolution of the PNG figures.

# match: map-matching surface tracks onto the graph and comparing with the optimum.
match:
  flight_gap_s: 900.0  # A gap longer than this between two reports of one (icao24, callsign) starts a new flight.
  min_points: 10  # Flights with fewer ground reports are skipped.
  radius_m: 40.0  # Candidate segments lie within this distance of a report.
  max_candidates: 8  # Nearest candidate segments kept per report.
  sigma_m: 10.0  # Position noise of the emission model (Gaussian).
  beta_m: 15.0  # Scale of the transition model: exp(-|route distance - straight distance| / beta) (Newson & Krumm).
  max_speed_kt: 200.0  # A transition faster than this (plus 2 radius of noise) is impossible (covers the runway roll).
  turn_m_per_deg: 0.2  # Route distance added per degree of heading change between segments (apron manoeuvres excepted): of two near-parallel ways, the straighter one is more likely.
  stand_prior: 3.0  # Log-odds that a track starts (ends) at a stand: bonus of the first (last) report's candidates leaving (reaching) a stand node.
  runway_prior: 3.0  # Log-odds that a report faster than roll_speed_kt is on a runway: its candidates off runways lose this much.
  heading_sigma_deg: 15.0  # Spread of the reported ground track (track column) about a candidate segment's driving direction (von Mises emission; 0: tracks unused). Reports under 3 kt and stationary periods are left out.
  backward_m: 15.0  # Backward jitter along one segment tolerated at no extra cost (stationary noise).
  roll_speed_kt: 50.0  # A run of straight runway segments at the start (arrival) or end (departure) of a flight, reached faster than this, is the runway roll; taxi time stops (starts) at its runway entry (exit).
  stop_radius_m: 10.0  # A stop: moving less than this along the path for at least stop_min_s.
  stop_min_s: 15.0  # Shortest stop (see stop_radius_m).
  within_m: 20.0  # Match quality: share of reports within this distance of the matched path.
  calibration_min_m: 40.0  # Segments shorter than this do not enter the speed calibration (their timing is too coarse at 1-10 s sampling).
  unimpeded_percentile: 20.0  # Statistical unimpeded taxi time of a stand group and runway: this percentile of its real taxi times (performance-review style).

# zones: geometric conflict zones, waiting rules and the zone planners (issue 10).
zones:
  piece_m: 10.0  # Longest straight piece the polylines are cut into; zone intervals and planner reservations are exact to about one piece.
  strip_half_width_m: 75.0  # Runway strip half-width from the centreline: no waiting inside (holding positions stand 88 m or more from the centrelines at LFPO and LFPG).
  best_of_k: 8  # Priority orders tried by the prioritised planner (fcfs, shortest/longest first, then seeded random orders); the plan with the least total delay is kept.
  max_expansions: 20000  # Labels one aircraft's route-free search may expand; past it the aircraft is planned on its fastest route (waits only; counted as a fallback).
  pbs_time_limit_s: 30.0  # Wall-clock limit of the priority-based search (coordinated planner) per sample; past it the sample gets no PBS plan.

# traffic: traffic-aware agents (issue 11): go / slow / hold, traffic in the view.
traffic:
  policy: latest  # Single-aircraft train artifact to continue.
  n_agents: 8  # Aircraft per episode.
  num_envs: 32  # Episodes stepped together.
  hold_s: 5.0  # Seconds of one hold action.
  slow_fraction: 0.5  # Speed of the slow action as a fraction of the cost model's.
  horizon_s: [0.0, 2.5, 5.0, 7.5, 10.0, 12.5, 15.0, 17.5, 20.0, 22.5, 25.0, 27.5, 30.0, 35.0, 40.0, 45.0, 50.0, 55.0, 60.0, 75.0, 90.0, 105.0, 120.0]  # Look-ahead times of the traffic features (own and others' predicted positions; up to 15 s counts as near).
  runway_lookahead_s: 30.0  # A move into a runway's blocked area is masked while the runway is occupied (take-off roll, landing window) within its drive time plus this.
  max_taxi_s: 1800.0  # An aircraft not arrived this many seconds after it was ready is truncated.
  pool_samples: 128  # Traffic samples drawn per stage.
  shield: 'off'  # Filter the agent's moves with the reactive layer's claims: at a waiting point a move is allowed only when the stretch to the next one is free (chain: or that driven on through the next waiting points; the longest free one is committed; book: a move at go speed books its whole chain to the destination from the earliest time it is free, the aircraft holding until then), and the agent then drives it (see docs/traffic_agents.md).
  critic: ippo  # ippo: the value sees the aircraft's own observation; mappo: also the episode's (mean of every aircraft's own features).
  reward_time_per_min: 1.0  # Penalty per minute an aircraft is ready and not arrived, less its cost-to-go gain.
  reward_loss: 10.0  # Penalty per loss of separation (each aircraft of the pair, when it starts).
  reward_stop: 0.1  # Penalty per stop (a hold en route after moving).
  reward_arrival: 1.0  # Reward on arrival.
  stages: [{frames: 60000, per_hour: 30.0, start_delay_mean_s: 0.0, speed_deviation: 0.0}, {frames: 60000, per_hour: 60.0, start_delay_mean_s: 0.0, speed_deviation: 0.0}, {frames: 80000, per_hour: 70.0, start_delay_mean_s: 30.0, speed_deviation: 0.1}]  # Curriculum over traffic density and noise, in order.
  eval_samples: 16  # Held-out samples of the last stage flown greedily at the end of training.
  other_airport: false  # Continue a policy trained at another airport (refused by default).
  target:  # Target times at the destination.
    enabled: false  # Give aircraft a target time (changes the observation: two more own features).
    roles: departures  # departures: target take-off times only; all: also the arrivals' in-block times (and every aircraft of traffic without roles).
    slack_s: [0.0, 300.0]  # Spare seconds beyond the free-flow taxi, uniform in [low, high].
    tolerance_s: 60.0  # No penalty within this many seconds of the target.
    reward_per_min: 2.0  # Penalty per minute early or late beyond the tolerance, paid as the arrival it would make unimpeded from each step moves away from the target.
    seed: 0  # Seed of the slack draws.

# execution: where fan-out work runs (validate airports, experiment samples, seeds).
execution:
  engine: local  # local: one process, in order (no Ray needed); ray: one task per airport / sample chunk / seed (`pip install -e '.[ray]'`).
  address: null  # Ray only. null: start a local Ray on this machine; "auto": join the cluster this machine belongs to; "ray://HOST:10001": a Ray client address.
  num_cpus: null  # CPUs of a local Ray (null: all of this machine).
  max_retries: 1  # Ray only: retries of a task whose worker died (a task that raised is never retried).
  chunk_samples: 25  # Traffic samples per experiment task, on either engine (the table's floats may differ in their last bits with another value, not by engine).
  fetch_interval_s: 1.0  # fetch-osm --airports: seconds between two Overpass requests (one request at a time per endpoint; mirrors and files are not throttled).
