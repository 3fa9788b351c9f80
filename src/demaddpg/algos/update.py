"""The training phase shared by every algorithm: critic steps with (prioritised) replay, then the
delayed actor step, repeated; and the mapping from a `TrainConfig` to an `AlgoSpec`."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from demaddpg.algos import de_maddpg, single_critic
from demaddpg.algos.buffer import ReplayBuffer, sample_prioritised, sample_uniform, update_priorities
from demaddpg.algos.common import AlgoSpec, Learner


def algo_spec(config, env) -> AlgoSpec:
    """The static variant of a resolved `TrainConfig` on `env` (SPEC §2 schedule)."""
    decomposed = config.algo == "de_maddpg"
    twin = config.td3 or config.algo == "matd3"
    if decomposed:
        critic_steps, actor_steps = config.global_updates, config.local_updates
    else:
        delay = config.policy_delay if twin else 1
        critic_steps, actor_steps = config.baseline_updates * delay, config.baseline_updates
    return AlgoSpec(
        num_agents=env.num_agents, obs_dim=env.obs_dim, action_dim=env.action_dim, goal_dim=env.goal_dim,
        hidden=tuple(config.hidden), decomposed=decomposed, centralised=config.algo in ("maddpg", "matd3"),
        twin=twin, smoothing=twin, per=config.per, uvfa=config.uvfa,
        critic_steps=critic_steps, actor_steps=actor_steps, batch_size=config.batch_size,
        gamma=config.gamma, tau=config.tau, actor_lr=config.actor_lr, critic_lr=config.critic_lr,
        grad_clip=config.grad_clip, target_noise=config.target_noise, target_noise_clip=config.target_noise_clip,
        per_alpha=config.per_alpha, per_eps=config.per_eps,
    )


def update_phase(spec: AlgoSpec, learner: Learner, buffer: ReplayBuffer, key: jax.Array, beta: jax.Array,
                 num_envs: int = 1):
    """One training phase: `actor_steps * num_envs` times, `policy_delay` critic steps then one actor step.

    Returns (learner, buffer with updated priorities, mean losses of the phase).
    """
    algo = de_maddpg if spec.decomposed else single_critic
    size = spec.batch_size
    keep_batch = not spec.decomposed

    def critic_once(carry, key):
        learner, buffer, _ = carry
        k_sample, k_noise = jax.random.split(key)
        if spec.per:
            batch, slots, weights = sample_prioritised(buffer, k_sample, size, beta)
        else:
            batch, slots = sample_uniform(buffer, k_sample, size)
            weights = jnp.ones((size,), jnp.float32)
        learner, td_abs, loss = algo.critic_step(spec, learner, batch, weights, k_noise)
        if spec.per:
            buffer = update_priorities(buffer, slots, td_abs, spec.per_alpha, spec.per_eps)
        return (learner, buffer, batch if keep_batch else None), loss

    def actor_once(carry, key):
        learner, buffer = carry
        k_critic, k_sample, k_actor = jax.random.split(key, 3)
        empty = jax.tree.map(lambda x: jnp.zeros((size,) + x.shape[1:], x.dtype), buffer.data) if keep_batch else None
        (learner, buffer, last_batch), critic_losses = jax.lax.scan(
            critic_once, (learner, buffer, empty), jax.random.split(k_critic, spec.policy_delay))
        batch = last_batch if keep_batch else sample_uniform(buffer, k_sample, size)[0]
        learner, info = algo.actor_step(spec, learner, batch, k_actor)
        return (learner, buffer), {"critic_loss": critic_losses.mean(), **info}

    (learner, buffer), losses = jax.lax.scan(
        actor_once, (learner, buffer), jax.random.split(key, spec.actor_steps * num_envs))
    return learner, buffer, jax.tree.map(jnp.mean, losses)
