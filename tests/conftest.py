"""Shared test setup: persistent compilation cache, float64 context, small fixtures."""

from __future__ import annotations

import contextlib
import os

import jax
import pytest

# Opt-in: jax 0.10.2 on CPU segfaulted / aborted in the persistent cache's write and read of some
# executables (tracking step, matcher) in clean CI runs, so CI compiles without it.
_CACHE = os.environ.get("IGSLAM_JAX_CACHE", "")
if _CACHE:
    jax.config.update("jax_compilation_cache_dir", _CACHE)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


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
