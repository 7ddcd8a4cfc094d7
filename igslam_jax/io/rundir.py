"""Run directories: creation rules, atomic writes, the resolved config and `metrics.json`.

A run directory is checked (`check_run_dir`) before a command reads its input, and created
(`prepare_run_dir`) with its `config.yaml` only once the input and the config have passed
their checks; a folder that holds only what a failed start left behind is reused.

Every command that evaluates writes `metrics.json` with every key of `METRIC_KEYS` (null where a
key does not apply, so scripts can read any run the same way; `evaluation.metrics_json` builds
the record), plus anything else useful. Files are written atomically (`igslam_jax.io.atomic`),
so a killed run never leaves a half-written output.
"""

from __future__ import annotations

import json
import math
import resource
import sys
from pathlib import Path
from typing import Any

import yaml

from igslam_jax.config import config_to_dict
from igslam_jax.errors import UserError
from igslam_jax.io.atomic import os_reason, write_text_atomic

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


# the first line of every config.yaml a command writes: how a folder left by a failed start
# (that file alone) is told from the user's own files
CONFIG_HEADER = "# igslam: the resolved config of this run (loadable with --config)\n"


def _written_config(path: Path) -> bool:
    """Whether `path` is a config.yaml a command wrote (it starts with `CONFIG_HEADER`)."""
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            return f.readline() == CONFIG_HEADER
    except OSError:
        return False


def holds_results(out: Path) -> bool:
    """Whether the folder `out` holds anything a rerun must not overwrite.

    A run that failed before its first checkpoint leaves only its `config.yaml` (and maybe a
    temporary file of an interrupted write); such a folder holds no results and is reused.
    """
    for p in out.iterdir():
        if p.name == "config.yaml" and p.is_file() and _written_config(p):
            continue
        if p.name.startswith(".") and ".tmp" in p.name and p.is_file():
            continue
        return True
    return False


def check_run_dir(out: str | Path, *, resume: bool = False) -> Path:
    """Check, without changing anything, that `out` may become (or, with `resume`, is) a run
    directory: a folder holding results is refused unless `resume` is set."""
    out = Path(out)
    try:
        if out.exists() and not out.is_dir():
            raise UserError(f"{out}: exists and is not a directory")
        if resume and not out.is_dir():
            raise UserError(f"{out}: nothing to resume (directory does not exist)")
        if not resume and out.is_dir() and holds_results(out):
            raise UserError(
                f"{out}: output directory exists; pass --resume to continue it or choose "
                "another --out"
            )
    except OSError as e:
        raise UserError(f"{out}: cannot read the output directory ({os_reason(e)})") from None
    return out


def prepare_run_dir(out: str | Path, *, resume: bool = False) -> Path:
    """Create the run directory (`check_run_dir` first): a folder holding results is refused
    unless `resume` is set; one left by a failed start (`holds_results`) is reused."""
    out = check_run_dir(out, resume=resume)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"{out}: cannot create the output directory ({os_reason(e)})") from None
    return out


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
    """Save the resolved config as `out/config.yaml` (loadable with `--config`), after the
    `CONFIG_HEADER` line."""
    text = CONFIG_HEADER + yaml.safe_dump(config_to_dict(cfg), sort_keys=False)
    write_text_atomic(Path(out) / "config.yaml", text)
