# `igslam map` on the built-in synthetic room (its default config): the scene's config with the
# mapping budget of map-only mode (ground-truth poses and depth, no tracking cost, 10 minutes on
# a 2-core CPU). See configs/synthetic.yaml for every other deviation from the official values.
# Measured with `igslam map` (25 keyframes, 15 evaluation frames, after post-processing):
# - synthetic.yaml's mapping with 6 iterations / 1500 post-processing: 35.5 dB, depth L1 1.32 cm;
# - depth weight up (alpha 0.3) alone: 35.1 dB / 1.04 cm, but the map filled g_max 16384;
#   with room (24576) alpha 0.15-0.3 grew to 17-18k Gaussians and 1.6-1.9 cm: the later
#   keyframes' insertions where the map's depth is off by > 10 % pile Gaussians on depth edges;
# - alpha 0.3 + insertion only where the depth is off by > 20 % (uncovered_depth 0.2), g_max
#   24576: 35.8 dB / 0.76 cm, 15.7k Gaussians, 262 s.
inherit_from: synthetic.yaml
mapping:
  g_max: 24576
  uncovered_depth: 0.2
  iters_per_level: 6
  post_process_iters: 1500
hyper:
  alpha: 0.3
