"""Actions of unlike agents: continuous agents of different sizes and discrete agents, on one `[N, A]` array.

Each agent's actor writes the first a_i of A outputs (A the largest agent's size); the rest is padding
that no action and no gradient ever sees:
- a continuous agent acts `tanh(out) · mask_i`, so its padded entries are 0 and their outputs get zero gradient;
- a discrete agent of n_i choices acts a one-hot over its first n_i entries. Its logits outside them are
  `NEG_INF`, so softmax gives them exactly 0 and their gradient is exactly 0.

Discrete agents follow openai/maddpg and BenchMARL: the actor's objective reads a Gumbel-softmax sample
with the straight-through estimator (the forward pass a hard one-hot of argmax(logits + g), the backward
pass the gradient of softmax((logits + g) / τ)); exploration samples the categorical of the logits; the
deterministic policy is the greedy one-hot. A TD target's next action a'_i is a sample of the target
policy's categorical, as openai/maddpg's `target_act` draws it (`--discrete-target sample`, the default):
the critic then values the sampling policy the actor's objective differentiates. With `--discrete-target
greedy` it is the greedy one-hot, except where TD3 smooths the target: smoothing reads, for a discrete
agent, as that same sample (σ and the noise clip have no discrete meaning and do not apply to those agents).

Shape legend: N agents, A (padded) action; `...` any leading axes.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

NEG_INF = -1e9
"""The logit of a padded choice: softmax gives it exactly 0 in float32."""
GUMBEL_TEMPERATURE = 1.0
"""τ of the relaxed sample whose gradient the straight-through estimator uses (openai/maddpg's 1)."""


def action_masks(action_sizes: tuple[int, ...], width: int) -> np.ndarray:
    """[N, A] float32: 1 on the entries agent i uses (its first a_i), 0 on its padding."""
    return (np.arange(width)[None, :] < np.asarray(action_sizes)[:, None]).astype(np.float32)


def masked_logits(raw: jax.Array, mask: jax.Array) -> jax.Array:
    """raw: [..., N, A] -> the logits with every padded choice at NEG_INF."""
    return jnp.where(mask > 0, raw, NEG_INF)


def greedy_one_hot(raw: jax.Array, mask: jax.Array) -> jax.Array:
    """The deterministic discrete action: one-hot of the largest valid logit. [..., N, A]."""
    return jax.nn.one_hot(jnp.argmax(masked_logits(raw, mask), axis=-1), raw.shape[-1], dtype=raw.dtype)


def sample_one_hot(key: jax.Array, raw: jax.Array, mask: jax.Array) -> jax.Array:
    """A one-hot sample of the categorical softmax(logits) (Gumbel-max). [..., N, A]."""
    gumbel = jax.random.gumbel(key, raw.shape, raw.dtype)
    return jax.nn.one_hot(jnp.argmax(masked_logits(raw, mask) + gumbel, axis=-1), raw.shape[-1], dtype=raw.dtype)


def straight_through_sample(key: jax.Array, raw: jax.Array, mask: jax.Array,
                            temperature: float = GUMBEL_TEMPERATURE) -> jax.Array:
    """Gumbel-softmax with the straight-through estimator: the value is a hard one-hot sample, the gradient
    that of softmax((logits + g) / τ) for the same Gumbel noise g. [..., N, A]."""
    gumbel = jax.random.gumbel(key, raw.shape, raw.dtype)
    soft = jax.nn.softmax((masked_logits(raw, mask) + gumbel) / temperature, axis=-1)
    hard = jax.nn.one_hot(jnp.argmax(soft, axis=-1), raw.shape[-1], dtype=raw.dtype)
    return soft + jax.lax.stop_gradient(hard - soft)


def by_kind(discrete: jax.Array, discrete_actions: jax.Array, continuous_actions: jax.Array) -> jax.Array:
    """Each agent's row from the discrete or the continuous actions. discrete: [N] bool, actions: [..., N, A]."""
    return jnp.where(discrete[:, None], discrete_actions, continuous_actions)


__all__ = ["GUMBEL_TEMPERATURE", "NEG_INF", "action_masks", "by_kind", "greedy_one_hot", "masked_logits",
           "sample_one_hot", "straight_through_sample"]
