"""Replay buffers as a frozen dataclass of pure functions (after Flashbax): `init`, `add`,
`sample`, `update_priorities`, each jitted (inlined inside a jitted caller; called eagerly, they
compile once instead of op by op).

Storage is a flat ring of `Transition` arrays with leading axis `[C]`. `uniform_replay` samples
uniformly and returns unit importance weights (its `update_priorities` leaves the state as it
is); `prioritised_replay` keeps a sum-tree whose leaf i is slot i (Schaul et al. 2016,
proportional PER): new transitions enter at the running maximum priority, P(j) = p_j / Σ p,
importance weights w_j = (n P(j))^-β normalised by the batch maximum, priorities p = (|δ| + ε)^α.
Algorithms call the four functions and never branch on which buffer they were given.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from demaddpg.algos.sumtree import SumTree, sumtree_init, sumtree_sample, sumtree_set, sumtree_total


@struct.dataclass
class NStepTarget:
    """The global critic's n-step bootstrap of a transition (`global_n_step` > 1):
    y = reward + discount · Q'_g(next_obs, π'(next_obs))."""

    reward: jax.Array
    """[...]: Σ_{k<m} γ^k r_g,t+k over the m <= n steps left in the episode and the segment."""
    next_obs: jax.Array
    """[..., N, O]: the observation m steps on (before any automatic reset)."""
    discount: jax.Array
    """[...]: γ^m, or 0 when the episode terminated within the m steps."""
    blocked: jax.Array | None = None
    """[...]: Σ_{k<m} γ^k (T0 − T)_t+k over the same steps (`Transition.reward_blocked`), or None."""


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
    global_n_step: NStepTarget | None = None
    """The global critic's n-step bootstrap, or None for the one-step target (the paper's)."""
    reward_blocked: jax.Array | None = None
    """[...]: the threat the guards blocked, T0 − T (unprotected minus residual), so that r_g = −T0 + (T0 − T);
    stored for `global_heads="threat"` only, else None."""


def example_transition(num_agents: int, obs_dim: int, action_dim: int, goal_dim: int,
                       n_step: bool = False, blocked: bool = False) -> Transition:
    """An all-zero unbatched transition: the shapes a buffer is allocated for (`blocked`: with `reward_blocked`)."""
    n, o, a = num_agents, obs_dim, action_dim
    zero = jnp.zeros(()) if blocked else None
    return Transition(
        obs=jnp.zeros((n, o)), actions=jnp.zeros((n, a)), reward_global=jnp.zeros(()), reward_local=jnp.zeros((n,)),
        reward_total=jnp.zeros((n,)), next_obs=jnp.zeros((n, o)), terminated=jnp.zeros(()), goal=jnp.zeros((goal_dim,)),
        global_n_step=NStepTarget(jnp.zeros(()), jnp.zeros((n, o)), jnp.zeros(()), zero) if n_step else None,
        reward_blocked=zero,
    )


def n_step_targets(reward: jax.Array, terminated: jax.Array, episode_over: jax.Array, next_obs: jax.Array,
                   gamma: float, n: int, blocked: jax.Array | None = None) -> NStepTarget:
    """n-step bootstraps of one segment's transitions, time-major: reward, terminated, episode_over
    (and `blocked`, the steps' T0 − T, summed alike when given): [T, E], next_obs: [T, E, N, O] ->
    NStepTarget with the same leading [T, E].

    Transition t sums m = min(n, steps to its episode's end, steps to the segment's end) rewards:
    the segment's later steps are not stored yet when it is, so its last transitions bootstrap sooner.
    """
    steps = reward.shape[0]
    later = lambda x, k: jnp.concatenate([x[k:], jnp.zeros((k,) + x.shape[1:], x.dtype)])  # x[t + k], 0 past T
    total = jnp.zeros_like(reward)
    blocked_total = None if blocked is None else jnp.zeros_like(blocked)
    discount = jnp.ones_like(reward)
    bootstrap = next_obs
    alive = jnp.ones(reward.shape, bool)
    for k in range(n):
        alive = alive & (jnp.arange(steps) + k < steps)[:, None]
        total = total + jnp.where(alive, gamma**k * later(reward, k), 0.0)
        if blocked is not None:
            blocked_total = blocked_total + jnp.where(alive, gamma**k * later(blocked, k), 0.0)
        discount = jnp.where(alive, gamma ** (k + 1) * (1.0 - later(terminated, k)), discount)
        bootstrap = jnp.where(alive[..., None, None], later(next_obs, k), bootstrap)
        alive = alive & ~later(episode_over, k)
    return NStepTarget(total, bootstrap, discount, blocked_total)


@struct.dataclass
class ReplayState:
    data: Transition
    """Transitions with leading axis [C]."""
    position: jax.Array
    """[] int32: next slot to write."""
    size: jax.Array
    """[] int32: number of filled slots."""
    priorities: SumTree | None
    """Sum-tree over slots (prioritised replay), or None (uniform)."""
    max_priority: jax.Array
    """[] float32: largest priority p^α seen; new transitions enter with it."""

    @property
    def capacity(self) -> int:
        return self.data.reward_global.shape[0]


class Sample(NamedTuple):
    batch: Transition
    """[B] transitions."""
    slots: jax.Array
    """[B] int32 buffer slots they came from."""
    weights: jax.Array
    """[B] importance weights (ones for uniform sampling)."""


@dataclass(frozen=True)
class Replay:
    """A replay buffer's pure functions; build one with `uniform_replay` or `prioritised_replay`."""

    init: Callable[[Transition], ReplayState]
    """`init(example)`: an empty buffer shaped like the unbatched `example`."""
    add: Callable[[ReplayState, Transition], ReplayState]
    """`add(state, batch [T])`: append, overwriting the oldest slots."""
    sample: Callable[[ReplayState, jax.Array, jax.Array], Sample]
    """`sample(state, key, beta)`: a minibatch of the buffer's batch size (beta: PER's IS exponent)."""
    update_priorities: Callable[[ReplayState, jax.Array, jax.Array], ReplayState]
    """`update_priorities(state, slots [B], td_abs [B])`: new priorities from |TD error|."""


def _init(capacity: int, prioritised: bool, example: Transition) -> ReplayState:
    data = jax.tree.map(lambda x: jnp.zeros((capacity,) + x.shape, x.dtype), example)
    return ReplayState(
        data=data,
        position=jnp.zeros((), jnp.int32),
        size=jnp.zeros((), jnp.int32),
        priorities=sumtree_init(capacity) if prioritised else None,
        max_priority=jnp.ones((), jnp.float32),
    )


def add(state: ReplayState, batch: Transition) -> ReplayState:
    """Append `batch` (leading axis [T], T <= capacity), overwriting the oldest slots; new slots
    of a prioritised buffer enter at the running maximum priority."""
    count = batch.reward_global.shape[0]
    if count > state.capacity:
        raise ValueError(f"cannot add {count} transitions at once to a buffer of capacity {state.capacity}")
    slots = (state.position + jnp.arange(count)) % state.capacity
    data = jax.tree.map(lambda store, x: store.at[slots].set(x), state.data, batch)
    priorities = state.priorities
    if priorities is not None:
        priorities = sumtree_set(priorities, slots, jnp.full((count,), state.max_priority))
    return state.replace(
        data=data,
        position=(state.position + count) % state.capacity,
        size=jnp.minimum(state.size + count, state.capacity),
        priorities=priorities,
    )


def sample_uniform(state: ReplayState, key: jax.Array, batch_size: int) -> Sample:
    """Uniform minibatch (with replacement) from the filled slots, unit weights."""
    slots = jax.random.randint(key, (batch_size,), 0, jnp.maximum(state.size, 1))
    return Sample(jax.tree.map(lambda x: x[slots], state.data), slots, jnp.ones((batch_size,), jnp.float32))


def importance_weights(probabilities: jax.Array, size: jax.Array, beta: jax.Array) -> jax.Array:
    """PER importance weights w_j = (n P(j))^-β / max_k w_k over the batch. probabilities: [B]."""
    w = (size * probabilities) ** (-beta)
    return w / jnp.max(w)


def sample_prioritised(state: ReplayState, key: jax.Array, batch_size: int, beta: jax.Array) -> Sample:
    """Minibatch with P(j) ∝ p_j (stratified over the sum-tree) and its importance weights."""
    tree = state.priorities
    slots = jnp.minimum(sumtree_sample(tree, key, batch_size), jnp.maximum(state.size - 1, 0))
    probabilities = tree.nodes[slots + tree.num_leaves] / sumtree_total(tree)
    weights = importance_weights(probabilities, state.size.astype(jnp.float32), beta)
    return Sample(jax.tree.map(lambda x: x[slots], state.data), slots, weights)


def priority_of(td_abs: jax.Array, alpha: float, eps: float) -> jax.Array:
    """Stored priority p^α with p = |δ| + ε."""
    return (td_abs + eps) ** alpha


def set_priorities(state: ReplayState, slots: jax.Array, td_abs: jax.Array, alpha: float, eps: float) -> ReplayState:
    """Set the priorities of `slots: [B]` from their new |TD error| `td_abs: [B]`."""
    p = priority_of(td_abs, alpha, eps)
    return state.replace(
        priorities=sumtree_set(state.priorities, slots, p),
        max_priority=jnp.maximum(state.max_priority, jnp.max(p)),
    )


def uniform_replay(capacity: int, batch_size: int) -> Replay:
    """Uniform sampling with replacement; priorities are ignored."""
    return Replay(
        init=jax.jit(lambda example: _init(capacity, False, example)),
        add=jax.jit(add),
        sample=jax.jit(lambda state, key, beta: sample_uniform(state, key, batch_size)),
        update_priorities=lambda state, slots, td_abs: state,
    )


def prioritised_replay(capacity: int, batch_size: int, alpha: float = 0.6, eps: float = 1e-6) -> Replay:
    """Proportional prioritised replay with importance weights."""
    return Replay(
        init=jax.jit(lambda example: _init(capacity, True, example)),
        add=jax.jit(add),
        sample=jax.jit(lambda state, key, beta: sample_prioritised(state, key, batch_size, beta)),
        update_priorities=jax.jit(lambda state, slots, td_abs: set_priorities(state, slots, td_abs, alpha, eps)),
    )
