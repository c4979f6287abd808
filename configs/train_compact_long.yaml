# Stage 1e of the compact network: the paper objective from stage 1b step 400 with clips of larger
# motion (data.flow_max 0.09 of the width: the held-out drone sequences move 14-24 px per 50 ms
# grid at 240 px) on a long schedule, 6,000 steps (about five hours on two CPU processes).
base: train_compact_finetune.yaml
data:
  flow_max: 0.09
optim:
  steps: 6000
  lr: 0.0001
run:
  out_dir: runs/long
  init: runs/finetune/checkpoints/step_00000400.pt
  seed: 3
  checkpoint_every: 100
  keep_checkpoints: 20
