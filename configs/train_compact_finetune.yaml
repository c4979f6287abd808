# Stage 1b of the compact network: the paper objective (BA unroll, the pose phase from the first
# step) from the end of stage 0b, on an 800-step schedule. Its step 400 failed the fewest held-out
# sequences of any stage (4 of 10) and starts stage 1e, configs/train_compact_long.yaml.
base: train_compact.yaml
data:
  flow_max: 0.0625
  validation: []
unroll:
  revisions: ba
  direct_noise: 0.5
loss:
  structure_only_steps: 0
optim:
  steps: 800
  lr: 0.0002
run:
  out_dir: runs/finetune
  init: runs/pretrain2/checkpoints/step_00002000.pt
  checkpoint_every: 50
  keep_checkpoints: 100
  image_every: 0
  validate_every: 0
