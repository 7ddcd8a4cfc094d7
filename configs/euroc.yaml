# EuRoC MAV (ASL): left camera rectified (ORB-SLAM2 constants) 752x480 -> 512x384, monocular.
# Set data.start_idx per sequence: MH_01 300, MH_02 400, MH_03 250, MH_04 400, MH_05 250,
# V1_01 400, V1_02 400, V1_03 200, V2_01 250, V2_02 250, V2_03 250.
inherit_from: base.yaml
data:
  dataset: euroc
  start_idx: 300
tracking:
  kf_max: 512
camera:
  H: 480
  W: 752
  fx: 435.2046959714599
  fy: 435.2046959714599
  cx: 367.4517211914062
  cy: 252.2008514404297
  H_out: 384
  W_out: 512
  png_depth_scale: 1.0
mapping:
  window_size: 3
  iters_per_level: 6
  densify_every: 50
  densify_offset: 20
  post_process_iters: 2000
