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
# (set before any backend starts; the CLI subprocesses inherit it). Measured on the 2-core
# machine: tests/mapping/test_mapper.py 119 -> 86 s; tests/test_slam.py + test_resume.py +
# mapping/test_render.py, which run more steps, 232 -> 225 s. Benchmarks and `igslam` itself
# keep the default level.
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
    compilation or persistent-cache access segfaults (measured: 65.2k mappings at the crash).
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


# The longest modules first (measured on the 2-core machine, slowest first), so that the two
# xdist workers (`--dist loadfile`) do not end with one of them running a long module alone:
# in collection order these end-to-end modules came last and left a tail of several minutes.
_SLOW_MODULES = (
    "test_pallas_map.py",
    "test_map_cmd.py",
    "test_resume.py",
    "test_sharded_ablation.py",
    "test_grad_pipeline.py",
    "test_run_cmd.py",
    "test_mapper.py",
    "test_slam.py",
    "test_track.py",
)


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(_SLOW_MODULES)}
    # A stable sort: the other modules keep their collection order.
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))
