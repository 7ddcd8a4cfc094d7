# Replica (NICE-SLAM rendering): 1200x680 -> 640x320 (aspect squeezed, as the official code), no crop.
inherit_from: base.yaml
data:
  dataset: replica
camera:
  H: 680
  W: 1200
  fx: 600.0
  fy: 600.0
  cx: 599.5
  cy: 339.5
  H_out: 320
  W_out: 640
  png_depth_scale: 6553.5
mapping:
  window_size: 5
  iters_per_level: 8
  opacity_reset_every: 2001
  post_process_iters: 2000
