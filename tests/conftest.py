"""Shared test setup: compiled-program cleanup, opt-in persistent cache, float64 context."""

from __future__ import annotations

import contextlib
import gc
import os

import jax
import pytest

# Opt-in (IGSLAM_JAX_CACHE=DIR): a clean CI run starts with an empty cache anyway.
_CACHE = os.environ.get("IGSLAM_JAX_CACHE", "")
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
