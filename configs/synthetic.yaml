# The built-in synthetic room: rendered directly at the working resolution.
inherit_from: base.yaml
data:
  dataset: synthetic
  synthetic:
    seed: 0
    # The camera replays 5 s of the real handheld TUM fr1_xyz ground truth (shipped with the
    # package) at its real speed and 30 Hz; `trajectory: ""` gives the scene's own slow rig.
    trajectory: fr1_xyz
    trajectory_start: 0.0
    num_frames: 150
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
  # Tuned for `igslam map` (GT poses + depth, 25 keyframes) on a 2-core CPU; base.yaml keeps the
  # official values. Each deviation, measured on the 25-keyframe run:
  # - the official sparse init (theta 17/52/102, sigma 0.11-0.14 x RMS-NN, opacity 0.5) covers
  #   the image only after long training (4 it/level, beta 300: ~19 dB). Instead: one dense
  #   insertion per keyframe at full resolution (theta 2, sigma = pixel_scale sqrt(theta) z/f,
  #   opacity 0.99; pixel_scale 0.6 gives alpha 0.97 and 22 dB from the insertion alone), only
  #   where the map's render misses (alpha < 0.5 or depth off by > 10 %; a 3 % depth test
  #   filled g_max and lost 1.5 dB). pixel_scale 0.45 vs 0.6 after post-processing: 35.5 dB /
  #   1.32 cm vs 35.0 dB / 1.47 cm (sharper depth edges), 15.5k vs 13.4k Gaussians;
  # - k_tile 256: at 128 the dense map overflowed ~2/3 of the blocks, the cut-off far pairs
  #   leave holes on the grazing floor, the depth term inflates Gaussians to fill them and
  #   post-processing diverged (22.9 -> 20.9 dB); 256: overflow 24 blocks of 300 at worst;
  # - one pyramid level (1.0): insertion and training at full resolution, one compiled render
  #   shape (the 3-level pyramid was not measured with the dense insertion);
  # - g_max 16384 (capacity-sized sort/scatter work; the map reaches 15.5k), window 3 + 1
  #   random view, few iterations per keyframe (post-processing of single views does most):
  #   `igslam run` uses 4 per keyframe and 800 post-processing iterations to stay within 5
  #   minutes on a 2-core CPU (one iteration of 4 views is ~0.4 s, one post-processing
  #   iteration ~0.1 s); `igslam map` (configs/synthetic_map.yaml) 6 and 1500;
  # - post-processing with the official lr_scales 6e-3 peaks and then degrades (Gaussians keep
  #   growing: 500 / 1000 / 1500 iterations gave 33.8 / 34.5 / 33.8 dB, depth L1 1.57 / 1.70 /
  #   2.26 cm); with lr_scales 2e-3 (hyper below) 1500 iterations give 35.0 dB / 1.47 cm
  #   (2500: 35.3 dB / 1.65 cm; lr_scales 1e-3 and 2500: 35.1 dB / 1.50 cm).
  # - mask_kernel 8: the covariance mask's 32 px filters are sized for 640-wide images; at 160 x
  #   120 they kept 0-40 % of each keyframe's pixels in `igslam run` (PSNR 18.1 dB), 8 keeps
  #   30-80 % (30.6 dB; ATE equal).
  # The fr1_xyz path sees more of the room than the map reaches in 16384 slots (4.1k insertions
  # dropped in `igslam run`), hence 24576.
  g_max: 24576
  g_start: 24576               # one capacity bucket: the map fills most of it (no recompile)
  mask_kernel: 8
  k_tile: 256
  pyramid_scales: [1.0]
  thetas: [2.0]
  init_scale: pixel
  pixel_scale: 0.45
  init_opacity: 0.99
  insert_mask: uncovered
  window_size: 3
  random_views: 1
  iters_per_level: 4
  post_process_iters: 800
tracking:
  # ~10 keyframes for the 150 frames (up to ~30 on the slow rig at lowered thresholds); global BA
  # over 48 slots ((radius + 2)·2·48 edges) is cheap
  kf_max: 48
  global_e_max: 288
  # 2-core CPU budget: the window holds ~40 active edges (the operator runs on max_factors
  # slots, BA on 2x as many), and global BA gets 4 operator steps instead of 6. Measured
  # (seed 0, igslam run): 100/6 -> 48/4 changed ATE 0.16 -> 0.19 cm, KF step 2.5 -> 1.4 s.
  max_factors: 48
  global_iters: 4
hyper:
  # The official tracking values of base.yaml, as for any real sequence of this size.
  # mapping: 2e-3 instead of 6e-3 (see the mapping block: limits the growth in post-processing)
  lr_scales: 2.0e-3
