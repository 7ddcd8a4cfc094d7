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
  # Sized for 160x120 on a 2-core CPU (measured: `igslam map` maps 25 keyframes in 578 s incl.
  # compile, load ~14): the 25-keyframe map holds ~17.5k Gaussians; k_tile 128 renders ~1.7x
  # faster than 256; beta 300 instead of 2000. Quality is far from the issue-3 target.
  g_max: 32768
  k_tile: 128
  window_size: 5
  iters_per_level: 4
  post_process_iters: 300
tracking:
  # ~25-30 keyframes for 100 frames; global BA over 48 slots ((radius + 2)·2·48 edges) is cheap
  kf_max: 48
  global_e_max: 288
hyper:
  # The whole 100-frame path moves the 20x15 BA grid by only ~4 grid px in total (0.02-0.08 px
  # per frame at 160x120, fx/8 = 15): the 4.0 px default would keep the first frame only. 0.1 px
  # inserts a keyframe every 2-4 frames; the redundancy test (0.15) removes the closest ones.
  # Measured (seed 0, robust_k 0): 0.1/0.15 ATE 2.3 cm, 0.15/0.2 3.2 cm, 0.2/0.3 5.8 cm.
  motion_thresh: 0.1
  keyframe_thresh: 0.15
