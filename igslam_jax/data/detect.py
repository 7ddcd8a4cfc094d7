"""`detect_dataset(path)`: the reader (`data.dataset`) a `--data` path's layout calls for.

A file is a video when its extension is a video container's or OpenCV decodes a frame of it. A
folder is matched against every layout the readers know; exactly one must match:

* tum: `rgb.txt`;
* replica: `traj.txt` and `results/frame*.jpg|png`;
* scannet: `color/` and `pose/`, or `frames/color/` and `frames/pose/`;
* euroc: `mav0/cam0/data.csv` (or the folder is `mav0/` with `cam0/data.csv`);
* folder: image files (`igslam_jax.data.folder.IMAGE_SUFFIXES`) in the folder itself.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cv2

from igslam_jax.data.folder import IMAGE_SUFFIXES
from igslam_jax.errors import UserError

VIDEO_SUFFIXES = (
    ".mp4", ".m4v", ".mov", ".avi", ".mkv", ".webm", ".mpg", ".mpeg", ".wmv", ".flv", ".ts",
    ".mts", ".m2ts", ".3gp", ".ogv",
)  # fmt: skip

EXPECTED = (
    "a video file, or a folder holding rgb.txt (tum), traj.txt + results/frame*.jpg (replica), "
    "[frames/]color/ + pose/ (scannet), mav0/cam0/data.csv (euroc) or images (folder)"
)


def _is_tum(root: Path) -> bool:
    return (root / "rgb.txt").is_file()


def _is_replica(root: Path) -> bool:
    results = root / "results"
    if not (root / "traj.txt").is_file() or not results.is_dir():
        return False
    return any(results.glob("frame*.jpg")) or any(results.glob("frame*.png"))


def _is_scannet(root: Path) -> bool:
    return any((b / "color").is_dir() and (b / "pose").is_dir() for b in (root, root / "frames"))


def _is_euroc(root: Path) -> bool:
    if (root / "mav0" / "cam0" / "data.csv").is_file():
        return True
    return root.name == "mav0" and (root / "cam0" / "data.csv").is_file()


def _is_folder(root: Path) -> bool:
    return any(p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES for p in root.iterdir())


LAYOUTS: dict[str, Callable[[Path], bool]] = {
    "tum": _is_tum,
    "replica": _is_replica,
    "scannet": _is_scannet,
    "euroc": _is_euroc,
    "folder": _is_folder,
}


def _decodes_as_video(path: Path) -> bool:
    cap = cv2.VideoCapture(str(path))
    try:
        return cap.isOpened() and cap.read()[0]
    finally:
        cap.release()


def detect_dataset(path: Path) -> str:
    """The dataset name (`data.dataset`) of the video file or dataset folder at `path`.

    Raises:
        UserError: naming `path`, when it is missing, matches no layout (listing the expected
            ones) or more than one (naming them and the key `data.dataset`).
    """
    path = Path(path)
    if path.is_file():
        suffix = path.suffix.lower()
        if suffix in VIDEO_SUFFIXES or (suffix not in IMAGE_SUFFIXES and _decodes_as_video(path)):
            return "video"
        raise UserError(f"{path}: not a video OpenCV reads; expected {EXPECTED}")
    if not path.is_dir():
        raise UserError(f"{path}: not found; expected {EXPECTED}")
    found = [name for name, matches in LAYOUTS.items() if matches(path)]
    if len(found) == 1:
        return found[0]
    if not found:
        raise UserError(f"{path}: unknown dataset layout; expected {EXPECTED}")
    raise UserError(
        f"{path}: ambiguous dataset layout ({' and '.join(found)}); "
        f"choose one with --set data.dataset={found[0]} (or {', '.join(found[1:])})"
    )
