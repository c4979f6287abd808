# Stage 1f of the compact network: the paper objective (BA unroll) on clips of consecutive grids
# (data.flow_max below any motion, so every clip walks frame by frame), the structure the tracker
# sees at its start and at the head of its window; stages 1b-1e drew frames 3.8-21 px apart, and
# the tracker fails where consecutive grids move 0.1-1 px (docs/design.md, "Training: session 9").
# From stage 1b step 400 (checkpoints/compact_finetune2.pt), 1,000 steps.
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
  flow_min: 0.0
  flow_max: 1.0e-06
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
  out_dir: runs/consec1
  device: cpu
  precision: auto
  threads: 1
  workers: 0
  seed: 5
  checkpoint_every: 100
  keep_checkpoints: 20
  log_every: 10
  image_every: 0
  validate_every: 0
  validation_sequences: 2
  vo_config: null
  init: checkpoints/compact_finetune2.pt
  tensorboard: true
