# The study's multi-aircraft step: continue a trained single-aircraft policy with
# 5 aircraft per episode sharing it (`airground train-multi configs/multi.yaml`),
# then fly and time them (`airground simulate --policy latest`).
# Sections not given here keep their defaults (configs/default.yaml).

multi:
  policy: latest        # the single-aircraft train artifact to start from
  n_agents: 5           # aircraft per episode (study: 5), one shared policy
  num_envs: 64          # episodes stepped together
  total_frames: 120000  # aircraft-steps of continued training
  alpha: 1.0            # step budget ceil(alpha * SP_nodes): the curriculum's end

# PPO as configs/ppo.yaml (the default single-aircraft policy was trained with it);
# the model, n_max, masking, oversize rule and cost model come from the policy's signature.
collector:
  frames_per_batch: 16384   # aircraft-steps per PPO update

loss:
  gamma: 0.9
  lmbda: 0.95
  clip_epsilon: 0.2
  entropy_coef: 0.01
  ppo_epochs: 4
  mini_batch_size: 4096

optim:
  lr_actor: 0.003
  lr_critic: 0.003
  max_grad_norm: 0.5

env:
  destinations_per_airport: 1024
  departures_per_destination: 64

train:
  seed: 0
  eval_pairs: 400

simulate:
  n_aircraft: 5
  horizon_s: 0.0            # the study: all aircraft start together
