"""Real-camera nuisances for synthetic frames: auto-exposure steps, vignetting, sensor noise.

Applied to a rendered (motion-blurred, when asked) frame in the order light takes:
vignetting (optics) -> exposure gain -> saturation at 1 -> sensor noise -> 8-bit quantisation.
Every random draw derives from the scene seed (and the frame index for noise), so frames are
reproducible and can be rendered in any order. Motion blur itself is the average of sub-frame
renders along the path (igslam_jax.data.synthetic_sequence); `blur_offsets` gives their times.

- Auto-exposure: a multiplicative gain that holds for 1-2 s, then steps by a factor
  1 +- gain_step * U(0.8, 1.2) (the sign drawn, or towards 1 once the gain leaves
  [1 / GAIN_LIMIT, GAIN_LIMIT]), ramping linearly over `GAIN_RAMP_FRAMES` frames.
- Vignetting: intensity x ((1 - v) + v cos^4 theta), theta the angle of the pixel's ray to the
  optical axis (cos theta = 1 / sqrt(1 + x^2 + y^2), x, y normalised coordinates).
- Noise: Gaussian read noise of std `read_noise` plus shot noise of variance
  `shot_noise * intensity` (intensity in [0, 1]), then rounding to 8 bits.

Shapes:
    rgb: (H, W, 3) float32 in [0, 1]; intrinsics: (4,) fx, fy, cx, cy; gains: (N,) float64
"""

from __future__ import annotations

import dataclasses

import numpy as onp

GAIN_HOLD_S = (1.0, 2.0)  # seconds between exposure steps (uniform)
GAIN_RAMP_FRAMES = 3  # frames over which a step is smoothed
GAIN_LIMIT = 1.8  # the gain stays within [1 / GAIN_LIMIT, GAIN_LIMIT]
_STREAM = 0x6E75  # seeds nuisance generators apart from the scene's own streams
# `igslam synth --nuisance NAME`: data.synthetic values of each nuisance at a realistic level.
PRESETS: dict[str, dict[str, float]] = {
    "exposure": {"gain_step": 0.25},
    "blur": {"blur_exposure": 0.03},  # 30 ms, about a full frame period at 30 Hz
    "noise": {"read_noise": 0.008, "shot_noise": 4e-4},  # ~2 and ~3.6 levels of 255 at mid-gray
    "vignette": {"vignette": 0.6},
    "lowtex": {"lowtex": 0.95},
}


def gain_schedule(num_frames: int, fps: float, step: float, seed: int) -> onp.ndarray:
    """(N,) auto-exposure gain per frame (1 everywhere when step is 0; starts at 1)."""
    gains = onp.ones(num_frames)
    if step <= 0.0 or num_frames < 2:
        return gains
    rng = onp.random.default_rng([seed, _STREAM, 0])
    level, frame = 1.0, 0
    while True:
        frame += max(1, int(round(rng.uniform(*GAIN_HOLD_S) * fps)))
        if frame >= num_frames:
            return gains
        factor = 1.0 + step * rng.uniform(0.8, 1.2)
        up = rng.random() < 0.5
        if level * factor > GAIN_LIMIT:
            up = False
        elif level / factor < 1.0 / GAIN_LIMIT:
            up = True
        new = level * factor if up else level / factor
        ramp = onp.arange(1, num_frames - frame + 1) / GAIN_RAMP_FRAMES
        gains[frame:] = level + (new - level) * onp.minimum(ramp, 1.0)
        level = new


def vignette_factor(width: int, height: int, intrinsics, strength: float) -> onp.ndarray:
    """(H, W) float32 multiplier (1 - strength) + strength * cos^4 of the ray angle."""
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    x = (onp.arange(width) - cx) / fx
    y = (onp.arange(height) - cy) / fy
    cos2 = 1.0 / (1.0 + x[None, :] ** 2 + y[:, None] ** 2)
    return ((1.0 - strength) + strength * cos2**2).astype(onp.float32)


def sensor_noise(
    rgb: onp.ndarray, read_noise: float, shot_noise: float, rng: onp.random.Generator
) -> onp.ndarray:
    """rgb plus Gaussian noise of variance read_noise^2 + shot_noise * rgb, clipped to [0, 1]."""
    var = read_noise**2 + shot_noise * onp.clip(rgb, 0.0, 1.0)
    noisy = rgb + onp.sqrt(var) * rng.standard_normal(rgb.shape)
    return onp.clip(noisy, 0.0, 1.0).astype(onp.float32)


def quantize8(rgb: onp.ndarray) -> onp.ndarray:
    """Round [0, 1] intensities to the 256 levels of an 8-bit image (float32 out)."""
    return (onp.rint(onp.clip(rgb, 0.0, 1.0) * 255.0) / 255.0).astype(onp.float32)


def blur_offsets(exposure: float, samples: int) -> onp.ndarray:
    """(S,) sub-frame times (s, relative to the frame's time) spread evenly over the exposure;
    S odd, so the middle one (index S // 2) is at 0: the frame's ground-truth pose."""
    return exposure * ((onp.arange(samples) + 0.5) / samples - 0.5)


@dataclasses.dataclass(frozen=True)
class Nuisances:
    """The `data.synthetic` nuisance settings (all 0 = off) and the scene seed."""

    seed: int = 0
    gain_step: float = 0.0
    blur_exposure: float = 0.0  # seconds of camera time (0 = no motion blur)
    blur_samples: int = 5
    read_noise: float = 0.0
    shot_noise: float = 0.0
    vignette: float = 0.0
    lowtex: float = 0.0  # contrast removed from the far wall's texture (0 = none, 1 = flat)

    @classmethod
    def from_config(cls, syn) -> Nuisances:
        """From a `SyntheticConfig` (fields of the same names)."""
        return cls(**{f.name: getattr(syn, f.name) for f in dataclasses.fields(cls)})

    @property
    def any(self) -> bool:
        return dataclasses.replace(self, seed=0, blur_samples=5) != Nuisances()

    @property
    def blurred(self) -> bool:
        return self.blur_exposure > 0.0

    @property
    def noisy(self) -> bool:
        return self.read_noise > 0.0 or self.shot_noise > 0.0

    def finish(self, rgb: onp.ndarray, index: int, intrinsics, gain: float) -> onp.ndarray:
        """Vignetting, gain, saturation, noise and quantisation of frame `index`'s render."""
        h, w = rgb.shape[:2]
        out = rgb
        if self.vignette > 0.0:
            out = out * vignette_factor(w, h, intrinsics, self.vignette)[:, :, None]
        if gain != 1.0:
            out = out * onp.float32(gain)
        out = onp.clip(out, 0.0, 1.0).astype(onp.float32)
        if self.noisy:
            rng = onp.random.default_rng([self.seed, _STREAM, 1, index])
            out = quantize8(sensor_noise(out, self.read_noise, self.shot_noise, rng))
        return out
