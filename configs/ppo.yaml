# airground train configs/ppo.yaml: the fast default (about 10-20 s at LFPO on 2 cores).
# Permutation-equivariant candidate scorer, masked actions, early stop on the held-back eval.
# Sections in build order, as in TorchRL's sota-implementations/ppo; every key is documented
# in configs/default.yaml.

env:
  airports: [LFPO]
  n_max: 5
  masked: true            # MaskedCategorical over valid slots: never wastes a step
  oversize: drop          # LFPO has two stand-fan nodes with 11 and 17 ways on (logged)
  num_aircraft: 1024
  destinations_per_airport: 1024
  departures_per_destination: 64

model:
  kind: candidate_scorer  # one MLP per slot: (obs, valid, obs - best) -> logit
  hidden: 16

collector:
  frames_per_batch: 16384
  total_frames: 327680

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

curriculum:
  kind: linear
  alpha_start: 10.0
  alpha_end: 1.0
  decay_frames: 98304

train:
  seed: 0
  torch_threads: 1
  eval_interval_frames: 32768
  eval_pairs: 400
  stop_at_eval_delta: 99.9
