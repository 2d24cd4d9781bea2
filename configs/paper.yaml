# airground train configs/paper.yaml: the paper's agent (LARCASE study, Table 2) at LFPO.
# Kept from the paper: the 5-15-5 ReLU actor and 5-15-1 critic (model.kind paper_mlp,
# n_max 5), Adam lr 4e-5 for both, 12 000 steps collected between updates, 600 000 steps in
# all, the Table 1 rewards, alpha from 10 down to 1.
# Our choices where the paper is silent or where it did not learn (measured at LFPO):
# - loss.mini_batch_size 256 (the paper's "batch size 6000"): with 6000-step minibatches
#   lr 4e-5 makes ~1000 Adam steps in 600k frames and the greedy policy never moves
#   (eval delta 5.7 %); with 256, 10 epochs, it learns;
# - env.obs_power 30 (sharper ctg ratio): with the plain ratio the flat MLP plateaued at
#   86-87 %; paper mode is kept (env.masked false: an invalid slot costs -5, aircraft stays;
#   --set env.masked=true is steadier early on and ends at 98.7 %);
# - model.shuffle_slots true: the MLP sees the slots in a random order while training
#   (mapped back), so a rarely optimal third slot is learned as well as the first;
# - gamma 0.9, no entropy bonus, alpha linear from 10 to 1 over 300 000 steps.

env:
  airports: [LFPO]
  n_max: 5
  obs_power: 30.0
  masked: false           # paper mode
  oversize: drop          # LFPO has two stand-fan nodes with 11 and 17 ways on (logged)
  num_aircraft: 1000      # 12 frames per aircraft per batch: 12 000 steps per update

model:
  kind: paper_mlp
  hidden: 15
  shuffle_slots: true

collector:
  frames_per_batch: 12000
  total_frames: 600000

loss:
  gamma: 0.9
  lmbda: 0.95
  clip_epsilon: 0.2
  entropy_coef: 0.0
  ppo_epochs: 10
  mini_batch_size: 256

optim:
  lr_actor: 0.00004
  lr_critic: 0.00004
  max_grad_norm: 0.5

curriculum:
  kind: linear
  alpha_start: 10.0
  alpha_end: 1.0
  decay_frames: 300000

train:
  seed: 0
  torch_threads: 1
  eval_interval_frames: 24000
  eval_pairs: 400
