# Traffic-aware agents (issue 11): continue the single-aircraft policy (configs/ppo.yaml)
# as an agent that sees the traffic and goes, slows or holds, with multi-agent PPO
# (shared parameters) over a curriculum of traffic density and execution noise:
#   airground train configs/ppo.yaml && airground train configs/traffic.yaml
#   airground simulate --policy latest --samples 20
# Sections not given here keep their defaults (configs/default.yaml).

train:
  task: traffic
  seed: 0
  torch_threads: 1

traffic:
  policy: latest          # the single-aircraft train artifact to continue
  n_agents: 8             # aircraft per episode (operational: stand <-> runway)
  num_envs: 32            # episodes stepped together
  hold_s: 5.0             # one hold action
  slow_fraction: 0.5      # the slow action's share of the cost model's speed
  critic: ippo            # ippo (per aircraft) or mappo (centralised value)
  reward_time_per_min: 1.0
  reward_loss: 10.0       # per loss of separation (60 m), each aircraft of the pair
  reward_stop: 0.1
  reward_arrival: 1.0
  stages:                 # curriculum: density (movements / h) and noise
    - {frames: 400000, per_hour: 30.0, start_delay_mean_s: 0.0, speed_deviation: 0.0}
    - {frames: 600000, per_hour: 60.0, start_delay_mean_s: 0.0, speed_deviation: 0.0}
    - {frames: 1000000, per_hour: 70.0, start_delay_mean_s: 30.0, speed_deviation: 0.1}
  eval_samples: 16

collector:
  frames_per_batch: 8192  # aircraft-steps per PPO update

loss:
  gamma: 0.99            # per decision of an aircraft (decision_gae)
  lmbda: 0.95
  clip_epsilon: 0.2
  entropy_coef: 0.01
  ppo_epochs: 4
  mini_batch_size: 1024

optim:
  lr_actor: 0.001
  lr_critic: 0.003
  max_grad_norm: 0.5
