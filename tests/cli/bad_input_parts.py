"""The building blocks of the bad-input harness rows (`bad_input_rows`): mutations of the clean
inputs, simulated refusals of the system, and checks of what a command left behind.

A mutation, a check and the workspace argument of a patch are functions of the row's
workspace (its copy of the clean inputs); paths are relative to it.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as onp

Mutation = Callable[[Path], None]
Check = Callable[[Path], None]
Patch = Callable[[object, Path], None]  # (pytest's monkeypatch, workspace)


# ----------------------------------------------------------------------------------------------
# mutations (each a function of the workspace)


def put(rel: str, data: str | bytes) -> Mutation:
    """Write `data` to the file `rel` (its folder created)."""

    def m(ws: Path) -> None:
        path = ws / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(data, bytes):
            path.write_bytes(data)
        else:
            path.write_text(data)

    return m


def edit(rel: str, lineno: int, fn: Callable[[str], str | None]) -> Mutation:
    """Replace line `lineno` (1-based) of `rel` by `fn(line)` (None drops the line)."""

    def m(ws: Path) -> None:
        path = ws / rel
        lines = path.read_text().splitlines()
        new = fn(lines[lineno - 1])
        lines[lineno - 1 : lineno] = [] if new is None else [new]
        path.write_text("".join(f"{ln}\n" for ln in lines))

    return m


def replace(rel: str, old: str, new: str) -> Mutation:
    """Replace the text `old` (which must occur) by `new` in the file `rel`."""

    def m(ws: Path) -> None:
        text = (ws / rel).read_text()
        assert old in text, (rel, old)
        (ws / rel).write_text(text.replace(old, new))

    return m


def truncate(rel: str, keep: float = 0.5) -> Mutation:
    """Keep the first `keep` share of the bytes of `rel`."""

    def m(ws: Path) -> None:
        data = (ws / rel).read_bytes()
        (ws / rel).write_bytes(data[: int(len(data) * keep)])

    return m


def remove(*rels: str) -> Mutation:
    def m(ws: Path) -> None:
        for rel in rels:
            (ws / rel).unlink()

    return m


def empty_folder(rel: str) -> Mutation:
    """Delete every file in the folder `rel`."""

    def m(ws: Path) -> None:
        for p in (ws / rel).iterdir():
            p.unlink()

    return m


def nth(ws: Path, folder: str, k: int) -> Path:
    """The k-th file (sorted by name) of `folder`."""
    return sorted(p for p in (ws / folder).iterdir() if p.is_file())[k]


def damage(folder: str, k: int) -> Mutation:
    """The k-th file of `folder` becomes bytes no decoder reads."""
    return lambda ws: nth(ws, folder, k).write_bytes(b"not an image")


def zero_bytes(folder: str, k: int) -> Mutation:
    return lambda ws: nth(ws, folder, k).write_bytes(b"")


def resize(folder: str, k: int) -> Mutation:
    """The k-th image of `folder` becomes a 40 x 30 image of the same format."""

    def m(ws: Path) -> None:
        path = nth(ws, folder, k)
        assert cv2.imwrite(str(path), onp.zeros((30, 40, 3), onp.uint8))

    return m


def symlink_loop(rel: str) -> Mutation:
    """`rel` becomes a symbolic link to itself."""

    def m(ws: Path) -> None:
        path = ws / rel
        if path.exists():
            path.unlink()
        os.symlink(path.name, path)

    return m


def field(k: int, value: str, sep: str | None = None) -> Callable[[str], str]:
    """A line with its k-th field replaced by `value`."""

    def f(line: str) -> str:
        parts = line.split(sep)
        parts[k] = value
        return (sep or " ").join(parts)

    return f


def shift_times(rel: str, offset: float, first_line: int, sep: str | None = None) -> Mutation:
    """Add `offset` to the first field of every line of `rel` from `first_line` on."""

    def m(ws: Path) -> None:
        path = ws / rel
        lines = path.read_text().splitlines()
        for i in range(first_line - 1, len(lines)):
            parts = lines[i].split(sep)
            t = float(parts[0]) + offset
            parts[0] = str(int(t)) if sep == "," else f"{t:.6f}"
            lines[i] = (sep or " ").join(parts)
        path.write_text("".join(f"{ln}\n" for ln in lines))

    return m


def copy_line_time(rel: str, src: int, dst: int, sep: str | None = None) -> Mutation:
    """Give line `dst` the timestamp of line `src` (a duplicate timestamp)."""

    def m(ws: Path) -> None:
        t = (ws / rel).read_text().splitlines()[src - 1].split(sep)[0]
        edit(rel, dst, field(0, t, sep))(ws)

    return m


def swap_lines(rel: str, a: int, b: int) -> Mutation:
    def m(ws: Path) -> None:
        path = ws / rel
        lines = path.read_text().splitlines()
        lines[a - 1], lines[b - 1] = lines[b - 1], lines[a - 1]
        path.write_text("".join(f"{ln}\n" for ln in lines))

    return m


def leftover(rel: str) -> Mutation:
    """`rel`: the folder a run that failed before its first checkpoint left (its config.yaml)."""

    def m(ws: Path) -> None:
        (ws / rel).mkdir()
        (ws / rel / "config.yaml").write_text((ws / "resume" / "config.yaml").read_text())

    return m


def mkdir(rel: str) -> Mutation:
    return lambda ws: (ws / rel).mkdir(parents=True)


def chmod(rel: str, mode: int) -> Mutation:
    return lambda ws: (ws / rel).chmod(mode)


def npz(rel: str, **arrays) -> Mutation:
    def m(ws: Path) -> None:
        with open(ws / rel, "wb") as f:
            onp.savez(f, **arrays)

    return m


def npy(rel: str) -> Mutation:
    def m(ws: Path) -> None:
        with open(ws / rel, "wb") as f:
            onp.save(f, onp.zeros(3))

    return m


# ----------------------------------------------------------------------------------------------
# simulated refusals of the system (root ignores permission bits)


def refuse_writes(rel: str) -> Callable[[object, Path], None]:
    """Patch: the system refuses to create any file or folder under `rel`, as for a read-only
    folder (PermissionError from os.open with O_CREAT and from os.mkdir)."""

    def patch(mp, ws: Path) -> None:
        folder = os.path.abspath(ws / rel)
        real_open, real_mkdir = os.open, os.mkdir

        def inside(path) -> bool:
            return os.path.abspath(path).startswith(folder + os.sep)

        def refusing_open(path, flags, *a, **k):
            if flags & os.O_CREAT and inside(path):
                raise PermissionError(13, "Permission denied", str(path))
            return real_open(path, flags, *a, **k)

        def refusing_mkdir(path, *a, **k):
            if inside(path):
                raise PermissionError(13, "Permission denied", str(path))
            return real_mkdir(path, *a, **k)

        mp.setattr(os, "open", refusing_open)
        mp.setattr(os, "mkdir", refusing_mkdir)

    return patch


def ctrl_c_in_first_step(mp, ws: Path) -> None:
    """Patch: the first step receives SIGINT while it runs (as while it compiles)."""
    import threading

    import pytest

    from igslam_jax import slam

    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signal handlers are set in the main thread only")

    def make_step():
        def step(state, frame):
            os.kill(os.getpid(), signal.SIGINT)
            return state, {"num_keyframes": 1}

        return step

    mp.setattr(slam, "make_step", make_step)
    mp.setattr(slam, "precompile_finish", lambda specs, stop=None: None)


def resumes_from_frame(frame: int) -> Callable[[Path], None]:
    """Check: out/checkpoint.npz restores into a fresh state of out/config.yaml at `frame`."""

    def check(ws: Path) -> None:
        from igslam_jax import slam
        from igslam_jax.config import load_config
        from igslam_jax.data.registry import open_dataset
        from igslam_jax.io.checkpoint import read_latest_checkpoint, restore_checkpoint

        cfg = load_config(ws / "out" / "config.yaml")
        saved = read_latest_checkpoint(ws / "out" / "checkpoint.npz")
        assert saved.meta["next_frame"] == frame and not saved.note
        restore_checkpoint(saved, slam.init_state(cfg, cfg.hyper.to_hyper(), open_dataset(cfg)[0]))

    return check


def absent(rel: str) -> Callable[[Path], None]:
    def check(ws: Path) -> None:
        assert not (ws / rel).exists(), sorted(p.name for p in (ws / rel).iterdir())

    return check


def empty(rel: str) -> Callable[[Path], None]:
    def check(ws: Path) -> None:
        assert not any((ws / rel).iterdir()), sorted(p.name for p in (ws / rel).iterdir())

    return check


def present(rel: str) -> Callable[[Path], None]:
    def check(ws: Path) -> None:
        assert (ws / rel).is_file()

    return check


def has_line(rel: str, line: str) -> Callable[[Path], None]:
    """The file holds `line` (stripped of its indentation)."""

    def check(ws: Path) -> None:
        assert line in [ln.strip() for ln in (ws / rel).read_text().splitlines()]

    return check
