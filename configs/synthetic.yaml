# The built-in synthetic room: rendered directly at the working resolution.
inherit_from: base.yaml
data:
  dataset: synthetic
  synthetic:
    seed: 0
    num_frames: 100
    fps: 30.0
camera:
  H: 120
  W: 160
  fx: 120.0
  fy: 120.0
  cx: 79.5
  cy: 59.5
  H_out: 120
  W_out: 160
  png_depth_scale: 5000.0
mapping:
  g_max: 60000
  window_size: 5
  iters_per_level: 8
