"""The defensive-escort (VIP protection) environments in pure JAX (SPEC §1).

`make(scenario, **overrides)` builds one scenario, `make_multi([...])` samples a scenario per
episode; both return an `Env` whose `reset`/`step`/`step_autoreset` jit, vmap and scan.
"""

from __future__ import annotations

from demaddpg.envs.core import Done, Env, EnvState, Reward, entangled_reward, local_reward, observe
from demaddpg.envs.scenarios import DEFAULTS, SCENARIOS, ScenarioParams, scenario_params


def make(scenario: str, **overrides) -> Env:
    """The environment of one scenario (`SCENARIOS`), with any `ScenarioParams` field overridden."""
    return Env((scenario_params(scenario, **overrides),))


def make_multi(scenarios: list[str] | tuple[str, ...], **overrides) -> Env:
    """An environment that draws one of `scenarios` uniformly at the start of every episode."""
    if isinstance(scenarios, str):
        scenarios = [s for s in scenarios.split(",") if s]
    if not scenarios:
        raise ValueError(f"make_multi needs at least one scenario; valid scenarios: {', '.join(SCENARIOS)}")
    if len(set(scenarios)) != len(scenarios):
        raise ValueError(f"make_multi got a scenario twice: {list(scenarios)}")
    return Env(tuple(scenario_params(s, **overrides) for s in scenarios))


__all__ = [
    "Done", "Env", "EnvState", "Reward", "SCENARIOS", "DEFAULTS", "ScenarioParams",
    "entangled_reward", "local_reward", "make", "make_multi", "observe", "scenario_params",
]
