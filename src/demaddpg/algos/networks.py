"""The one network module: MLP actors and critics, initialised stacked on leading axes.

Per-agent (and twin) networks are a single parameter pytree with leading axes `[N]` or `[N, K]`;
they are applied with `jax.vmap`, never looped in Python. Initialisation follows SPEC §2:
Xavier-normal weights, zero biases, and the target critics' output layer drawn U(-0.01, 0.01).
"""

from __future__ import annotations

from typing import Any, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

Params = Any

TARGET_OUTPUT_INIT = 0.01
"""Target critics' output layer is drawn U(-0.01, 0.01) (SPEC §2), so early bootstrap targets ≈ r."""


class MLP(nn.Module):
    """ReLU MLP with a linear output layer named `output`."""

    hidden: Sequence[int]
    out: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        init = nn.initializers.xavier_normal()
        for i, width in enumerate(self.hidden):
            x = nn.relu(nn.Dense(width, kernel_init=init, name=f"hidden_{i}")(x))
        return nn.Dense(self.out, kernel_init=init, name="output")(x)


def actor_apply(model: MLP, params: Params, obs: jax.Array) -> jax.Array:
    """Deterministic action of one actor. obs: [..., O] -> action: [..., A] in [-1, 1] (tanh squash)."""
    return jnp.tanh(model.apply(params, obs))


def critic_apply(model: MLP, params: Params, inputs: jax.Array) -> jax.Array:
    """Q-value of one critic. inputs: [..., D] -> q: [...]."""
    return model.apply(params, inputs)[..., 0]


def first_layer(params: Params) -> tuple[jax.Array, jax.Array]:
    """(kernel [D, H1], bias [H1]) of an MLP's first layer."""
    layer = params["params"]["hidden_0"]
    return layer["kernel"], layer["bias"]


def critic_from_first_preactivation(params: Params, pre: jax.Array) -> jax.Array:
    """The critic MLP from its first layer's pre-activation on: relu, the other hidden layers, the
    output. pre: [..., H1] -> q: [...]; `critic_apply(model, params, x)` is this at `pre = x W + b`."""
    layers = params["params"]
    x = nn.relu(pre)
    for i in range(1, len(layers) - 1):
        x = nn.relu(x @ layers[f"hidden_{i}"]["kernel"] + layers[f"hidden_{i}"]["bias"])
    return (x @ layers["output"]["kernel"] + layers["output"]["bias"])[..., 0]


def init_stacked(model: MLP, key: jax.Array, shape: tuple[int, ...], in_dim: int) -> Params:
    """Independent initialisations stacked on leading axes `shape` (e.g. `(N,)` or `(N, K)`)."""
    count = 1
    for s in shape:
        count *= s
    keys = jax.random.split(key, count)
    params = jax.vmap(lambda k: model.init(k, jnp.zeros((in_dim,), jnp.float32)))(keys)
    return jax.tree.map(lambda x: x.reshape(shape + x.shape[1:]), params)


def target_critic_init(key: jax.Array, params: Params) -> Params:
    """Target copy of stacked critics whose output layer is redrawn U(-0.01, 0.01)."""
    out = params["params"]["output"]
    k_w, k_b = jax.random.split(key)
    redrawn = {
        "kernel": jax.random.uniform(k_w, out["kernel"].shape, minval=-TARGET_OUTPUT_INIT, maxval=TARGET_OUTPUT_INIT),
        "bias": jax.random.uniform(k_b, out["bias"].shape, minval=-TARGET_OUTPUT_INIT, maxval=TARGET_OUTPUT_INIT),
    }
    return {"params": {**params["params"], "output": redrawn}}


def count_params(params: Params) -> int:
    """Number of scalars in a parameter pytree."""
    return sum(int(x.size) for x in jax.tree.leaves(params))
