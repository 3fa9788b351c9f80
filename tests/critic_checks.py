"""A check shared by the tests of DE-MADDPG's structured global critics (entity, line of sight)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from demaddpg.algos import de_maddpg
from demaddpg.algos.common import central_inputs, first_twin
from demaddpg.algos.networks import critic_apply
from demaddpg.envs import observe


def assert_each_actor_value_swaps_in_its_own_action_alone(spec, env, batch_size: int) -> None:
    """Agent i's Q_g value (what its actor ascends) is the global critic on the stored joint action with
    agent i's action replaced by its own, and its gradient reaches agent i's own action only."""
    learner = de_maddpg.init(spec, jax.random.key(0))
    keys = jax.random.split(jax.random.key(1), 3)
    _, states = jax.vmap(env.reset)(jax.random.split(keys[0], batch_size))
    n = env.num_agents
    batch = type("Batch", (), {})()
    batch.obs = jax.vmap(lambda s: observe(env.params, s))(states)
    batch.actions = jax.random.uniform(keys[1], (batch_size, n, env.action_dim), minval=-1, maxval=1)
    batch.goal = jnp.zeros((batch_size, env.goal_dim))
    own = jax.random.uniform(keys[2], (batch_size, n, env.action_dim), minval=-1, maxval=1)
    q_global, _ = de_maddpg.critic_values(spec, learner, batch, own)
    critic = first_twin(learner.global_critic)
    for i in range(n):
        joint = batch.actions.at[:, i].set(own[:, i])
        expected = critic_apply(spec.global_critic_model, critic, central_inputs(spec, batch.obs, joint, batch.goal))
        np.testing.assert_allclose(q_global[i], expected, rtol=1e-5, atol=1e-6)
    jac = jax.jacobian(lambda a: de_maddpg.critic_values(spec, learner, batch, a)[0].sum(-1))(own)  # [N(i), B, N, A]
    assert np.abs(np.asarray(jac) * (1 - np.eye(n))[:, None, :, None]).max() == 0.0
    assert np.abs(np.asarray(jac)[np.arange(n), :, np.arange(n)]).max() > 0
