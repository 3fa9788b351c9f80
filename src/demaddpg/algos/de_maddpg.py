"""DE-MADDPG (Algorithm 1 of the paper): a global centralised (twin) critic on r_g shared by all
agents, a local critic per agent on r_l,i, actors climbing ∇a_i Q_g,1 + ∇a_i Q_l,i (eq. 2)."""

from __future__ import annotations

import jax

from demaddpg.algos.buffer import Transition
from demaddpg.algos.common import AlgoSpec, Learner, update_actors, update_agent_critics, update_global_critic


def critic_step(spec: AlgoSpec, learner: Learner, batch: Transition, weights: jax.Array, key: jax.Array):
    """The global critic on r_g (IS-weighted under PER) -> (learner, |δ| [B], loss)."""
    return update_global_critic(spec, learner, batch, weights, key)


def actor_step(spec: AlgoSpec, learner: Learner, batch: Transition, key: jax.Array):
    """Local critics on r_l,i (plain DDPG targets), then the actors, on a uniform minibatch."""
    weights = jax.numpy.ones_like(batch.reward_global)
    learner, _, local_loss = update_agent_critics(spec, learner, batch, batch.reward_local, weights, key)
    learner, loss = update_actors(spec, learner, batch)
    return learner, {"actor_loss": loss, "local_critic_loss": local_loss}
