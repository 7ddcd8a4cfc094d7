"""Configuration: frozen dataclasses for static config, a traced `Hyper` pytree for swept knobs.

Static config (shapes, capacities, iteration counts, backend names, dataset geometry) lives in
frozen, hashable dataclasses that `jit` closes over: changing one recompiles. Everything an
ablation may sweep lives in `Hyper`, a pytree of float32 scalars: `jax.vmap` over a batch of
`Hyper` runs many ablations in one compiled program.

Each `Hyper` knob is declared once, as a field of `HyperConfig` (the YAML `hyper:` section,
with its default); `Hyper` is derived from those fields.

YAML files in `configs/` hold one file per dataset or scene. A file may name a parent with
`inherit_from: other.yaml` (resolved relative to the file, recursively); its keys are merged
over the parent's. Several files given in order (`--config a.yaml --config b.yaml`) merge the
same way: each one's keys over those of the files before it, so an overlay such as
`configs/cpu.yaml` (no `inherit_from`) applies on top of any dataset config. `--set a.b=value`
overrides any key after loading. Unknown keys, values of
the wrong type and inconsistent values (`validate`) are `UserError`s naming the key.

Traced vs static (jaxls habit):

| knob | class | why |
|---|---|---|
| image sizes, capacities (KF_MAX, E_MAX, G_MAX, K_TILE), windows | static | set shapes |
| iteration counts, pyramid scales, densify period | static | set loop lengths / schedules |
| backend, update operator, dataset, switches (mask on/off, loss form) | static | select code |
| learning rates, decay lr_init/lr_final/tau, loss weight alpha | traced (`Hyper`) | swept by ablations |
| BA damping lm/ep (local and global), motion/keyframe thresholds | traced (`Hyper`) | swept, no shape effect |
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import yaml

from igslam_jax.config_ranges import check_ranges
from igslam_jax.errors import UserError

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
if not CONFIG_DIR.is_dir():  # editable/source checkout: configs/ sits at the repository root
    CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


@dataclasses.dataclass(frozen=True)
class CameraConfig:
    """Raw camera and the working (output) geometry, as the DROID-family `cam:` block.

    The loader resizes the raw image to (H_out + 2 H_edge) x (W_out + 2 W_edge), scales the
    intrinsics per axis, then crops H_edge / W_edge pixels from each side.
    """

    H: int = 480  # raw image height (pixels)
    W: int = 640  # raw image width
    fx: float = 320.0  # raw intrinsics (pixels)
    fy: float = 320.0
    cx: float = 319.5
    cy: float = 239.5
    distortion: tuple[float, ...] = ()  # OpenCV (k1, k2, p1, p2[, k3]); empty = none
    H_out: int = 120  # working resolution (multiple of 8); 0 = chosen from the raw size
    W_out: int = 160  # (igslam_jax.data.working_size, configs/own.yaml)
    H_edge: int = 0  # crop per side after resize
    W_edge: int = 0
    png_depth_scale: float = 5000.0  # depth PNG value / scale = metres

    def intrinsics_out(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) at the working resolution after resize and crop."""
        sx = (self.W_out + 2 * self.W_edge) / self.W
        sy = (self.H_out + 2 * self.H_edge) / self.H
        return (
            self.fx * sx,
            self.fy * sy,
            self.cx * sx - self.W_edge,
            self.cy * sy - self.H_edge,
        )


@dataclasses.dataclass(frozen=True)
class SyntheticConfig:
    """The built-in synthetic room (igslam_jax.data.synthetic)."""

    seed: int = 0  # scene layout, textures and camera path are deterministic from this
    room_scale: float = 1.0  # the room's floor extents x this (room for long real trajectories)
    num_frames: int = 100
    fps: float = 30.0  # timestamps = index / fps (the scene's rig; a trajectory has its own)
    # A real camera path (igslam_jax.data.trajectory_path): TUM groundtruth.txt or EuRoC
    # state_groundtruth_estimate0/data.csv; "" = the scene's sinusoidal rig. Sampled at the
    # source camera's rate (TUM 30 Hz, EuRoC 20 Hz) and placed in the room by a rigid transform.
    trajectory: str = ""
    trajectory_start: float = 0.0  # seconds after the file's first pose
    speed: float = 1.0  # the camera moves speed x farther per frame (rig or trajectory)
    # Real-camera nuisances (igslam_jax.data.nuisance), 0 = off, deterministic from the seed.
    gain_step: float = 0.0  # auto-exposure: relative gain step every 1-2 s (e.g. 0.25)
    blur_exposure: float = 0.0  # motion blur: exposure time (s, e.g. 0.03)
    blur_samples: int = 5  # sub-frame renders averaged per blurred frame (odd)
    read_noise: float = 0.0  # Gaussian noise std (intensity in [0, 1]); noise => 8-bit rounding
    shot_noise: float = 0.0  # shot noise variance per unit intensity (e.g. 1e-3)
    vignette: float = 0.0  # weight of the cos^4 falloff (1 = pure cos^4)
    lowtex: float = 0.0  # contrast removed from the far wall (+y) texture (1 = uniform)


@dataclasses.dataclass(frozen=True)
class DataConfig:
    """Which input to read and how to clip it."""

    dataset: str = "synthetic"  # synthetic | tum | replica | scannet | euroc | folder | video
    path: str = ""  # dataset root (folder with the dataset's own layout)
    start_idx: int = 0  # first frame of the associated list (e.g. EuRoC's published clips)
    stride: int = 1  # take every stride-th frame
    max_frames: int = 0  # 0 = all frames
    frame_rate: float = 32.0  # TUM association thinning (keep frames > 1/frame_rate s apart)
    max_time_diff: float = 0.08  # TUM association threshold (s)
    calib: str = ""  # folder/video: calibration file (fx fy cx cy [k1 k2 p1 p2 [k3]])
    synthetic: SyntheticConfig = SyntheticConfig()


@dataclasses.dataclass(frozen=True)
class TrackingConfig:
    """DROID-style frontend and backend; defaults are the values of IG-SLAM's configs."""

    update_operator: str = "matcher"  # matcher (weight-free) | droid (converted weights)
    weights: str = ""  # orbax checkpoint from `igslam convert-weights`
    kf_max: int = 216  # KF_MAX: keyframe buffer capacity
    warmup: int = 8  # keyframes before initialisation
    frontend_window: int = 16  # local BA window (keyframes)
    frontend_radius: int = 2
    frontend_nms: int = 1
    frontend_thresh: float = 25.0  # proximity edge distance threshold
    max_factors: int = 100  # active edges per local-BA update (E_MAX = 2x: active + inactive)
    max_age: int = 25
    beta: float = 0.75  # frame-distance translation/rotation mix
    init_iters: int = 8  # GRU steps per init stage
    iters1: int = 4  # GRU steps per new keyframe
    iters2: int = 2  # extra steps when the keyframe is kept
    ba_iters: int = 2  # GN iterations per GRU step
    init_ba_iters: int = 2  # GN iterations per step of the warmup initialisation
    backend_thresh: float = 25.0
    backend_radius: int = 1
    backend_nms: int = 5
    global_every: int = 10  # global BA every N new keyframes once #KF > frontend_window
    global_iters: int = 6
    global_e_max: int = 1000  # edge capacity of the global-BA graph
    fix_gauge: int = 1  # poses held fixed (DROID 1; IG-SLAM code 0, held by ep damping)
    backsub_quirk: bool = False  # reproduce DROID's t0 back-substitution guard bug
    filler_iters: int = 6  # trajectory filler motion-only steps
    covariance: bool = True  # compute depth covariance after local BA
    # keyframe disparity / variance to full resolution (weight-free matcher; droid: convex):
    # confidence (variance-weighted) | guided (+ image colour, joint bilateral) | bilinear
    upsample: str = "confidence"
    matcher_fb: bool = False  # matcher forward-backward consistency weighting (2x LK cost)
    robust_k: float = 3.0  # matcher: Cauchy reweighting at k x per-edge median |revision| (0 off)


@dataclasses.dataclass(frozen=True)
class MappingConfig:
    """IG-SLAM mapper; defaults are the values of the official code."""

    backend: str = "auto"  # auto (pallas on GPU, reference on CPU) | reference | pallas
    g_max: int = 200_000  # G_MAX: Gaussian capacity
    g_start: int = 16_384  # first capacity bucket; it doubles up to g_max as the map grows
    k_tile: int = 256  # K_TILE: static candidates per 16x16 tile (reference backend)
    tile: int = 16
    near: float = 0.01  # near plane (m)
    window_size: int = 5  # last N keyframes
    random_views: int = 2  # random older mapped keyframes per iteration (at the level's size)
    iters_per_level: int = 8  # mapping_itr_num, per pyramid level
    pyramid_scales: tuple[float, ...] = (0.64, 0.8, 1.0)  # coarse to fine
    theta_base: float = 128.0  # sampling factor; level L uses theta_base / 1.25**(L**2)
    thetas: tuple[float, ...] = ()  # per-level theta (coarse to fine); empty = the rule above
    point_size: float = 0.01  # initial isotropic scale factor p_L = point_size * 1.25**L
    init_scale: str = "knn"  # knn (code: 3-NN rule) | pixel (pixel_scale * sqrt(theta) * z / f)
    pixel_scale: float = 1.0  # init_scale=pixel: sigma in sampled-pixel spacings
    init_opacity: float = 0.5  # opacity of inserted Gaussians (code 0.5)
    insert_mask: str = "all"  # all (code) | uncovered: only where the map's render misses
    uncovered_alpha: float = 0.5  # uncovered: accumulated alpha below this ...
    uncovered_depth: float = 0.1  # ... or |normalised depth - D| > this * D (0 = alpha only)
    adaptive_point_size: bool = False  # p_L = min(0.05, p_L * median depth) (TUM, ScanNet)
    max_depth: float = 100.0  # depth_trunc for initialisation
    covariance_mask: bool = True  # apply the mask (paper); False = code parity (keeps all)
    mask_threshold: float = 0.2  # mask_uncertainty=minmax: on the normalised variance
    mask_kernel: int = 32
    # minmax (paper: min-max normalised depth variance) | relative (sigma_z / z over its median)
    mask_uncertainty: str = "minmax"
    mask_relative_threshold: float = 3.0  # relative: drop above this many medians
    depth_weight: str = "inv_std"  # inv_std (code: 1/sigma) | inv_var (paper) | none
    rgb_boundary_threshold: float = 0.01
    densify_every: int = 150
    densify_offset: int = 50
    densify_grad: float = 2e-4
    percent_dense: float = 0.01  # clone/split size boundary = percent_dense * extent
    extent: float = 6.0  # cameras_extent (MonoGS hard-coded)
    opacity_prune: float = 0.1
    size_prune: float = 0.1  # world-size prune: max scale > size_prune * extent
    opacity_reset_every: int = 200_000
    post_processing: bool = True
    post_process_iters: int = 2000  # beta


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """Evaluation protocol: which frames are scored and how the trajectory is aligned."""

    every: int = 5  # every 5th frame ...
    skip_keyframes: bool = True  # ... skipping (mapped) keyframes
    lpips: bool = True  # compute LPIPS when the [lpips] extra is installed
    align: str = "sim3"  # ATE alignment: sim3 | se3 | none


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Run-level settings."""

    seed: int = 43  # PRNG key (official code seeds 43)
    checkpoint_every: int = 50  # frames between checkpoints (0 = only at the end)


@dataclasses.dataclass(frozen=True)
class HyperConfig:
    """The swept knobs: one field per knob with its default, as read from the YAML `hyper:`
    section. Static and hashable; `to_hyper()` gives the traced `Hyper` with the same fields."""

    lr_means_init: float = 9.6e-4  # 1.6e-4 x spatial_lr_scale 6 (code)
    lr_means_final: float = 9.6e-6  # 1.6e-6 x 6
    lr_tau: float = 3000.0  # decay constant tau (global iterations)
    lr_colors: float = 7.05e-4  # RGB colour (f_dc 2.5e-3 x C0)
    lr_opacities: float = 5e-2
    lr_scales: float = 6e-3  # 1e-3 x 6
    lr_quats: float = 1e-3
    alpha: float = 0.5  # colour weight of the mapping loss
    ba_lm: float = 1e-4  # local BA damping
    ba_ep: float = 0.1
    global_lm: float = 1e-4  # global BA damping
    global_ep: float = 0.1
    motion_thresh: float = 4.0  # motion filter mean flow (1/8-grid pixels)
    keyframe_thresh: float = 4.0  # redundant-keyframe distance

    def to_hyper(self, **overrides: float) -> Hyper:
        """The traced knobs: these values (or `overrides` by name) as float32 scalars."""
        values = {**dataclasses.asdict(self), **overrides}
        return Hyper(**{k: jnp.asarray(v, jnp.float32) for k, v in values.items()})


Hyper = jax.tree_util.register_dataclass(
    dataclasses.make_dataclass(
        "Hyper",
        [(f.name, jax.Array) for f in dataclasses.fields(HyperConfig)],
        frozen=True,
        namespace={
            "__doc__": "Traced, vmappable knobs: the fields of `HyperConfig` as float32 scalars "
            "(or with a leading batch axis under vmap).",
            "__module__": __name__,
        },
    )
)


@dataclasses.dataclass(frozen=True)
class SlamConfig:
    """The whole static configuration."""

    data: DataConfig = DataConfig()
    camera: CameraConfig = CameraConfig()
    tracking: TrackingConfig = TrackingConfig()
    mapping: MappingConfig = MappingConfig()
    eval: EvalConfig = EvalConfig()
    run: RunConfig = RunConfig()
    hyper: HyperConfig = HyperConfig()


def program_config(cfg: SlamConfig) -> SlamConfig:
    """The part of `cfg` that compiled programs read, for closing programs over.

    `data`, `run` and `hyper` go back to their defaults (the swept values are traced, in
    `Hyper`) and the camera keeps only its working size H_out x W_out (the intrinsics are
    arrays in the tracker state). So one compiled program serves every run that agrees on the
    working size and the tracking, mapping and evaluation settings, whatever its sequence,
    camera, depth scale, checkpoint cadence or `Hyper` values.
    """
    camera = CameraConfig(H_out=cfg.camera.H_out, W_out=cfg.camera.W_out)
    return dataclasses.replace(
        cfg, data=DataConfig(), camera=camera, run=RunConfig(), hyper=HyperConfig()
    )


def stack_hypers(hypers: list[Hyper]) -> Hyper:
    """Stack Hyper pytrees along a new leading batch axis (for `jax.vmap`)."""
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *hypers)


# ----------------------------------------------------------------------------------------------
# YAML loading, inheritance, overrides and type checking


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def _read_yaml(path: Path, seen: tuple[Path, ...] = ()) -> dict:
    path = Path(path)
    if not path.is_file():
        alt = CONFIG_DIR / path.name
        if not path.is_absolute() and alt.is_file() and not path.parent.parts:
            path = alt
        else:
            raise UserError(f"{path}: config file not found")
    path = path.resolve()
    if path in seen:
        raise UserError(f"{path}: inherit_from cycle")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        raise UserError(f"{path}{line}: invalid YAML ({getattr(e, 'problem', e)})") from None
    except (OSError, UnicodeDecodeError) as e:
        raise UserError(f"{path}: cannot read config file ({e})") from None
    if doc is None:
        raise UserError(
            f"{path}: empty config file (no settings); give the sections to change, or "
            "'inherit_from: synthetic.yaml' for the built-in scene"
        )
    if not isinstance(doc, dict):
        raise UserError(f"{path}: a config file must hold a mapping of sections")
    parent = doc.pop("inherit_from", None)
    if parent is None:
        return doc
    parent_path = Path(parent)
    if not parent_path.is_absolute():
        parent_path = path.parent / parent_path
    return _merge(_read_yaml(parent_path, seen + (path,)), doc)


def _coerce(value: Any, tp: Any, key: str) -> Any:
    """Check/convert a YAML value to the annotated type, or raise a UserError naming `key`."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise UserError(f"config key '{key}': expected a mapping, got {value!r}")
        return _build(tp, value, key)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise UserError(f"config key '{key}': expected a list, got {value!r}")
        (elem, _) = typing.get_args(tp)
        return tuple(_coerce(v, elem, f"{key}[{i}]") for i, v in enumerate(value))
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _coerce(value, args[0], key)
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise UserError(f"config key '{key}': expected true/false, got {value!r}")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise UserError(f"config key '{key}': expected an integer, got {value!r}")
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str):
            try:
                return float(value)
            except ValueError:
                pass
        raise UserError(f"config key '{key}': expected a number, got {value!r}")
    if tp is str:
        if isinstance(value, str):
            return value
        raise UserError(f"config key '{key}': expected a string, got {value!r}")
    raise TypeError(f"unsupported config type {tp} for {key}")


def _build(cls: type, values: dict, prefix: str = "") -> Any:
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    kwargs = {}
    for k, v in values.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if k not in names:
            raise UserError(f"unknown config key '{key}'")
        kwargs[k] = _coerce(v, hints[k], key)
    return cls(**kwargs)


def parse_override(item: str) -> tuple[list[str], Any]:
    """Parse one ``a.b=value`` override; the value is read as YAML (numbers, lists, booleans)."""
    if "=" not in item:
        raise UserError(f"--set '{item}': expected key=value")
    key, raw = item.split("=", 1)
    key = key.strip()
    if not key:
        raise UserError(f"--set '{item}': empty key")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    return key.split("."), value


def apply_overrides(doc: dict, overrides: list[str]) -> dict:
    """Apply ``a.b=value`` overrides to a config mapping (returns a new mapping)."""
    doc = _merge({}, doc)
    for item in overrides:
        parts, value = parse_override(item)
        node = doc
        for p in parts[:-1]:
            child = node.get(p)
            if not isinstance(child, dict):
                child = {}
                node[p] = child
            node = child
        node[parts[-1]] = value
    return doc


def config_from_dict(doc: dict) -> SlamConfig:
    """Build a typed `SlamConfig` from a (merged) mapping, validating every key."""
    return _build(SlamConfig, doc)


ConfigPaths = str | Path | Sequence[str | Path] | None


def config_doc(path: ConfigPaths = None, overrides: list[str] | tuple[str, ...] = ()) -> dict:
    """The mapping `load_config` builds from: the YAML file(s) with `inherit_from` resolved,
    merged in order, and the ``a.b=value`` overrides applied, not yet checked (shows which keys
    are set at all)."""
    if path is None or isinstance(path, (str, Path)):
        paths = [CONFIG_DIR / "synthetic.yaml" if path is None else path]
    else:
        paths = list(path) or [CONFIG_DIR / "synthetic.yaml"]
    doc: dict = {}
    for p in paths:  # each file over the ones before it, as a file over its inherit_from parent
        doc = _merge(doc, _read_yaml(Path(p)))
    return apply_overrides(doc, list(overrides))


def load_config(
    path: ConfigPaths = None, overrides: list[str] | tuple[str, ...] = ()
) -> SlamConfig:
    """Load a YAML config (with `inherit_from`), or several merged in order (a list of paths),
    and apply ``a.b=value`` overrides.

    With no path, the built-in synthetic scene's config (`configs/synthetic.yaml`) is used.
    """
    cfg = config_from_dict(config_doc(path, overrides))
    validate(cfg)
    return cfg


def validate(cfg: SlamConfig) -> None:
    """Raise a one-line UserError naming the key of the first inconsistent value of `cfg`.

    Only what the config decides on its own: the range of every number
    (`config_ranges.check_ranges`: sizes, capacities, intrinsics, counts, knobs), choices, and
    capacities against windows; what depends on the data (frame counts, image sizes) is checked
    where the data is read. H_out / W_out = 0 (chosen from the frames) passes.
    """
    # imported here: these modules import this one
    from igslam_jax.data.registry import READERS
    from igslam_jax.eval.ate import EVAL_ALIGN, check_alignment
    from igslam_jax.mapping.init import INIT_SCALES
    from igslam_jax.mapping.losses import DEPTH_WEIGHTS
    from igslam_jax.mapping.mapper import INSERT_MASKS
    from igslam_jax.mapping.mask import UNCERTAINTIES
    from igslam_jax.mapping.render import BACKENDS
    from igslam_jax.tracking.frontend import WINDOW_MARGIN
    from igslam_jax.tracking.operator import OPERATORS, UPSAMPLERS

    check_ranges(cfg)
    cam, tc, mc = cfg.camera, cfg.tracking, cfg.mapping
    if cam.H_out % 8 or cam.W_out % 8:
        raise UserError(
            f"config keys 'camera.H_out/W_out': must be multiples of 8, got {cam.H_out}x{cam.W_out}"
        )
    if tc.update_operator not in OPERATORS:
        raise UserError(
            f"config key 'tracking.update_operator': expected one of {', '.join(OPERATORS)}, "
            f"got {tc.update_operator!r}"
        )
    if tc.upsample not in UPSAMPLERS:
        raise UserError(
            f"config key 'tracking.upsample': expected one of {', '.join(UPSAMPLERS)}, "
            f"got {tc.upsample!r}"
        )
    if tc.update_operator == "droid" and not tc.weights:
        raise UserError("config key 'tracking.weights': empty; the droid operator needs one")
    if tc.kf_max < tc.frontend_window + WINDOW_MARGIN:
        raise UserError(
            f"config key 'tracking.kf_max': must be >= frontend_window + {WINDOW_MARGIN}"
            f" = {tc.frontend_window + WINDOW_MARGIN}, got {tc.kf_max}"
        )
    if tc.warmup < 4 or tc.warmup > tc.frontend_window:
        raise UserError(
            f"config key 'tracking.warmup': must be in [4, frontend_window], got {tc.warmup}"
        )
    if mc.thetas and len(mc.thetas) != len(mc.pyramid_scales):
        raise UserError(
            f"config key 'mapping.thetas': {len(mc.thetas)} values for "
            f"{len(mc.pyramid_scales)} pyramid scales"
        )
    if any(not t >= 1.0 for t in mc.thetas):
        raise UserError(f"config key 'mapping.thetas': values must be >= 1, got {mc.thetas}")
    if mc.init_scale not in INIT_SCALES:
        raise UserError(f"config key 'mapping.init_scale': expected one of {INIT_SCALES}")
    if mc.insert_mask not in INSERT_MASKS:
        raise UserError(f"config key 'mapping.insert_mask': expected one of {INSERT_MASKS}")
    if not 0.0 < mc.init_opacity < 1.0:
        raise UserError("config key 'mapping.init_opacity': must be in (0, 1)")
    if mc.mask_uncertainty not in UNCERTAINTIES:
        raise UserError(
            f"config key 'mapping.mask_uncertainty': expected one of {', '.join(UNCERTAINTIES)}, "
            f"got {mc.mask_uncertainty!r}"
        )
    if mc.depth_weight not in DEPTH_WEIGHTS:
        raise UserError(
            f"config key 'mapping.depth_weight': expected one of {', '.join(DEPTH_WEIGHTS)}, "
            f"got {mc.depth_weight!r}"
        )
    if mc.backend not in BACKENDS:
        raise UserError(f"config key 'mapping.backend': expected one of {BACKENDS}")
    if cfg.eval.every < 1:
        raise UserError(f"config key 'eval.every': must be >= 1, got {cfg.eval.every}")
    check_alignment(cfg.eval.align, EVAL_ALIGN)
    data = cfg.data
    if data.dataset not in READERS:
        raise UserError(
            f"config key 'data.dataset': unknown dataset {data.dataset!r} "
            f"(one of {', '.join(READERS)})"
        )
    if data.stride < 1:
        raise UserError(f"config key 'data.stride': must be >= 1, got {data.stride}")
    if data.start_idx < 0 or data.max_frames < 0:
        raise UserError("config keys 'data.start_idx' and 'data.max_frames' must be >= 0")
    _validate_synthetic(data.synthetic)


_NONNEGATIVE_SYNTHETIC = ("gain_step", "blur_exposure", "read_noise", "shot_noise", "vignette")


def _validate_synthetic(syn: SyntheticConfig) -> None:
    """The `data.synthetic` part of `validate`."""
    if syn.num_frames < 1:
        raise UserError(
            f"config key 'data.synthetic.num_frames': must be >= 1, got {syn.num_frames}"
        )
    if not syn.fps > 0:
        raise UserError(f"config key 'data.synthetic.fps': must be > 0, got {syn.fps}")
    for key in ("speed", "room_scale"):
        if not getattr(syn, key) > 0:
            raise UserError(
                f"config key 'data.synthetic.{key}': must be > 0, got {getattr(syn, key)}"
            )
    if syn.trajectory_start < 0:
        raise UserError(
            f"config key 'data.synthetic.trajectory_start': must be >= 0, "
            f"got {syn.trajectory_start}"
        )
    for key in _NONNEGATIVE_SYNTHETIC:
        if not getattr(syn, key) >= 0:
            raise UserError(f"config key 'data.synthetic.{key}': must be >= 0")
    if not 0 <= syn.vignette <= 1 or not 0 <= syn.lowtex <= 1:
        raise UserError("config keys 'data.synthetic.vignette' and 'lowtex' must be in [0, 1]")
    if syn.blur_samples < 1 or syn.blur_samples % 2 == 0:
        raise UserError(
            f"config key 'data.synthetic.blur_samples': must be odd and >= 1, "
            f"got {syn.blur_samples}"
        )


def config_to_dict(cfg: Any) -> dict:
    """Plain-python (YAML/JSON-serialisable) form of a config dataclass."""

    def conv(x: Any) -> Any:
        if dataclasses.is_dataclass(x):
            return {f.name: conv(getattr(x, f.name)) for f in dataclasses.fields(x)}
        if isinstance(x, tuple):
            return [conv(v) for v in x]
        return x

    return conv(cfg)
