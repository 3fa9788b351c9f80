"""Jitted rollouts of a policy over many parallel episodes (`lax.scan` over steps, `vmap` over envs).

Shape legend: E parallel episodes, T = `max_steps`, N guards.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from demaddpg.envs.core import Env
from demaddpg.envs.heuristics import Policy


class EpisodeStats(NamedTuple):
    """Per-episode results of `evaluate_policy`, each `[E]` (`agent_returns` `[E, N]`)."""

    global_return: jax.Array  # Σ_t r_g
    local_return: jax.Array  # Σ_i Σ_t r_l,i
    residual_threat: jax.Array  # mean over steps of T
    unprotected_threat: jax.Array  # mean over steps of T0 (nothing blocked)
    guards_in_band: jax.Array  # mean over steps of the fraction of guards in the reward band
    vip_progress: jax.Array  # (d_0 − d_end) / d_0 of the VIP's distance d to its goal: 1 there, below 0 pushed back
    agent_returns: jax.Array  # [E, N]: Σ_t r_l,i of each agent (in a mixed game, each side's own return)


def episode(env: Env, policy: Policy, key: jax.Array):
    """One full episode of `policy` from `env.reset`: `(states, rewards, infos, dones)`.

    `states` holds the T + 1 states (the reset one first) stacked on a leading axis; `rewards`,
    `infos` and `dones` the T steps'. Pure: jit and vmap it.
    """
    key_reset, key_steps = jax.random.split(key)
    obs, state = env.reset(key_reset)

    def one_step(carry, step_key):
        obs, state = carry
        key_act, key_env = jax.random.split(step_key)
        actions = policy(key_act, env, state, obs)
        obs, next_state, reward, done, info = env.step(key_env, state, actions)
        return (obs, next_state), (next_state, reward, info, done)

    _, (states, rewards, infos, dones) = jax.lax.scan(one_step, (obs, state), jax.random.split(key_steps, env.max_steps))
    states = jax.tree.map(lambda first, rest: jnp.concatenate([first[None], rest]), state, states)
    return states, rewards, infos, dones


def episode_stats(env: Env, policy: Policy, key: jax.Array, num_episodes: int) -> EpisodeStats:
    """`num_episodes` episodes of `policy` (episode e from `split(key, E)[e]`), vmapped, not jitted:
    call it inside jit (it closes over learned parameters there). Steps after a termination
    are not counted."""

    if not isinstance(env, Env):
        return jax.vmap(lambda k: _returns_only(env, policy, k))(jax.random.split(key, num_episodes))

    def stats(episode_key):
        states, rewards, infos, dones = episode(env, policy, episode_key)
        ended_before = jnp.cumsum(dones.terminated) - dones.terminated  # terminations before step t
        alive = (ended_before == 0).astype(jnp.float32)
        steps = jnp.sum(alive)
        # The rewards never ask the VIP to get anywhere; this says whether the guards escort it or hold it back.
        to_goal = jnp.linalg.norm(states.vip_pos - states.vip_goal, axis=-1)  # [T + 1]: the reset state, then each step's
        last = to_goal[steps.astype(jnp.int32)]  # after the last counted step
        return EpisodeStats(
            global_return=jnp.sum(alive * rewards.global_),
            local_return=jnp.sum(alive[:, None] * rewards.local),
            residual_threat=jnp.sum(alive * infos["residual_threat"]) / steps,
            unprotected_threat=jnp.sum(alive * infos["total_threat"]) / steps,
            guards_in_band=jnp.sum(alive * infos["guards_in_band"]) / steps,
            vip_progress=jnp.where(to_goal[0] > 0, (to_goal[0] - last) / jnp.maximum(to_goal[0], 1e-12), 0.0),
            agent_returns=jnp.sum(alive[:, None] * rewards.local, axis=0),
        )

    return jax.vmap(stats)(jax.random.split(key, num_episodes))


def _returns_only(env, policy: Policy, key: jax.Array) -> EpisodeStats:
    """An own JAX env's episode: its returns; the threat and VIP measures are NaN (it has neither)."""
    _, rewards, _, dones = episode(env, policy, key)
    ended_before = jnp.cumsum(dones.terminated) - dones.terminated
    alive = (ended_before == 0).astype(jnp.float32)
    nan = jnp.float32(jnp.nan)
    return EpisodeStats(global_return=jnp.sum(alive * rewards.global_),
                        local_return=jnp.sum(alive[:, None] * rewards.local), residual_threat=nan,
                        unprotected_threat=nan, guards_in_band=nan, vip_progress=nan,
                        agent_returns=jnp.sum(alive[:, None] * rewards.local, axis=0))


_evaluate = jax.jit(episode_stats, static_argnums=(0, 1, 3))


def evaluate_policy(env: Env, policy: Policy, key: jax.Array, num_episodes: int) -> EpisodeStats:
    """Run `num_episodes` episodes of `policy` in parallel (episode e from `split(key, E)[e]`),
    jitted; returns per-episode `EpisodeStats` (`[E]` each). The same key gives every policy
    the same scenes, so policies compare on common random numbers."""
    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    return _evaluate(env, policy, key, int(num_episodes))
