"""`igslam ate GT EST`: ATE RMSE (m) between a ground-truth and an estimated trajectory file."""

from __future__ import annotations

import argparse
import sys

from igslam_jax.errors import UserError
from igslam_jax.eval.ate import ALIGNMENTS, ate_result_from_files


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("gt", metavar="GT", help="ground truth: TUM file or EuRoC data.csv")
    parser.add_argument("est", metavar="EST", help="estimate: TUM file (camera-to-world)")
    parser.add_argument(
        "--align",
        choices=ALIGNMENTS,
        default="sim3",
        help="Umeyama alignment of the estimate: sim3 (monocular, default), se3 or none",
    )
    parser.add_argument(
        "--max-diff",
        type=float,
        default=0.01,
        metavar="S",
        help="largest timestamp difference (s) for associating poses (default 0.01)",
    )


def main(args: argparse.Namespace) -> int:
    if not 0 <= args.max_diff < float("inf"):
        raise UserError(f"--max-diff: must be a number of seconds >= 0, got {args.max_diff}")
    r = ate_result_from_files(args.gt, args.est, args.align, args.max_diff)
    print(f"{r.rmse:.6f}")
    print(
        f"ATE RMSE {r.rmse:.6f} m ({args.align}), {r.num_matched} associated poses "
        f"(GT {r.num_gt}, estimate {r.num_est}), scale {r.scale:.6f}",
        file=sys.stderr,
    )
    return 0
