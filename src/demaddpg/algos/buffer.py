"""The one replay module: a circular transition store, uniform and prioritised sampling.

Storage is a flat ring of `Transition` arrays with leading axis `[C]`; the prioritised variant
keeps a sum-tree whose leaf i is slot i (Schaul et al. 2016, proportional PER): new
transitions enter at the running maximum priority, P(j) = p_j / Σ p, importance weights
w_j = (n P(j))^-β normalised by the batch maximum, and priorities p = (|δ| + ε)^α.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from demaddpg.algos.sumtree import SumTree, sumtree_init, sumtree_sample, sumtree_set, sumtree_total


@struct.dataclass
class Transition:
    """One step of all agents (leading batch axes `[...]` in front of each shape)."""

    obs: jax.Array
    """[..., N, O]"""
    actions: jax.Array
    """[..., N, A]"""
    reward_global: jax.Array
    """[...]: team reward r_g."""
    reward_local: jax.Array
    """[..., N]: local rewards r_l,i."""
    reward_total: jax.Array
    """[..., N]: entangled rewards α r_g + (1 − α) r_l,i."""
    next_obs: jax.Array
    """[..., N, O]: observation reached (before any automatic reset)."""
    terminated: jax.Array
    """[...] float32: 1 when s' is terminal (no bootstrap); truncation stays 0."""
    goal: jax.Array
    """[..., G]: one-hot scenario goal (UVFA)."""


@struct.dataclass
class ReplayBuffer:
    data: Transition
    """Transitions with leading axis [C]."""
    position: jax.Array
    """[] int32: next slot to write."""
    size: jax.Array
    """[] int32: number of filled slots."""
    priorities: SumTree | None
    """Sum-tree over slots (prioritised replay), or None."""
    max_priority: jax.Array
    """[] float32: largest priority p^α seen; new transitions enter with it."""

    @property
    def capacity(self) -> int:
        return self.data.reward_global.shape[0]


def buffer_init(example: Transition, capacity: int, prioritised: bool) -> ReplayBuffer:
    """An empty buffer of `capacity` slots shaped like the unbatched `example`."""
    data = jax.tree.map(lambda x: jnp.zeros((capacity,) + x.shape, x.dtype), example)
    return ReplayBuffer(
        data=data,
        position=jnp.zeros((), jnp.int32),
        size=jnp.zeros((), jnp.int32),
        priorities=sumtree_init(capacity) if prioritised else None,
        max_priority=jnp.ones((), jnp.float32),
    )


def buffer_add(buffer: ReplayBuffer, batch: Transition) -> ReplayBuffer:
    """Append `batch` (leading axis [T], T <= capacity), overwriting the oldest slots."""
    count = batch.reward_global.shape[0]
    if count > buffer.capacity:
        raise ValueError(f"cannot add {count} transitions at once to a buffer of capacity {buffer.capacity}")
    slots = (buffer.position + jnp.arange(count)) % buffer.capacity
    data = jax.tree.map(lambda store, x: store.at[slots].set(x), buffer.data, batch)
    priorities = buffer.priorities
    if priorities is not None:
        priorities = sumtree_set(priorities, slots, jnp.full((count,), buffer.max_priority))
    return buffer.replace(
        data=data,
        position=(buffer.position + count) % buffer.capacity,
        size=jnp.minimum(buffer.size + count, buffer.capacity),
        priorities=priorities,
    )


def sample_uniform(buffer: ReplayBuffer, key: jax.Array, batch_size: int) -> tuple[Transition, jax.Array]:
    """Uniform minibatch (with replacement) from the filled slots -> (batch [B], slots [B])."""
    slots = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buffer.size, 1))
    return jax.tree.map(lambda x: x[slots], buffer.data), slots


def importance_weights(probabilities: jax.Array, size: jax.Array, beta: jax.Array) -> jax.Array:
    """PER importance weights w_j = (n P(j))^-β / max_k w_k over the batch. probabilities: [B]."""
    w = (size * probabilities) ** (-beta)
    return w / jnp.max(w)


def sample_prioritised(
    buffer: ReplayBuffer, key: jax.Array, batch_size: int, beta: jax.Array
) -> tuple[Transition, jax.Array, jax.Array]:
    """Minibatch with P(j) ∝ p_j -> (batch [B], slots [B], importance weights [B])."""
    tree = buffer.priorities
    slots = jnp.minimum(sumtree_sample(tree, key, batch_size), jnp.maximum(buffer.size - 1, 0))
    probabilities = tree.nodes[slots + tree.num_leaves] / sumtree_total(tree)
    weights = importance_weights(probabilities, buffer.size.astype(jnp.float32), beta)
    return jax.tree.map(lambda x: x[slots], buffer.data), slots, weights


def priority_of(td_abs: jax.Array, alpha: float, eps: float) -> jax.Array:
    """Stored priority p^α with p = |δ| + ε."""
    return (td_abs + eps) ** alpha


def update_priorities(buffer: ReplayBuffer, slots: jax.Array, td_abs: jax.Array, alpha: float, eps: float) -> ReplayBuffer:
    """Set the priorities of `slots: [B]` from their new |TD error| `td_abs: [B]`."""
    p = priority_of(td_abs, alpha, eps)
    return buffer.replace(
        priorities=sumtree_set(buffer.priorities, slots, p),
        max_priority=jnp.maximum(buffer.max_priority, jnp.max(p)),
    )
