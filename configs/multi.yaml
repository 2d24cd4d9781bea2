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

collector:
  frames_per_batch: 12000   # aircraft-steps per PPO update (paper)

loss:
  mini_batch_size: 6000     # paper batch
  ppo_epochs: 4

optim:
  lr_actor: 4.0e-5          # paper
  lr_critic: 4.0e-5

simulate:
  n_aircraft: 5
  horizon_s: 0.0            # the study: all aircraft start together
