"""`igslam run --viewer`: the run's page, updated after each keyframe while the run goes on.

Host side only: `LiveViewer.update` runs between two compiled steps and reads what the loop
already holds (the step's outputs and the state it returned, before the next step takes it):
the keyframe buffer's poses, stream indices and images when the keyframe count changed, and the
Gaussian buffer at most every `--viewer-map-every` keyframes. The trajectory shown is the
keyframes' (the tracker estimates the other frames only when the run finishes). Any error in
the viewer is reported once and the viewer is switched off; the run goes on. When the process
ends, one line says how many updates the page got and how long they took.
"""

from __future__ import annotations

import argparse
import atexit
import sys
import time

import jax
import numpy as onp

from igslam_jax.config import SlamConfig
from igslam_jax.errors import UserError, brief, warn
from igslam_jax.io.trajectory import quat_xyzw_to_matrix
from igslam_jax.viewer import DEFAULT_PORT, require_viser
from igslam_jax.viewer.scene import (
    Camera,
    Keyframe,
    ground_truth_in_map,
    splats,
    valid_gaussians,
)

MAP_EVERY = 5


def add_viewer_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--viewer", action="store_true", help="serve a live web page of the run (viser)"
    )
    parser.add_argument(
        "--port",
        type=int,
        default=DEFAULT_PORT,
        metavar="P",
        help="port of the --viewer page (default %(default)s; 0 = any free port)",
    )
    parser.add_argument(
        "--viewer-map-every",
        type=int,
        default=MAP_EVERY,
        metavar="N",
        help="send the map to the --viewer page every N keyframes (default %(default)s)",
    )


def c2w_from_poses(poses: onp.ndarray) -> onp.ndarray:
    """Camera->world (K, 4, 4) float64 from the tracker's world->camera `wxyz_xyz` (K, 7)."""
    poses = onp.asarray(poses, onp.float64)
    R = quat_xyzw_to_matrix(poses[:, [1, 2, 3, 0]])  # world->camera rotations
    c2w = onp.tile(onp.eye(4), (len(poses), 1, 1))
    c2w[:, :3, :3] = R.transpose(0, 2, 1)
    c2w[:, :3, 3] = -onp.einsum("kji,kj->ki", R, poses[:, 4:])
    return c2w


class LiveViewer:
    """The page of a running `igslam run`.

    Args:
        server: the viser server of the page.
        camera: the input frames' camera.
        gt_c2w: (N, 4, 4) ground-truth camera->world of the stream, or None.
        align: the run's `eval.align` (how the ground truth is brought to the map frame).
        num_frames: length of the stream (for the status line).
        map_every: send the map every this many new keyframes.
        renderer: a `MapRenderer` (the toggle's rendered view).
    """

    def __init__(
        self, server, camera: Camera, gt_c2w, align: str, num_frames: int, map_every: int,
        renderer,
    ):  # fmt: skip
        from igslam_jax.viewer.page import Page  # viser: imported only when a viewer runs

        self._gt = gt_c2w
        self._align = align
        self._num_frames = num_frames
        self._map_every = map_every
        self._count = 0  # keyframes shown
        self._mapped_at = 0  # keyframe count when the map was last sent
        self._images: dict[int, onp.ndarray] = {}  # stream index -> input frame (uint8)
        self._map = None  # host copy of the last map sent (for the rendered view)
        self._renderer = renderer
        self.updates, self.seconds = 0, 0.0  # page updates made, seconds spent in `update`
        self.page: Page | None = Page(server, camera, render=self.render)

    def render(self, kf: Keyframe) -> onp.ndarray | None:
        """The last map sent, rendered from `kf`'s pose (None before the first)."""
        return None if self._map is None else self._renderer(self._map, kf.c2w)

    def update(self, state, step_out: dict, frame: int) -> None:
        """After the step of stream index `frame`: refresh the page when a keyframe was added
        (or the count changed: the tracker drops redundant keyframes).
        Never raises: the first error is reported and switches the viewer off."""
        if self.page is None:
            return
        t0 = None
        try:
            count = int(step_out["num_keyframes"])  # waits for the step (the progress bar does)
            t0 = time.perf_counter()
            if count != self._count or bool(step_out["is_keyframe"]):
                self._update(state, step_out, frame, count)
        except Exception as e:  # a viewer failure must never stop the run
            warn(f"viewer stopped ({brief(e)}); the run goes on")
            self.page = None
        if t0 is not None:
            self.seconds += time.perf_counter() - t0

    def report(self) -> str:
        return f"viewer: {self.updates} page updates took {self.seconds:.2f} s"

    def _update(self, state, step_out: dict, frame: int, count: int) -> None:
        kf = state.tracker.kf
        poses, frames = jax.device_get((kf.poses[:count], kf.frame[:count]))
        for slot, f in enumerate(frames.tolist()):
            if f not in self._images:
                self._images[f] = onp.asarray(jax.device_get(kf.images[slot]))
        self._images = {f: self._images[f] for f in frames.tolist()}
        c2w = c2w_from_poses(poses)
        keyframes = [
            Keyframe(frame=f, c2w=p, image=self._images[f])
            for f, p in zip(frames, c2w, strict=True)
        ]
        gt = None
        if self._gt is not None:
            gt, _ = ground_truth_in_map(c2w, self._gt[frames], self._align)
        self.page.show_keyframes(keyframes)
        self.page.show_trajectories(c2w[:, :3, 3], gt)
        num_g = int(step_out["num_gaussians"])
        if num_g and (self._map is None or count - self._mapped_at >= self._map_every):
            first = self._map is None
            self._map = jax.device_get(state.mapper.gaussians)
            shown = splats(valid_gaussians(self._map))
            if first:
                self.page.set_initial_view(c2w, shown.centers)
            self._mapped_at = count
            self.page.show_map(shown)
        self.page.show_status(
            f"frame {frame + 1} / {self._num_frames}, {count} keyframes, {num_g} Gaussians"
        )
        self._count = count
        self.updates += 1


def start_live_viewer(args: argparse.Namespace, cfg: SlamConfig, dataset) -> LiveViewer | None:
    """The live viewer `--viewer` asks for (its address printed), or None without it.

    Raises:
        UserError: viser is not installed, `--port` or `--viewer-map-every` is out of range.
    """
    if not args.viewer:
        return None
    require_viser()
    if args.viewer_map_every < 1:
        raise UserError(f"--viewer-map-every: must be >= 1, got {args.viewer_map_every}")
    from igslam_jax.viewer.render import MapRenderer
    from igslam_jax.viewer.server import address_lines, start_server

    server = start_server(args.port)
    camera = Camera.from_config(cfg.camera)
    viewer = LiveViewer(
        server, camera, dataset.gt_poses, cfg.eval.align, len(dataset), args.viewer_map_every,
        MapRenderer(cfg.mapping, camera),
    )  # fmt: skip
    for line in address_lines(server.get_port()):
        print(line, flush=True)
    atexit.register(lambda: print(viewer.report(), file=sys.stderr))
    return viewer
