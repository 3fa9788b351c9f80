"""Shared test fixtures."""

import os
import tempfile

import jax
import pytest

# Many tests build a trainer of the same tiny config afresh (a resumed run, an uninterrupted one);
# XLA's persistent cache compiles each identical program once per session instead of every time.
TEST_XLA_CACHE = os.path.join(tempfile.gettempdir(), "demaddpg-test-xla-cache")
jax.config.update("jax_compilation_cache_dir", TEST_XLA_CACHE)
os.environ["DEMADDPG_XLA_CACHE"] = TEST_XLA_CACHE  # a `demaddpg` started by a test keeps its programs there, not in ~/.cache
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


@pytest.fixture(scope="session", autouse=True)
def fast_compile():
    """Tiny networks everywhere: XLA's optimisation passes cost far more than they save here (a cold
    suite is mostly compilation). Tests still compare against values computed with full optimisation
    (tests/data/update_golden.npz) within their float tolerances."""
    previous = jax.config.read("jax_disable_most_optimizations")
    jax.config.update("jax_disable_most_optimizations", True)
    yield
    jax.config.update("jax_disable_most_optimizations", previous)
