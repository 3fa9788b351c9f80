"""A vectorised sum-tree in pure JAX for prioritised replay.

Heap layout in one array `nodes: [2L]` (L = capacity rounded up to a power of two): node 1 is the
root, node n has children 2n and 2n+1, leaves are nodes L..2L-1 (leaf i = node L + i), node 0 is
unused. Writes set a batch of leaves and then recompute their ancestors one level at a time
(each parent from its two children, so duplicate indices and float rounding never make parents
drift from their leaves); sampling descends all B queries in parallel, one level per step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class SumTree:
    nodes: jax.Array
    """[2L] float32: node sums; leaves at [L, 2L)."""
    depth: int = struct.field(pytree_node=False)
    """log2(L): number of levels below the root."""

    @property
    def num_leaves(self) -> int:
        return 1 << self.depth


def sumtree_init(capacity: int) -> SumTree:
    """An all-zero tree with at least `capacity` leaves."""
    depth = max(1, (capacity - 1).bit_length())
    return SumTree(nodes=jnp.zeros((2 << depth,), jnp.float32), depth=depth)


def sumtree_total(tree: SumTree) -> jax.Array:
    """Sum of all leaves: []."""
    return tree.nodes[1]


def sumtree_leaves(tree: SumTree) -> jax.Array:
    """Leaf values: [L]."""
    return tree.nodes[tree.num_leaves:]


def sumtree_set(tree: SumTree, index: jax.Array, value: jax.Array) -> SumTree:
    """Set leaves `index: [B]` to `value: [B]` (with duplicate indices one of the values wins)."""
    node = index.astype(jnp.int32) + tree.num_leaves
    nodes = tree.nodes.at[node].set(value.astype(jnp.float32))

    def level(_, carry):
        nodes, node = carry
        node = node // 2
        return nodes.at[node].set(nodes[2 * node] + nodes[2 * node + 1]), node

    # A loop (not unrolled levels) lets XLA update the node array in place.
    nodes, _ = jax.lax.fori_loop(0, tree.depth, level, (nodes, node))
    return tree.replace(nodes=nodes)


def sumtree_find(tree: SumTree, mass: jax.Array) -> jax.Array:
    """Leaf index where the prefix sum of leaves first exceeds `mass: [B]` -> [B] int32.

    Leaf j is returned for mass in [sum(leaves[:j]), sum(leaves[:j+1])); a zero-valued subtree is
    never entered (so float rounding at the top of the range cannot pick an empty leaf).
    """

    def level(_, carry):
        node, mass = carry
        left = tree.nodes[2 * node]
        right = tree.nodes[2 * node + 1]
        go_right = ((mass >= left) & (right > 0)) | (left <= 0)
        return 2 * node + go_right.astype(jnp.int32), jnp.where(go_right, mass - left, mass)

    node, _ = jax.lax.fori_loop(0, tree.depth, level, (jnp.ones(mass.shape, jnp.int32), mass))
    return node - tree.num_leaves


def sumtree_sample(tree: SumTree, key: jax.Array, batch_size: int) -> jax.Array:
    """Stratified sampling of `batch_size` leaves with probability ∝ value -> [B] int32.

    Query j draws its mass uniformly from the j-th of B equal slices of the total.
    """
    u = (jnp.arange(batch_size) + jax.random.uniform(key, (batch_size,))) / batch_size
    return sumtree_find(tree, u * sumtree_total(tree))
