"""Range checks of the config's numbers: every size, capacity, intrinsic, count and knob.

`check_ranges(cfg)` is the first part of `config.validate`: it runs when a config is loaded,
before any dataset is opened or program compiled, and raises a one-line `UserError` naming the
first key whose value is out of its range (`RANGES`), or any float key that is not finite.
Checks that relate two keys (capacities against windows, choices of names) stay in
`config.validate`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from igslam_jax.errors import UserError


@dataclasses.dataclass(frozen=True)
class Bound:
    """An interval of allowed values: `low` <= x (or < x when `open_low`), likewise `high`."""

    low: float | None = None
    high: float | None = None
    open_low: bool = False
    open_high: bool = False

    def holds(self, x: float) -> bool:
        """Whether `x` lies in the interval."""
        if self.low is not None and not (x > self.low if self.open_low else x >= self.low):
            return False
        return self.high is None or (x < self.high if self.open_high else x <= self.high)

    def describe(self) -> str:
        """The interval in words: '>= 1', '> 0', 'in [0, 1]', 'in (0, 1]'."""
        if self.high is None:
            return f"{'>' if self.open_low else '>='} {self.low:g}"
        if self.low is None:
            return f"{'<' if self.open_high else '<='} {self.high:g}"
        return (
            f"in {'(' if self.open_low else '['}{self.low:g}, {self.high:g}"
            f"{')' if self.open_high else ']'}"
        )


AT_LEAST_1 = Bound(low=1)
NONNEGATIVE = Bound(low=0)
POSITIVE = Bound(low=0, open_low=True)
UNIT = Bound(low=0, high=1)

# key -> the interval each of its values must lie in (every element, for a list)
RANGES: dict[str, Bound] = {
    # raw camera, working size (0 = chosen from the raw size) and crop
    "camera.H": AT_LEAST_1,
    "camera.W": AT_LEAST_1,
    "camera.fx": POSITIVE,
    "camera.fy": POSITIVE,
    "camera.H_out": NONNEGATIVE,
    "camera.W_out": NONNEGATIVE,
    "camera.H_edge": NONNEGATIVE,
    "camera.W_edge": NONNEGATIVE,
    "camera.png_depth_scale": POSITIVE,
    # input clipping and association
    "data.frame_rate": NONNEGATIVE,
    "data.max_time_diff": POSITIVE,
    # tracking capacities, windows, iteration counts and thresholds
    "tracking.frontend_window": AT_LEAST_1,
    "tracking.frontend_radius": NONNEGATIVE,
    "tracking.frontend_nms": NONNEGATIVE,
    "tracking.frontend_thresh": POSITIVE,
    "tracking.max_factors": AT_LEAST_1,
    "tracking.max_age": NONNEGATIVE,
    "tracking.beta": UNIT,
    "tracking.init_iters": AT_LEAST_1,
    "tracking.iters1": AT_LEAST_1,
    "tracking.iters2": NONNEGATIVE,
    "tracking.ba_iters": AT_LEAST_1,
    "tracking.init_ba_iters": AT_LEAST_1,
    "tracking.backend_thresh": POSITIVE,
    "tracking.backend_radius": NONNEGATIVE,
    "tracking.backend_nms": NONNEGATIVE,
    "tracking.global_every": AT_LEAST_1,
    "tracking.global_iters": NONNEGATIVE,
    "tracking.global_e_max": AT_LEAST_1,
    "tracking.fix_gauge": NONNEGATIVE,
    "tracking.filler_iters": NONNEGATIVE,
    "tracking.robust_k": NONNEGATIVE,
    # mapping capacities, windows, schedules and thresholds
    "mapping.g_max": AT_LEAST_1,
    "mapping.g_start": AT_LEAST_1,
    "mapping.k_tile": AT_LEAST_1,
    "mapping.tile": AT_LEAST_1,
    "mapping.near": POSITIVE,
    "mapping.window_size": AT_LEAST_1,
    "mapping.random_views": NONNEGATIVE,
    "mapping.iters_per_level": NONNEGATIVE,
    "mapping.pyramid_scales": Bound(low=0, high=1, open_low=True),
    "mapping.theta_base": POSITIVE,
    "mapping.point_size": POSITIVE,
    "mapping.pixel_scale": POSITIVE,
    "mapping.uncovered_alpha": UNIT,
    "mapping.uncovered_depth": NONNEGATIVE,
    "mapping.max_depth": POSITIVE,
    "mapping.mask_threshold": NONNEGATIVE,
    "mapping.mask_kernel": AT_LEAST_1,
    "mapping.mask_relative_threshold": NONNEGATIVE,
    "mapping.rgb_boundary_threshold": NONNEGATIVE,
    "mapping.densify_every": AT_LEAST_1,
    "mapping.densify_offset": NONNEGATIVE,
    "mapping.densify_grad": NONNEGATIVE,
    "mapping.percent_dense": NONNEGATIVE,
    "mapping.extent": POSITIVE,
    "mapping.opacity_prune": UNIT,
    "mapping.size_prune": POSITIVE,
    "mapping.opacity_reset_every": AT_LEAST_1,
    "mapping.post_process_iters": NONNEGATIVE,
    # run
    "run.checkpoint_every": NONNEGATIVE,
    # traced knobs: learning rates, decay, loss weight, damping, thresholds
    "hyper.lr_means_init": NONNEGATIVE,
    "hyper.lr_means_final": NONNEGATIVE,
    "hyper.lr_tau": POSITIVE,
    "hyper.lr_colors": NONNEGATIVE,
    "hyper.lr_opacities": NONNEGATIVE,
    "hyper.lr_scales": NONNEGATIVE,
    "hyper.lr_quats": NONNEGATIVE,
    "hyper.alpha": UNIT,
    "hyper.ba_lm": NONNEGATIVE,
    "hyper.ba_ep": NONNEGATIVE,
    "hyper.global_lm": NONNEGATIVE,
    "hyper.global_ep": NONNEGATIVE,
    "hyper.motion_thresh": NONNEGATIVE,
    "hyper.keyframe_thresh": NONNEGATIVE,
}

# list keys that need at least one value
NONEMPTY = ("mapping.pyramid_scales",)


def _leaves(node: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """(dotted key, value) of every field of a config dataclass, nested sections flattened."""
    out = []
    for f in dataclasses.fields(node):
        key = f"{prefix}{f.name}"
        value = getattr(node, f.name)
        if dataclasses.is_dataclass(value):
            out += _leaves(value, f"{key}.")
        else:
            out.append((key, value))
    return out


def _numbers(value: Any) -> list[float]:
    """The numbers of a scalar or list value (booleans and strings are not numbers)."""
    items = value if isinstance(value, tuple) else (value,)
    return [v for v in items if isinstance(v, (int, float)) and not isinstance(v, bool)]


def range_error(key: str, value: Any) -> str | None:
    """The one-line error of `key`'s value, or None when it is in range and finite."""
    shown = list(value) if isinstance(value, tuple) else value
    if key in NONEMPTY and not value:
        return f"config key '{key}': needs at least one value, got {shown}"
    numbers = _numbers(value)
    if any(isinstance(x, float) and not math.isfinite(x) for x in numbers):
        return f"config key '{key}': must be a finite number, got {shown}"
    bound = RANGES.get(key)
    if bound is not None and not all(bound.holds(x) for x in numbers):
        return f"config key '{key}': must be {bound.describe()}, got {shown}"
    return None


def check_ranges(cfg: Any) -> None:
    """Raise a one-line UserError naming the first key of `cfg` (a `SlamConfig`) out of range.

    Raises:
        UserError: a value outside its `RANGES` interval, an empty `NONEMPTY` list, or a
            non-finite float anywhere in the config.
    """
    for key, value in _leaves(cfg):
        message = range_error(key, value)
        if message is not None:
            raise UserError(message)
