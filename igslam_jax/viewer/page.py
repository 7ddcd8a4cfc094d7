"""The viser page of a run: the map as splats, the trajectories, the keyframes, the metrics.

Scene nodes (names are stable, so a live run replaces them in place):

* `/map`: the Gaussians as splats;
* `/trajectory/estimate` and `/trajectory/ground_truth`: polylines of camera positions;
* `/keyframes/frame%06d`: one frustum per keyframe with its input frame as the thumbnail.
  Clicking one moves the viewer's camera to that keyframe and selects it in the panel.

The panel holds the metrics (a table and the per-frame PSNR / depth error plot) and the
selected keyframe, shown as its input frame or as the map rendered from its pose (the toggle).
Callbacks run on viser's threads; the `show_*` methods may be called from any thread.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping, Sequence

import numpy as onp
import viser

from igslam_jax.viewer.scene import (
    Camera,
    Keyframe,
    Splats,
    scene_scale,
    thumbnail,
    up_direction,
)

ESTIMATE_RGB = (31, 119, 180)
GROUND_TRUTH_RGB = (214, 39, 40)
KEYFRAME_RGB = (40, 40, 40)
SELECTED_RGB = (255, 127, 14)
LINE_PIXELS = 2.0
FRUSTUM_FRACTION = 0.025  # frustum depth as a fraction of the scene's size
SHOW = ("input frame", "rendered map")

# the panel's table: metrics.json keys and how they read
METRIC_ROWS = (
    ("ate_rmse_m", "ATE RMSE [m]", ".4f"),
    ("psnr", "PSNR [dB]", ".2f"),
    ("ssim", "SSIM", ".3f"),
    ("lpips", "LPIPS", ".3f"),
    ("depth_l1_cm", "depth L1 [cm]", ".2f"),
    ("fps", "fps", ".2f"),
    ("num_frames", "frames", "d"),
    ("num_keyframes", "keyframes", "d"),
    ("num_gaussians", "Gaussians", "d"),
    ("total_seconds", "total [s]", ".1f"),
    ("peak_rss_mb", "peak RSS [MiB]", ".0f"),
)


def polyline(points: onp.ndarray) -> onp.ndarray:
    """Segments joining consecutive finite points.  points: (N, 3); returns (M, 2, 3) with
    M < N (a segment touching a non-finite point is left out)."""
    p = onp.asarray(points, onp.float32).reshape(-1, 3)
    seg = onp.stack([p[:-1], p[1:]], axis=1)
    return seg[onp.all(onp.isfinite(seg), axis=(1, 2))]


def metrics_markdown(metrics: Mapping) -> str:
    """The panel's table of a `metrics.json` record (rows for the keys it holds)."""
    rows = ["| metric | value |", "|---|---|"]
    for key, label, spec in METRIC_ROWS:
        if key in metrics:
            v = metrics[key]
            rows.append(f"| {label} | {'n/a' if v is None else format(v, spec)} |")
    overflow = {k: v for k, v in (metrics.get("overflow") or {}).items() if v}
    if overflow:
        rows.append(f"| overflow | {', '.join(f'{k} {v}' for k, v in overflow.items())} |")
    return "\n".join(rows)


class Page:
    """A run's page on a viser server.

    Args:
        server: the viser server.
        camera: the input frames' camera (frustum shape and the camera a keyframe jumps to).
        render: the map rendered from a keyframe's pose, (H, W, 3) uint8; None = the toggle
            offers the input frame only.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        camera: Camera,
        render: Callable[[Keyframe], onp.ndarray] | None = None,
    ):
        self.server = server
        self.camera = camera
        self._render = render
        self._lock = threading.Lock()
        self._frusta: dict[int, viser.CameraFrustumHandle] = {}
        self._keyframes: dict[int, Keyframe] = {}
        self._selected: int | None = None
        self._size = 1.0
        self._plot = None
        server.scene.world_axes.visible = False
        with server.gui.add_folder("Run"):
            self._status = server.gui.add_markdown("")
            self._table = server.gui.add_markdown("")
        with server.gui.add_folder("Keyframe"):
            self._caption = server.gui.add_markdown("Click a keyframe's frustum.")
            self._show = server.gui.add_button_group("Show", SHOW if render else SHOW[:1])
            self._image = server.gui.add_image(
                onp.zeros((camera.height, camera.width, 3), onp.uint8), visible=False
            )
        self._show.on_click(lambda _: self._refresh_selection())

    def set_initial_view(self, c2w: onp.ndarray, points: onp.ndarray) -> None:
        """Where a newly opened page looks from: behind and above the cameras `c2w` (K, 4, 4),
        at the median of `points` (M, 3) (the map), with the cameras' mean up as the scene's."""
        c2w = onp.asarray(c2w, onp.float64).reshape(-1, 4, 4)
        points = onp.asarray(points, onp.float64).reshape(-1, 3)
        if len(c2w) == 0:
            return
        centers = c2w[:, :3, 3]
        up, forward = up_direction(c2w), c2w[:, :3, 2].mean(axis=0)
        size = max(scene_scale(centers), self._size)
        self.server.scene.set_up_direction(up)
        self.server.initial_camera.position = (
            centers.mean(axis=0) - 0.5 * size * forward + 0.3 * size * up
        )
        self.server.initial_camera.look_at = (
            onp.median(points, axis=0) if len(points) else centers.mean(axis=0) + forward
        )
        self.server.initial_camera.up = up

    def show_status(self, text: str) -> None:
        self._status.content = text

    def show_metrics(self, metrics: Mapping) -> None:
        """The metrics table, and the per-frame PSNR / depth error plot of `per_frame`."""
        self._table.content = metrics_markdown(metrics)
        rows = metrics.get("per_frame") or []
        if not rows:
            return
        x = onp.asarray([r["frame"] for r in rows], onp.float64)
        data, series = [x], [viser.uplot.Series(label="frame")]
        axes = [viser.uplot.Axis(label="frame")]
        for key, label, color, side in (
            ("psnr", "PSNR [dB]", "#1f77b4", 3),
            ("depth_l1_cm", "depth L1 [cm]", "#d62728", 1),
        ):
            y = onp.asarray([onp.nan if r.get(key) is None else r[key] for r in rows], float)
            if onp.isfinite(y).any():
                data.append(y)
                series.append(viser.uplot.Series(label=label, stroke=color, width=2, scale=key))
                axes.append(viser.uplot.Axis(scale=key, side=side, label=label))
        if len(data) < 2:
            return
        if self._plot is not None:
            self._plot.remove()
        with self.server.gui.add_folder("Per frame"):
            self._plot = self.server.gui.add_uplot(
                tuple(data), tuple(series), axes=tuple(axes), title="evaluation frames",
                scales={"x": viser.uplot.Scale(time=False)}, aspect=1.6,
            )  # fmt: skip

    def show_map(self, splats: Splats) -> None:
        """Replace the splats; the scene's size (for frusta) follows the map's extent."""
        if len(splats):
            lo, hi = onp.percentile(splats.centers, [2, 98], axis=0)
            self._resize(scene_scale(onp.stack([lo, hi])))
        self.server.scene.add_gaussian_splats(
            "/map", splats.centers, splats.covariances, splats.rgbs, splats.opacities
        )

    def show_trajectories(self, estimate: onp.ndarray, ground_truth: onp.ndarray | None) -> None:
        """The estimated positions (N, 3) and the ground truth (M, 3) in the map frame, or None."""
        for name, points, rgb in (
            ("estimate", estimate, ESTIMATE_RGB),
            ("ground_truth", ground_truth, GROUND_TRUTH_RGB),
        ):
            seg = onp.zeros((0, 2, 3), onp.float32) if points is None else polyline(points)
            self.server.scene.add_line_segments(
                f"/trajectory/{name}", seg, rgb, thickness=LINE_PIXELS, thickness_units="screen"
            )
        if not self._frusta:
            self._resize(scene_scale(estimate))

    def show_keyframes(self, keyframes: Sequence[Keyframe]) -> None:
        """Make the frusta those of `keyframes`: new ones added, moved ones moved, gone ones
        removed (a live tracker refines and drops keyframes)."""
        with self._lock:
            new = {k.frame: k for k in keyframes}
            for frame in [f for f in self._frusta if f not in new]:
                self._frusta.pop(frame).remove()
            for frame, kf in new.items():
                old = self._keyframes.get(frame)
                if frame not in self._frusta:
                    self._add_frustum(kf)
                elif not onp.array_equal(old.c2w, kf.c2w):
                    wxyz, position = _pose(kf.c2w)
                    self._frusta[frame].wxyz, self._frusta[frame].position = wxyz, position
            self._keyframes = new
        if self._selected in new:
            self._refresh_selection()

    def _add_frustum(self, kf: Keyframe) -> None:
        wxyz, position = _pose(kf.c2w)
        handle = self.server.scene.add_camera_frustum(
            f"/keyframes/frame{kf.frame:06d}",
            fov=self.camera.fov,
            aspect=self.camera.aspect,
            scale=FRUSTUM_FRACTION * self._size,
            thickness=LINE_PIXELS,
            thickness_units="screen",
            color=SELECTED_RGB if kf.frame == self._selected else KEYFRAME_RGB,
            image=None if kf.image is None else thumbnail(kf.image),
            wxyz=wxyz,
            position=position,
        )
        handle.on_click(lambda event, frame=kf.frame: self._select(frame, event.client))
        self._frusta[kf.frame] = handle

    def _resize(self, size: float) -> None:
        """Scale the frusta to a scene of `size` when it differs from the last by > 25 %."""
        if abs(size - self._size) <= 0.25 * self._size:
            return
        self._size = size
        with self._lock:
            for handle in self._frusta.values():
                handle.scale = FRUSTUM_FRACTION * size

    def _select(self, frame: int, client: viser.ClientHandle | None) -> None:
        with self._lock:
            kf = self._keyframes.get(frame)
            if kf is None:
                return
            previous, self._selected = self._selected, frame
            if previous in self._frusta:
                self._frusta[previous].color = KEYFRAME_RGB
            self._frusta[frame].color = SELECTED_RGB
        if client is not None:
            wxyz, position = _pose(kf.c2w)
            with client.atomic():
                client.camera.fov = self.camera.fov
                client.camera.wxyz = wxyz
                client.camera.position = position
        self._refresh_selection()

    def _refresh_selection(self) -> None:
        """The panel's image: the selected keyframe as the toggle asks."""
        kf = self._keyframes.get(self._selected) if self._selected is not None else None
        if kf is None:
            return
        if self._show.value == SHOW[1] and self._render is not None:
            image, what, missing = self._render(kf), "the map from its pose", "no map yet"
        else:
            image, what, missing = kf.image, "its input frame", "its frame could not be read"
        self._caption.content = (
            f"Keyframe at frame {kf.frame}: {what if image is not None else missing}."
        )
        if image is None:
            self._image.visible = False
            return
        self._image.image = image
        self._image.visible = True


def _pose(c2w: onp.ndarray) -> tuple[onp.ndarray, onp.ndarray]:
    """(wxyz (4,), position (3,)) of a camera->world (4, 4) pose."""
    so3 = viser.transforms.SO3.from_matrix(onp.asarray(c2w, onp.float64)[:3, :3])
    return so3.wxyz, onp.asarray(c2w, onp.float64)[:3, 3]
