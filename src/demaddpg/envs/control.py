"""The steering controller shared by the greedy blocker and the goal action space: a damped
controller that drives guards to target points by inverting the MPE velocity update.

Shape legend: N guards.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from demaddpg.envs import physics
from demaddpg.envs.scenarios import ScenarioParams

STEER_GAIN = 0.5
"""Fraction of the remaining distance to its target a guard closes per step (exponential, no overshoot)."""
STEER_MAX_SPEED = 1.5
"""Speed cap of the steering controller: from it the guard can still brake within one step's approach."""


def steer(p: ScenarioParams, pos: jax.Array, vel: jax.Array, target: jax.Array) -> jax.Array:
    """`actions: [N, 2]` of a damped controller driving guards at `pos, vel: [N, 2]` to `target`.

    It asks for the velocity that closes `STEER_GAIN` of the gap in one step (capped at
    `STEER_MAX_SPEED`), inverts the MPE update `v' = (1 − damping) v + F dt` for the force, and
    scales the action down as a whole when it exceeds the unit disc, so the direction is kept.
    """
    wanted = STEER_GAIN / p.dt * (target - pos)
    speed = physics.safe_norm(wanted, keepdims=True)
    wanted = jnp.where(speed > STEER_MAX_SPEED, wanted / jnp.where(speed > 0, speed, 1.0) * STEER_MAX_SPEED, wanted)
    force = (wanted - (1.0 - p.damping) * vel) / p.dt
    action = force / p.guard_sensitivity
    size = physics.safe_norm(action, keepdims=True)
    return jnp.where(size > 1.0, action / jnp.where(size > 0, size, 1.0), action)


def goal_targets(p: ScenarioParams, vip: jax.Array, goals: jax.Array) -> jax.Array:
    """`targets: [N, 2]` of goal actions `goals: [N, 2]` in [−1, 1]²: points relative to the VIP
    (`vip: [2]`), scaled by the reward band's outer radius, so the band lies inside the action box."""
    return vip + p.band_max * jnp.clip(goals, -1.0, 1.0)
