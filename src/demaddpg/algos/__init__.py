"""The algorithm family (SPEC §2): DDPG, MADDPG, MATD3 (`baselines`) and DE-MADDPG (`de_maddpg`).

Each algorithm module exposes `Learner`, `init(spec, key)` and `train_phase(spec, replay,
learner, buffer, key, beta)`, and for `demaddpg diagnose` `state_critics(spec, learner, obs,
actions, goal) -> {name: value}` (its critics at one state: a team critic named `global`, a
scalar, where the algorithm has one, and one per-agent critic, [N]) with `CRITIC_REWARDS`
({name: the reward that critic learns: global, local or total}); `algorithm(name)` picks the module of a name.
"""

from types import ModuleType

from demaddpg.algos import baselines, de_maddpg
from demaddpg.algos.common import AlgoSpec, policy_actions
from demaddpg.algos.replay import Replay, ReplayState, Transition, prioritised_replay, uniform_replay

ALGORITHMS: dict[str, ModuleType] = {"ddpg": baselines, "maddpg": baselines, "matd3": baselines, "de_maddpg": de_maddpg}
"""Algorithm name -> the module holding its update."""


def algorithm(name: str) -> ModuleType:
    """The module of algorithm `name` (ValueError listing the valid names)."""
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; valid algorithms: {', '.join(ALGORITHMS)}")
    return ALGORITHMS[name]


__all__ = [
    "ALGORITHMS", "AlgoSpec", "Replay", "ReplayState", "Transition", "algorithm", "policy_actions",
    "prioritised_replay", "uniform_replay",
]
