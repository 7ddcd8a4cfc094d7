"""Shared test setup: compile settings, shared compilation cache, compiled-program cleanup,
float64 context."""

from __future__ import annotations

import contextlib
import gc
import os
from pathlib import Path

import jax
import pytest

# The suite is dominated by XLA:CPU compilation, so tests compile with LLVM optimisation level 0
# (set before any backend starts; the CLI subprocesses inherit it): the tests run small problems
# a few steps each, so compile time saved outweighs the slower code (docs/benchmarks.md, "Test
# suite and CI"). Benchmarks and `igslam` itself keep the default level.
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0"
    ).strip()

# One persistent compilation cache for the whole run (IGSLAM_JAX_CACHE=DIR overrides it): both
# xdist workers and the CLI subprocesses reuse each other's programs, and so do modules that run
# after `_free_compiled_programs` dropped the in-memory ones.
_CACHE = os.environ.setdefault(
    "IGSLAM_JAX_CACHE",
    str(Path(__file__).resolve().parent.parent / ".pytest_cache" / "jax-compilation-cache"),
)
if _CACHE:
    jax.config.update("jax_compilation_cache_dir", _CACHE)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def _memory_mappings() -> tuple[int, int]:
    """(mappings of this process, the kernel's vm.max_map_count); (1, 1) where unknown."""
    try:
        with open("/proc/self/maps") as f:
            used = sum(1 for _ in f)
        with open("/proc/sys/vm/max_map_count") as f:
            return used, int(f.read())
    except (OSError, ValueError):
        return 1, 1


@pytest.fixture(autouse=True, scope="module")
def _free_compiled_programs():
    """Drop every compiled program after a test module once half the mapping limit is used.

    Each XLA:CPU executable holds ~6 memory mappings; the whole suite in one process compiles
    enough of them to reach the kernel's vm.max_map_count (65530), after which the next
    compilation or persistent-cache access segfaults.
    Until then modules share compiled programs (the tiny `slam_step` compiles in ~50 s).
    """
    yield
    used, limit = _memory_mappings()
    if used >= limit // 2:
        jax.clear_caches()
        gc.collect()


@contextlib.contextmanager
def _x64():
    prev = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    try:
        yield
    finally:
        jax.config.update("jax_enable_x64", prev)


@pytest.fixture
def x64():
    """Run a test body in float64 (jax_enable_x64) without changing other tests."""
    with _x64():
        yield


# Test scheduling under `pytest -n 2 --dist loadfile` (the README's command), with approximate
# seconds per module on a 2-core CPU: the longest modules go first, so that the two
# workers do not end with one of them running a long module alone (xdist's default order, by
# number of tests per module, put the end-to-end modules last and left a tail of minutes).
_SLOW_MODULES = (
    "slam_tiny",  # test_slam.py + test_resume.py + test_run_cmd.py: ~280 s compiled separately
    "test_ba.py",  # 108
    "test_mapper.py",  # 100
    "test_grad_pipeline.py",  # 84
    "test_sharded_ablation.py",  # 72
    "test_cli_errors.py",  # 67
    "test_render.py",  # 57
    "test_frontend.py",  # 56
    "test_map_cmd.py",  # 56
    "test_lie.py",  # 53
    "test_matcher.py",  # 42
    "test_track.py",  # 41
    "test_pallas_map.py",  # 40
    "test_covariance.py",  # 38
)
# Modules that compile the same programs (the tiny `slam_step`, `finish` and evaluation, ~45 s
# of tracing and compilation each) run on one worker, one after the other, so they compile once.
_SHARED_PROGRAMS = {
    name: "slam_tiny" for name in ("test_slam.py", "test_resume.py", "test_run_cmd.py")
}


def _unit(path: str) -> str:
    """The scheduling unit of a test file: its `_SHARED_PROGRAMS` group, else the file itself."""
    return _SHARED_PROGRAMS.get(Path(path).name, path)


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(_SLOW_MODULES)}
    # A stable sort: the other modules keep their collection order.
    items.sort(key=lambda item: rank.get(_unit(item.path.name), len(rank)))


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config, log):
    """`--dist loadfile` with the modules of `_SHARED_PROGRAMS` as one unit, in collection order."""
    if config.getoption("dist") != "loadfile":
        return None
    from xdist.scheduler import LoadScopeScheduling

    class SharedPrograms(LoadScopeScheduling):
        def _split_scope(self, nodeid: str) -> str:
            return _unit(nodeid.split("::", 1)[0])

    config.option.loadscopereorder = False  # keep the order of pytest_collection_modifyitems
    return SharedPrograms(config, log)
