"""igslam-jax: a JAX-native, functional re-implementation of IG-SLAM (Instant Gaussian SLAM)."""

from igslam_jax.config import Hyper, SlamConfig, load_config

__all__ = ["Hyper", "SlamConfig", "load_config"]
__version__ = "0.1.0"
