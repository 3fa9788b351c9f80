"""DDPG, MADDPG and MATD3: one critic (or twin) per agent on the entangled reward (SPEC §2).

`ddpg` critics read (o_i, a_i), `maddpg`/`matd3` critics read (s, a_1..a_N); `matd3` adds twin
critics, target-policy smoothing and the delayed actor. Actor i climbs ∇a_i Q_i (first twin).
"""

from __future__ import annotations

import jax

from demaddpg.algos.buffer import Transition
from demaddpg.algos.common import AlgoSpec, Learner, update_actors, update_agent_critics


def critic_step(spec: AlgoSpec, learner: Learner, batch: Transition, weights: jax.Array, key: jax.Array):
    """The agent critics on the entangled reward -> (learner, |δ| [B], loss)."""
    return update_agent_critics(spec, learner, batch, batch.reward_total, weights, key)


def actor_step(spec: AlgoSpec, learner: Learner, batch: Transition, key: jax.Array):
    """The actors, on the minibatch of the last critic step (as MADDPG and TD3 do) -> (learner, losses)."""
    learner, loss = update_actors(spec, learner, batch)
    return learner, {"actor_loss": loss}
