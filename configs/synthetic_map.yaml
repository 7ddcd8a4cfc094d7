# `igslam map` on the built-in synthetic room (its default config): the scene's config with the
# mapping budget of map-only mode (ground-truth poses and depth, no tracking cost, 10 minutes on
# a 2-core CPU). See configs/synthetic.yaml for every other deviation from the official values.
inherit_from: synthetic.yaml
mapping:
  iters_per_level: 6
  post_process_iters: 1500
