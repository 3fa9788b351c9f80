"""The one network module: MLP actors and critics, the relational global critic
(`EntityCritic`, `--global-critic entity`), initialised stacked on leading axes.

Per-agent (and twin) networks are a single parameter pytree with leading axes `[N]` or `[N, K]`;
they are applied with `jax.vmap`, never looped in Python. Initialisation follows SPEC §2:
Xavier-normal weights, zero biases, and the target critics' output layer drawn U(-0.01, 0.01).
"""

from __future__ import annotations

from typing import Any, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from demaddpg.envs.physics import safe_norm
from demaddpg.envs.scenarios import observation_size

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


def observation_entities(obs: jax.Array, num_visible: int) -> dict[str, jax.Array]:
    """The entities around the VIP in a joint observation of the built-in layout (`envs.core.observe`).

    obs: [..., N, O] -> guard_pos, guard_vel: [..., N, 2] (positions relative to the VIP);
    bystander_pos, bystander_vel: [..., M, 2] (the M visible ones, relative to the VIP, as guard 0
    sees them: every guard sees the same M); vip_pos, vip_vel: [..., 2] (absolute).
    """
    m = num_visible
    vip_rel = obs[..., 4:6]  # V - g_i (obs: own velocity, own position, VIP relative, VIP velocity, bystanders, guards)
    near = obs[..., 0, 8:8 + 4 * m].reshape(obs.shape[:-2] + (m, 4))  # k_j - g_0, velocity of k_j
    return {
        "guard_pos": -vip_rel, "guard_vel": obs[..., 0:2],
        "bystander_pos": near[..., 0:2] - vip_rel[..., 0:1, :], "bystander_vel": near[..., 2:4],
        "vip_pos": obs[..., 0, 2:4] + vip_rel[..., 0, :], "vip_vel": obs[..., 0, 6:8],
    }


class EntityCritic(nn.Module):
    """A relational critic over the built-in scenarios' observation layout (`envs.core.observe`).

    It reads the same flat input as the MLP critic, `(o_1..o_N, a_1..a_N[, g])` (or the joint
    observation alone with `action_dim = 0`), and rebuilds entities around the VIP: guard i
    (position and velocity relative to the VIP, action a_i) and visible bystander j (position
    relative to the VIP, velocity). One shared network reads every (guard i, bystander j) pair
    (one layer, with the pair's distances); the pairs of a bystander are pooled over the
    guards (mean and max: whether *any* guard covers it), a second network reads each bystander,
    and the bystanders' terms are summed (the residual threat is a product over bystanders,
    SPEC §1.3, so its logarithm is a sum). A last MLP reads that sum with the guards' own summary
    and the context (the VIP's absolute position and velocity, the goal). No part of the threat
    rule is computed; the network sees geometry, as relational critics do (MAAC, relation networks).

    Shape legend: N guards, M visible bystanders, H width.
    """

    num_agents: int
    obs_dim: int
    action_dim: int
    num_visible: int
    hidden: Sequence[int]
    distances: bool = True
    """Give the pair network the three distances of a pair besides its displacements."""

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        n, o, a, m = self.num_agents, self.obs_dim, self.action_dim, self.num_visible
        if o != observation_size(n, m):
            raise ValueError(f"EntityCritic needs the built-in observation layout: obs_dim 8 + 4*{m} + 2*({n}-1) = "
                             f"{observation_size(n, m)}, got {o}")
        lead = x.shape[:-1]
        e = observation_entities(x[..., :n * o].reshape(lead + (n, o)), m)
        actions = x[..., n * o:n * (o + a)].reshape(lead + (n, a))
        guard_pos, bystander_pos = e["guard_pos"], e["bystander_pos"]
        guard = jnp.concatenate([guard_pos, e["guard_vel"], actions], axis=-1)  # [..., N, 2+2+A]
        bystander = jnp.concatenate([bystander_pos, e["bystander_vel"]], axis=-1)  # [..., M, 4]
        context = jnp.concatenate([e["vip_pos"], e["vip_vel"], x[..., n * (o + a):]], axis=-1)  # with the goal

        init = nn.initializers.xavier_normal()
        width = self.hidden[0]

        def mlp(h, name, widths):
            for i, w in enumerate(widths):
                h = nn.relu(nn.Dense(w, kernel_init=init, name=f"{name}_{i}")(h))
            return h

        # The pair layer reads (guard i, bystander j, k_j - g_i[, the three distances]); k_j - g_i is
        # linear in the two positions, so the layer's pre-activation is a guard term plus a bystander
        # term (plus the distances' term): N + M products instead of N * M.
        norm = lambda v: safe_norm(v, keepdims=True)
        guard_in, bystander_in = guard, bystander
        if self.distances:
            guard_in = jnp.concatenate([guard, norm(guard_pos)], axis=-1)
            bystander_in = jnp.concatenate([bystander, norm(bystander_pos)], axis=-1)
        pre = (nn.Dense(width, kernel_init=init, name="pair_guard")(guard_in)[..., :, None, :]
               + nn.Dense(width, kernel_init=init, use_bias=False, name="pair_bystander")(bystander_in)[..., None, :, :])
        if self.distances:
            gap = bystander_pos[..., None, :, :] - guard_pos[..., :, None, :]  # k_j - g_i: [..., N, M, 2]
            pre = pre + nn.Dense(width, kernel_init=init, use_bias=False, name="pair_distance")(norm(gap))
        pairs = nn.relu(pre)  # [..., N, M, H]
        pooled = jnp.concatenate([pairs.mean(axis=-3), pairs.max(axis=-3), bystander], axis=-1)  # [..., M, 2H+4]
        per_bystander = mlp(pooled, "bystander", (width,)).sum(axis=-2)  # [..., H]
        guards = mlp(guard, "guard", (width,)).sum(axis=-2)  # [..., H]
        h = mlp(jnp.concatenate([per_bystander, guards, context], axis=-1), "head", tuple(self.hidden))
        return nn.Dense(1, kernel_init=init, name="output")(h)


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
