"""The CLI turns JAX's persistent compilation cache on when IGSLAM_JAX_CACHE names a folder (empty = off)
and a compiled program lands in it. Runs in a subprocess: the test session has its own cache."""

from __future__ import annotations

import os
import subprocess
import sys

PROBE = """
import jax, jax.numpy as jnp
from igslam_jax import cli
cli.enable_compilation_cache()
print(jax.config.jax_compilation_cache_dir)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.jit(lambda x: jnp.sin(x) @ x.T)(jnp.ones((8, 8))).block_until_ready()
"""


def _probe(cache: str) -> str:
    env = dict(os.environ, IGSLAM_JAX_CACHE=cache)
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_cache_folder_receives_compiled_programs(tmp_path):
    assert _probe(str(tmp_path / "xla")) == str(tmp_path / "xla")
    assert any((tmp_path / "xla").iterdir())


def test_empty_variable_turns_the_cache_off():
    assert _probe("") == "None"
