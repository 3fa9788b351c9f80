"""Building environments: one scenario (`make`) or several drawn per episode (`make_multi`)."""

from __future__ import annotations

from demaddpg.envs.core import Env
from demaddpg.envs.scenarios import SCENARIOS, scenario_params


def make(scenario: str, action_repeat: int = 1, action_space: str = "force", **overrides) -> Env:
    """The environment of one scenario (`SCENARIOS`), with any `ScenarioParams` field overridden;
    `action_repeat` > 1 holds every action for that many steps, `action_space="goal"` makes an
    action a place to stand relative to the VIP (`Env`)."""
    return Env((scenario_params(scenario, **overrides),), action_repeat, action_space)


def make_multi(scenarios: list[str] | tuple[str, ...], action_repeat: int = 1, action_space: str = "force",
               **overrides) -> Env:
    """An environment that draws one of `scenarios` uniformly at the start of every episode."""
    if isinstance(scenarios, str):
        scenarios = [s for s in scenarios.split(",") if s]
    if not scenarios:
        raise ValueError(f"make_multi needs at least one scenario; valid scenarios: {', '.join(SCENARIOS)}")
    if len(set(scenarios)) != len(scenarios):
        raise ValueError(f"make_multi got a scenario twice: {list(scenarios)}")
    return Env(tuple(scenario_params(s, **overrides) for s in scenarios), action_repeat, action_space)
