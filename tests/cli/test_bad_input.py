"""The bad-input harness: no traceback ever reaches a user.

Every row of `bad_input_rows.ROWS` (a mutation of a tiny dataset of each layout, a config, a
run directory, a checkpoint or a trajectory, built from `bad_input_parts`) runs its `igslam`
command line in this process
(`cli.main`, stdout and stderr captured) on a copy of the clean inputs of `bad_input_data`, and
the test asserts:

* no traceback on stderr;
* the expected exit code: 2 with exactly one error line holding the row's fragment, or 0 (or
  130) with the fragment on stderr, or that the command reached its first compilation;
* every file that existed before is unchanged (by hash), and a refused command wrote nothing.

No row compiles anything: the harness replaces every command's first compilation by an
exception, so each row takes a fraction of a second, and a row whose checks let it reach a
compilation fails (the rows that expect it say so).
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import time
from pathlib import Path

import pytest
from bad_input_data import build_base
from bad_input_rows import COMPILES, ROWS

from igslam_jax import cli, slam
from igslam_jax.commands import eval as eval_cmd
from igslam_jax.commands import map as map_cmd
from igslam_jax.commands import track as track_cmd

ROW_SECONDS = 20  # a row takes well under a second on a 2-core CPU; this bounds a loaded one
ERROR_LINE = re.compile(r"^igslam [\w-]+: error: ")


class Compiles(Exception):
    """Raised where a command would compile its first program."""


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return build_base(tmp_path_factory.mktemp("bad_input_base"))


@pytest.fixture
def no_compilation(monkeypatch):
    """Every command's first compilation raises `Compiles`."""

    def stop(*args, **kwargs):
        raise Compiles

    monkeypatch.setattr(slam, "make_step", stop)
    monkeypatch.setattr(slam, "precompile_finish", stop)
    monkeypatch.setattr(track_cmd, "track_sequence", stop)
    monkeypatch.setattr(map_cmd, "map_sequence", stop)
    monkeypatch.setattr(eval_cmd, "render_metrics", stop)


def permissions_enforced(tmp: Path) -> bool:
    """Whether this process is refused a write into a folder of mode 0555 (root is not)."""
    probe = tmp / "probe"
    probe.mkdir()
    probe.chmod(0o555)
    try:
        (probe / "x").write_text("")
        return False
    except PermissionError:
        return True
    finally:
        probe.chmod(0o755)
        shutil.rmtree(probe)


def _digest(path: Path) -> str:
    if path.is_symlink():
        return "link " + os.readlink(path)
    return hashlib.sha256(path.read_bytes()).hexdigest()


def snapshot(root: Path) -> dict[str, str]:
    """Relative path -> content hash of every file and symbolic link under `root`."""
    out = {}
    for folder, dirs, files in os.walk(root):
        for name in files + [d for d in dirs if os.path.islink(os.path.join(folder, d))]:
            path = Path(folder) / name
            out[str(path.relative_to(root))] = _digest(path)
    return out


def _workspace(base: Path, ws: Path, uses: tuple[str, ...]) -> None:
    ws.mkdir()
    for part in uses:
        src = base / part
        if src.is_dir():
            shutil.copytree(src, ws / part, symlinks=True)
        else:
            shutil.copy2(src, ws / part)


def _igslam(argv: list[str], capsys) -> tuple[int | str, str, str]:
    """(exit code or COMPILES, stdout, stderr) of `igslam argv` in this process."""
    capsys.readouterr()
    try:
        code = cli.main(argv)
    except SystemExit as e:  # argparse's usage errors
        code = e.code
    except Compiles:
        code = COMPILES
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize("row", ROWS, ids=[row.id for row in ROWS])
def test_bad_input(row, base, tmp_path, capsys, monkeypatch, no_compilation):
    if row.needs_enforced_permissions and not permissions_enforced(tmp_path):
        pytest.skip("this OS does not enforce file permissions here (running as root)")
    ws = tmp_path / "ws"
    _workspace(base, ws, row.uses)
    for mutation in row.mutate:
        mutation(ws)
    before = snapshot(ws)
    if row.patch is not None:
        row.patch(monkeypatch, ws)
    start = time.perf_counter()
    code, out, err = _igslam([arg.format(ws=ws) for arg in row.argv], capsys)
    seconds = time.perf_counter() - start
    monkeypatch.undo()

    assert "Traceback" not in err, err
    assert code == row.code, err
    if code == 2:
        errors = [ln for ln in err.splitlines() if ERROR_LINE.match(ln)]
        assert len(errors) == 1, err
        assert err.strip().splitlines()[-1] == errors[0], err  # the last line
        assert row.says in errors[0], errors[0]
    else:
        assert row.says in err, err
    assert row.stdout in out, out
    after = snapshot(ws)
    changed = sorted(p for p, h in before.items() if after.get(p) != h and p not in row.changes)
    assert not changed, changed
    if code == 2:
        written = sorted(set(after) - set(before) - set(row.changes))
        assert not written, written
    if row.check is not None:
        row.check(ws)
    assert seconds < ROW_SECONDS, seconds


def test_the_harness_covers_every_group():
    """At least 60 rows, and rows for every dataset layout, configs, run folders,
    checkpoints, eval and ate."""
    groups = {row.id.split("/")[0] for row in ROWS}
    layouts = {"tum", "replica", "scannet", "euroc", "folder", "video", "synthetic", "detect"}
    assert layouts | {"config", "out", "checkpoint", "eval", "ate"} <= groups, groups
    assert len(ROWS) >= 60 and len({row.id for row in ROWS}) == len(ROWS)
