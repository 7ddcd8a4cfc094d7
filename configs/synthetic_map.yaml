# `igslam map` on the built-in synthetic room (its default config): the scene's config with the
# mapping budget of map-only mode (ground-truth poses and depth, no tracking cost, 10 minutes on
# a 2-core CPU). See configs/synthetic.yaml for every other deviation from the official values.
# Why these values (the measurements are in docs/benchmarks.md, "Mapping"):
# - a larger depth weight (alpha 0.3) sharpens the depth, but later keyframes then insert
#   Gaussians on depth edges wherever the map's depth is off by > 10 %, and the map fills up;
# - inserting only where the depth is off by > 20 % (uncovered_depth 0.2) keeps that in check,
#   with room for the larger map (g_max 24576).
# - the scene's own slow rig (100 frames), not the real fr1_xyz path of `igslam run`: these
#   values and the figures in docs/benchmarks.md were measured on it.
inherit_from: synthetic.yaml
data:
  synthetic:
    trajectory: ""
    num_frames: 100
mapping:
  g_max: 24576
  uncovered_depth: 0.2
  iters_per_level: 6
  post_process_iters: 1500
hyper:
  alpha: 0.3
