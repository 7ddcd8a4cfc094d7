# Defaults shared by every dataset: the official IG-SLAM code's values (its per-dataset YAML
# after inherit_from), except the switches marked "paper" (docs/design.md, "Where we depart
# from the official code"). Dataset files inherit from this one and override what differs.
# Flow thresholds (motion_thresh, keyframe_thresh, *_thresh) are in pixels of the official
# 64x48 grid (the 1/8 grid of a 512x384 image), so they mean the same motion at any size.
data:
  start_idx: 0
  stride: 1
  max_frames: 0
tracking:
  update_operator: matcher
  upsample: confidence         # BA grid -> full resolution: confidence | guided | bilinear
  kf_max: 216
  warmup: 8
  frontend_window: 16
  frontend_radius: 2
  frontend_nms: 1
  frontend_thresh: 25.0
  max_factors: 100             # active frontend edges (operator slots); local E_MAX = 2x
  max_age: 25
  beta: 0.75
  init_iters: 8
  iters1: 4
  iters2: 2
  ba_iters: 2
  # The warmup initialisation starts from identity poses and flat depth, and the matcher's
  # revision is the whole correction at once (DROID's GRU revises gradually), so 2 GN iterations
  # per update leave BA in a wrong basin: fr1_xyz 1x at 256x192 gave 2.05 cm / 25 % keyframe
  # depth error with 2 (and 2.65 cm with 4), 0.10 cm / 1.7 % with 10. Only the warmup runs them.
  init_ba_iters: 10
  backend_thresh: 25.0
  backend_radius: 1
  backend_nms: 5
  global_every: 10
  global_iters: 6
  matcher_fb: false            # matcher forward-backward weighting (2x LK; robust_k is better)
  robust_k: 3.0                # matcher Cauchy reweighting, k x per-edge median revision
mapping:
  backend: auto                # pallas on a GPU, reference on CPU; or reference | pallas
  window_size: 5
  random_views: 2              # older mapped keyframes per iteration, at the level's size
  iters_per_level: 8
  pyramid_scales: [0.64, 0.8, 1.0]
  theta_base: 128.0
  thetas: []                   # per-level theta override (coarse to fine); [] = 128/1.25^(L^2)
  point_size: 0.01
  adaptive_point_size: false
  init_scale: knn              # code: sqrt(p_L x 3-NN mean sq. distance); pixel = footprint rule
  pixel_scale: 1.0             # init_scale pixel: sigma = pixel_scale sqrt(theta) z / f
  init_opacity: 0.5
  insert_mask: all             # code: every sampled pixel; uncovered = where the map misses
  uncovered_alpha: 0.5
  uncovered_depth: 0.1
  # Off, as the official code (which builds the mask but never applies it). The paper applies
  # it; with BA's depth covariance no longer flattened by a damping prior it drops 3 dB on the
  # built-in room (30.2 against 32.8 dB) and no-mask won on the real-motion sequences too
  # (docs/benchmarks.md, "Keyframe depth hand-off").
  covariance_mask: false
  mask_uncertainty: relative   # sigma_z/z over its median; minmax = the paper's normalised variance
  mask_relative_threshold: 3.0 # relative: pixels above 3 medians (max-filtered) are dropped
  depth_weight: inv_std        # official code 1/sigma; inv_var = the paper's inverse variance
  densify_every: 150
  densify_offset: 50
  densify_grad: 0.0002
  opacity_prune: 0.1
  size_prune: 0.1
  opacity_reset_every: 200000
  post_processing: true
  post_process_iters: 2000
eval:
  every: 5
  skip_keyframes: true
  align: sim3
run:
  seed: 43
hyper:
  lr_means_init: 9.6e-4        # 1.6e-4 x spatial_lr_scale 6
  lr_means_final: 9.6e-6       # 1.6e-6 x 6
  lr_tau: 3000.0
  lr_colors: 7.05e-4           # f_dc 2.5e-3 in RGB units (x C0)
  lr_opacities: 0.05
  lr_scales: 0.006             # 1e-3 x 6
  lr_quats: 0.001
  alpha: 0.5
  ba_lm: 1.0e-4
  ba_ep: 0.1
  global_lm: 1.0e-4
  global_ep: 0.1
  motion_thresh: 4.0
  keyframe_thresh: 4.0
