"""Particle-world physics of the Multi-Agent Particle Environment (SPEC §1.1).

Pure, vectorised functions; leading batch dimensions broadcast, so `jax.vmap` adds env axes.
Shape legend: E entities, 2 spatial dimensions.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

CONTACT_FORCE = 100.0
CONTACT_MARGIN = 1e-3
DAMPING = 0.25
DT = 0.1


def safe_norm(x: jax.Array, axis: int = -1, keepdims: bool = False) -> jax.Array:
    """Euclidean norm whose gradient is finite at 0 (the plain one is NaN there)."""
    sq = jnp.sum(x * x, axis=axis, keepdims=keepdims)
    positive = sq > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, sq, 1.0)), 0.0)


def unit(x: jax.Array) -> jax.Array:
    """`x / |x|` over the last axis, 0 where `x` is 0."""
    n = safe_norm(x, keepdims=True)
    return jnp.where(n > 0, x / jnp.where(n > 0, n, 1.0), 0.0)


def contact_forces(
    pos: jax.Array,
    size: jax.Array,
    collide: jax.Array,
    movable: jax.Array,
    *,
    contact_force: float = CONTACT_FORCE,
    margin: float = CONTACT_MARGIN,
) -> jax.Array:
    """Soft-contact force on every entity, summed over all colliding partners.

    `pos: [..., E, 2]`, `size: [..., E]`, `collide, movable: [..., E] bool` → `force: [..., E, 2]`.
    Per pair: `penetration = margin * softplus(-(dist - (size_a + size_b)) / margin)`,
    `force_on_a = contact_force * (p_a - p_b) / dist * penetration` (MPE's rule). Coincident
    entities have no defined direction and exert no force on each other (instead of NaN).
    """
    delta = pos[..., :, None, :] - pos[..., None, :, :]  # [..., E, E, 2]: p_a - p_b
    dist = safe_norm(delta)  # [..., E, E]
    dist_min = size[..., :, None] + size[..., None, :]
    penetration = margin * jax.nn.softplus(-(dist - dist_min) / margin)
    num = size.shape[-1]
    pairs = collide[..., :, None] & collide[..., None, :] & ~jnp.eye(num, dtype=bool)
    direction = jnp.where(dist[..., None] > 0, delta / jnp.where(dist > 0, dist, 1.0)[..., None], 0.0)
    pair_force = jnp.where(pairs[..., None], contact_force * direction * penetration[..., None], 0.0)
    force = jnp.sum(pair_force, axis=-2)
    return jnp.where(movable[..., None], force, 0.0)


def integrate(
    pos: jax.Array,
    vel: jax.Array,
    force: jax.Array,
    *,
    damping: float = DAMPING,
    dt: float = DT,
    max_speed: jax.Array | float = jnp.inf,
    mass: jax.Array | float = 1.0,
) -> tuple[jax.Array, jax.Array]:
    """One MPE integration step, velocity first: damp, accelerate, clamp speed, move.

    `pos, vel, force: [..., E, 2]`, `max_speed, mass: [..., E]` or scalars (`inf`: no clamp).
    """
    max_speed = jnp.broadcast_to(jnp.asarray(max_speed, pos.dtype), pos.shape[:-1])
    mass = jnp.broadcast_to(jnp.asarray(mass, pos.dtype), pos.shape[:-1])
    vel = vel * (1.0 - damping)
    vel = vel + (force / mass[..., None]) * dt
    speed = safe_norm(vel, keepdims=True)
    too_fast = speed > max_speed[..., None]
    vel = jnp.where(too_fast, vel / jnp.where(too_fast, speed, 1.0) * max_speed[..., None], vel)
    return pos + vel * dt, vel
