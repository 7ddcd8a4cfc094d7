"""Which frames are scored, and how per-frame metrics are reduced.

IG-SLAM (and MonoGS) render every 5th frame from the start index and skip the keyframes; the
reported value of each metric is the mean over the scored frames.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping


def eval_frame_indices(
    num_frames: int,
    keyframe_indices: Iterable[int],
    every: int = 5,
    start: int = 0,
    skip_keyframes: bool = True,
) -> list[int]:
    """Frame indices start, start + every, ... below start + num_frames, keyframes left out.

    Args:
        num_frames: number of frames tracked from `start` on (IG-SLAM: the clipped sequence).
        keyframe_indices: frame indices of the keyframes.
        every: stride between scored frames.
        start: first candidate frame index.
        skip_keyframes: leave keyframes out (IG-SLAM/MonoGS); False scores them too.

    Returns:
        Sorted frame indices.
    """
    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    skip = set(int(k) for k in keyframe_indices) if skip_keyframes else set()
    return [i for i in range(start, start + num_frames, every) if i not in skip]


def summarize(per_frame: list[Mapping[str, float | None]]) -> dict[str, float | None]:
    """Mean of every metric over the frames that report it (None = not reported).

    Args:
        per_frame: one dict per scored frame, e.g. {"psnr": .., "ssim": .., "lpips": ..}.

    Returns:
        {metric: mean} (None where no frame reported it; NaN/inf propagate as in np.mean), plus
        "num_eval_frames".
    """
    keys = sorted({k for d in per_frame for k in d})
    out: dict[str, float | None] = {}
    for k in keys:
        vals = [float(d[k]) for d in per_frame if d.get(k) is not None]
        out[k] = sum(vals) / len(vals) if vals else None
    out["num_eval_frames"] = len(per_frame)
    return out
