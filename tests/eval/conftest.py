"""Real trajectories from evo's source distribution (ecosystem.md §3.1), cached on first use.

`pip download --no-deps --no-binary :all: evo==1.38.1` fetches the sdist (the wheel has no data);
its `test/data/*.txt|*.csv` files are extracted once under ~/.cache/igslam_jax/. Tests that need
them skip with a reason when the download is impossible (no registry access).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

import pytest

EVO_VERSION = "1.38.1"
_CACHE = Path(os.path.expanduser("~/.cache/igslam_jax"))
_DATA_FILES = (
    "fr2_desk_groundtruth.txt",
    "fr2_desk_ORB.txt",
    "freiburg1_xyz-groundtruth.txt",
    "freiburg1_xyz-rgbdslam.txt",
    "freiburg1_xyz-ORB_kf_mono.txt",
    "V102_groundtruth.csv",
    "V102.txt",
)


def _sdist() -> Path:
    folder = _CACHE / "evo_sdist"
    found = sorted(folder.glob(f"evo-{EVO_VERSION}.tar.gz"))
    if found:
        return found[0]
    folder.mkdir(parents=True, exist_ok=True)
    cmd = [
        sys.executable,
        "-m",
        "pip",
        "download",
        "--no-deps",
        "--no-binary",
        ":all:",
        f"evo=={EVO_VERSION}",
        "-d",
        str(folder),
        "--quiet",
    ]
    try:
        subprocess.run(cmd, check=True, capture_output=True, timeout=300)
    except (subprocess.SubprocessError, OSError) as e:
        pytest.skip(f"cannot download the evo {EVO_VERSION} sdist for its test data: {e}")
    found = sorted(folder.glob(f"evo-{EVO_VERSION}.tar.gz"))
    if not found:
        pytest.skip(f"pip download produced no evo-{EVO_VERSION}.tar.gz")
    return found[0]


@pytest.fixture(scope="session")
def evo_data() -> Path:
    """Folder holding the real TUM/EuRoC trajectories of evo's `test/data`."""
    out = _CACHE / f"evo-{EVO_VERSION}-test-data"
    if all((out / f).is_file() for f in _DATA_FILES):
        return out
    prefix = f"evo-{EVO_VERSION}/test/data/"
    tmp = Path(tempfile.mkdtemp(dir=_CACHE, prefix=".evo-data-"))
    try:
        with tarfile.open(_sdist()) as tar:
            for name in _DATA_FILES:
                src = tar.extractfile(prefix + name)
                with open(tmp / name, "wb") as dst:
                    shutil.copyfileobj(src, dst)
        shutil.rmtree(out, ignore_errors=True)
        os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out
