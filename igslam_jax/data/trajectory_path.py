"""Real camera trajectories placed in the synthetic room.

A ground-truth file (TUM `t tx ty tz qx qy qz qw` camera-to-world, or an EuRoC
`state_groundtruth_estimate0/data.csv` of the body, composed with cam0's extrinsic
`EUROC_T_BS_CAM0`) becomes a continuous camera path: positions interpolated linearly and
rotations by slerp between the recorded poses. A window of it is sampled at the source camera's
frame rate (`CAMERA_RATE`: TUM 30 Hz, EuRoC 20 Hz): frame i sits at path time
`start + i * speed / rate` and is shown at timestamp `i / rate`, so `speed` K moves the camera K
times farther per frame at the same frame rate.

The window is placed in the room by one rigid transform (metric scale kept): a rotation about
the world z axis that turns the window's mean horizontal optical axis to the scene rig's viewing
direction (across the room, at the furniture), and a translation that puts the window's mean
camera centre at the rig's rest position, shifted by the least amount that keeps every camera
inside the room (`inward_shift`: none for a window that fits there). Both TUM's motion-capture frame and EuRoC's Vicon /
Leica frame are gravity-aligned with z up, like the room, so no tilt is applied. Every camera
centre must keep `ROOM_MARGIN` from the walls, floor and ceiling and `FURNITURE_MARGIN` from
every piece of furniture's bounding sphere; a window that does not fit is a `UserError`
suggesting a start that does.

Shapes:
    times: (M,) float64 seconds from the file's first pose; c2w: (M, 4, 4) float64
    camera-to-world (OpenCV axes: x right, y down, z forward)
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
from pathlib import Path

import numpy as onp
from scipy.spatial.transform import Rotation, Slerp

from igslam_jax.data.synthetic_scene import CameraRig, SyntheticScene
from igslam_jax.errors import UserError
from igslam_jax.io.trajectory import read_euroc_groundtruth, read_tum_trajectory

CAMERA_RATE = {"tum": 30.0, "euroc": 20.0}  # frames per second of the source camera
# EuRoC cam0 extrinsic (body/IMU from camera), sensor.yaml of every EuRoC sequence.
EUROC_T_BS_CAM0 = onp.array(
    [
        [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975],
        [0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768],
        [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
# Real ground-truth windows shipped with the package, usable by name as
# data.synthetic.trajectory (see the folder's README for their source and licence).
BUILTIN_DIR = Path(__file__).resolve().parent / "paths"
ROOM_MARGIN = 0.3  # minimum distance (m) of a camera centre to walls, floor and ceiling
FURNITURE_MARGIN = 0.1  # minimum distance (m) to a piece of furniture's bounding sphere
_SUGGEST_STEP = 0.5  # seconds between the window starts tried for a suggestion


def builtin_paths() -> list[str]:
    """Names of the trajectories shipped with the package (`BUILTIN_DIR`)."""
    return sorted(p.stem for p in BUILTIN_DIR.glob("*.txt"))


def resolve_trajectory(value: str | Path) -> Path:
    """A trajectory file: a shipped one by name (e.g. "fr1_xyz"), else the path itself."""
    text = str(value)
    builtin = BUILTIN_DIR / f"{text}.txt"
    if "/" not in text and "\\" not in text and builtin.is_file():
        return builtin
    return Path(value)


def trajectory_kind(path: str | Path) -> str:
    """ "euroc" when the first data line is comma-separated, else "tum"."""
    path = resolve_trajectory(path)
    try:
        with open(path) as f:
            for line in f:
                s = line.strip()
                if s and not s.startswith("#"):
                    return "euroc" if "," in s else "tum"
    except FileNotFoundError:
        names = ", ".join(builtin_paths())
        raise UserError(f"{path}: trajectory file not found (built-in paths: {names})") from None
    except (OSError, UnicodeDecodeError) as e:
        raise UserError(f"{path}: cannot read trajectory file ({e})") from None
    raise UserError(f"{path}: no poses in trajectory file")


@dataclasses.dataclass(frozen=True, eq=False)
class CameraTrajectory:
    """A recorded camera path (strictly increasing times) and its interpolation."""

    path: str
    kind: str  # "tum" | "euroc"
    times: onp.ndarray  # (M,) seconds from the first pose
    c2w: onp.ndarray  # (M, 4, 4) camera-to-world

    @property
    def rate(self) -> float:
        """Frame rate (Hz) of the source camera."""
        return CAMERA_RATE[self.kind]

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    @functools.cached_property
    def _slerp(self) -> Slerp:
        return Slerp(self.times, Rotation.from_matrix(self.c2w[:, :3, :3]))

    def poses(self, t: onp.ndarray) -> onp.ndarray:
        """(N,) path times (s, within [0, duration]) -> (N, 4, 4) interpolated camera-to-world."""
        t = onp.asarray(t, onp.float64)
        out = onp.tile(onp.eye(4), (len(t), 1, 1))
        out[:, :3, :3] = self._slerp(t).as_matrix()
        for k in range(3):
            out[:, k, 3] = onp.interp(t, self.times, self.c2w[:, k, 3])
        return out


def load_camera_trajectory(path: str | Path) -> CameraTrajectory:
    """Read a TUM or EuRoC ground-truth file as a camera trajectory (see the module docstring).

    Repeated or decreasing timestamps (motion-capture duplicates) keep their first pose.
    """
    path = resolve_trajectory(path)
    kind = trajectory_kind(path)
    if kind == "tum":
        t, c2w = read_tum_trajectory(path)
    else:
        t, body = read_euroc_groundtruth(path)
        c2w = body @ EUROC_T_BS_CAM0
    keep = onp.concatenate([[True], t[1:] > onp.maximum.accumulate(t)[:-1]])
    t, c2w = t[keep], c2w[keep]
    if len(t) < 2:
        raise UserError(f"{path}: a camera trajectory needs at least 2 poses, found {len(t)}")
    return CameraTrajectory(str(path), kind, t - t[0], c2w)


def window_times(start: float, num_frames: int, rate: float, speed: float) -> onp.ndarray:
    """(N,) path times of the frames of a window: start + i * speed / rate."""
    return start + onp.arange(num_frames, dtype=onp.float64) * (speed / rate)


def rig_heading(rig: CameraRig) -> float:
    """Yaw (rad, about world z) of the rig's rest viewing direction."""
    d = onp.asarray(rig.look) - onp.asarray(rig.base)
    return float(onp.arctan2(d[1], d[0]))


def placement(c2w: onp.ndarray, anchor: onp.ndarray, heading: float) -> onp.ndarray:
    """The rigid transform placing a window in the room.

    Args:
        c2w: (N, 4, 4) camera-to-world poses of the window in the source frame.
        anchor: (3,) where the window's mean camera centre goes.
        heading: target yaw (rad) of the window's mean horizontal optical axis.

    Returns:
        (4, 4) T with placed c2w = T @ c2w: a rotation about z and a translation.
    """
    axes = c2w[:, :2, 2]  # horizontal part of the optical axes
    norms = onp.linalg.norm(axes, axis=1, keepdims=True)
    mean = (axes / onp.maximum(norms, 1e-9)).mean(0)
    if onp.linalg.norm(mean) < 1e-3:  # looking straight down or spinning: use the first frame
        mean = axes[0]
    yaw = heading - onp.arctan2(mean[1], mean[0])
    c, s = onp.cos(yaw), onp.sin(yaw)
    T = onp.eye(4)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = onp.asarray(anchor, onp.float64) - T[:3, :3] @ c2w[:, :3, 3].mean(0)
    return T


def clearance(scene: SyntheticScene, centres: onp.ndarray) -> onp.ndarray:
    """(N,) margin (m) left to each camera centre (N, 3): min over the room's walls minus
    `ROOM_MARGIN` and the furniture's bounding spheres minus `FURNITURE_MARGIN`; < 0 = too close.
    """
    room = scene.primitives[0]
    walls = (room.half - onp.abs(centres - room.center)).min(1) - ROOM_MARGIN
    gaps = [walls]
    for prim in scene.primitives[1:]:
        centre, radius = prim.bound
        gaps.append(onp.linalg.norm(centres - centre, axis=1) - radius - FURNITURE_MARGIN)
    return onp.min(gaps, axis=0)


@dataclasses.dataclass(frozen=True, eq=False)
class PlacedWindow:
    """A window of a trajectory placed in the room: frame i is `transform @ poses(path_times[i])`."""

    trajectory: CameraTrajectory
    transform: onp.ndarray  # (4, 4)
    path_times: onp.ndarray  # (N,) seconds
    speed: float

    @property
    def timestamps(self) -> onp.ndarray:  # (N,) index / rate
        return onp.arange(len(self.path_times), dtype=onp.float64) / self.trajectory.rate

    def poses(self, path_times: onp.ndarray) -> onp.ndarray:
        """(N,) path times -> (N, 4, 4) placed camera-to-world."""
        return self.transform @ self.trajectory.poses(path_times)

    @functools.cached_property
    def c2w(self) -> onp.ndarray:  # (N, 4, 4) the frames' poses
        return self.poses(self.path_times)

    def digest(self) -> str:
        """Key of the placed poses: the file's bytes, the window and the placement."""
        h = hashlib.sha1(Path(self.trajectory.path).read_bytes())
        h.update(onp.ascontiguousarray(self.c2w).tobytes())
        return h.hexdigest()[:16]


def _place(traj, scene, start, num_frames, speed) -> PlacedWindow | None:
    """The placed window, or None when it runs past the end of the trajectory."""
    t = window_times(start, num_frames, traj.rate, speed)
    if t[-1] > traj.duration:
        return None
    raw = traj.poses(t)
    T = placement(raw, onp.asarray(scene.rig.base), rig_heading(scene.rig))
    T[:3, 3] += inward_shift(scene, (T @ raw)[:, :3, 3])
    return PlacedWindow(traj, T, t, speed)


def inward_shift(scene: SyntheticScene, centres: onp.ndarray) -> onp.ndarray:
    """(3,) smallest translation that keeps camera centres (N, 3) `ROOM_MARGIN` inside the room.

    Per axis: zero when the window already fits (so a window placed at the rig's rest position
    stays there), else the least shift that brings it inside; a window wider than the room
    along an axis is centred on that axis (and fails the clearance check).
    """
    room = scene.primitives[0]
    lo = room.center - room.half + ROOM_MARGIN - centres.min(0)  # shift >= lo
    hi = room.center + room.half - ROOM_MARGIN - centres.max(0)  # shift <= hi
    return onp.where(lo <= hi, onp.clip(0.0, lo, hi), 0.5 * (lo + hi))


def fitting_start(
    traj: CameraTrajectory,
    scene: SyntheticScene,
    num_frames: int,
    speed: float,
    earliest: float = 0.0,
) -> float | None:
    """First window start >= `earliest` (s, on a `_SUGGEST_STEP` grid from it) that fits the
    room, or None."""
    for start in onp.arange(earliest, traj.duration, _SUGGEST_STEP):
        w = _place(traj, scene, float(start), num_frames, speed)
        if w is None:
            return None
        if clearance(scene, w.c2w[:, :3, 3]).min() >= 0.0:
            return float(start)
    return None


def place_window(
    traj: CameraTrajectory, scene: SyntheticScene, start: float, num_frames: int, speed: float
) -> PlacedWindow:
    """Place `num_frames` frames from path time `start` (s) at `speed` in the scene's room.

    Raises:
        UserError: a window past the end of the file, or a window whose
            camera leaves the room or comes too close to the furniture (suggesting a start).
    """
    where = traj.path
    end = start + (num_frames - 1) * speed / traj.rate
    w = _place(traj, scene, start, num_frames, speed)
    if w is None:
        raise UserError(
            f"{where}: window {start:.2f}-{end:.2f} s (speed {speed:g}, {num_frames} frames) "
            f"runs past the trajectory's end at {traj.duration:.2f} s; use an earlier "
            "data.synthetic.trajectory_start, fewer frames or a lower speed"
        )
    gap = clearance(scene, w.c2w[:, :3, 3])
    if gap.min() < 0.0:
        i = int(onp.argmin(gap))
        fit = fitting_start(traj, scene, num_frames, speed)
        hint = (
            f"try data.synthetic.trajectory_start={fit:g} (--traj-start {fit:g})"
            if fit is not None
            else "no window of this length fits: use fewer frames or a lower speed"
        )
        raise UserError(
            f"{where}: window {start:.2f}-{end:.2f} s (speed {speed:g}) does not fit the room of "
            f"scene seed {scene.seed} (frame {i} is {-gap[i]:.2f} m too close to a wall or "
            f"furniture); {hint}"
        )
    return w
