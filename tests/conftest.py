"""Shared test fixtures."""

import jax
import pytest


@pytest.fixture(scope="module")
def fast_compile():
    """Tiny networks: XLA's optimisation passes cost far more than they save here.

    Opt in per module with `pytestmark = pytest.mark.usefixtures("fast_compile")`.
    """
    previous = jax.config.read("jax_disable_most_optimizations")
    jax.config.update("jax_disable_most_optimizations", True)
    yield
    jax.config.update("jax_disable_most_optimizations", previous)
