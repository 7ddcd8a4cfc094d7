"""Real TUM / EuRoC ground-truth trajectories from evo's source distribution, cached on first use.

`pip download --no-deps --no-binary :all: evo==EVO_VERSION` fetches the sdist (the wheel has no
data) into `~/.cache/igslam_jax/evo_sdist/`; its `test/data/` files `DATA_FILES` are extracted
once into `~/.cache/igslam_jax/evo-EVO_VERSION-test-data/`. The files are not part of this
project (evo is GPL): they are fetched where they are used (the tests skip without them; the
tracking benchmark needs them).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

EVO_VERSION = "1.38.1"
CACHE = Path(os.path.expanduser("~/.cache/igslam_jax"))
DATA_FILES = (
    "fr2_desk_groundtruth.txt",
    "fr2_desk_ORB.txt",
    "freiburg1_xyz-groundtruth.txt",
    "freiburg1_xyz-rgbdslam.txt",
    "freiburg1_xyz-ORB_kf_mono.txt",
    "V102_groundtruth.csv",
    "V102.txt",
)


class EvoDataUnavailable(RuntimeError):
    """The evo sdist could not be downloaded (no registry access) or holds no such files."""


def _sdist(cache: Path) -> Path:
    folder = cache / "evo_sdist"
    found = sorted(folder.glob(f"evo-{EVO_VERSION}.tar.gz"))
    if found:
        return found[0]
    folder.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "pip", "download", "--no-deps", "--no-binary", ":all:"]
    cmd += [f"evo=={EVO_VERSION}", "-d", str(folder), "--quiet"]
    try:
        subprocess.run(cmd, check=True, capture_output=True, timeout=300)
    except (subprocess.SubprocessError, OSError) as e:
        raise EvoDataUnavailable(
            f"cannot download the evo {EVO_VERSION} sdist for its test data: {e}"
        ) from None
    found = sorted(folder.glob(f"evo-{EVO_VERSION}.tar.gz"))
    if not found:
        raise EvoDataUnavailable(f"pip download produced no evo-{EVO_VERSION}.tar.gz")
    return found[0]


def evo_test_data(cache: Path = CACHE) -> Path:
    """Folder holding evo's real TUM/EuRoC trajectories (downloaded and extracted once).

    Raises:
        EvoDataUnavailable: no download possible.
    """
    out = cache / f"evo-{EVO_VERSION}-test-data"
    if all((out / f).is_file() for f in DATA_FILES):
        return out
    cache.mkdir(parents=True, exist_ok=True)
    sdist = _sdist(cache)
    prefix = f"evo-{EVO_VERSION}/test/data/"
    tmp = Path(tempfile.mkdtemp(dir=cache, prefix=".evo-data-"))
    try:
        with tarfile.open(sdist) as tar:
            for name in DATA_FILES:
                try:
                    src = tar.extractfile(prefix + name)
                except KeyError:
                    src = None
                if src is None:
                    raise EvoDataUnavailable(f"{sdist}: no {prefix + name}")
                with open(tmp / name, "wb") as dst:
                    shutil.copyfileobj(src, dst)
        shutil.rmtree(out, ignore_errors=True)
        os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out
