# ScanNet (SensReader export): resize to 352x256, crop 16/8 -> 320x240; depth intrinsics.
inherit_from: base.yaml
data:
  dataset: scannet
tracking:
  kf_max: 512
camera:
  H: 480
  W: 640
  fx: 577.590698
  fy: 578.729797
  cx: 318.905426
  cy: 242.683609
  H_out: 240
  W_out: 320
  H_edge: 8
  W_edge: 16
  png_depth_scale: 1000.0
mapping:
  window_size: 5
  iters_per_level: 5
  adaptive_point_size: true
  post_process_iters: 26000
