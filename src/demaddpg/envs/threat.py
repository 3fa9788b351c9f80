"""Threat model: attack chance, occlusion and the team's residual threat (SPEC §1.3).

Shape legend: N bodyguards, K bystanders.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from demaddpg.envs.physics import safe_norm

OCCLUSION_RULES = ("center", "body")
CENTER_RTOL = 0.01
"""`center` rule: relative tolerance of `isclose(|k-V|, |g-V| + |k-g|)` (on the right-hand side, as numpy's)."""
CENTER_ATOL = 1e-8
"""`center` rule: absolute tolerance of that `isclose` (numpy's default)."""


def attack_chance(d: jax.Array, *, contact: float = 0.1, radius: float = 0.4) -> jax.Array:
    """Chance that a bystander at distance `d` from the VIP attacks (elementwise).

    0 beyond the threat radius, 1 in contact, else `0.01 ** (d / radius)`.
    """
    d = jnp.asarray(d, jnp.float32)
    p = jnp.power(0.01, d / radius)
    return jnp.where(d > radius, 0.0, jnp.where(d < contact, 1.0, p))


def blocked_by(
    vip: jax.Array, guards: jax.Array, bystanders: jax.Array, *, rule: str = "center", guard_size: float = 0.08
) -> jax.Array:
    """`blocked: [K] bool`, whether any guard stands on bystander k's line of sight to the VIP.

    `vip: [2]`, `guards: [N, 2]`, `bystanders: [K, 2]`.
    - `center`: g's centre inside the thin ellipse with foci V and k,
      `isclose(|k-V|, |g-V| + |k-g|, rtol=0.01)` (numpy's isclose, atol 1e-8);
    - `body`: g's disc of radius `guard_size` meets the segment from k to V.
    """
    if rule not in OCCLUSION_RULES:
        raise ValueError(f"unknown occlusion rule {rule!r}; valid rules: {', '.join(OCCLUSION_RULES)}")
    k_to_v = safe_norm(bystanders - vip)  # [K]
    if rule == "center":
        g_to_v = safe_norm(guards - vip)  # [N]
        k_to_g = safe_norm(bystanders[:, None, :] - guards[None, :, :])  # [K, N]
        rhs = g_to_v[None, :] + k_to_g
        on_line = jnp.abs(k_to_v[:, None] - rhs) <= CENTER_ATOL + CENTER_RTOL * jnp.abs(rhs)
    else:
        seg = vip - bystanders  # [K, 2], from k to V
        seg_len2 = jnp.sum(seg * seg, axis=-1)  # [K]
        rel = guards[None, :, :] - bystanders[:, None, :]  # [K, N, 2]
        t = jnp.sum(rel * seg[:, None, :], axis=-1) / jnp.where(seg_len2 > 0, seg_len2, 1.0)[:, None]
        closest = bystanders[:, None, :] + jnp.clip(t, 0.0, 1.0)[..., None] * seg[:, None, :]
        on_line = safe_norm(guards[None, :, :] - closest) < guard_size
    return jnp.any(on_line, axis=-1)


def residual_threat(
    vip: jax.Array,
    guards: jax.Array,
    bystanders: jax.Array,
    *,
    rule: str = "center",
    guard_size: float = 0.08,
    contact: float = 0.1,
    radius: float = 0.4,
) -> jax.Array:
    """Team residual threat `T = 1 - prod_k (1 - p_k [k not blocked])`, a scalar in [0, 1].

    `vip: [2]`, `guards: [N, 2]`, `bystanders: [K, 2]`; vmap adds batch axes.
    """
    p = attack_chance(safe_norm(bystanders - vip), contact=contact, radius=radius)
    blocked = blocked_by(vip, guards, bystanders, rule=rule, guard_size=guard_size)
    return 1.0 - jnp.prod(1.0 - jnp.where(blocked, 0.0, p))


def unprotected_threat(vip: jax.Array, bystanders: jax.Array, *, contact: float = 0.1, radius: float = 0.4) -> jax.Array:
    """Threat `T0` with nothing blocked: `1 - prod_k (1 - p_k)`."""
    p = attack_chance(safe_norm(bystanders - vip), contact=contact, radius=radius)
    return 1.0 - jnp.prod(1.0 - p)
