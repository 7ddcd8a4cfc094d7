"""`igslam view RUN_DIR [--port P]`: a web page of a finished run, served until Ctrl-C.

The page (`igslam_jax.viewer.page`) holds the Gaussian map as splats, the estimated and the
ground-truth trajectories, one camera frustum per keyframe (its input frame as thumbnail; a
click moves the view there), the metrics of `metrics.json` with the per-frame PSNR and depth
error, and the selected keyframe as its input frame or as the map rendered from its pose. It
listens on localhost only; the command prints the URL and the SSH forwarding command for
viewing it from another machine. Needs the `viewer` extra (viser).
"""

from __future__ import annotations

import argparse
import os
import sys
import threading

import numpy as onp

from igslam_jax.viewer import DEFAULT_PORT, require_viser

PORT_HELP = "port of the web page (default %(default)s; 0 = any free port)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a finished run directory")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, metavar="P", help=PORT_HELP)


def main(args: argparse.Namespace) -> int:
    require_viser()
    from igslam_jax.viewer.page import Page
    from igslam_jax.viewer.render import MapRenderer
    from igslam_jax.viewer.run_dir import load_run
    from igslam_jax.viewer.scene import splats, valid_gaussians
    from igslam_jax.viewer.server import address_lines, start_server

    run = load_run(args.run_dir)
    server = start_server(args.port)
    renderer = MapRenderer(run.cfg.mapping, run.camera)
    page = Page(server, run.camera, render=lambda kf: renderer(run.gaussians, kf.c2w))
    page.show_map(splats(valid_gaussians(run.gaussians)))
    page.show_trajectories(run.estimate, run.ground_truth)
    page.show_keyframes(run.keyframes)
    page.set_initial_view(
        onp.asarray([k.c2w for k in run.keyframes]), onp.asarray(run.gaussians.means)
    )
    page.show_metrics(run.metrics)
    page.show_status(f"`{args.run_dir}`")
    for line in address_lines(server.get_port()):
        print(line, flush=True)
    print("viewer: Ctrl-C to stop", flush=True)
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    # Ctrl-C ends the command now. A map render still running on one of viser's callback
    # threads (its first render compiles, minutes on a loaded CPU) would otherwise hold the
    # interpreter's exit until it finishes; the viewer writes nothing that could be cut short.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)
