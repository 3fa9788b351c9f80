"""The defensive-escort (VIP protection) environments in pure JAX (SPEC §1).

`make(scenario, **overrides)` builds one scenario, `make_multi([...])` samples a scenario per
episode; both return an `Env` whose `reset`/`step`/`step_autoreset` jit, vmap and scan.
`parallel_env` (PettingZoo) is imported on first use, so `import demaddpg.envs` needs neither
pettingzoo, gymnasium nor matplotlib.
"""

from __future__ import annotations

from demaddpg.envs.core import ACTION_SPACES, Done, Env, EnvState, Reward, entangled_reward, local_reward, observe
from demaddpg.envs.factory import make, make_multi
from demaddpg.envs.line_of_sight import PAIR_FEATURES, ObservationLayout, observation_layout
from demaddpg.envs.rollout import evaluate_policy
from demaddpg.envs.scenarios import DEFAULTS, SCENARIOS, ScenarioParams, scenario_params


def __getattr__(name: str):
    if name == "parallel_env":
        from demaddpg.envs.pettingzoo_env import parallel_env

        return parallel_env
    raise AttributeError(f"module 'demaddpg.envs' has no attribute {name!r}")


__all__ = [
    "ACTION_SPACES", "Done", "Env", "EnvState", "ObservationLayout", "PAIR_FEATURES", "Reward", "SCENARIOS",
    "DEFAULTS", "ScenarioParams", "entangled_reward", "evaluate_policy", "local_reward", "make", "make_multi",
    "observation_layout", "observe", "parallel_env", "scenario_params",
]
