"""The rows of the bad-input harness: one mutation of a clean input each, and what the CLI must
answer (`test_bad_input.py` runs them).

A row names the parts of the clean inputs it works on (`uses`, folders and files written by
`bad_input_data.build_base`), mutates its copy of them, runs one `igslam` command line
(`{ws}` is the copy's folder) and expects an exit code (2 for bad input, 0 with a warning where
going on is right, 130 for Ctrl-C) or `COMPILES`: the command passed every check and reached
its first compilation (which the harness stops), for the clean inputs each group starts from.
`says` is a fragment of the error line (exit 2) or of stderr (otherwise).
"""

from __future__ import annotations

import dataclasses

import numpy as onp
from bad_input_parts import (
    Check,
    Mutation,
    Patch,
    absent,
    chmod,
    copy_line_time,
    ctrl_c_in_first_step,
    damage,
    edit,
    empty,
    empty_folder,
    field,
    has_line,
    leftover,
    mkdir,
    npy,
    npz,
    present,
    put,
    refuse_writes,
    remove,
    replace,
    resize,
    resumes_from_frame,
    shift_times,
    swap_lines,
    symlink_loop,
    truncate,
    zero_bytes,
)

COMPILES = "compiles"


@dataclasses.dataclass(frozen=True)
class Row:
    """One bad input and the answer the CLI must give (see the module docstring)."""

    id: str
    argv: tuple[str, ...]
    uses: tuple[str, ...]
    mutate: tuple[Mutation, ...] = ()
    code: int | str = 2
    says: str = ""
    stdout: str = ""
    changes: tuple[str, ...] = ()  # files that may change or appear (relative to the workspace)
    check: Check | None = None
    patch: Patch | None = None
    needs_enforced_permissions: bool = False


# ----------------------------------------------------------------------------------------------
# command lines

CAM = ("--config", "{ws}/cam.yaml")


def inspect(data: str, *extra: str) -> tuple[str, ...]:
    return ("inspect", "--data", f"{{ws}}/{data}", *CAM, "--no-progress", *extra)


def run(data: str = "tum", *extra: str, out: str = "out") -> tuple[str, ...]:
    return ("run", "--data", f"{{ws}}/{data}", *CAM, "--out", f"{{ws}}/{out}", "--no-progress",
            *extra)  # fmt: skip


def sets(*items: str) -> tuple[str, ...]:
    return tuple(a for item in items for a in ("--set", item))


RESUME = ("run", "--out", "{ws}/resume", "--resume", "--no-progress")
EVAL = ("eval", "{ws}/run")
ATE = ("ate", "{ws}/traj/gt.txt", "{ws}/traj/est.txt")
DAMAGED = "checkpoint is damaged"
AFRESH = "start afresh with another --out"

TUM = ("tum", "cam.yaml")
GT, RGB, TUM_RGB, TUM_DEPTH = "tum/groundtruth.txt", "tum/rgb.txt", "tum/rgb", "tum/depth"
CKPT, PREV = "resume/checkpoint.npz", "resume/checkpoint.prev.npz"
RESUME_USES = ("resume", "tum")
EUROC_CAM, EUROC_GT = "euroc/mav0/cam0", "euroc/mav0/state_groundtruth_estimate0/data.csv"
SCANNET = "scannet/frames"


def _dataset_rows() -> list[Row]:
    tum = [
        Row("tum/clean", inspect("tum"), TUM, code=0, stdout="poses 4/4, depth 4/4"),
        Row("tum/groundtruth malformed line", inspect("tum"), TUM,
            (edit(GT, 5, field(2, "zero")),), says="groundtruth.txt:5: non-numeric"),
        Row("tum/groundtruth too few columns", inspect("tum"), TUM,
            (edit(GT, 4, lambda s: s.rsplit(" ", 1)[0]),), says="groundtruth.txt:4: expected 8"),
        Row("tum/groundtruth zero quaternion", inspect("tum"), TUM,
            (edit(GT, 6, lambda s: " ".join([*s.split()[:4], "0", "0", "0", "0"])),),
            says="groundtruth.txt:6: quaternion has zero norm"),
        Row("tum/groundtruth duplicate timestamps", inspect("tum"), TUM,
            (copy_line_time(GT, 4, 5),), code=0,
            says="groundtruth.txt:5: duplicate timestamp 1.000000 s"),
        Row("tum/groundtruth swapped timestamps", inspect("tum"), TUM, (swap_lines(GT, 5, 6),),
            code=0, says="groundtruth.txt:6: timestamp 1.033333 s is earlier than line 5's"),
        Row("tum/groundtruth binary", inspect("tum"), TUM, (put(GT, b"\xff\xfe\x00\x81" * 8),),
            says="groundtruth.txt: cannot read trajectory file"),
        Row("tum/groundtruth far in time", inspect("tum"), TUM, (shift_times(GT, 100.0, 4),),
            says="no RGB frame has depth and ground truth"),
        Row("tum/rgb.txt malformed line", inspect("tum"), TUM, (edit(RGB, 4, lambda s: s + " x"),),
            says="rgb.txt:4: expected 'timestamp path'"),
        Row("tum/rgb.txt bad timestamp", inspect("tum"), TUM, (edit(RGB, 5, field(0, "1.0.3")),),
            says="rgb.txt:5: timestamp is not a number"),
        Row("tum/rgb.txt comments only", inspect("tum"), TUM, (put(RGB, "# color images\n"),),
            says="rgb.txt: no images listed"),
        Row("tum/damaged image", inspect("tum"), TUM, (damage(TUM_RGB, 2),),
            says="1.066667.png: cannot read image"),
        Row("tum/image of another size", inspect("tum"), TUM, (resize(TUM_RGB, 1),),
            says="1.033333.png: image size differs: 40x30, expected 64x48"),
        Row("tum/image symlink loop", inspect("tum"), TUM,
            (symlink_loop("tum/rgb/1.033333.png"),), says="1.033333.png: cannot read image"),
        Row("tum/zero-byte depth png", inspect("tum"), TUM, (zero_bytes(TUM_DEPTH, 2),),
            says="depth/1.066667.png: cannot read depth image"),
        Row("tum/zero-byte depth png (run keeps the frame)", run(), TUM,
            (zero_bytes(TUM_DEPTH, 0),), code=COMPILES, changes=("out/config.yaml",),
            says="warning: frame 0 has no ground-truth depth: "),
        Row("tum/depth.txt comments only", inspect("tum"), TUM,
            (put("tum/depth.txt", "# depth maps\n"),), says="depth.txt: no depth images listed"),
        Row("tum/missing depth png", inspect("tum"), TUM, (remove("tum/depth/1.100000.png"),),
            says="depth/1.100000.png: cannot read depth image"),
        Row("tum/empty rgb folder (inspect)", inspect("tum"), TUM, (empty_folder(TUM_RGB),),
            says="1.000000.png: cannot read image"),
        Row("tum/empty rgb folder (run, before compiling)", run(), TUM, (empty_folder(TUM_RGB),),
            says="tum: no frame could be read (frame 0: ", check=absent("out")),
        Row("tum/every image of another size (run)", run(), TUM,
            tuple(resize(TUM_RGB, k) for k in range(4)), says="no frame could be read"),
        Row("tum/start_idx past the end", inspect("tum", *sets("data.start_idx=10")), TUM,
            says="config key 'data.start_idx': 10 but tum has only 4 frames"),
        Row("tum/data path is a symlink loop", inspect("loop"), TUM, (symlink_loop("loop"),),
            says="loop: not found"),
    ]  # fmt: skip
    replica = [
        Row("replica/clean", inspect("replica"), ("replica", "cam.yaml"), code=0,
            stdout="poses 4/4, depth 4/4"),
        Row("replica/traj line of 15 numbers", inspect("replica"), ("replica", "cam.yaml"),
            (edit("replica/traj.txt", 2, lambda s: s.rsplit(" ", 1)[0]),),
            says="traj.txt:2: expected 16 numbers, found 15"),
        Row("replica/traj non-numeric", inspect("replica"), ("replica", "cam.yaml"),
            (edit("replica/traj.txt", 1, field(3, "nan?")),), says="traj.txt:1: non-numeric"),
        Row("replica/traj one pose short", inspect("replica"), ("replica", "cam.yaml"),
            (edit("replica/traj.txt", 4, lambda s: None),), says="traj.txt: 3 poses for 4 frames"),
        Row("replica/missing depth", inspect("replica"), ("replica", "cam.yaml"),
            (remove("replica/results/depth000002.png"),),
            says="depth000002.png: depth image not found"),
        Row("replica/damaged jpg", inspect("replica"), ("replica", "cam.yaml"),
            (put("replica/results/frame000003.jpg", b"\xff\xd8 truncated"),),
            says="frame000003.jpg: cannot read image"),
        Row("replica/odd frame name", inspect("replica"), ("replica", "cam.yaml"),
            (put("replica/results/frameABC.jpg", b""),),
            says="frameABC.jpg: expected a name like frame000000.jpg"),
    ]  # fmt: skip
    sc = ("scannet", "cam.yaml")
    scannet = [
        Row("scannet/clean", inspect("scannet"), sc, code=0, stdout="poses 4/4, depth 4/4"),
        Row("scannet/pose file of 3 lines", inspect("scannet"), sc,
            (edit(f"{SCANNET}/pose/1.txt", 4, lambda s: None),),
            says="pose/1.txt: expected 4 pose lines, found 3"),
        Row("scannet/pose non-numeric", inspect("scannet"), sc,
            (edit(f"{SCANNET}/pose/1.txt", 2, field(1, "x")),), says="pose/1.txt:2: non-numeric"),
        Row("scannet/missing depth", inspect("scannet"), sc, (remove(f"{SCANNET}/depth/2.png"),),
            says="depth/2.png: depth image not found"),
        Row("scannet/first colour unreadable", inspect("scannet"), sc,
            (damage(f"{SCANNET}/color", 0),), says="color/0.jpg: cannot read image"),
        Row("scannet/colour of another size", inspect("scannet"), sc,
            (resize(f"{SCANNET}/color", 2),), says="color/2.jpg: image size differs"),
    ]  # fmt: skip
    eu = ("euroc", "cam.yaml")
    euroc = [
        Row("euroc/clean", inspect("euroc"), eu, code=0, stdout="poses 4/4, depth 0/4"),
        Row("euroc/image list malformed", inspect("euroc"), eu,
            (edit(f"{EUROC_CAM}/data.csv", 3, lambda s: "garbage"),),
            says="cam0/data.csv:3: expected 'timestamp_ns,filename'"),
        Row("euroc/groundtruth of 16 columns", inspect("euroc"), eu,
            (edit(EUROC_GT, 2, lambda s: s.rsplit(",", 1)[0]),),
            says="state_groundtruth_estimate0/data.csv:2: expected 17"),
        Row("euroc/groundtruth duplicate timestamps", inspect("euroc"), eu,
            (copy_line_time(EUROC_GT, 2, 3, ","),), code=0,
            says="data.csv:3: duplicate timestamp 1000000000 ns"),
        Row("euroc/groundtruth outside the images' span", inspect("euroc"), eu,
            (shift_times(EUROC_GT, 1e12, 2, ","),), says="data.csv: no image of"),
        Row("euroc/bad sensor.yaml", inspect("euroc"), eu,
            (put(f"{EUROC_CAM}/sensor.yaml", "T_BS: 3\n"),),
            says="sensor.yaml: expected a 'T_BS' block"),
        Row("euroc/damaged image", inspect("euroc"), eu, (damage(f"{EUROC_CAM}/data", 1),),
            says="1050000000.png: cannot read image"),
    ]  # fmt: skip
    fo = ("folder", "cam.yaml")
    folder = [
        Row("folder/clean", inspect("folder"), fo, code=0, stdout="frames        4"),
        Row("folder/no images", inspect("folder", *sets("data.dataset=folder")), fo,
            (remove(*(f"folder/img_{i}.png" for i in range(4))),),
            says="folder: no images (.png"),
        Row("folder/calib of 3 numbers", inspect("folder"), fo,
            (put("folder/calib.txt", "48 48 31.5\n"),),
            says="calib.txt:1: expected 4, 8 or 9 finite numbers"),
        Row("folder/calib non-numeric", inspect("folder"), fo,
            (put("folder/calib.txt", "48 48 cx cy\n"),),
            says="calib.txt:1: non-numeric calibration value"),
        Row("folder/empty calib", inspect("folder"), fo, (put("folder/calib.txt", "# none\n"),),
            says="calib.txt: empty calibration file"),
        Row("folder/image of another size", inspect("folder"), fo, (resize("folder", 3),),
            says="img_2.png: image size differs: 40x30, expected 64x48"),
        Row("folder/first image damaged", inspect("folder"), fo, (damage("folder", 1),),
            says="img_0.png: cannot read image"),
    ]  # fmt: skip
    vi = ("video", "cam.yaml")
    video = [
        Row("video/clean", inspect("video/clip.avi"), vi, code=0, stdout="frames        4"),
        Row("video/no calibration", inspect("video/clip.avi"), vi, (remove("video/calib.txt"),),
            says="config key 'data.calib': a video needs a calibration file"),
        Row("video/calib non-numeric", inspect("video/clip.avi"), vi,
            (put("video/calib.txt", "fx fy cx cy\n"),), says="calib.txt:1: non-numeric"),
        Row("video/not a video", inspect("video/clip.avi"), vi,
            (put("video/clip.avi", onp.random.default_rng(0).bytes(4096)),),
            says="clip.avi: cannot open video"),
    ]  # fmt: skip
    detect = [
        Row("detect/empty folder", inspect("nothing"), ("cam.yaml",), (mkdir("nothing"),),
            says="nothing: unknown dataset layout"),
        Row("detect/ambiguous layout", inspect("tum"), TUM, (put("tum/x.png", b""),),
            says="ambiguous dataset layout (tum and folder)"),
        Row("detect/missing path", inspect("gone"), ("cam.yaml",), says="gone: not found"),
        Row("detect/a text file", inspect("notes.txt"), ("cam.yaml",),
            (put("notes.txt", "hello\n"),), says="notes.txt: not a video OpenCV reads"),
        Row("synthetic/clean", ("inspect", *CAM, "--no-progress", *sets(
                "data.dataset=synthetic", "data.synthetic.num_frames=2")), ("cam.yaml",),
            code=0, stdout="frames        2"),
    ]  # fmt: skip
    return tum + replica + scannet + euroc + folder + video + detect


def _config_rows() -> list[Row]:
    def bad_set(key_value: str, says: str) -> Row:
        return Row(f"config/{key_value}", run("tum", *sets(key_value)), TUM, says=says)

    def bad_file(name: str, mutation: Mutation, says: str) -> Row:
        return Row(f"config/{name}", run("tum"), TUM, (mutation,), says=says)

    return [
        Row("config/clean (run reaches its first compilation)", run("tum"), TUM, code=COMPILES,
            changes=("out/config.yaml",), check=present("out/config.yaml")),
        Row("config/working size 0 is chosen (compiles)", run("tum", *sets("camera.H_out=0")),
            TUM, code=COMPILES, changes=("out/config.yaml",)),
        bad_set("mapping.bogus=1", "unknown config key 'mapping.bogus'"),
        bad_set("camera.fx=abc", "config key 'camera.fx': expected a number"),
        bad_set("mapping.g_max=0", "config key 'mapping.g_max': must be >= 1, got 0"),
        bad_set("camera.H=0", "config key 'camera.H': must be >= 1"),
        bad_set("camera.W_out=-8", "config key 'camera.W_out': must be >= 0"),
        bad_set("camera.H_out=12", "config keys 'camera.H_out/W_out': must be multiples of 8"),
        bad_set("camera.fx=0", "config key 'camera.fx': must be > 0"),
        bad_set("camera.fy=-1", "config key 'camera.fy': must be > 0"),
        bad_set("camera.cx=.nan", "config key 'camera.cx': must be a finite number"),
        bad_set("camera.png_depth_scale=0", "config key 'camera.png_depth_scale'"),
        bad_set("tracking.max_factors=0", "config key 'tracking.max_factors'"),
        bad_set("tracking.global_e_max=0", "config key 'tracking.global_e_max'"),
        bad_set("tracking.iters1=0", "config key 'tracking.iters1'"),
        bad_set("tracking.kf_max=10", "config key 'tracking.kf_max': must be >= frontend_window"),
        bad_set("mapping.k_tile=0", "config key 'mapping.k_tile'"),
        bad_set("mapping.window_size=0", "config key 'mapping.window_size'"),
        bad_set("mapping.pyramid_scales=[]", "config key 'mapping.pyramid_scales': needs"),
        bad_set("mapping.depth_weight=inv_cube", "config key 'mapping.depth_weight'"),
        bad_set("hyper.alpha=.nan", "config key 'hyper.alpha': must be a finite number"),
        bad_set("data.stride=0", "config key 'data.stride'"),
        bad_set("eval.align=sim4", "config key 'eval.align'"),
        bad_set("tracking.update_operator=droid", "config key 'tracking.weights': empty"),
        bad_set("tracking.update_operator=raft", "config key 'tracking.update_operator'"),
        Row("config/droid weights missing",
            run("tum", *sets("tracking.update_operator=droid", "tracking.weights={ws}/w")), TUM,
            says="w: no such weights checkpoint directory"),
        Row("config/--set without =", run("tum", "--set", "camera.fx"), TUM,
            says="--set 'camera.fx': expected key=value"),
        Row("config/several pairs after one --set (compiles)",
            run("tum", "--set", "camera.fx=500", "mapping.g_max=1000", *sets("eval.every=2")),
            TUM, code=COMPILES, changes=("out/config.yaml",),
            check=has_line("out/config.yaml", "g_max: 1000")),
        Row("config/a bad key among several --set pairs",
            run("tum", "--set", "camera.fx=500", "mapping.bogus=1", "eval.every=2"), TUM,
            says="unknown config key 'mapping.bogus'"),
        Row("config/a pair without = among several", run("tum", "--set", "eval.every=2", "fx"),
            TUM, says="--set 'fx': expected key=value"),
        Row("config/--set with no pair", run("tum", "--set"), TUM,
            says="argument --set: expected at least one argument"),
        Row("config/the cpu.yaml overlay (compiles)", run("tum", "--config", "cpu.yaml"), TUM,
            code=COMPILES, changes=("out/config.yaml",),
            check=has_line("out/config.yaml", "post_process_iters: 500")),
        Row("config/a bad key in the second --config", run("tum", "--config", "{ws}/over.yaml"),
            TUM, (put("over.yaml", "mapping:\n  bogus: 1\n"),),
            says="unknown config key 'mapping.bogus'"),
        Row("config/second --config not found", run("tum", "--config", "{ws}/none.yaml"), TUM,
            says="none.yaml: config file not found"),
        Row("config/file not found", ("run", "--config", "{ws}/none.yaml", "--out", "{ws}/out"),
            (), says="none.yaml: config file not found"),
        bad_file("invalid YAML", put("cam.yaml", "camera: [1, 2\n"), "cam.yaml:2: invalid YAML"),
        bad_file("empty file", put("cam.yaml", ""), "cam.yaml: empty config file"),
        bad_file("comments only", put("cam.yaml", "# nothing\n"), "cam.yaml: empty config file"),
        bad_file("a list", put("cam.yaml", "- 1\n- 2\n"), "must hold a mapping of sections"),
        bad_file("binary file", put("cam.yaml", b"\x9c\xff\x00" * 10), "cannot read config"),
        bad_file("section not a mapping", put("cam.yaml", "camera: 5\n"),
                 "config key 'camera': expected a mapping"),
        Row("config/inherit_from cycle", run("tum"), TUM,
            (put("cam.yaml", "inherit_from: b.yaml\n"), put("b.yaml", "inherit_from: cam.yaml\n")),
            says="inherit_from cycle"),
    ]  # fmt: skip


def _run_dir_rows() -> list[Row]:
    return [
        Row("out/finished --out", run(out="run"), (*TUM, "run"),
            says="run: output directory exists; pass --resume"),
        Row("out/--out is a file", run(out="cam.yaml"), TUM,
            says="cam.yaml: exists and is not a directory"),
        Row("out/--out below a file", run(out="cam.yaml/run"), TUM,
            says="cam.yaml/run: cannot create the output directory (Not a directory)"),
        Row("out/--resume of nothing", run("tum", "--resume"), TUM,
            says="out: nothing to resume (directory does not exist)"),
        Row("out/--resume of a failed start", ("run", "--out", "{ws}/left", "--resume"),
            (*TUM, "resume"), (leftover("left"),),
            says="the run stopped before its first one: run it again without --resume"),
        Row("out/a failed start does not block the rerun (compiles)", run(out="left"),
            (*TUM, "resume"), (leftover("left"),), code=COMPILES, changes=("left/config.yaml",)),
        Row("out/a failed start leaves nothing behind", run(out="new/run"), TUM,
            (empty_folder(TUM_RGB),), says="no frame could be read", check=absent("new")),
        Row("out/--resume with another config", (*RESUME, *sets("mapping.window_size=4")),
            RESUME_USES, says="--resume with a different configuration"),
        Row("out/read-only parent (simulated)", run(out="ro/run"), TUM, (mkdir("ro"),),
            patch=refuse_writes("ro"),
            says="ro/run: cannot create the output directory (Permission denied)"),
        Row("out/read-only --out (simulated)", run(out="ro"), TUM, (mkdir("ro"),),
            patch=refuse_writes("ro"), says="ro/config.yaml: cannot write (Permission denied)",
            check=empty("ro")),
        Row("out/read-only parent (chmod)", run(out="ro/run"), TUM,
            (mkdir("ro"), chmod("ro", 0o555)), needs_enforced_permissions=True,
            says="ro/run: cannot create the output directory (Permission denied)"),
        Row("out/read-only --out (chmod)", run(out="ro"), TUM,
            (mkdir("ro"), chmod("ro", 0o555)), needs_enforced_permissions=True,
            says="ro/config.yaml: cannot write (Permission denied)"),
        Row("out/Ctrl-C in the first step", run("tum"), TUM, code=130,
            patch=ctrl_c_in_first_step, says="interrupted after frame 1; resume with --resume",
            changes=("out/config.yaml", "out/checkpoint.npz"), check=resumes_from_frame(1)),
    ]  # fmt: skip


def _checkpoint_rows() -> list[Row]:
    def damaged(name: str, mutation: Mutation) -> Row:
        return Row(f"checkpoint/{name}", RESUME, RESUME_USES, (mutation, remove(PREV)),
                   says=f"{DAMAGED} (")  # fmt: skip

    return [
        Row("checkpoint/clean (resume reaches its first compilation)", RESUME, RESUME_USES,
            (remove(PREV),), code=COMPILES),
        damaged("truncated", truncate(CKPT)),
        damaged("zero bytes", put(CKPT, b"")),
        damaged("random bytes", put(CKPT, onp.random.default_rng(1).bytes(5000))),
        damaged("pickled object", put(CKPT, b"\x80\x04K\x01.")),
        damaged("a single array", npy(CKPT)),
        damaged("an npz without metadata", npz(CKPT, x=onp.zeros(2))),
        damaged("metadata without a frame count",
                npz(CKPT, __meta__=onp.frombuffer(b'{"elapsed_s": 1}', onp.uint8))),
        Row("checkpoint/damaged says what to do", RESUME, RESUME_USES,
            (truncate(CKPT), remove(PREV)), says=AFRESH),
        Row("checkpoint/both generations damaged", RESUME, RESUME_USES,
            (truncate(CKPT), put(PREV, b"")), says=f"checkpoint.npz: {DAMAGED}"),
        Row("checkpoint/newest missing, previous damaged", RESUME, RESUME_USES,
            (remove(CKPT), truncate(PREV, 0.1)),
            says="missing, and the previous checkpoint is damaged"),
        Row("checkpoint/another configuration's state", RESUME, RESUME_USES,
            (npz(CKPT, x=onp.zeros(2), __meta__=onp.frombuffer(b'{"next_frame": 1}', onp.uint8)),
             remove(PREV)), says="checkpoint.npz: checkpoint does not match"),
        Row("checkpoint/damaged newest, previous of another configuration", RESUME, RESUME_USES,
            (truncate(CKPT),
             npz(PREV, x=onp.zeros(2), __meta__=onp.frombuffer(b'{"next_frame": 0}', onp.uint8))),
            says="checkpoint.prev.npz: checkpoint does not match"),
        Row("checkpoint/damaged newest: resumes from the previous one (compiles)", RESUME,
            RESUME_USES, (truncate(CKPT),), code=COMPILES,
            says="resuming from the previous checkpoint",
            changes=(CKPT, "resume/checkpoint.damaged.npz"),
            check=present("resume/checkpoint.damaged.npz")),
        Row("checkpoint/run folder's config damaged", RESUME, RESUME_USES,
            (put("resume/config.yaml", "tracking: {kf_max: many}\n"),),
            says="config key 'tracking.kf_max': expected an integer"),
        Row("checkpoint/none in a finished run", ("run", "--out", "{ws}/run", "--resume"),
            (*TUM, "run"), says=f"no checkpoint to resume from; {AFRESH}"),
    ]  # fmt: skip


def _eval_rows() -> list[Row]:
    ev = ("run", "tum")
    traj, kfs = "run/trajectory.txt", "run/keyframes.txt"
    return [
        Row("eval/clean (reaches rendering)", EVAL, ev, code=COMPILES),
        Row("eval/no map.ply", EVAL, ev, (remove("run/map.ply"),),
            says="map.ply: missing; is"),
        Row("eval/no config.yaml", EVAL, ev, (remove("run/config.yaml"),),
            says="config.yaml: missing; is"),
        Row("eval/no run folder", ("eval", "{ws}/gone"), (), says="gone/config.yaml: missing"),
        Row("eval/truncated metrics.json", EVAL, ev, (truncate("run/metrics.json"),),
            says="metrics.json: unreadable"),
        Row("eval/truncated metrics.json keeps what it cannot recompute", EVAL, ev,
            (truncate("run/metrics.json"),), says="restore it, or move it away"),
        Row("eval/metrics.json a list", EVAL, ev, (put("run/metrics.json", "[1, 2]\n"),),
            says="metrics.json: holds a JSON list, not an object"),
        Row("eval/trajectory of another length", EVAL, ev, (edit(traj, 3, lambda s: None),),
            says="trajectory.txt: 3 poses for a dataset of 4 frames"),
        Row("eval/trajectory malformed line", EVAL, ev, (edit(traj, 3, field(2, "x")),),
            says="trajectory.txt:3: non-numeric"),
        Row("eval/keyframes malformed line", EVAL, ev, (edit(kfs, 2, lambda s: "1 2 3"),),
            says="keyframes.txt:2: expected 8"),
        Row("eval/map.ply garbage", EVAL, ev, (put("run/map.ply", b"ply\ngarbage\n"),),
            says="map.ply: not a readable 3DGS PLY"),
        Row("eval/map.ply zero bytes", EVAL, ev, (put("run/map.ply", b""),),
            says="map.ply: not a readable 3DGS PLY"),
        Row("eval/the run's dataset is gone", EVAL, ("run",),
            (replace("run/config.yaml", "/tum\n", "/gone\n"),), says="gone: TUM sequence folder"),
        Row("eval/config.yaml invalid YAML", EVAL, ev, (put("run/config.yaml", "data: [\n"),),
            says="config.yaml:2: invalid YAML"),
        Row("eval/config.yaml out of range", EVAL, ev,
            (replace("run/config.yaml", "  g_max: 24576\n", "  g_max: 0\n"),),
            says="config key 'mapping.g_max'"),
    ]  # fmt: skip


def _ate_rows() -> list[Row]:
    est, gt = "traj/est.txt", "traj/gt.txt"
    tr = ("traj",)
    return [
        Row("ate/clean", ATE, tr, code=0, stdout="0.0", says="6 associated poses"),
        Row("ate/missing ground truth", ("ate", "{ws}/traj/none.txt", "{ws}/traj/est.txt"), tr,
            says="none.txt: trajectory file not found"),
        Row("ate/estimate malformed line", ATE, tr, (edit(est, 3, field(1, "zero")),),
            says="est.txt:3: non-numeric"),
        Row("ate/estimate non-finite", ATE, tr, (edit(est, 4, field(2, "inf")),),
            says="est.txt:4: non-finite"),
        Row("ate/estimate zero quaternion", ATE, tr,
            (edit(est, 2, lambda s: " ".join([*s.split()[:4], "0", "0", "0", "0"])),),
            says="est.txt:2: quaternion has zero norm"),
        Row("ate/estimate empty", ATE, tr, (put(est, "# nothing\n"),),
            says="est.txt: no poses in TUM trajectory file"),
        Row("ate/estimate binary", ATE, tr, (put(est, b"\x00\xff" * 40),),
            says="est.txt: cannot read trajectory file"),
        Row("ate/estimate is a folder", ("ate", "{ws}/traj/gt.txt", "{ws}/traj"), tr,
            says="traj: cannot read trajectory file"),
        Row("ate/negative --max-diff", (*ATE, "--max-diff", "-1"), tr,
            says="--max-diff: must be a number of seconds >= 0, got -1.0"),
        Row("ate/nan --max-diff", (*ATE, "--max-diff", "nan"), tr, says="--max-diff: must be"),
        Row("ate/unknown --align", (*ATE, "--align", "sim4"), tr,
            says="argument --align: invalid choice: 'sim4'"),
        Row("ate/no pose within max-diff", ATE, tr, (shift_times(est, 100.0, 2),),
            says="est.txt: no pose within 0.01 s of a ground-truth timestamp"),
        Row("ate/estimate duplicate timestamps", ATE, tr, (copy_line_time(est, 2, 3),), code=0,
            says="est.txt:3: duplicate timestamp 0.000000 s"),
        Row("ate/ground truth swapped timestamps", ATE, tr, (swap_lines(gt, 3, 4),), code=0,
            says="gt.txt:4: timestamp 0.100000 s is earlier than line 3's"),
        Row("ate/estimate that never moves", ATE, tr,
            tuple(edit(est, k, lambda s: " ".join([s.split()[0], "1", "1", "1", *s.split()[4:]]))
                  for k in range(2, 8)), says="ATE sim3 alignment of 6 poses"),
        Row("ate/EuRoC ground truth of 16 columns", ("ate", "{ws}/gt.csv", "{ws}/traj/est.txt"),
            tr, (put("gt.csv", "#t\n" + ",".join(["1"] * 16) + "\n"),),
            says="gt.csv:2: expected 17 EuRoC ground-truth columns"),
    ]  # fmt: skip


def _other_command_rows() -> list[Row]:
    synth = ("synth", "{ws}/s", "--format", "tum")
    fo = ("folder", "cam.yaml")
    return [
        Row("synth/--frames 0", (*synth, "--frames", "0"), (), says="--frames: must be >= 1"),
        Row("synth/into a non-empty folder", ("synth", "{ws}/traj", "--format", "tum"),
            ("traj",), says="traj: already exists and is not an empty folder"),
        Row("synth/unknown nuisance", (*synth, "--nuisance", "fog"), (),
            says="--nuisance: unknown 'fog'"),
        Row("synth/--traj-start without --traj", (*synth, "--traj-start", "1"), (),
            says="--traj-start / --traj-start-frame: need --traj FILE"),
        Row("synth/--traj missing", (*synth, "--traj", "{ws}/none.txt"), (),
            says="none.txt: trajectory file not found"),
        Row("synth/bad --set", (*synth, *sets("camera.fx=0")), (),
            says="config key 'camera.fx': must be > 0"),
        Row("synth/read-only parent (simulated)", ("synth", "{ws}/ro/s", "--format", "tum",
                                                   "--frames", "1"), (), (mkdir("ro"),),
            patch=refuse_writes("ro"), says="ro/s: cannot create the folder (Permission denied)"),
        Row("map/--kf-every 0", ("map", "--data", "{ws}/tum", *CAM, "--kf-every", "0"), TUM,
            says="--kf-every: must be >= 1"),
        Row("map/--depth-noise -1", ("map", "--data", "{ws}/tum", *CAM, "--depth-noise", "-1"),
            TUM, says="--depth-noise: must be >= 0"),
        Row("map/no ground-truth poses", ("map", "--data", "{ws}/folder", *CAM, "--out",
                                          "{ws}/out"), fo,
            says="folder: igslam map needs ground-truth poses"),
        Row("map/finished --out", ("map", "--data", "{ws}/tum", *CAM, "--out", "{ws}/run"),
            (*TUM, "run"), says="run: output directory exists"),
        Row("map/zero-byte depth png", ("map", "--data", "{ws}/tum", *CAM, "--out", "{ws}/out",
                                        "--kf-every", "1", "--no-progress"), TUM,
            (zero_bytes(TUM_DEPTH, 1),), says="1.033333.png: cannot read depth image",
            check=absent("out")),
        Row("track/finished --out", ("track", "--data", "{ws}/tum", *CAM, "--out", "{ws}/run"),
            (*TUM, "run"), says="run: output directory exists"),
        Row("track/out of range", ("track", "--data", "{ws}/tum", *CAM, "--out", "{ws}/out",
                                   *sets("tracking.frontend_window=0")), TUM,
            says="config key 'tracking.frontend_window'"),
        Row("track/read-only parent (simulated)", ("track", "--data", "{ws}/tum", *CAM, "--out",
                                                   "{ws}/ro/t"), TUM, (mkdir("ro"),),
            patch=refuse_writes("ro"), says="cannot create the output directory"),
        Row("convert-weights/missing file", ("convert-weights", "{ws}/droid.pth", "{ws}/w"), (),
            says="droid.pth: no such checkpoint file"),
        Row("convert-weights/not a checkpoint", ("convert-weights", "{ws}/droid.pth", "{ws}/w"),
            (), (put("droid.pth", onp.random.default_rng(2).bytes(2000)),), says="droid.pth"),
    ]  # fmt: skip


ROWS: list[Row] = [
    *_dataset_rows(),
    *_config_rows(),
    *_run_dir_rows(),
    *_checkpoint_rows(),
    *_eval_rows(),
    *_ate_rows(),
    *_other_command_rows(),
]
