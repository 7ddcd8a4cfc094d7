"""The peer of the tracking benchmark: COLMAP incremental SfM through pycolmap.

SIFT features (CPU), sequential matching (each image against the next `OVERLAP`), incremental
mapping with the intrinsics fixed to the true ones (PINHOLE, no refinement of focal length,
principal point or extra parameters). The largest reconstruction is scored with the benchmark's
Sim(3) ATE (igslam_jax.eval.ate) on its registered frames; how many registered is reported.
Needs the `bench` extra (`pip install -e ".[bench]"`).

COLMAP's pixel coordinates put the top-left pixel's centre at (0.5, 0.5), this project's at
(0, 0): the principal point passed to COLMAP is (cx + 0.5, cy + 0.5).
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import numpy as onp

from igslam_jax.config import load_config
from igslam_jax.data.registry import open_dataset
from igslam_jax.eval.ate import ate_rmse

OVERLAP = 10  # sequential matching: images matched with the next OVERLAP ones
IMAGE_FOLDERS = {"tum": ("rgb", "*.png"), "replica": ("results", "frame*.jpg")}


def _pycolmap():
    try:
        import pycolmap
    except ImportError as e:
        raise RuntimeError(
            f"--peer colmap needs pycolmap ({e}); install the bench extra: "
            'pip install -e ".[bench]"'
        ) from None
    return pycolmap


def run_colmap(data: Path, camera: dict, work: Path, threads: int = 2) -> dict:
    """SfM on a written sequence; ATE against its ground truth.

    Args:
        data: a folder written by `igslam synth` (its igslam.yaml reads it back).
        camera: the render's camera keys W, H, fx, fy, cx, cy.
        work: scratch folder (replaced).
        threads: CPU threads for extraction, matching and mapping.

    Returns:
        ate_m (None with fewer than 3 registered frames), registered, frames, seconds, note.
    """
    pycolmap = _pycolmap()
    cfg = load_config(Path(data) / "igslam.yaml")
    dataset = open_dataset(cfg)
    sub, pattern = IMAGE_FOLDERS[cfg.data.dataset]
    images = Path(data) / sub
    names = sorted(p.name for p in images.glob(pattern))
    t0 = time.perf_counter()
    shutil.rmtree(work, ignore_errors=True)
    (work / "sparse").mkdir(parents=True)
    db = work / "database.db"
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "PINHOLE"
    c = camera
    reader.camera_params = f"{c['fx']},{c['fy']},{c['cx'] + 0.5},{c['cy'] + 0.5}"
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = threads
    extraction.use_gpu = False
    pycolmap.extract_features(
        db,
        images,
        image_names=names,
        camera_mode=pycolmap.CameraMode.SINGLE,
        reader_options=reader,
        extraction_options=extraction,
        device=pycolmap.Device.cpu,
    )
    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = OVERLAP
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = threads
    matching.use_gpu = False
    pycolmap.match_sequential(
        db, matching_options=matching, pairing_options=pairing, device=pycolmap.Device.cpu
    )
    opts = pycolmap.IncrementalPipelineOptions()
    opts.ba_refine_focal_length = False
    opts.ba_refine_principal_point = False
    opts.ba_refine_extra_params = False
    opts.num_threads = threads
    models = pycolmap.incremental_mapping(db, images, work / "sparse", opts)
    seconds = time.perf_counter() - t0
    result = {"frames": len(names), "registered": 0, "ate_m": None, "seconds": seconds}
    if not models:
        return result | {"note": "no reconstruction"}
    best = max(models.values(), key=lambda r: r.num_reg_images())
    index = {n: i for i, n in enumerate(names)}
    reg = sorted(
        (index[im.name], im.projection_center()) for im in best.images.values() if im.has_pose
    )
    result |= {"registered": len(reg), "models": len(models)}
    if len(reg) < 3:
        return result | {"note": "fewer than 3 registered frames"}
    idx = onp.array([i for i, _ in reg])
    est = onp.array([p for _, p in reg], onp.float64)
    gt = onp.asarray(dataset.gt_poses)[idx, :3, 3]
    rmse, _, _ = ate_rmse(gt, est, "sim3")
    return result | {"ate_m": float(rmse), "note": ""}
