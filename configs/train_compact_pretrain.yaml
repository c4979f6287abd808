# Stage 0 of the compact network: correspondence pre-training (unroll.revisions: direct, no bundle
# adjustment) on clips of 5 grids, 6 updates, 2 clips per step, with the confidence term. Its end
# (step 3,000) starts stage 0b, configs/train_compact_pretrain2.yaml. Lineage and results:
# docs/design.md, "Training". Load with eventvo.train.load_train_config(path).
base: train_compact.yaml
data:
  frames: 5
  flow_max: 0.0625
  validation: []
unroll:
  iterations: 6
  init_frames: 5
  revisions: direct
  direct_noise: 0.5
loss:
  confidence_weight: 0.1
  structure_only_steps: 0
optim:
  steps: 3000
  lr: 0.0005
  batch_size: 2
run:
  out_dir: runs/pretrain
  checkpoint_every: 100
  keep_checkpoints: 100
  image_every: 0
  validate_every: 0
