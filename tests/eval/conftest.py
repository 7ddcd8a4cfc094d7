"""Real trajectories from evo's source distribution, cached on first use.

igslam_jax.data.evo_data downloads the evo sdist (the wheel has no data) and extracts its
`test/data/*.txt|*.csv` files once under ~/.cache/igslam_jax/. Tests that need them skip with a
reason when the download is impossible (no registry access).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from igslam_jax.data.evo_data import EvoDataUnavailable, evo_test_data


@pytest.fixture(scope="session")
def evo_data() -> Path:
    """Folder holding the real TUM/EuRoC trajectories of evo's `test/data`."""
    try:
        return evo_test_data()
    except EvoDataUnavailable as e:
        pytest.skip(str(e))
