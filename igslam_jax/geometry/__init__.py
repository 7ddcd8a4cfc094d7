"""Geometry: SE3 conventions (`lie`), pinhole camera (`camera`), reprojection with Jacobians
(`projective`), Sim(3) alignment (`align`). Import functions from their modules, e.g.
`from igslam_jax.geometry import lie; lie.retract_left(poses, xi)`.
"""

from igslam_jax.geometry import align as align
from igslam_jax.geometry import camera as camera
from igslam_jax.geometry import lie as lie
from igslam_jax.geometry import projective as projective
from igslam_jax.geometry.projective import Reprojection as Reprojection
from igslam_jax.geometry.projective import ReprojectionJacobians as ReprojectionJacobians
