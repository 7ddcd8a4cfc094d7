"""A synthetic sequence: the room of `data.synthetic.seed`, a camera path and the nuisances.

The path is the scene's sinusoidal rig (frame i at rig time i * speed / fps, shown at i / fps)
or, with `data.synthetic.trajectory`, a real trajectory window placed in the room
(igslam_jax.data.trajectory_path; frame rate of the source camera). `render(i, ...)` gives the
frame as a real camera would record it: the ray-cast room, averaged over the exposure when
motion blur is on (sub-frames along the path; depth from the middle one, the frame's pose), then
vignetting, auto-exposure gain, saturation, noise and 8-bit rounding (igslam_jax.data.nuisance).

Shapes:
    timestamps, path_times, gains: (N,) float64; c2w: (N, 4, 4) float64 camera-to-world
    rgb: (H, W, 3) float32 in [0, 1]; depth: (H, W) float32 metres
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Callable

import numpy as onp

from igslam_jax.data.nuisance import Nuisances, blur_offsets, gain_schedule
from igslam_jax.data.synthetic_scene import SyntheticScene, scene_from_seed
from igslam_jax.data.trajectory_path import load_camera_trajectory, place_window

FAR_WALL = 3  # room face +y: the wall across the room from the rig (and placed trajectories)


@dataclasses.dataclass(frozen=True, eq=False)
class SyntheticSequence:
    """Frames 0..N-1 of a synthetic sequence (see the module docstring)."""

    scene: SyntheticScene  # with the low-texture far wall when asked
    rate: float  # frames per second (timestamps = index / rate)
    timestamps: onp.ndarray  # (N,) seconds shown to the tracker
    path_times: onp.ndarray  # (N,) seconds along the path
    c2w: onp.ndarray  # (N, 4, 4)
    path: Callable[[onp.ndarray], onp.ndarray]  # (M,) path times -> (M, 4, 4) poses
    path_range: tuple[float, float]  # path times the path is defined on
    speed: float
    nuisances: Nuisances
    gains: onp.ndarray  # (N,) auto-exposure gain per frame
    key: str  # what the frames depend on besides the scene seed ("" = today's rig, no nuisance)

    @classmethod
    def from_config(cls, syn) -> SyntheticSequence:
        """From `data.synthetic` (a `SyntheticConfig`)."""
        scene = scene_from_seed(syn.seed, syn.room_scale)
        n = syn.num_frames
        if syn.trajectory:
            traj = load_camera_trajectory(syn.trajectory)
            w = place_window(traj, scene, syn.trajectory_start, n, syn.speed)
            rate, path_times, c2w = traj.rate, w.path_times, w.c2w
            path, path_range, path_key = w.poses, (0.0, traj.duration), w.digest()
        else:
            rate = syn.fps
            path_times = onp.arange(n, dtype=onp.float64) * syn.speed / rate
            c2w, path = scene.rig.poses(path_times), scene.rig.poses
            path_range = (-onp.inf, onp.inf)
            path_key = "" if syn.speed == 1.0 else f"rig speed {syn.speed!r}"
        nuis = Nuisances.from_config(syn)
        if nuis.lowtex > 0:
            scene = scene.with_face_contrast(FAR_WALL, 1.0 - nuis.lowtex)
        key = path_key
        if nuis.any or syn.room_scale != 1.0:
            parts = (path_key, nuis) if syn.room_scale == 1.0 else (path_key, nuis, syn.room_scale)
            key = hashlib.sha1(repr(parts).encode()).hexdigest()[:16]
        return cls(
            scene=scene,
            rate=float(rate),
            timestamps=onp.arange(n, dtype=onp.float64) / rate,
            path_times=path_times,
            c2w=c2w,
            path=path,
            path_range=path_range,
            speed=float(syn.speed),
            nuisances=nuis,
            gains=gain_schedule(n, rate, nuis.gain_step, syn.seed),
            key=key,
        )

    def __len__(self) -> int:
        return len(self.timestamps)

    def subframe_poses(self, i: int) -> onp.ndarray:
        """(S, 4, 4) poses of frame i's motion-blur sub-frames; the middle one is c2w[i]."""
        nuis = self.nuisances
        if not nuis.blurred:
            return self.c2w[i][None]
        off = blur_offsets(nuis.blur_exposure, nuis.blur_samples) * self.speed
        poses = self.path(onp.clip(self.path_times[i] + off, *self.path_range))
        poses[len(off) // 2] = self.c2w[i]
        return poses

    def render_raw(self, i: int, intrinsics, width: int, height: int):
        """Frame i before the sensor: (H, W, 3) exposure-averaged colour, (H, W) depth."""
        poses = self.subframe_poses(i)
        mid = len(poses) // 2
        acc = depth = None
        for k, c2w in enumerate(poses):
            rgb, d = self.scene.render(c2w, intrinsics, width, height)
            acc = rgb.astype(onp.float64) if acc is None else acc + rgb
            if k == mid:
                depth = d
        return (acc / len(poses)).astype(onp.float32), depth

    def render(self, i: int, intrinsics, width: int, height: int):
        """Frame i as recorded: (H, W, 3) float32 colour in [0, 1], (H, W) float32 depth (m)."""
        rgb, depth = self.render_raw(i, intrinsics, width, height)
        return self.nuisances.finish(rgb, i, intrinsics, float(self.gains[i])), depth
