"""The built-in synthetic room as a `Dataset`, and writers to real on-disk dataset layouts.

`SyntheticDataset(cfg)` is the default input of `igslam run`: the scene of
`cfg.data.synthetic.seed` (igslam_jax.data.synthetic_scene), its camera path sampled at
`num_frames` / `fps` (or a real trajectory window, and any real-camera nuisances:
igslam_jax.data.synthetic_sequence), clipped by `data.start_idx / stride / max_frames`. Frames are rendered
directly at the working resolution (camera.H_out x W_out, where 0 chosen from the raw size as
the readers do: `igslam_jax.data.working_size`) with `camera.intrinsics_out()`, not
rendered at the raw size and resized: the geometry is the same as the loaders' resize + crop rule
and the ground-truth depth stays exact. (The DROID-family intrinsics scaling has no half-pixel
correction, so a raw frame resized by a loader sits a fraction of a pixel away from its scaled
intrinsics; frames rendered here match `intrinsics_out()` exactly.) Rendered frames are kept in
memory and, unless disabled, on disk under `~/.cache/igslam_jax/synthetic/` (keyed by a hash of
the renderer's source, the library versions, seed, fps, size and intrinsics; set
`IGSLAM_JAX_SYNTHETIC_CACHE` to another folder, or to an empty string to disable).

`write_synthetic(out, fmt, cfg)` renders the raw camera (camera.H x W, fx, fy, cx, cy; any
`distortion` is ignored, the images are ideal pinhole) and writes it in the real layout
(the layouts the TUM and Replica readers expect; see the README's dataset table):

- `tum`: `rgb/<t>.png` (8-bit RGB), `depth/<t>.png` (16-bit, value / 5000 = m, 0 = missing),
  `rgb.txt`, `depth.txt`, `groundtruth.txt` (`t tx ty tz qx qy qz qw`, camera-to-world), each
  with TUM's three comment lines; timestamps `TUM_T0 + index / fps`.
- `replica`: `results/frame%06d.jpg` (JPEG quality `JPEG_QUALITY`, 4:4:4), `results/depth%06d.png`
  (16-bit, value / 6553.5 = m), `traj.txt` (16 floats per line, row-major camera-to-world),
  `cam_params.json` (as Replica's).

Both also get `calib.txt` (`fx fy cx cy`) and `igslam.yaml`, a config that reads the folder back
(data.dataset, data.path and the camera block with the format's depth scale and no distortion).
For TUM at fps >= `data.frame_rate` (32 Hz) it switches off the reader's thinning, which would
otherwise drop frames.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as onp
import skimage
import yaml
from tqdm import tqdm

from igslam_jax.config import SlamConfig, config_to_dict
from igslam_jax.data import nuisance, synthetic_scene, synthetic_sequence, trajectory_path
from igslam_jax.data.frame import Frame
from igslam_jax.data.frame_list import FrameList
from igslam_jax.data.preprocess import select_indices
from igslam_jax.data.synthetic_scene import SyntheticScene
from igslam_jax.data.synthetic_sequence import SyntheticSequence
from igslam_jax.data.working_size import with_working_size
from igslam_jax.errors import UserError
from igslam_jax.io.atomic import os_reason
from igslam_jax.io.trajectory import matrix_to_quat_xyzw

FORMATS = ("tum", "replica")
DEPTH_SCALE = {"tum": 5000.0, "replica": 6553.5}  # PNG value / scale = metres
TUM_T0 = 1_700_000_000.0  # first TUM timestamp (seconds since the epoch, like real TUM)
JPEG_QUALITY = 98  # with 4:4:4 chroma (no subsampling): ~45 dB PSNR on the synthetic frames
_JPEG_444 = (cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444)
_MEMORY_BUDGET = 512 << 20  # bytes of rendered frames a dataset keeps in memory


def default_cache_dir() -> Path | None:
    """Folder of the on-disk frame cache, or None when disabled (see the module docstring)."""
    env = os.environ.get("IGSLAM_JAX_SYNTHETIC_CACHE")
    if env is None:
        return Path.home() / ".cache" / "igslam_jax" / "synthetic"
    return Path(env) if env else None


@dataclasses.dataclass(frozen=True)
class _View:
    """What a rendered frame depends on (besides its pose index)."""

    seed: int
    fps: float
    width: int
    height: int
    intrinsics: tuple[float, float, float, float]
    sequence: str  # SyntheticSequence.key: the path and nuisances ("" = the rig, none)

    def digest(self) -> str:
        """Cache key: this view, the renderer's source and the libraries that shape the frames."""
        h = hashlib.sha1()
        for module in (synthetic_scene, synthetic_sequence, trajectory_path, nuisance):
            h.update(Path(module.__file__).read_bytes())
        versions = (onp.__version__, skimage.__version__, cv2.__version__)
        h.update(repr((dataclasses.astuple(self), versions)).encode())
        return h.hexdigest()[:16]


class SyntheticDataset(FrameList):
    """The built-in synthetic scene as a random-access `Dataset` of `Frame`s.

    Shapes:
        timestamps: (N,) float64 seconds (index / fps); gt_poses: (N, 4, 4) float64
        camera-to-world. Frames: image (H_out, W_out, 3) float32, gt_depth (H_out, W_out) float32.

    Args:
        cfg: `data.synthetic` (seed, num_frames, fps), `data` clipping, `camera` working geometry.
        cache_dir: on-disk frame cache folder; "default" = `default_cache_dir()`, None = none.
    """

    def __init__(self, cfg: SlamConfig, *, cache_dir: str | os.PathLike | None = "default"):
        syn = cfg.data.synthetic
        self.sequence = SyntheticSequence.from_config(syn)
        name = f"synthetic-seed{syn.seed}"
        self.scene: SyntheticScene = self.sequence.scene
        self._keep = select_indices(syn.num_frames, cfg.data, f"synthetic scene {name}")
        super().__init__(name, self.sequence.timestamps[self._keep], self.sequence.c2w[self._keep])
        self.camera = cam = with_working_size(cfg.camera)  # a working size of 0: the raw one's
        intr = tuple(float(v) for v in cam.intrinsics_out())
        self._intrinsics = onp.asarray(intr, onp.float64)
        self._view = _View(
            syn.seed, self.sequence.rate, cam.W_out, cam.H_out, intr, self.sequence.key
        )
        cache_dir = default_cache_dir() if cache_dir == "default" else cache_dir
        self._disk = None if cache_dir is None else Path(cache_dir) / self._view.digest()
        frame_bytes = cam.W_out * cam.H_out * 16
        self._memory_slots = max(1, _MEMORY_BUDGET // frame_bytes)
        self._memory: dict[int, tuple[onp.ndarray, onp.ndarray]] = {}

    def _render(self, i: int) -> tuple[onp.ndarray, onp.ndarray]:
        if i in self._memory:
            return self._memory[i]
        path = None if self._disk is None else self._disk / f"{int(self._keep[i]):06d}.npz"
        rgb = depth = None
        if path is not None and path.is_file():
            with contextlib.suppress(OSError, ValueError, KeyError), onp.load(path) as z:
                rgb, depth = z["rgb"], z["depth"]
        v = self._view
        if rgb is None or rgb.shape != (v.height, v.width, 3) or depth.shape != rgb.shape[:2]:
            rgb, depth = self.sequence.render(int(self._keep[i]), v.intrinsics, v.width, v.height)
            if path is not None:
                _save_npz(path, rgb=rgb, depth=depth)
        if len(self._memory) < self._memory_slots:
            self._memory[i] = (rgb, depth)
        return rgb, depth

    def __getitem__(self, i: int) -> Frame:
        self.check_index(i)
        rgb, depth = self._render(i)
        return Frame(
            index=i,
            timestamp=float(self._timestamps[i]),
            image=rgb.copy(),
            intrinsics=self._intrinsics.copy(),
            gt_pose=self._gt[i].copy(),
            gt_depth=depth.copy(),
            name=f"{self.name}/{int(self._keep[i]):06d}",
        )


def _save_npz(path: Path, **arrays: onp.ndarray) -> None:
    """Best-effort atomic cache write (a failure only means no cache)."""
    with contextlib.suppress(OSError):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".npz", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                onp.savez(f, **arrays)
            os.replace(tmp, path)
        finally:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)


# ---------------------------------------------------------------------------------------------
# Writers


def _to_u8(rgb: onp.ndarray) -> onp.ndarray:
    """(H, W, 3) float RGB in [0, 1] -> (H, W, 3) uint8 BGR (OpenCV order)."""
    u8 = onp.clip(onp.rint(rgb * 255.0), 0, 255).astype(onp.uint8)
    return cv2.cvtColor(u8, cv2.COLOR_RGB2BGR)


def _to_u16(depth: onp.ndarray, scale: float) -> onp.ndarray:
    """(H, W) metres -> (H, W) uint16 PNG values (0 = missing, also beyond the range)."""
    v = onp.rint(onp.where(onp.isfinite(depth), depth, 0.0) * scale)
    return onp.where((v > 0) & (v <= 65535), v, 0).astype(onp.uint16)


def _imwrite(path: Path, img: onp.ndarray, params: tuple[int, ...] = ()) -> None:
    if not cv2.imwrite(str(path), img, list(params)):
        raise UserError(f"{path}: cannot write image")


def _tum_lists(root: Path, stamps: list[str], c2w: onp.ndarray) -> None:
    bag = "# file: 'igslam_synthetic.bag'\n"
    (root / "rgb.txt").write_text(
        "# color images\n"
        + bag
        + "# timestamp filename\n"
        + "".join(f"{s} rgb/{s}.png\n" for s in stamps)
    )
    (root / "depth.txt").write_text(
        "# depth maps\n"
        + bag
        + "# timestamp filename\n"
        + "".join(f"{s} depth/{s}.png\n" for s in stamps)
    )
    q = matrix_to_quat_xyzw(c2w[:, :3, :3])
    rows = [
        f"{s} " + " ".join(f"{x:.9f}" for x in (*c2w[i, :3, 3], *q[i]))
        for i, s in enumerate(stamps)
    ]
    (root / "groundtruth.txt").write_text(
        "# ground truth trajectory\n"
        + bag
        + "# timestamp tx ty tz qx qy qz qw\n"
        + "".join(r + "\n" for r in rows)
    )


def _readback_config(cfg: SlamConfig, fmt: str, out: Path, fps: float) -> dict:
    doc = config_to_dict(cfg)
    doc["data"].update(dataset=fmt, path=str(out.resolve()))
    doc["camera"].update(png_depth_scale=DEPTH_SCALE[fmt], distortion=[])  # ideal pinhole
    syn = doc["data"]["synthetic"]
    if syn["trajectory"]:
        syn["trajectory"] = str(Path(syn["trajectory"]).resolve())
    if fmt == "tum" and fps >= cfg.data.frame_rate > 0:
        doc["data"]["frame_rate"] = 0.0  # the TUM thinning would drop frames: keep them all
    return doc


def write_synthetic(
    out_dir: str | os.PathLike, fmt: str, cfg: SlamConfig, *, progress: bool = False
) -> Path:
    """Render the synthetic scene at the raw camera of `cfg` and write it in a dataset layout.

    Args:
        out_dir: folder to create; it must not exist or be empty. Written atomically (a hidden
            temporary folder beside it, renamed at the end).
        fmt: "tum" or "replica".
        cfg: scene (`data.synthetic`) and raw camera (`camera.H, W, fx, fy, cx, cy`).
        progress: show a tqdm bar (stderr) while rendering.

    Returns:
        The written folder.
    """
    if fmt not in FORMATS:
        raise UserError(f"unknown format {fmt!r}: expected one of {', '.join(FORMATS)}")
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UserError(f"{out}: already exists and is not an empty folder; refusing to overwrite")
    syn, cam = cfg.data.synthetic, cfg.camera
    seq = SyntheticSequence.from_config(syn)
    t, c2w = seq.timestamps, seq.c2w
    intr = (cam.fx, cam.fy, cam.cx, cam.cy)
    scale = DEPTH_SCALE[fmt]
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    except OSError as e:
        raise UserError(f"{out}: cannot create the folder ({os_reason(e)})") from None
    try:
        if fmt == "tum":
            (tmp / "rgb").mkdir()
            (tmp / "depth").mkdir()
            stamps = [f"{TUM_T0 + ti:.6f}" for ti in t]
        else:
            (tmp / "results").mkdir()
        for i in tqdm(
            range(syn.num_frames), desc=f"synth {fmt}", unit="frame", disable=not progress
        ):
            rgb, depth = seq.render(i, intr, cam.W, cam.H)
            if fmt == "tum":
                _imwrite(tmp / "rgb" / f"{stamps[i]}.png", _to_u8(rgb))
                _imwrite(tmp / "depth" / f"{stamps[i]}.png", _to_u16(depth, scale))
            else:
                jpg = (cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY, *_JPEG_444)
                _imwrite(tmp / "results" / f"frame{i:06d}.jpg", _to_u8(rgb), jpg)
                _imwrite(tmp / "results" / f"depth{i:06d}.png", _to_u16(depth, scale))
        if fmt == "tum":
            _tum_lists(tmp, stamps, c2w)
        else:
            onp.savetxt(tmp / "traj.txt", c2w.reshape(len(c2w), 16), fmt="%.12e")
            params = {
                "w": cam.W,
                "h": cam.H,
                "fx": cam.fx,
                "fy": cam.fy,
                "cx": cam.cx,
                "cy": cam.cy,
            }
            (tmp / "cam_params.json").write_text(json.dumps({"camera": {**params, "scale": scale}}))
        (tmp / "calib.txt").write_text(" ".join(f"{v:.9g}" for v in intr) + "\n")
        doc = _readback_config(cfg, fmt, out, seq.rate)
        (tmp / "igslam.yaml").write_text(
            "# Reads this folder back: igslam run --config igslam.yaml\n"
            + yaml.safe_dump(doc, sort_keys=False)
        )
        umask = os.umask(0)
        os.umask(umask)
        tmp.chmod(0o777 & ~umask)  # mkdtemp creates 0700
        if out.is_dir():
            out.rmdir()  # empty (checked above)
        os.replace(tmp, out)
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        raise UserError(f"{out}: cannot write ({os_reason(e)})") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
