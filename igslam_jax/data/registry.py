"""`open_dataset(cfg)`: the reader named by `cfg.data.dataset`; `resolve_camera(cfg, dataset)`:
the config with the camera the reader settled on."""

from __future__ import annotations

import dataclasses
import importlib

from igslam_jax.config import SlamConfig
from igslam_jax.data.frame import Dataset
from igslam_jax.errors import UserError

# data.dataset -> (module, class); imported on use so a reader's dependencies load only when needed
READERS: dict[str, tuple[str, str]] = {
    "synthetic": ("igslam_jax.data.synthetic", "SyntheticDataset"),
    "tum": ("igslam_jax.data.tum", "TumDataset"),
    "replica": ("igslam_jax.data.replica", "ReplicaDataset"),
    "scannet": ("igslam_jax.data.scannet", "ScanNetDataset"),
    "euroc": ("igslam_jax.data.euroc", "EurocDataset"),
    "folder": ("igslam_jax.data.folder", "FolderDataset"),
    "video": ("igslam_jax.data.video", "VideoDataset"),
}


def open_dataset(cfg: SlamConfig) -> Dataset:
    """Open the dataset `cfg.data.dataset` at `cfg.data.path` (images load lazily).

    Raises:
        UserError: empty `data.path` for a reader that needs one, or any input error of the
            reader (naming the file).
    """
    name = cfg.data.dataset  # a known reader: `config.validate` checked it
    if name != "synthetic" and not cfg.data.path:
        raise UserError(f"config key 'data.path': empty; give the {name} dataset path (--data)")
    module, cls = READERS[name]
    return getattr(importlib.import_module(module), cls)(cfg)


def resolve_camera(cfg: SlamConfig, dataset: Dataset) -> SlamConfig:
    """`cfg` with the camera block the reader settled on, for building the compiled programs.

    The video and image-folder readers take the raw size from the frames, the intrinsics from
    the calibration file and, where the config leaves it 0, the working size from the raw size
    (`igslam_jax.data.working_size`); every file-list reader fills a working size of 0. The
    commands call this right after `open_dataset`, before any program is built or the config
    is written, so that `config.program_config` sees the concrete working size.
    """
    camera = getattr(dataset, "camera", None)
    if camera is None or camera == cfg.camera:
        return cfg
    return dataclasses.replace(cfg, camera=camera)
