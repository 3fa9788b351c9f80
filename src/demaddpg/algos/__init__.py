"""The algorithm family (SPEC §2): DDPG, MADDPG, MATD3 and DE-MADDPG with TD3/PER/UVFA flags."""

from demaddpg.algos.buffer import ReplayBuffer, Transition, buffer_add, buffer_init
from demaddpg.algos.common import AlgoSpec, Learner, init_learner, policy_actions
from demaddpg.algos.update import algo_spec, update_phase

__all__ = [
    "AlgoSpec", "Learner", "ReplayBuffer", "Transition", "algo_spec", "buffer_add", "buffer_init",
    "init_learner", "policy_actions", "update_phase",
]
