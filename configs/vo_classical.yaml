# The feature-track front-end's setting (eventvo run without --weights): 64 patches, lifetime 10, keyframes from 2 px
# of flow, motion probe 0.25 px, windows of 0.2 events per pixel (see docs/design.md, "VO engine").
# Written from eventvo.vo.VOConfig.preset('classical'), the single source of these values;
# tests/vo/test_vo_config.py checks that the two agree. Use with `eventvo run --config classical` or
# `--config configs/vo_classical.yaml` (a copy of this file may change any field; missing fields keep the paper's defaults).
patches_per_frame: 64
removal_window: 12
optimization_window: 8
patch_lifetime: 10
keyframe_threshold: 2.0
keyframe_index: 4
removed_pose: neighbours
motion_model: damped_linear
motion_damping: 0.5
init_frames: 8
init_updates: 12
motion_probe_px: 0.25
depth_init_frames: 3
ba_iterations: 2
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
window_ms: 10.0
window_events_per_px: 0.2
min_windows: 30
window_scale: 1.0
