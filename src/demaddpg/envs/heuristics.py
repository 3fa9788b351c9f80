"""Scripted bodyguard policies: `noop`, `random` and the greedy blocking baseline (issue 3).

The greedy policy is the sanity baseline of the threat model and the yardstick for learned
policies: each guard blocks the line of sight of one of the most threatening bystanders not yet
covered, standing between the two bodies, or else holds its slot around the VIP. Everything is
a pure JAX function of the state, so it jits, vmaps and scans with the environment.

Shape legend: N guards, K bystanders.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from demaddpg.envs import physics, threat
from demaddpg.envs.control import steer
from demaddpg.envs.core import Env, EnvState
from demaddpg.envs.scenarios import ScenarioParams

BLOCK_GAP = 0.14
"""A blocking guard stands this far in front of its bystander: guard + bystander radius (0.13) plus 0.01 of air."""
BLOCK_MAX = 0.3
"""Blocking guards stay within this distance of the VIP (the middle of the reward band)."""
DETOUR_CLEARANCE = 0.18
"""A straight path passing closer than this to the VIP (contact at 0.13) would shove it: go around instead
(bystanders: contact distance + 0.03)."""
DETOUR_TURN = jnp.pi / 3
"""How far around an obstacle a detour waypoint lies, from the guard's own bearing."""

Policy = Callable[[jax.Array, Env, EnvState, jax.Array], jax.Array]
"""`(key, env, state, obs: [N, O]) -> actions: [N, 2]`, a pure function usable under jit/vmap/scan."""


def blocking_points(p: ScenarioParams, vip: jax.Array, bystanders: jax.Array) -> jax.Array:
    """`points: [K, 2]`, where a guard blocks each bystander: on the ray from the VIP to it at
    distance `clip(d − 0.14, band_min, 0.3)`, `d` the bystander's distance (`vip: [2]`,
    `bystanders: [K, 2]`). For d in [0.34, 0.44] that is between the two bodies without touching
    the bystander; closer in, the guard stays on the band's inner edge rather than the VIP's body."""
    offset = bystanders - vip
    d = physics.safe_norm(offset)
    reach = jnp.clip(d - BLOCK_GAP, p.band_min, BLOCK_MAX)
    direction = jnp.where(d[:, None] > 0, offset / jnp.where(d > 0, d, 1.0)[:, None], jnp.array([1.0, 0.0]))
    return vip + reach[:, None] * direction


def slot_points(p: ScenarioParams, vip: jax.Array) -> jax.Array:
    """`slots: [N, 2]`, guard i's resting place: angle 360°·(i+1)/N (the start layout) at the
    middle of the reward band around the VIP."""
    n = p.num_guards
    angles = 2.0 * jnp.pi * (jnp.arange(n) + 1) / n
    radius = 0.5 * (p.band_min + p.band_max)
    return vip + radius * jnp.stack([jnp.cos(angles), jnp.sin(angles)], axis=-1)


def greedy_assignment(p: ScenarioParams, state: EnvState) -> tuple[jax.Array, jax.Array]:
    """`(target: [N, 2], assigned: [N] int32)`: each guard's target and the bystander it blocks
    (−1: none, it holds its slot).

    Positions are predicted one step ahead (`x + v·dt`) so moving scenes are met where they
    will be. Bystanders are visited in descending attack chance; one with a positive chance that
    no already chosen blocking point covers (by the scenario's occlusion rule) gets the nearest
    free guard. No bystander gets two guards and no guard two bystanders. A bystander already
    inside the band's inner edge gets none: its blocking point would lie behind it, and the
    guard would only shove it into the VIP.
    """
    n = p.num_guards
    vip = state.vip_pos + p.dt * state.vip_vel
    bystanders = state.bystander_pos + p.dt * state.bystander_vel
    distance_to_vip = physics.safe_norm(bystanders - vip)
    chance = threat.attack_chance(distance_to_vip, contact=p.vip_size + p.bystander_size, radius=p.threat_radius)
    points = blocking_points(p, vip, bystanders)
    order = jnp.argsort(-chance)
    far_away = vip + 1e3  # stands in for "no blocking point yet": it blocks nothing under either rule

    def visit(carry, k):
        target, assigned = carry
        free = assigned < 0
        chosen = jnp.where(free[:, None], far_away, target)
        covered = threat.blocked_by(vip, chosen, bystanders[k][None], rule=p.occlusion, guard_size=p.guard_size)[0]
        distance = jnp.where(free, physics.safe_norm(state.guard_pos - points[k]), jnp.inf)
        guard = jnp.argmin(distance)
        take = (chance[k] > 0) & (distance_to_vip[k] > p.band_min) & ~covered & jnp.any(free)
        target = jnp.where(take, target.at[guard].set(points[k]), target)
        assigned = jnp.where(take, assigned.at[guard].set(k.astype(jnp.int32)), assigned)
        return (target, assigned), None

    init = (slot_points(p, vip), jnp.full(n, -1, jnp.int32))
    (target, assigned), _ = jax.lax.scan(visit, init, order)
    return target, assigned


def detour(p: ScenarioParams, vip: jax.Array, bystanders: jax.Array, pos: jax.Array, target: jax.Array) -> jax.Array:
    """`waypoint: [N, 2]` for guards at `pos: [N, 2]` heading to `target: [N, 2]`.

    The target itself where the straight path is clear; else a point `DETOUR_TURN` further
    around the first body the path would run into (the VIP, `vip: [2]`, or a bystander,
    `bystanders: [K, 2]`), on the target's side. Guards crossing over thereby circle the VIP
    instead of ramming it, and reach a bystander's blocking point from the VIP's side instead of
    shoving the bystander into the VIP from behind. A bystander the path only reaches at its
    very end (a blocking point next to it) is an obstacle only to a guard farther out than it.
    """
    obstacles = jnp.concatenate([vip[None], bystanders])  # [1 + K, 2]
    clearance = jnp.concatenate([
        jnp.full(1, DETOUR_CLEARANCE), jnp.full(bystanders.shape[0], p.guard_size + p.bystander_size + 0.03)
    ])
    around_radius = jnp.concatenate([
        jnp.full(1, 0.5 * (p.band_min + p.band_max)), jnp.full(bystanders.shape[0], p.guard_size + p.bystander_size + 0.05)
    ])
    path = target - pos  # [N, 2]
    to_obstacle = obstacles[None, :, :] - pos[:, None, :]  # [N, 1 + K, 2]
    along = jnp.sum(to_obstacle * path[:, None, :], axis=-1) / jnp.maximum(jnp.sum(path * path, axis=-1), 1e-12)[:, None]
    closest = pos[:, None, :] + along[..., None] * path[:, None, :]
    near_path = physics.safe_norm(closest - obstacles[None]) < clearance  # [N, 1 + K]
    # A bystander next to the target only counts when the guard comes from beyond it: arriving
    # from farther out would shove it into the VIP; from the VIP's side it pushes it away.
    beyond = physics.safe_norm(pos - vip)[:, None] > physics.safe_norm(obstacles - vip)[None, :]
    reaches_at_end = (along >= 1) & jnp.concatenate([jnp.zeros(1, bool), jnp.ones(bystanders.shape[0], bool)])
    hit = near_path & (along > 0) & ((along < 1) | (reaches_at_end & beyond))
    first = jnp.argmin(jnp.where(hit, along, jnp.inf), axis=-1)  # [N]
    centre, radius = obstacles[first], around_radius[first]
    from_centre, to_target = pos - centre, target - centre
    side = jnp.where(from_centre[:, 0] * to_target[:, 1] - from_centre[:, 1] * to_target[:, 0] >= 0, 1.0, -1.0)
    bearing = jnp.arctan2(from_centre[:, 1], from_centre[:, 0]) + side * DETOUR_TURN
    around = centre + radius[:, None] * jnp.stack([jnp.cos(bearing), jnp.sin(bearing)], axis=-1)
    return jnp.where(jnp.any(hit, axis=-1)[:, None], around, target)


def greedy_actions(p: ScenarioParams, state: EnvState) -> jax.Array:
    """`actions: [N, 2]` of the greedy blocking policy in `state` (pure; jit/vmap/scan)."""
    target, _ = greedy_assignment(p, state)
    waypoint = detour(p, state.vip_pos + p.dt * state.vip_vel, state.bystander_pos + p.dt * state.bystander_vel,
                      state.guard_pos, target)
    return steer(p, state.guard_pos, state.guard_vel, waypoint)


def shared_params(env: Env) -> ScenarioParams:
    """The scenario parameters that the greedy policy and the threat read (guard count, time step,
    damping, sensitivity, sizes, threat radius, band, occlusion rule), for a one- or multi-scenario env.

    They are the first scenario's; ValueError if another scenario of the env sets one of them differently.
    """
    fields = ("num_guards", "dt", "damping", "guard_sensitivity", "guard_size", "vip_size", "bystander_size",
              "threat_radius", "band_min", "band_max", "occlusion")
    first = env.scenarios[0]
    for other in env.scenarios[1:]:
        for field in fields:
            if getattr(other, field) != getattr(first, field):
                raise ValueError(f"the greedy policy needs one {field} for all scenarios of the env, "
                                 f"got {first.name}={getattr(first, field)} and {other.name}={getattr(other, field)}")
    return first


def noop_policy(key: jax.Array, env: Env, state: EnvState, obs: jax.Array) -> jax.Array:
    """Guards stand still (zero force)."""
    return jnp.zeros((env.num_agents, env.action_dim), jnp.float32)


def random_policy(key: jax.Array, env: Env, state: EnvState, obs: jax.Array) -> jax.Array:
    """Actions uniform in [−1, 1]², drawn from `key`."""
    return jax.random.uniform(key, (env.num_agents, env.action_dim), minval=-1.0, maxval=1.0)


def greedy_policy(key: jax.Array, env: Env, state: EnvState, obs: jax.Array) -> jax.Array:
    """The greedy blocking policy (`greedy_actions`); deterministic, `key` is unused."""
    return greedy_actions(shared_params(env), state)


POLICIES: dict[str, Policy] = {"noop": noop_policy, "random": random_policy, "greedy": greedy_policy}
"""The scripted policies by name."""


def policy_fn(name: str) -> Policy:
    """The scripted policy called `name` (one of `POLICIES`)."""
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; valid policies: {', '.join(POLICIES)}")
    return POLICIES[name]
