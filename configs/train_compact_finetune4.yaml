# Stage 1d of the compact network: the paper objective (BA unroll, as stages 1b-1c) from stage 1b step
# 400 (checkpoints/compact_finetune2.pt, as stage 1c) with clips of larger motion, data.flow_max 0.09
# of the width (21.6 px at 240 wide) instead of 0.0625 (15 px): the held-out drone sequences move
# 14-24 px per 50 ms grid (median; 46-51 px at the 90th percentile), above the range stages 1b-1c
# drew clips from (benchmarks/bench_motion.py; docs/design.md, "Training: session 8"). Seed 2: other
# clips than 1b and 1c drew.
# Load with eventvo.train.load_train_config(path).
model:
  bins: 5
  encoder_dim: 8
  matching_dim: 32
  context_dim: 64
  scorer_dims:
  - 2
  - 4
  - 8
  score_map: scorer
  patch_size: 3
  corr_radius: 2
  corr_levels:
  - 1
  - 4
  sampling:
    method: pooled_multinomial
    train_method: 3p_random
    patches_per_frame: 48
    grid: 2
    shift_quirk: true
data:
  paths:
  - data/train
  frames: 10
  flow_min: 0.015625
  flow_max: 0.09
  covisible_flow: 0.4
  min_valid: 0.7
  flow_stride: 16
  depth_quantile: 0.98
  depth_target: 0.7
  cached_sequences: 8
  validation: []
augment:
  crop:
  - 160
  - 120
  crop_mode: random
  scale_prob: 0.8
  max_scale_log2: 0.25
  photometric_prob: 0.33
  jitter: 0.0
unroll:
  iterations: 12
  init_frames: 8
  patches_per_frame: null
  ba_iterations: 2
  ba_lambda: 0.0001
  ba_pose_damping: 10.0
  edge_drop_prob: 0.1
  revisions: ba
  direct_noise: 0.5
loss:
  flow_weight: 0.1
  pose_weight: 10.0
  score_weight: 0.05
  flow_max_gap: 2
  score_max_gap: 16
  score_alpha: 0.5
  pose_from_iteration: 2
  max_scale: 10.0
  structure_only_steps: 0
optim:
  steps: 1000
  lr: 0.0001
  weight_decay: 1.0e-06
  warmup: 0.01
  clip: 10.0
  batch_size: 1
run:
  out_dir: runs/finetune4
  device: cpu
  precision: auto
  threads: 1
  workers: 0
  seed: 2
  checkpoint_every: 100
  keep_checkpoints: 100
  log_every: 10
  image_every: 0
  validate_every: 0
  validation_sequences: 2
  vo_config: null
  init: checkpoints/compact_finetune2.pt
  tensorboard: true
