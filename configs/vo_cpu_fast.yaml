# The compact network's CPU setting: 24 patches per frame, patch lifetime 8, removal window 10, optimisation window 8 (see docs/design.md, "VO engine").
# Written from eventvo.vo.VOConfig.preset('cpu-fast'), the single source of these values;
# tests/vo/test_vo_config.py checks that the two agree. Use with `eventvo run --config cpu-fast` or
# `--config configs/vo_cpu_fast.yaml` (a copy of this file may change any field; missing fields keep the paper's defaults).
patches_per_frame: 24
removal_window: 10
optimization_window: 8
patch_lifetime: 8
keyframe_threshold: 15.0
keyframe_index: 4
removed_pose: neighbours
motion_model: damped_linear
motion_damping: 0.5
init_frames: 8
init_updates: 12
motion_probe_px: 2.0
depth_init_frames: 3
ba_iterations: 2
ba_rules: training
final_updates: 12
ba_lambda: 0.0001
normalization: std
min_nonzero: 0.02
empty_nonzero: 0.001
sampling: null
mixed_precision: true
max_failures: 3
max_step: 10.0
crop_346: true
window_ms: 50.0
window_scale: 1.0
