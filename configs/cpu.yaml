# CPU profile: an overlay for any dataset config, given after it:
#   igslam run --config configs/tum.yaml --config configs/cpu.yaml --data DIR
# It keeps every tracking setting, the capacities, the pyramid and the insertion of the config
# below it and trades mapping iterations for time. Renders (forward + backward) per keyframe are
# levels x iters_per_level x (window_size + random_views), the cost of a mapping cycle:
#   official (tum.yaml): 3 x 4 x (4 + 2) = 72   replica.yaml: 3 x 8 x (5 + 2) = 168
#   with this overlay:   3 x 2 x (3 + 1) = 24   (the built-in scene, 1 level: 1 x 2 x 4 = 8)
# and post-processing (one single-view render per iteration) runs 500 iterations instead of the
# official 2000 (Replica, EuRoC) or 26000 (TUM, ScanNet). Expect a blurrier map (fewer steps
# per keyframe and in the final refinement) for the same trajectory: tracking does not read
# the map. Measured (one mapping cycle, 320x240, g_max 200k, ~30k live Gaussians, a loaded
# 2-core CPU): 57 s with tum.yaml, 28 s with this overlay, both before the Gaussian buffer grew
# in capacity buckets (mapping.g_start); the rest was work that scaled with the capacity
# (projection, sorting), not with the iterations.
mapping:
  iters_per_level: 2           # official 4-8 per pyramid level
  window_size: 3               # last keyframes per iteration (official 3-5)
  random_views: 1              # older keyframes per iteration (official 2)
  post_process_iters: 500      # official 2000 / 26000
