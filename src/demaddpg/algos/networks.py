"""The one network module: MLP actors and critics, the relational global critics (`EntityCritic`,
`--global-critic entity`; `LineOfSightCritic`, `--global-critic los`), the actor that reads features
(`FeatureMLP`, `--actor-features los`), initialised stacked on leading axes.

Nothing here knows the environment: the networks that read the observation's structure are handed
its `layout` (`envs.line_of_sight.ObservationLayout` for the built-in scenarios), an object with
`check(obs_dim, who)` (ValueError for another observation size), `entities(obs [..., N, O])` (the
guards', bystanders' and VIP's positions and velocities around the VIP), `pair_features(obs [..., N, O])
-> [..., N, M, F]`, `bystander_features(obs [..., N, O]) -> [..., M, F_b]` and
`own_features(obs_i [..., O]) -> [..., M·F]`.

Per-agent (and twin) networks are a single parameter pytree with leading axes `[N]` or `[N, K]`;
they are applied with `jax.vmap`, never looped in Python. Initialisation follows SPEC §2:
Xavier-normal weights, zero biases, and the target critics' output layer drawn U(-0.01, 0.01).
"""

from __future__ import annotations

from typing import Any, Protocol, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

Params = Any


class ObservationReader(Protocol):
    """What the layout-reading networks are handed about the observation (see the module docstring)."""

    def check(self, obs_dim: int, who: str = ...) -> None: ...
    def entities(self, obs: jax.Array) -> dict[str, jax.Array]: ...
    def pair_features(self, obs: jax.Array) -> jax.Array: ...
    def bystander_features(self, obs: jax.Array) -> jax.Array: ...
    def own_features(self, obs: jax.Array) -> jax.Array: ...


def safe_norm(x: jax.Array, axis: int = -1, keepdims: bool = False) -> jax.Array:
    """Euclidean norm whose gradient is finite at 0 (the plain one is NaN there)."""
    sq = jnp.sum(x * x, axis=axis, keepdims=keepdims)
    positive = sq > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, sq, 1.0)), 0.0)

TARGET_OUTPUT_INIT = 0.01
"""Target critics' output layer is drawn U(-0.01, 0.01) (SPEC §2), so early bootstrap targets ≈ r."""


def _mlp_layers(x: jax.Array, hidden: Sequence[int], out: int) -> jax.Array:
    """The layers of `MLP` (called inside a compact module, whose parameters they become)."""
    init = nn.initializers.xavier_normal()
    for i, width in enumerate(hidden):
        x = nn.relu(nn.Dense(width, kernel_init=init, name=f"hidden_{i}")(x))
    return nn.Dense(out, kernel_init=init, name="output")(x)


def _named_relu_layers(h: jax.Array, name: str, widths: Sequence[int]) -> jax.Array:
    """ReLU layers `<name>_0`, `<name>_1`, ... of a compact module's body (Xavier-normal kernels)."""
    for i, w in enumerate(widths):
        h = nn.relu(nn.Dense(w, kernel_init=nn.initializers.xavier_normal(), name=f"{name}_{i}")(h))
    return h


class MLP(nn.Module):
    """ReLU MLP with a linear output layer named `output`."""

    hidden: Sequence[int]
    out: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        return _mlp_layers(x, self.hidden, self.out)


class FeatureMLP(nn.Module):
    """`MLP` on one agent's observation with the layout's own features appended, `(o_i, own_features(o_i))`
    (`--actor-features los`: the guard's line-of-sight features to every bystander it sees). Same
    parameter names as `MLP`; its first layer has `layout.own_features`' extra rows.

    Shape legend: O observation size, F' own-feature size.
    """

    hidden: Sequence[int]
    out: int
    layout: ObservationReader

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        self.layout.check(x.shape[-1], "FeatureMLP")
        return _mlp_layers(jnp.concatenate([x, self.layout.own_features(x)], axis=-1), self.hidden, self.out)


class EntityCritic(nn.Module):
    """A relational critic over an observation layout of entities around a VIP (`layout.entities`).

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
    hidden: Sequence[int]
    layout: ObservationReader
    """The environment's reader of the observation (`envs.ObservationLayout` for the built-in scenarios)."""
    distances: bool = True
    """Give the pair network the three distances of a pair besides its displacements."""
    out: int = 1
    """Output heads (two with `--global-heads threat`)."""

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        n, o, a = self.num_agents, self.obs_dim, self.action_dim
        self.layout.check(o, "EntityCritic")
        lead = x.shape[:-1]
        e = self.layout.entities(x[..., :n * o].reshape(lead + (n, o)))
        actions = x[..., n * o:n * (o + a)].reshape(lead + (n, a))
        guard_pos, bystander_pos = e["guard_pos"], e["bystander_pos"]
        guard = jnp.concatenate([guard_pos, e["guard_vel"], actions], axis=-1)  # [..., N, 2+2+A]
        bystander = jnp.concatenate([bystander_pos, e["bystander_vel"]], axis=-1)  # [..., M, 4]
        context = jnp.concatenate([e["vip_pos"], e["vip_vel"], x[..., n * (o + a):]], axis=-1)  # with the goal

        init = nn.initializers.xavier_normal()
        width = self.hidden[0]
        mlp = _named_relu_layers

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
        return nn.Dense(self.out, kernel_init=init, name="output")(h)


class LineOfSightCritic(nn.Module):
    """A global critic that reads the line-of-sight features of every (guard, visible bystander) pair
    (`layout.pair_features`: the guard's offset from the bystander's line of sight to the VIP, its
    projection along it, its ellipse coordinate of the `center` rule, the bystander's attack chance and
    distance, the move onto the line), `--global-critic los`.

    One shared MLP reads each pair's features with that guard's action; the pairs of a bystander are
    pooled over the guards (mean and max: whether *any* guard blocks it) and read with the bystander's
    own features (`layout.bystander_features`: its attack chance and distance) by a second MLP, whose
    terms are summed over the bystanders (the residual threat is a product over bystanders, so its
    logarithm is a sum). Beside it, an MLP reads the flat
    input as the paper's critic does, `(o_1..o_N, a_1..a_N[, g])`, so nothing of what the MLP critic
    sees is lost; a last MLP reads both. With `action_dim = 0` it reads the joint observation alone.

    Shape legend: N guards, M visible bystanders, F pair features, H width.
    """

    num_agents: int
    obs_dim: int
    action_dim: int
    hidden: Sequence[int]
    layout: ObservationReader
    """The environment's reader of the observation (`envs.ObservationLayout` for the built-in scenarios)."""
    out: int = 1
    """Output heads (two with `--global-heads threat`)."""

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        n, o, a = self.num_agents, self.obs_dim, self.action_dim
        self.layout.check(o, "LineOfSightCritic")
        lead = x.shape[:-1]
        pairs = self.layout.pair_features(x[..., :n * o].reshape(lead + (n, o)))  # [..., N, M, F]
        m = pairs.shape[-2]
        actions = x[..., n * o:n * (o + a)].reshape(lead + (n, 1, a))
        pair_in = jnp.concatenate([pairs, jnp.broadcast_to(actions, lead + (n, m, a))], axis=-1)

        init = nn.initializers.xavier_normal()
        width = self.hidden[0]
        mlp = _named_relu_layers

        per_pair = mlp(pair_in, "pair", (width, width))  # [..., N, M, H]
        bystander = self.layout.bystander_features(x[..., :n * o].reshape(lead + (n, o)))  # [..., M, F_b]
        pooled = jnp.concatenate([per_pair.mean(axis=-3), per_pair.max(axis=-3), bystander], axis=-1)
        per_bystander = mlp(pooled, "bystander", (width, width)).sum(axis=-2)  # [..., H]
        joint = mlp(x, "joint", tuple(self.hidden))  # [..., H]
        h = mlp(jnp.concatenate([per_bystander, joint], axis=-1), "head", (width,))
        return nn.Dense(self.out, kernel_init=init, name="output")(h)


def actor_apply(model: MLP, params: Params, obs: jax.Array) -> jax.Array:
    """Deterministic action of one actor. obs: [..., O] -> action: [..., A] in [-1, 1] (tanh squash)."""
    return jnp.tanh(model.apply(params, obs))


def critic_heads(model: MLP, params: Params, inputs: jax.Array) -> jax.Array:
    """The heads of one critic. inputs: [..., D] -> q: [..., H] (H = 1 but for `--global-heads threat`)."""
    return model.apply(params, inputs)


def critic_apply(model: MLP, params: Params, inputs: jax.Array) -> jax.Array:
    """Q-value of one critic, the sum of its heads. inputs: [..., D] -> q: [...]."""
    return critic_heads(model, params, inputs).sum(-1)


def first_layer(params: Params) -> tuple[jax.Array, jax.Array]:
    """(kernel [D, H1], bias [H1]) of an MLP's first layer."""
    layer = params["params"]["hidden_0"]
    return layer["kernel"], layer["bias"]


def critic_from_first_preactivation(params: Params, pre: jax.Array) -> jax.Array:
    """The critic MLP from its first layer's pre-activation on: relu, the other hidden layers, the
    output's heads summed. pre: [..., H1] -> q: [...]; `critic_apply(model, params, x)` is this at `pre = x W + b`."""
    layers = params["params"]
    x = nn.relu(pre)
    for i in range(1, len(layers) - 1):
        x = nn.relu(x @ layers[f"hidden_{i}"]["kernel"] + layers[f"hidden_{i}"]["bias"])
    return (x @ layers["output"]["kernel"] + layers["output"]["bias"]).sum(-1)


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
