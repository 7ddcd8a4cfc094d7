"""Tracking benchmark: the synthetic room driven by real camera trajectories and nuisances.

    python experiments/bench_tracking.py [--quick] [--only NAME] [--frames N] [--peer colmap]
                                         [--cache DIR] [--out experiments/results] [--list]

Sequences are windows of real ground truth (TUM fr1_xyz and fr2_desk, EuRoC V1_02, from evo's
source distribution, fetched into ~/.cache/igslam_jax by igslam_jax.data.evo_data) at 1x, 2x and
4x real speed, rendered at 320x240 and 640x480 with TUM's fr1 intrinsics (scaled), in several
scene seeds, in the TUM and Replica layouts, and with each real-camera nuisance alone and all
together. Each window starts at the first time >= its nominal start (0.5 s grid) whose camera
fits the room; one that never fits is reported, not run. Sequences are written once with
`igslam synth` into the cache folder (default ~/.cache/igslam_jax/bench_tracking) and then
tracked with `igslam track --data DIR --config configs/tum.yaml` (or replica.yaml for the Replica
layout), the shipped configs, setting only camera.* keys, and only where the rendered size is
not the config's raw camera (320x240: raw camera halved, working size 256x192, the config's
0.8 ratio). `--peer colmap` also runs COLMAP incremental SfM (experiments/_colmap_peer.py) on
each sequence. Writes OUT/bench_tracking.md, .json and .png (ATE per sequence).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import matplotlib
import numpy as onp

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import markdown_table, save_figure, write_results  # noqa: E402

from igslam_jax.data.evo_data import CACHE, EvoDataUnavailable, evo_test_data  # noqa: E402
from igslam_jax.data.synthetic_scene import scene_from_seed  # noqa: E402
from igslam_jax.data.trajectory_path import fitting_start, load_camera_trajectory  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SOURCES = {  # name -> (evo file, nominal window start in s: past the take-off / first seconds)
    "fr1_xyz": ("freiburg1_xyz-groundtruth.txt", 0.0),
    "fr2_desk": ("fr2_desk_groundtruth.txt", 5.0),
    "V1_02": ("V102_groundtruth.csv", 5.0),
}
# The room's floor extents x this (data.synthetic.room_scale): the EuRoC drone flies at ~1 m/s
# through a Vicon hall, and a window of 300 frames needs a room of about 10 x 7 m.
ROOM_SCALE = {"fr1_xyz": 1.0, "fr2_desk": 1.0, "V1_02": 2.5}
CONFIGS = {"tum": "configs/tum.yaml", "replica": "configs/replica.yaml"}
TUM_640 = {"W": 640, "H": 480, "fx": 517.3, "fy": 516.5, "cx": 318.6, "cy": 255.3}
# 320x240: TUM's camera halved; working size 256x192 (tum.yaml's 640x480 -> 512x384 ratio)
CAMERA_320 = {k: v / 2 for k, v in TUM_640.items()} | {"W": 320, "H": 240}
CAMERA_320 |= {"W_out": 256, "H_out": 192}
NUISANCES = ("exposure", "blur", "noise", "vignette", "lowtex", "all")


@dataclasses.dataclass(frozen=True)
class Sequence:
    """One benchmark sequence (written by igslam synth, tracked by igslam track)."""

    source: str  # key of SOURCES
    frames: int
    speed: float = 1.0
    width: int = 320  # 320 (TUM camera halved) or 640 (TUM's raw camera)
    seed: int = 0
    layout: str = "tum"  # tum | replica
    nuisance: str = "none"

    @property
    def name(self) -> str:
        parts = [
            self.source,
            f"x{self.speed:g}",
            f"{self.width}",
            f"s{self.seed}",
            f"n{self.frames}",
        ]
        if self.layout != "tum":
            parts.append(self.layout)
        if self.nuisance != "none":
            parts.append(self.nuisance)
        return "_".join(parts)

    def camera(self) -> dict:
        """The camera keys of the render (TUM's 640x480 intrinsics, scaled)."""
        return dict(TUM_640) if self.width == 640 else dict(CAMERA_320)

    def track_sets(self) -> list[str]:
        """camera.* overrides of the shipped config: only where the render differs from it."""
        if self.layout == "tum" and self.width == 640:
            return []
        return [f"camera.{k}={v!r}" for k, v in self.camera().items()]


def full_set(frames: int | None) -> list[Sequence]:
    """Every source at 1x / 2x / 4x (320x240), 1x at 640x480, other seeds, the Replica layout,
    and the nuisances on fr1_xyz."""

    def n(default: int) -> int:
        return frames or default

    length = {"fr1_xyz": (300, 150, 150), "fr2_desk": (300, 150, 150), "V1_02": (300, 150, 150)}
    out = []
    for src, per_speed in length.items():
        for speed, k in zip((1.0, 2.0, 4.0), per_speed, strict=True):
            out.append(Sequence(src, n(k), speed))
        out.append(Sequence(src, n(per_speed[0]), 1.0, width=640))
    out += [Sequence("fr1_xyz", n(300), seed=s) for s in (1, 2)]
    out += [Sequence("fr2_desk", n(300), seed=1), Sequence("fr1_xyz", n(300), layout="replica")]
    out += [Sequence("fr1_xyz", n(150), 2.0, nuisance=x) for x in NUISANCES]
    return out


def quick_set(frames: int | None) -> list[Sequence]:
    """Four 320x240 sequences of 120 frames: each source once and one with sensor noise."""
    n = frames or 120
    return [
        Sequence("fr1_xyz", n),
        Sequence("fr2_desk", n, 2.0),
        Sequence("V1_02", n),
        Sequence("fr1_xyz", n, 2.0, nuisance="noise"),
    ]


def resolve_start(seq: Sequence, gt: Path) -> float | None:
    """First window start >= the source's nominal one that fits the room, or None."""
    traj = load_camera_trajectory(gt)
    return fitting_start(
        traj,
        scene_from_seed(seq.seed, ROOM_SCALE[seq.source]),
        seq.frames,
        seq.speed,
        earliest=SOURCES[seq.source][1],
    )


def _run(cmd: list[str], log: Path, timeout: float | None = None) -> tuple[int, float]:
    """Run a command, output to `log`; (return code, wall seconds)."""
    env = dict(os.environ)
    env.setdefault("IGSLAM_JAX_CACHE", str(CACHE / "jax-compilation-cache"))  # compile once
    t0 = time.perf_counter()
    with open(log, "w") as f:
        try:
            rc = subprocess.run(
                cmd, stdout=f, stderr=subprocess.STDOUT, cwd=ROOT, env=env, timeout=timeout
            ).returncode
        except subprocess.TimeoutExpired:
            rc = -9
    return rc, time.perf_counter() - t0


def _igslam() -> list[str]:
    exe = shutil.which("igslam")
    return [exe] if exe else [sys.executable, "-m", "igslam_jax.cli"]


def synthesize(seq: Sequence, gt: Path, start: float, folder: Path) -> tuple[Path, float]:
    """Write the sequence unless it already is there; (folder, seconds spent writing)."""
    if (folder / "igslam.yaml").is_file():
        return folder, 0.0
    shutil.rmtree(folder, ignore_errors=True)
    folder.parent.mkdir(parents=True, exist_ok=True)
    sets = sum((["--set", f"camera.{k}={v!r}"] for k, v in seq.camera().items()), [])
    cmd = [*_igslam(), "synth", str(folder), "--format", seq.layout, "--config", CONFIGS["tum"]]
    cmd += ["--traj", str(gt), "--traj-start", f"{start!r}", "--frames", str(seq.frames)]
    cmd += ["--speed", f"{seq.speed!r}", "--seed", str(seq.seed), "--nuisance", seq.nuisance]
    cmd += [*sets, "--set", f"data.synthetic.room_scale={ROOM_SCALE[seq.source]!r}"]
    log = folder.parent / f"{folder.name}.synth.log"
    rc, wall = _run(cmd, log)
    if rc != 0:
        raise RuntimeError(f"igslam synth failed for {seq.name}: see {log}")
    return folder, wall


def track(seq: Sequence, data: Path, run_dir: Path, timeout: float | None) -> tuple[dict, float]:
    """igslam track on the sequence with the shipped config; (metrics or {error}, seconds)."""
    shutil.rmtree(run_dir, ignore_errors=True)
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    cmd = [*_igslam(), "track", "--data", str(data), "--config", CONFIGS[seq.layout]]
    cmd += ["--out", str(run_dir), "--no-progress"]
    cmd += sum((["--set", s] for s in seq.track_sets()), [])
    log = run_dir.parent / f"{run_dir.name}.track.log"
    rc, wall = _run(cmd, log, timeout)
    metrics = run_dir / "metrics.json"
    if rc != 0 or not metrics.is_file():
        tail = log.read_text().strip().splitlines()[-1:] if log.is_file() else []
        return {"error": f"igslam track exit {rc}: {' '.join(tail)[:200]}"}, wall
    return json.loads(metrics.read_text()), wall


def _cm(v):
    return f"{100 * v:.2f}"


COLUMNS = [
    ("sequence", "name", ""),
    ("frames", "frames", ""),
    ("start s", "start", ".1f"),
    ("ATE cm (Sim3)", "ate_m", _cm),
    ("KF", "num_keyframes", ""),
    ("lost", "tracking_lost", ""),
    ("skipped", "skipped", ""),
    ("held", "filler_held", ""),
    ("KF depth rel. med.", "kf_depth_rel_median", ".3f"),
    ("fps", "fps", ".2f"),
    ("init", "tracking_initialized", ""),
    ("peer ATE cm", "peer_ate_m", _cm),
    ("peer reg.", "peer_registered", ""),
    ("synth s", "synth_s", ".0f"),
    ("track s", "track_s", ".0f"),
    ("note", "note", ""),
]


def plot(rows: list[dict], path: Path) -> None:
    """ATE bars per sequence (log scale), the peer's beside them; hatched = never initialised."""
    fig, ax = plt.subplots(figsize=(max(6.0, 0.5 * len(rows) + 2), 4.0))
    x = onp.arange(len(rows))
    ate = [100 * r["ate_m"] if r.get("ate_m") is not None else onp.nan for r in rows]
    bars = ax.bar(x - 0.2, ate, 0.4, label="igslam track")
    for b, r in zip(bars, rows, strict=True):
        if not r.get("tracking_initialized", True):
            b.set_hatch("//")
    if any(r.get("peer_ate_m") is not None for r in rows):
        peer = [100 * r["peer_ate_m"] if r.get("peer_ate_m") is not None else onp.nan for r in rows]
        ax.bar(x + 0.2, peer, 0.4, label="COLMAP (registered frames)")
    ax.set_xticks(x, [r["name"] for r in rows], rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("ATE RMSE (cm, Sim(3))")
    if onp.nanmax(ate + [0.0]) > 0:
        ax.set_yscale("log")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    save_figure(fig, path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="4 sequences at 320x240, 120 frames")
    ap.add_argument(
        "--only",
        action="append",
        default=[],
        metavar="NAME",
        help="run only this sequence (repeatable; see --list)",
    )
    ap.add_argument("--frames", type=int, default=None, help="frames per sequence")
    ap.add_argument("--peer", choices=("colmap",), default=None, help="also run COLMAP SfM")
    ap.add_argument("--cache", default=str(CACHE / "bench_tracking"), help="sequences folder")
    ap.add_argument("--out", default="experiments/results", help="results folder")
    ap.add_argument("--timeout", type=float, default=None, help="seconds per igslam track run")
    ap.add_argument("--list", action="store_true", help="print the sequence names and exit")
    args = ap.parse_args()
    seqs = quick_set(args.frames) if args.quick else full_set(args.frames)
    if args.only:
        every = {s.name: s for s in full_set(args.frames) + quick_set(args.frames)}
        missing = [n for n in args.only if n not in every]
        if missing:
            sys.exit(f"--only: unknown sequence {missing[0]!r} (see --list)")
        seqs = [every[n] for n in args.only]
    if args.list:
        print("\n".join(s.name for s in seqs))
        return
    peer = None
    if args.peer == "colmap":
        from _colmap_peer import run_colmap  # noqa: PLC0415 (pycolmap is an optional extra)

        peer = run_colmap
    try:
        evo = evo_test_data()
    except EvoDataUnavailable as e:
        sys.exit(f"bench_tracking: {e}")
    cache = Path(args.cache)
    rows = []
    t_all = time.perf_counter()
    for seq in seqs:
        gt = evo / SOURCES[seq.source][0]
        row = {"name": seq.name, "frames": seq.frames, **dataclasses.asdict(seq)}
        start = resolve_start(seq, gt)
        row["start"] = start
        if start is None:
            row["note"] = "no window of this length fits the room"
            rows.append(row)
            print(f"{seq.name}: {row['note']}", flush=True)
            report(rows, args, time.perf_counter() - t_all, len(seqs))
            continue
        folder, row["synth_s"] = synthesize(seq, gt, start, cache / seq.name)
        metrics, row["track_s"] = track(seq, folder, cache / "runs" / seq.name, args.timeout)
        row["note"] = metrics.get("error", "")
        row.update(
            {
                k: metrics.get(k)
                for k in (
                    "num_keyframes",
                    "tracking_lost",
                    "skipped",
                    "filler_held",
                    "kf_depth_rel_median",
                    "fps",
                    "tracking_initialized",
                )
            }
        )
        row["ate_m"] = metrics.get("ate_rmse_m")
        row["metrics"] = metrics
        if peer is not None:
            res = peer(folder, seq.camera(), cache / "colmap" / seq.name)
            row.update(
                peer_ate_m=res["ate_m"], peer_registered=res["registered"], peer_s=res["seconds"]
            )
            row["peer"] = res
        rows.append(row)
        ate = "n/a" if row["ate_m"] is None else f"{100 * row['ate_m']:.2f} cm"
        print(
            f"{seq.name}: ATE {ate}, synth {row['synth_s']:.0f} s, track "
            f"{row['track_s']:.0f} s {row['note']}",
            flush=True,
        )
        report(rows, args, time.perf_counter() - t_all, len(seqs))
    report(rows, args, time.perf_counter() - t_all, len(seqs))
    print("\n".join(markdown_table(rows, COLUMNS)))


def report(rows: list[dict], args: argparse.Namespace, wall: float, total: int) -> None:
    """(Re)write the table, the JSON record and the plot with the rows so far."""
    out = Path(args.out)
    title = (
        f"Tracking benchmark: the synthetic room on real trajectories ({len(rows)} of {total} "
        "sequences, "
        f"{'quick' if args.quick else 'selected' if args.only else 'full'} set, "
        f"{wall / 60:.1f} min on {os.cpu_count()} CPU cores)"
    )
    write_results(
        out, "bench_tracking", title, markdown_table(rows, COLUMNS), {"rows": rows, "wall_s": wall}
    )
    plot(rows, out / "bench_tracking.png")


if __name__ == "__main__":
    main()
