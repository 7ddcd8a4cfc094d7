# Your own footage: a video file or an image folder with a calibration file (calib.txt,
# `fx fy cx cy [k1 k2 p1 p2 [k3]]`). The default config of `--data` for both. The official
# tracking and mapping values (base.yaml), nothing tuned to a scene. The raw size is the first
# frame's; the working size H_out x W_out = 0 x 0 is chosen from it (aspect kept, multiples of
# 8, the longer side at most 512 px, never upscaled: 1280x720 -> 512x288); set
# camera.H_out / camera.W_out to choose another.
inherit_from: base.yaml
camera:
  H_out: 0
  W_out: 0
