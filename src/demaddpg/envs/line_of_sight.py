"""Line-of-sight features: the geometry of the occlusion rule, computed from the observation (issue 20).

Under the `center` rule (`threat.blocked_by`) guard g blocks bystander k when
`|k−V| >= (|g−V| + |k−g|)(1 − rtol) − atol`, i.e. when g's centre lies in the ellipse with foci the VIP V
and k whose distance sum is `2a = (d + atol) / (1 − rtol)`, d = |k − V|: semi-axes

    a = (d + atol) / (2 (1 − rtol)),   b = sqrt(a² − (d/2)²)   (≈ 0.0712 d for rtol = 0.01).

A network that reads raw relative positions must resolve that sliver (b ≈ 2 cm for a bystander 0.3
away) on its own (`results/probe/`); these features hand it the sliver's coordinates instead. They
are a pure function of what a guard observes (`core.observe`): its own observation holds the VIP and
the M visible bystanders relative to itself, so guard i's features to every visible bystander come
from o_i alone, and the joint observation's are every guard's own.

`ObservationLayout` is the environment's knowledge of the observation that networks are handed (the
entity and line-of-sight critics, `--actor-features los`): hashable and equal by value, so it can sit
in the static `algos.common.AlgoSpec`.

Shape legend: N guards, M visible bystanders, F = `len(PAIR_FEATURES)`, O observation size.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from demaddpg.envs import threat
from demaddpg.envs.physics import safe_norm
from demaddpg.envs.scenarios import observation_size

PAIR_FEATURES = ("offset", "projection", "ellipse", "chance", "distance", "to_line_x", "to_line_y")
"""The features of one (guard g, visible bystander k) pair, in order; u = k − V, w = g − V, d = |u|:
- `offset`: g's signed distance from the line through V and k, `cross(u, w) / d` (positive to the left
  of V→k), in units of the `center` ellipse's half-width b; clipped to ±`OFFSET_CLIP`;
- `projection`: t = `w·u / d²`, 0 at the VIP, 1 at k; clipped to `PROJECTION_RANGE`;
- `ellipse`: `((2t − 1) d / (2a))² + (offset)²` with the unclipped coordinates, ≤ 1 exactly when g's
  centre is inside the `center` ellipse (g blocks k); clipped to ≤ `ELLIPSE_CLIP`;
- `chance`: k's attack chance `threat.attack_chance(d)` with the scenario's contact and threat radius;
- `distance`: d = |k − V|;
- `to_line_x`, `to_line_y`: `t u − w`, the displacement that takes g to the foot of its perpendicular on
  that line (world units, the frame of the actions)."""
OFFSET_CLIP = 4.0
PROJECTION_RANGE = (-1.0, 2.0)
ELLIPSE_CLIP = 4.0
"""The clips keep every feature O(1); what blocking needs (|offset| ≤ 1, t in [0, 1], ellipse ≤ 1) is inside them."""
_TINY = 1e-6
"""Floor of d in the divisions (a bystander exactly on the VIP has no line of sight to block)."""


def center_semi_axes(d: jax.Array, *, rtol: float = threat.CENTER_RTOL,
                     atol: float = threat.CENTER_ATOL) -> tuple[jax.Array, jax.Array]:
    """`(a, b)`: semi-axes of the region where the `center` rule's isclose holds, for a bystander at
    distance d from the VIP (the ellipse with foci V and k and distance sum (d + atol) / (1 − rtol))."""
    a = (d + atol) / (2.0 * (1.0 - rtol))
    half = 0.5 * d
    return a, jnp.sqrt(jnp.maximum(a * a - half * half, 0.0))


def pair_features(guard: jax.Array, bystanders: jax.Array, *, contact: float = 0.1,
                  radius: float = 0.4) -> jax.Array:
    """`[..., M, F]` (`PAIR_FEATURES`) of a guard to each bystander's line of sight, both relative to the VIP.

    `guard: [..., 2]` g − V, `bystanders: [..., M, 2]` k − V.
    """
    w = guard[..., None, :]
    u = bystanders
    d = safe_norm(u)
    d_safe = jnp.maximum(d, _TINY)
    t = jnp.sum(w * u, axis=-1) / (d_safe * d_safe)
    side = (u[..., 0] * w[..., 1] - u[..., 1] * w[..., 0]) / d_safe
    a, b = center_semi_axes(d)
    offset = side / jnp.maximum(b, 1e-12)
    ellipse = jnp.square((2.0 * t - 1.0) * d / (2.0 * a)) + jnp.square(offset)
    to_line = t[..., None] * u - w
    return jnp.stack([
        jnp.clip(offset, -OFFSET_CLIP, OFFSET_CLIP),
        jnp.clip(t, *PROJECTION_RANGE),
        jnp.minimum(ellipse, ELLIPSE_CLIP),
        threat.attack_chance(d, contact=contact, radius=radius),
        d,
        to_line[..., 0],
        to_line[..., 1],
    ], axis=-1)


def observation_entities(obs: jax.Array, num_visible: int) -> dict[str, jax.Array]:
    """The entities around the VIP in a joint observation of the built-in layout (`core.observe`).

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


def own_line_of_sight(obs: jax.Array, num_visible: int, *, contact: float = 0.1, radius: float = 0.4) -> jax.Array:
    """`[..., M, F]`: one guard's `pair_features` to each bystander it sees, from its own observation
    `obs: [..., O]` alone (g − V = −(V − g), k − V = (k − g) − (V − g))."""
    m = num_visible
    vip_rel = obs[..., 4:6]
    near = obs[..., 8:8 + 4 * m].reshape(obs.shape[:-1] + (m, 4))
    return pair_features(-vip_rel, near[..., 0:2] - vip_rel[..., None, :], contact=contact, radius=radius)


@dataclass(frozen=True)
class ObservationLayout:
    """The built-in observation layout of N guards seeing M bystanders (`core.observe`), and the
    line-of-sight features it allows, for a scenario's threat reach (contact, radius).

    What the networks of `algos/` are handed instead of importing the environment: `check(obs_dim)`,
    `entities(obs)`, `pair_features(obs)`, `bystander_features(obs)` and `own_features(obs_i)`.
    """

    num_guards: int
    num_visible: int
    contact: float = 0.1
    """Distance below which a bystander's attack chance is 1 (the VIP's plus a bystander's radius)."""
    radius: float = 0.4
    """Threat radius: farther bystanders pose no threat."""

    @classmethod
    def of_scenario(cls, p) -> "ObservationLayout":
        """The layout of scenario parameters `p` (`ScenarioParams`): its N, M and threat reach."""
        return cls(num_guards=p.num_guards, num_visible=p.num_visible, contact=float(p.vip_size + p.bystander_size),
                   radius=float(p.threat_radius))

    @property
    def obs_dim(self) -> int:
        return observation_size(self.num_guards, self.num_visible)

    @property
    def num_pair_features(self) -> int:
        return len(PAIR_FEATURES)

    @property
    def own_features_dim(self) -> int:
        """Size of `own_features`: M · F."""
        return self.num_visible * len(PAIR_FEATURES)

    def check(self, obs_dim: int, who: str = "this network") -> None:
        """ValueError unless `obs_dim` is this layout's observation size."""
        n, m = self.num_guards, self.num_visible
        if obs_dim != self.obs_dim:
            raise ValueError(f"{who} needs the built-in observation layout: obs_dim 8 + 4*{m} + 2*({n}-1) = "
                             f"{self.obs_dim}, got {obs_dim}")

    def entities(self, obs: jax.Array) -> dict[str, jax.Array]:
        """`observation_entities` of a joint observation `[..., N, O]`."""
        return observation_entities(obs, self.num_visible)

    def pair_features(self, obs: jax.Array) -> jax.Array:
        """`[..., N, M, F]`: every guard's features to every visible bystander, each from its own row
        of the joint observation `[..., N, O]`."""
        return own_line_of_sight(obs, self.num_visible, contact=self.contact, radius=self.radius)

    def bystander_features(self, obs: jax.Array) -> jax.Array:
        """`[..., M, 2]`: every visible bystander's attack chance and distance from the VIP, from a joint
        observation `[..., N, O]` (as guard 0 sees them: every guard sees the same M)."""
        k = self.entities(obs)["bystander_pos"]
        d = safe_norm(k)
        return jnp.stack([threat.attack_chance(d, contact=self.contact, radius=self.radius), d], axis=-1)

    def own_features(self, obs: jax.Array) -> jax.Array:
        """`[..., M·F]`: one guard's features from its own observation `[..., O]`, flattened (the actor's)."""
        features = own_line_of_sight(obs, self.num_visible, contact=self.contact, radius=self.radius)
        return features.reshape(obs.shape[:-1] + (self.own_features_dim,))


def observation_layout(env) -> ObservationLayout:
    """The `ObservationLayout` of a built-in env (every scenario of a multi-scenario env shares N and M;
    ValueError when their threat reach differs, since the features would differ per episode)."""
    first = ObservationLayout.of_scenario(env.scenarios[0])
    for p in env.scenarios[1:]:
        other = ObservationLayout.of_scenario(p)
        if other != first:
            raise ValueError(f"the line-of-sight features need one threat reach (contact, radius) for every scenario: "
                             f"{env.scenarios[0].name} has {(first.contact, first.radius)}, "
                             f"{p.name} {(other.contact, other.radius)}")
    return first


__all__ = ["ELLIPSE_CLIP", "OFFSET_CLIP", "PAIR_FEATURES", "PROJECTION_RANGE", "ObservationLayout",
           "center_semi_axes", "observation_entities", "observation_layout", "own_line_of_sight", "pair_features"]
