"""igslam-jax: a JAX-native, functional re-implementation of IG-SLAM (Instant Gaussian SLAM).

Public API::

    cfg = igslam_jax.load_config("configs/tum.yaml", ["data.path=/data/fr1_desk"])
    dataset = igslam_jax.open_dataset(cfg)
    cfg = igslam_jax.resolve_camera(cfg, dataset)  # the camera the reader settled on
    state = igslam_jax.init_state(cfg, cfg.hyper.to_hyper())
    step = igslam_jax.make_step()                  # jax.jit(slam_step), state donated
    for frame in dataset:                          # fit_capacity: grow the Gaussian buffer
        state, out = step(igslam_jax.fit_capacity(state), igslam_jax.frame_input(frame))
    result = igslam_jax.finish(state, dataset)
    metrics = igslam_jax.evaluate(result, dataset)
"""

from igslam_jax.config import Hyper, SlamConfig, load_config

__all__ = [
    "Hyper",
    "SlamConfig",
    "load_config",
    "open_dataset",
    "resolve_camera",
    "init_state",
    "slam_step",
    "make_step",
    "fit_capacity",
    "frame_input",
    "finish",
    "evaluate",
]
__version__ = "0.1.0"

_LAZY = {
    "open_dataset": "igslam_jax.data.registry",
    "resolve_camera": "igslam_jax.data.registry",
    "init_state": "igslam_jax.slam",
    "slam_step": "igslam_jax.slam",
    "make_step": "igslam_jax.slam",
    "fit_capacity": "igslam_jax.slam",
    "frame_input": "igslam_jax.slam",
    "finish": "igslam_jax.slam",
    "evaluate": "igslam_jax.slam",
}


def __getattr__(name: str):
    # the tracking/mapping stack is imported on first use, so `igslam ate` etc. start fast
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'igslam_jax' has no attribute {name!r}")
