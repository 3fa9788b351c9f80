"""Particle-world physics of the Multi-Agent Particle Environment (SPEC §1.1).

Pure, vectorised functions; leading batch dimensions broadcast, so `jax.vmap` adds env axes.
Shape legend: E entities, 2 spatial dimensions.
"""

from __future__ import annotations

import functools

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


def _pair_terms(delta_x, delta_y, size_sum, contact_force, margin):
    """Per-pair `contact_force * penetration / dist` (0 for coincident pairs)."""
    sq = delta_x * delta_x + delta_y * delta_y
    apart = sq > 0
    dist = jnp.sqrt(jnp.where(apart, sq, 1.0))
    penetration = margin * softplus(-(dist - size_sum) / margin)
    return jnp.where(apart, contact_force * penetration / dist, 0.0)  # coincident: no direction, no force


def env_axis_last(fn=None, *, static_argnums: tuple[int, ...] = ()):
    """`fn` whose batching rule moves the vmapped env axis to the end of every array.

    XLA's CPU code vectorises the innermost axis; pair axes are short (≈ 15) and the env axis
    long (1024), so with envs innermost the pairwise kernels run several times faster. `fn`
    takes and returns arrays and must be written for arbitrary trailing batch axes (index and
    reduce leading axes only); unbatched arguments get a trailing axis of 1 that broadcasts.
    """
    if fn is None:
        return functools.partial(env_axis_last, static_argnums=static_argnums)

    @functools.wraps(fn)
    def call(*args):
        static = {i: args[i] for i in static_argnums}
        arrays = [a for i, a in enumerate(args) if i not in static]

        def with_static(*arrays):
            it = iter(arrays)
            return fn(*[static[i] if i in static else next(it) for i in range(len(args))])

        wrapped = jax.custom_batching.custom_vmap(with_static)

        @wrapped.def_vmap
        def rule(axis_size, in_batched, *arrays):
            moved = [jnp.moveaxis(a, 0, -1) if batched else a[..., None] for a, batched in zip(arrays, in_batched)]
            out = with_static(*moved)
            return jnp.moveaxis(jnp.broadcast_to(out, out.shape[:-1] + (axis_size,)), -1, 0), True

        return wrapped(*arrays)

    return call


def _same_set_forces(pos, size, contact_force, margin):
    """`pos: [A, 2, ...]` → force on each of A from all others, `[A, 2, ...]`.

    Each unordered pair once: pairs (i, i + s) are the slices `[:A − s]` and `[s:]`, so the
    function holds no index constants (a `custom_vmap` inside `lax.switch` may hold none).
    Components stay separate arrays: XLA's CPU loops are fastest on plain `[P, E]` arrays.
    """
    num = pos.shape[0]
    x, y = pos[:, 0], pos[:, 1]
    shifts = range(1, num)
    dx = jnp.concatenate([x[: num - s] - x[s:] for s in shifts])  # [P, ...]
    dy = jnp.concatenate([y[: num - s] - y[s:] for s in shifts])
    size_sum = jnp.concatenate([size[: num - s] + size[s:] for s in shifts])
    coef = _pair_terms(dx, dy, size_sum, contact_force, margin)
    pair_x, pair_y = coef * dx, coef * dy  # on i from i + s; the opposite on i + s
    force_x, force_y = jnp.zeros_like(x), jnp.zeros_like(y)
    start = 0
    for s in shifts:
        fx, fy = pair_x[start : start + num - s], pair_y[start : start + num - s]
        start += num - s
        rest = [(0, 0)] * (fx.ndim - 1)
        force_x = force_x + jnp.pad(fx, [(0, s)] + rest) - jnp.pad(fx, [(s, 0)] + rest)
        force_y = force_y + jnp.pad(fy, [(0, s)] + rest) - jnp.pad(fy, [(s, 0)] + rest)
    return jnp.stack([force_x, force_y], axis=1)


def _cross_set_forces(pos_a, size_a, pos_b, size_b, collide_b, contact_force, margin):
    """`pos_a: [A, 2, ...]`, `pos_b: [B, 2, ...]` → force on each of A from all of B, `[A, 2, ...]`."""
    dx = pos_a[:, None, 0] - pos_b[None, :, 0]  # [A, B, ...]
    dy = pos_a[:, None, 1] - pos_b[None, :, 1]
    coef = _pair_terms(dx, dy, size_a[:, None] + size_b[None], contact_force, margin)
    coef = jnp.where(collide_b[None], coef, 0.0)
    return jnp.stack([jnp.sum(coef * dx, axis=1), jnp.sum(coef * dy, axis=1)], axis=1)


def pair_contact_forces(
    pos_a: jax.Array,
    size_a: jax.Array,
    pos_b: jax.Array | None = None,
    size_b: jax.Array | None = None,
    collide_b: jax.Array | None = None,
    *,
    contact_force: float = CONTACT_FORCE,
    margin: float = CONTACT_MARGIN,
) -> jax.Array:
    """Force on each entity of set A from every other entity of A, or of set B when given.

    `pos_a: [A, 2]`, `size_a: [A]`, `pos_b: [B, 2]`, `size_b, collide_b: [B]` → `[A, 2]`
    (every entity collides; `collide_b` masks B). `vmap` it for batches: its batching rule
    puts the env axis innermost.
    """
    if pos_b is None:
        fn = env_axis_last(lambda p, s: _same_set_forces(p, s, contact_force, margin))
        return fn(pos_a, size_a)
    collide_b = jnp.ones(pos_b.shape[0], bool) if collide_b is None else collide_b
    fn = env_axis_last(lambda pa, sa, pb, sb, cb: _cross_set_forces(pa, sa, pb, sb, cb, contact_force, margin))
    return fn(pos_a, size_a, pos_b, size_b, collide_b)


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
    coef = _pair_terms(delta[..., 0], delta[..., 1], size[..., :, None] + size[..., None, :], contact_force, margin)
    pairs = collide[..., :, None] & collide[..., None, :] & ~jnp.eye(size.shape[-1], dtype=bool)
    force = jnp.sum(jnp.where(pairs, coef, 0.0)[..., None] * delta, axis=-2)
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
