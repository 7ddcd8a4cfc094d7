"""Tiny end-to-end settings shared by the slam / resume / run-command tests (64 x 48 images,
short tracking and mapping budgets, one compiled `slam_step` for all of them)."""

TINY = [
    "camera.H=48", "camera.W=64", "camera.fx=48", "camera.fy=48", "camera.cx=31.5",
    "camera.cy=23.5", "camera.H_out=48", "camera.W_out=64",
    "data.synthetic.trajectory=", "data.synthetic.num_frames=100", "data.synthetic.fps=24",
    "tracking.kf_max=16", "tracking.frontend_window=8", "tracking.warmup=4",
    "tracking.max_factors=24", "tracking.init_iters=2", "tracking.iters1=2", "tracking.iters2=1",
    "tracking.global_every=3", "tracking.global_iters=1", "tracking.global_e_max=48",
    "hyper.motion_thresh=0.4", "hyper.keyframe_thresh=0.96",
    "mapping.g_max=3000", "mapping.iters_per_level=2", "mapping.window_size=3",
    "mapping.post_process_iters=20", "mapping.k_tile=64", "mapping.mask_kernel=8",
    "mapping.densify_every=10", "mapping.densify_offset=3",
]  # fmt: skip

# The official sparse insertion (3-level pyramid, theta_L, 3-NN scale); the synthetic config's
# dense one is tuned for 160x120 and renders the map to find holes, so tiny map tests pin this
# instead.
OFFICIAL_INSERTION = [
    "mapping.pyramid_scales=[0.64,0.8,1.0]", "mapping.thetas=[]", "mapping.init_scale=knn",
    "mapping.init_opacity=0.5", "mapping.insert_mask=all", "hyper.lr_scales=6e-3",
]  # fmt: skip
