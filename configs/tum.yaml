# TUM RGB-D: 640x480 -> 512x384, no crop, no undistortion, fr1 intrinsics (IG-SLAM configs).
inherit_from: base.yaml
data:
  dataset: tum
  frame_rate: 32.0
camera:
  H: 480
  W: 640
  fx: 517.3
  fy: 516.5
  cx: 318.6
  cy: 255.3
  H_out: 384
  W_out: 512
  png_depth_scale: 5000.0
mapping:
  window_size: 4
  iters_per_level: 4
  adaptive_point_size: true
  post_process_iters: 26000
