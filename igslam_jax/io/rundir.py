"""Run directories: creation rules, atomic writes, the resolved config and `metrics.json`.

Every command that evaluates writes `metrics.json` with every key of `METRIC_KEYS` (null where a
key does not apply, so scripts can read any run the same way; `evaluation.metrics_json` builds
the record), plus anything else useful. Files are written atomically (temporary file in the
same folder, then `os.replace`), so a killed run never leaves a half-written output.
"""

from __future__ import annotations

import json
import math
import os
import resource
import sys
from pathlib import Path
from typing import Any

import yaml

from igslam_jax.config import config_to_dict
from igslam_jax.errors import UserError

METRIC_KEYS = (
    "ate_rmse_m",
    "psnr",
    "ssim",
    "lpips",
    "depth_l1_cm",
    "fps",
    "num_frames",
    "num_keyframes",
    "num_gaussians",
    "peak_rss_mb",
    "overflow",
)


def prepare_run_dir(out: str | Path, *, resume: bool = False) -> Path:
    """Create the run directory. An existing non-empty one is refused unless `resume` is set."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not resume:
        raise UserError(
            f"{out}: output directory exists; pass --resume to continue it or choose another --out"
        )
    if resume and not out.is_dir():
        raise UserError(f"{out}: nothing to resume (directory does not exist)")
    out.mkdir(parents=True, exist_ok=True)
    return out


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def write_text_atomic(path: str | Path, text: str) -> None:
    write_bytes_atomic(path, text.encode())


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if hasattr(x, "item") and getattr(x, "ndim", 1) == 0:  # numpy / jax scalars
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_json_atomic(path: str | Path, obj: Any) -> None:
    write_text_atomic(path, json.dumps(_jsonable(obj), indent=2, sort_keys=False) + "\n")


def peak_rss_mb() -> float:
    """Peak resident set size of this process in MiB."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024.0 * 1024.0) if sys.platform == "darwin" else rss / 1024.0


def write_metrics(out: str | Path, record: dict[str, Any]) -> dict[str, Any]:
    """Write a `evaluation.metrics_json` record to `out/metrics.json` (non-finite floats as
    null); returns the record."""
    write_json_atomic(Path(out) / "metrics.json", record)
    return record


def write_config(out: str | Path, cfg) -> None:
    """Save the resolved config as `out/config.yaml` (loadable with `--config`)."""
    write_text_atomic(
        Path(out) / "config.yaml", yaml.safe_dump(config_to_dict(cfg), sort_keys=False)
    )
