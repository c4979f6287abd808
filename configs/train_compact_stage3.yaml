# Stage 3 of the compact network: continues from stage 2's last step
# (runs/compact2/checkpoints/step_00001200.pt, see docs/design.md "Training: session 2") in the
# pose phase on clips with flows up to 0.05 of the width, for 2000 more steps at half the rate.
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
  flow_max: 0.05
  covisible_flow: 0.4
  min_valid: 0.7
  flow_stride: 16
  depth_quantile: 0.98
  depth_target: 0.7
  cached_sequences: 8
  validation:
  - data/val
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
  steps: 2000
  lr: 2.0e-04
  weight_decay: 1.0e-06
  warmup: 0.02
  clip: 10.0
  batch_size: 1
run:
  out_dir: runs/compact3
  device: cpu
  precision: auto
  threads: 1
  workers: 0
  seed: 2
  checkpoint_every: 100
  keep_checkpoints: 20
  log_every: 10
  image_every: 200
  validate_every: 400
  validation_sequences: 2
  vo_config: null
  init: runs/compact2/checkpoints/step_00001200.pt
  tensorboard: true
