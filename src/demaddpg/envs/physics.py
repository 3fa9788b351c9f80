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


def softplus(x: jax.Array) -> jax.Array:
    """`log(1 + exp(x))`, stable, from one `exp` and one `log`.

    XLA's CPU `log1p` (inside `jax.nn.softplus`) made contacts 4x slower; for small
    `e = exp(-|x|)` the series `e - e²/2 + e³/3` replaces it (relative error < 1e-5).
    """
    e = jnp.exp(-jnp.abs(x))
    tail = jnp.where(e < 1e-2, e * (1.0 - e * (0.5 - e / 3.0)), jnp.log(1.0 + e))
    return jnp.maximum(x, 0.0) + tail


def pair_contact_forces(
    pos_a: jax.Array,
    size_a: jax.Array,
    pos_b: jax.Array,
    size_b: jax.Array,
    collide_b: jax.Array | None = None,
    *,
    same: bool = False,
    contact_force: float = CONTACT_FORCE,
    margin: float = CONTACT_MARGIN,
) -> jax.Array:
    """Force on each entity of set A from every entity of set B: `[..., A, 2]`.

    `pos_a: [..., A, 2]`, `size_a: [..., A]`, `pos_b: [..., B, 2]`, `size_b, collide_b: [..., B]`;
    `same=True` when A and B are the same set (self-pairs excluded).
    """
    dx = pos_a[..., :, None, 0] - pos_b[..., None, :, 0]  # [..., A, B]
    dy = pos_a[..., :, None, 1] - pos_b[..., None, :, 1]
    sq = dx * dx + dy * dy
    apart = sq > 0
    dist = jnp.sqrt(jnp.where(apart, sq, 1.0))
    penetration = margin * softplus(-(dist - (size_a[..., :, None] + size_b[..., None, :])) / margin)
    coef = jnp.where(apart, contact_force * penetration / dist, 0.0)  # coincident: no direction, no force
    if collide_b is not None:
        coef = jnp.where(collide_b[..., None, :], coef, 0.0)
    if same:
        coef = jnp.where(jnp.eye(pos_a.shape[-2], dtype=bool), 0.0, coef)
    return jnp.stack([jnp.sum(coef * dx, axis=-1), jnp.sum(coef * dy, axis=-1)], axis=-1)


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
    force = pair_contact_forces(
        pos, size, pos, size, collide, same=True, contact_force=contact_force, margin=margin
    )
    return jnp.where((movable & collide)[..., None], force, 0.0)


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
