"""Sum-tree against a brute-force reference, and prioritised sampling frequencies ∝ p^α."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from demaddpg.algos.replay import Transition, prioritised_replay, priority_of
from demaddpg.algos.sumtree import sumtree_find, sumtree_init, sumtree_leaves, sumtree_sample, sumtree_set, sumtree_total


pytestmark = pytest.mark.usefixtures("fast_compile")


def check_consistent(tree, reference: np.ndarray):
    """Leaves equal the reference and every internal node is the sum of its children."""
    nodes = np.asarray(tree.nodes, np.float64)
    leaves = nodes[tree.num_leaves:]
    np.testing.assert_allclose(leaves[: len(reference)], reference, rtol=1e-6)
    assert np.all(leaves[len(reference):] == 0)
    for n in range(1, tree.num_leaves):
        np.testing.assert_allclose(nodes[n], nodes[2 * n] + nodes[2 * n + 1], rtol=1e-5)
    np.testing.assert_allclose(float(sumtree_total(tree)), reference.sum(), rtol=1e-5)


def test_sumtree_set_total_and_prefix_search_match_brute_force():
    capacity = 37  # not a power of two: 64 leaves, 27 never written
    rng = np.random.default_rng(0)
    tree = sumtree_init(capacity)
    assert tree.num_leaves == 64
    reference = np.zeros(capacity)
    set_fn = jax.jit(sumtree_set)
    find_fn = jax.jit(sumtree_find)
    for _ in range(6):
        index = rng.integers(0, capacity, size=16)
        index = index[np.unique(index, return_index=True)[1]]  # distinct here; duplicates below
        value = rng.uniform(0.0, 5.0, size=index.size)
        value[rng.random(index.size) < 0.2] = 0.0
        tree = set_fn(tree, jnp.asarray(index), jnp.asarray(value, jnp.float32))
        reference[index] = value
        check_consistent(tree, reference)
        cumsum = np.cumsum(reference)
        mass = rng.uniform(0.0, cumsum[-1], size=200)
        expected = np.searchsorted(cumsum, mass, side="right")
        got = np.asarray(find_fn(tree, jnp.asarray(mass, jnp.float32)))
        # Float32 node sums may move a query sitting within rounding of a boundary by one leaf.
        near = np.min(np.abs(mass[:, None] - cumsum[None]), axis=1) < 1e-4 * cumsum[-1]
        np.testing.assert_array_equal(got[~near], expected[~near])
        assert np.all(reference[got] > 0), "an empty leaf was sampled"


def test_sumtree_duplicate_indices_keep_parents_consistent():
    tree = sumtree_init(8)
    tree = sumtree_set(tree, jnp.array([3, 3, 5, 3]), jnp.array([1.0, 2.0, 4.0, 7.0]))
    leaf3 = float(sumtree_leaves(tree)[3])
    assert leaf3 in (1.0, 2.0, 7.0)
    reference = np.zeros(8)
    reference[3], reference[5] = leaf3, 4.0
    check_consistent(tree, reference)
    tree = sumtree_set(tree, jnp.array([5, 5]), jnp.array([0.5, 0.5]))
    reference[5] = 0.5
    check_consistent(tree, reference)


def test_stratified_sampling_never_returns_empty_leaves():
    tree = sumtree_set(sumtree_init(100), jnp.arange(0, 100, 3), jnp.linspace(0.1, 2.0, 34))
    idx = np.asarray(jax.jit(sumtree_sample, static_argnums=2)(tree, jax.random.key(0), 4096))
    assert np.all(idx % 3 == 0) and idx.max() < 100


def small_transitions(size: int) -> Transition:
    return Transition(
        obs=jnp.arange(size, dtype=jnp.float32)[:, None, None] * jnp.ones((1, 2, 3)), actions=jnp.zeros((size, 2, 2)),
        reward_global=jnp.arange(size, dtype=jnp.float32), reward_local=jnp.zeros((size, 2)),
        reward_total=jnp.zeros((size, 2)), next_obs=jnp.zeros((size, 2, 3)), terminated=jnp.zeros((size,)),
        goal=jnp.zeros((size, 4)),
    )


def test_buffer_wraps_around_and_new_transitions_get_max_priority():
    batch = small_transitions(6)
    replay = prioritised_replay(8, 256, 0.6, 1e-6)
    buffer = replay.add(replay.init(jax.tree.map(lambda x: x[0], batch)), batch)
    buffer = replay.update_priorities(buffer, jnp.array([0, 1]), jnp.array([10.0, 0.0]))
    top = float(priority_of(10.0, 0.6, 1e-6))
    np.testing.assert_allclose(float(buffer.max_priority), top, rtol=1e-6)
    buffer = replay.add(buffer, small_transitions(4).replace(reward_global=jnp.array([60.0, 70.0, 80.0, 90.0])))
    assert int(buffer.size) == 8 and int(buffer.position) == 2
    np.testing.assert_array_equal(buffer.data.reward_global, [80, 90, 2, 3, 4, 5, 60, 70])
    leaves = np.asarray(sumtree_leaves(buffer.priorities))[:8]
    np.testing.assert_allclose(leaves[[0, 1, 6, 7]], top, rtol=1e-6)  # overwritten slots re-enter at the max
    np.testing.assert_allclose(leaves[2:6], 1.0)  # first insert: initial max priority 1
    batch, slots, _ = replay.sample(buffer, jax.random.key(0), 0.4)
    np.testing.assert_array_equal(batch.reward_global, np.asarray(buffer.data.reward_global)[np.asarray(slots)])


def test_prioritised_sampling_frequencies_follow_p_alpha():
    alpha, eps, size = 0.6, 1e-6, 8
    batch = small_transitions(size)
    replay = prioritised_replay(size, 512, alpha, eps)
    buffer = replay.add(replay.init(jax.tree.map(lambda x: x[0], batch)), batch)
    td = jnp.array([0.1, 0.5, 1.0, 2.0, 4.0, 0.0, 3.0, 0.25])
    buffer = replay.update_priorities(buffer, jnp.arange(size), td)

    def draw(key):
        return replay.sample(buffer, key, 0.4).slots

    slots = np.asarray(jax.jit(jax.vmap(draw))(jax.random.split(jax.random.key(1), 100))).ravel()
    counts = np.bincount(slots, minlength=size)
    p = (np.asarray(td) + eps) ** alpha
    expected = p / p.sum() * slots.size
    mask = expected > 5  # the ε-only slot is (correctly) almost never drawn
    assert counts[~mask].sum() <= 5
    chi2 = stats.chisquare(counts[mask], expected[mask] * counts[mask].sum() / expected[mask].sum())
    assert chi2.pvalue > 1e-3, (counts, expected)
