"""Keyframe-depth ablation: upsampler x covariance mask x depth weight, full `igslam run`s.

Each row is one `igslam run` (tracking, mapping, post-processing, evaluation) with the shipped
config and only the ablated keys changed:

* `tracking.upsample`: bilinear | confidence (default) | guided (how the BA grid's disparity and
  variance reach full resolution);
* `mapping.covariance_mask` / `mapping.mask_uncertainty`: off | minmax (the paper's min-max
  normalised depth variance) | relative (sigma_z / z over its image median);
* `mapping.depth_weight`: inv_std (official code) | inv_var (paper) | none.

Scenes: the built-in room (`igslam run` with no flags but the ablated keys) and the tracking
benchmark's real-motion sequences (`--seq NAME`, written by experiments/bench_tracking.py,
run with configs/tum.yaml + configs/cpu.yaml and the sequence's camera keys).

Columns: PSNR (after post-processing), rendered-map depth L1, the keyframe depth error that
tracking hands the mapper (median relative, L1), Gaussians and the run's `total_seconds`
(tracking, mapping and the finish phase, compilation included, evaluation not). A run folder
that already holds a metrics.json is read back, not run again (`--runs`, by default under
~/.cache/igslam_jax/).

    python experiments/ablate_keyframe_depth.py [--seq fr2_desk_x2_320_s0_n120 ...]
        [--variants NAME ...] [--no-builtin] [--existing] [--out experiments/results]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import publish, table_row  # noqa: E402
from bench_tracking import CACHE, _igslam, _run, full_set, quick_set  # noqa: E402

VARIANTS = {  # name -> --set keys
    "bilinear, mask off": ["tracking.upsample=bilinear", "mapping.covariance_mask=false"],
    "bilinear, minmax mask": ["tracking.upsample=bilinear", "mapping.mask_uncertainty=minmax"],
    "bilinear, relative mask": ["tracking.upsample=bilinear", "mapping.mask_uncertainty=relative"],
    "confidence, mask off": ["tracking.upsample=confidence", "mapping.covariance_mask=false"],
    "confidence, minmax mask": ["tracking.upsample=confidence", "mapping.mask_uncertainty=minmax"],
    "confidence, relative mask": [
        "tracking.upsample=confidence",
        "mapping.mask_uncertainty=relative",
    ],
    "guided, relative mask": ["tracking.upsample=guided", "mapping.mask_uncertainty=relative"],
    "confidence, relative mask, inv_var": [
        "tracking.upsample=confidence",
        "mapping.mask_uncertainty=relative",
        "mapping.depth_weight=inv_var",
    ],
    "confidence, relative mask, no weight": [
        "tracking.upsample=confidence",
        "mapping.mask_uncertainty=relative",
        "mapping.depth_weight=none",
    ],
}
COLUMNS = [
    ("scene", "scene", ""),
    ("variant", "variant", ""),
    ("PSNR dB", "psnr", ".2f"),
    ("depth L1 cm", "depth_l1_cm", ".2f"),
    ("KF depth median %", "kf_rel", ".2f"),
    ("KF depth L1 cm", "kf_depth_l1_cm", ".2f"),
    ("ATE cm", "ate_cm", ".2f"),
    ("Gaussians", "num_gaussians", ""),
    ("run s", "run_s", ".0f"),
    ("note", "note", ""),
]


def run_name(scene: str, variant: str) -> str:
    """The run folder's name."""
    return f"{scene}__{variant.replace(', ', '_').replace(' ', '-')}"


def run_one(scene: str, variant: str, runs: Path) -> dict:
    """One `igslam run` of a scene ("builtin" or a benchmark sequence name) and variant, in a
    folder under `runs`."""
    run_dir = runs / run_name(scene, variant)
    cmd = [*_igslam(), "run", "--out", str(run_dir), "--no-progress"]
    sets = list(VARIANTS[variant])
    if scene != "builtin":
        seqs = {s.name: s for s in full_set(None) + quick_set(None)}
        folder = CACHE / "bench_tracking" / scene
        if not (folder / "igslam.yaml").is_file():
            sys.exit(f"{folder}: missing; write it with bench_tracking.py --only {scene}")
        cmd += ["--data", str(folder), "--config", "configs/tum.yaml"]
        cmd += ["--config", "configs/cpu.yaml"]
        sets += seqs[scene].track_sets()
    cmd += sum((["--set", s] for s in sets), [])
    runs.mkdir(parents=True, exist_ok=True)
    if not (run_dir / "metrics.json").is_file():
        log = run_dir.parent / f"{run_dir.name}.log"
        rc, _ = _run(cmd, log)
        if rc != 0:
            tail = log.read_text().strip().splitlines()[-1:]
            return {"scene": scene, "variant": variant, "note": f"exit {rc}: {' '.join(tail)}"}
    m = json.loads((run_dir / "metrics.json").read_text())
    ate = m.get("ate_rmse_m")
    return {
        "scene": scene,
        "variant": variant,
        "psnr": m.get("psnr"),
        "depth_l1_cm": m.get("depth_l1_cm"),
        "kf_rel": None if m.get("kf_depth_rel_median") is None else 100 * m["kf_depth_rel_median"],
        "kf_depth_l1_cm": m.get("kf_depth_l1_cm"),
        "ate_cm": None if ate is None else 100 * ate,
        "num_gaussians": m.get("num_gaussians"),
        "run_s": m.get("total_seconds"),
        "note": "",
        "metrics": {k: m.get(k) for k in ("psnr", "ssim", "lpips", "depth_l1_cm", "no_post")},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seq", action="append", default=[], help="benchmark sequence (repeatable)")
    ap.add_argument(
        "--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS), metavar="NAME"
    )
    ap.add_argument("--no-builtin", action="store_true", help="skip the built-in room")
    ap.add_argument(
        "--existing", action="store_true", help="run nothing: tabulate the finished runs only"
    )
    ap.add_argument("--out", default="experiments/results", help="results folder")
    ap.add_argument(
        "--runs", default=str(CACHE / "ablate_keyframe_depth"), help="run folders (kept, reused)"
    )
    args = ap.parse_args()
    scenes = ([] if args.no_builtin else ["builtin"]) + args.seq
    out = Path(args.out)
    rows = []
    for scene in scenes:
        for variant in args.variants:
            if args.existing and not (Path(args.runs) / run_name(scene, variant)).is_dir():
                continue
            rows.append(run_one(scene, variant, Path(args.runs)))
            print(table_row(rows[-1], COLUMNS), flush=True)
    title = (
        "# Keyframe depth ablation (`python experiments/ablate_keyframe_depth.py`)\n\n"
        "One `igslam run` per row; PSNR and depth L1 of the map after post-processing, the "
        "keyframe depth error of the tracker's hand-off at the ATE's Sim(3) scale."
    )
    publish(out, "ablate_keyframe_depth", title, rows, COLUMNS, {"rows": rows})


if __name__ == "__main__":
    main()
