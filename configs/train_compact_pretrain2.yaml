# Stage 0b of the compact network: the correspondence pre-training of stage 0 continued from its
# end on a new one-cycle schedule, with clips of larger motion (data.flow_max 0.09 of the width:
# the stage-0 network's capture range from a zero-motion start is about 2 px at 1/4 resolution).
# Its end (step 2,000) starts stage 1b, configs/train_compact_finetune.yaml.
base: train_compact_pretrain.yaml
data:
  flow_max: 0.09
optim:
  steps: 2000
  lr: 0.0003
run:
  out_dir: runs/pretrain2
  init: runs/pretrain/checkpoints/step_00003000.pt
