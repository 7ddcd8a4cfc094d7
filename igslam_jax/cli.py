"""The `igslam` command.

Every sub-command lives in `igslam_jax.commands.<name>` and exposes `add_arguments(parser)` and
`main(args) -> int`. A `UserError` anywhere prints one line and exits with code 2.

With `IGSLAM_JAX_CACHE=DIR` set, compiled programs are kept in JAX's persistent compilation cache
in DIR, so a second run of the same configuration starts in seconds. It is off by default:
reading a cached executable back is not robust on every jax version for XLA:CPU, and a run must
not die of its cache.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from igslam_jax.errors import UserError

# sub-command name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "run": (
        "igslam_jax.commands.run",
        "track and map a sequence end to end (IG-SLAM), evaluate, write a run directory",
    ),
    "track": (
        "igslam_jax.commands.track",
        "track a sequence only: trajectory, keyframes, plot, ATE",
    ),
    "map": (
        "igslam_jax.commands.map",
        "map only, from ground-truth poses and depth (optionally noisy), and evaluate",
    ),
    "eval": (
        "igslam_jax.commands.eval",
        "recompute the metrics of a finished run directory",
    ),
    "view": (
        "igslam_jax.commands.view",
        "serve a web page of a finished run: splats, trajectories, keyframes, metrics",
    ),
    "synth": (
        "igslam_jax.commands.synth",
        "write the built-in synthetic scene in a dataset layout",
    ),
    "inspect": (
        "igslam_jax.commands.inspect",
        "read every frame of a dataset and print a summary (catches bad input early)",
    ),
    "convert-weights": (
        "igslam_jax.commands.convert_weights",
        "convert DROID droid.pth weights to an orbax flax checkpoint",
    ),
    "ate": (
        "igslam_jax.commands.ate",
        "ATE RMSE (m) between a ground-truth and an estimated trajectory",
    ),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="igslam",
        description="JAX-native IG-SLAM: RGB-only dense SLAM with Gaussian splatting.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        importlib.import_module(module).add_arguments(p)
        p.set_defaults(_module=module)
    return parser


def enable_compilation_cache() -> None:
    """Point JAX's persistent compilation cache at $IGSLAM_JAX_CACHE (if set, and not set already)."""
    import jax

    path = os.environ.get("IGSLAM_JAX_CACHE", "")
    if path and jax.config.jax_compilation_cache_dir is None:
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    enable_compilation_cache()
    try:
        return int(importlib.import_module(args._module).main(args) or 0)
    except UserError as e:
        print(f"igslam {args.command}: error: {e}", file=sys.stderr)
        return UserError.exit_code
    except KeyboardInterrupt:
        print(f"igslam {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
