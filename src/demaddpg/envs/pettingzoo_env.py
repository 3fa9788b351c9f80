"""The defensive-escort environments as a PettingZoo `ParallelEnv`, over the same JAX core (SPEC §1.7).

Agents are `guard_0 .. guard_{N-1}`; observations `Box(-inf, inf, (O,), float32)`, actions
`Box(-1, 1, (2,), float32)`. `rewards` carry the entangled reward `α r_g + (1 − α) r_l,i`; each
agent's info carries `global_reward`, `local_reward`, `residual_threat`, `total_threat`,
`guards_in_band` and `scenario_id`. Episodes end by truncation after `max_steps` steps, when
every agent leaves `agents`.

Randomness: `reset(seed=s)` starts the key chain `jax.random.key(s)`; every reset and step splits
a fresh key off it. A reset without a seed continues the chain, and the very first one without
a seed starts it from a seed drawn once from numpy's `default_rng()`.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import jax
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from demaddpg.envs.factory import make
from demaddpg.envs.core import EnvState

RENDER_MODES = ("rgb_array",)


class EscortParallelEnv(ParallelEnv):
    """PettingZoo parallel API over `demaddpg.envs.make(scenario, **overrides)`."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 10, "is_parallelizable": True}

    def __init__(self, scenario: str, render_mode: str | None = None, **overrides):
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: None, {', '.join(RENDER_MODES)}")
        self.env = make(scenario, **overrides)
        self.scenario = scenario
        self.render_mode = render_mode
        self.metadata = dict(self.metadata, name=f"demaddpg_{scenario}_v0")
        n = self.env.num_agents
        self.possible_agents = [f"guard_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._observation_spaces = {
            a: spaces.Box(-np.inf, np.inf, (self.env.obs_dim,), np.float32) for a in self.possible_agents
        }
        self._action_spaces = {a: spaces.Box(-1.0, 1.0, (self.env.action_dim,), np.float32) for a in self.possible_agents}
        self._reset_fn = jax.jit(self._reset_chain)
        self._step_fn = jax.jit(self._step_chain)
        self._key: jax.Array | None = None
        self._state: EnvState | None = None
        self._info: dict[str, float] = {}
        self._renderer = None

    # -- spaces ---------------------------------------------------------------------------------

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    # -- jitted core calls: one dispatch per reset/step, key splitting included -------------------

    def _reset_chain(self, key: jax.Array):
        key, reset_key = jax.random.split(key)
        obs, state = self.env.reset(reset_key)
        return key, obs, state

    def _step_chain(self, key: jax.Array, state: EnvState, actions: jax.Array):
        key, step_key = jax.random.split(key)
        obs, state, reward, done, info = self.env.step(step_key, state, actions)
        return key, obs, state, reward, done, info

    # -- API ------------------------------------------------------------------------------------

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._key = jax.random.key(int(seed))
        elif self._key is None:
            self._key = jax.random.key(int(np.random.default_rng().integers(2**31)))
        self._key, obs, self._state = self._reset_fn(self._key)
        self.agents = list(self.possible_agents)
        self._info = {}
        obs = np.asarray(obs)
        return {a: obs[i] for i, a in enumerate(self.agents)}, {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        if not self.agents:
            raise RuntimeError("the episode is over (every agent truncated): call reset() before step()")
        stacked = self._check_actions(actions)
        self._key, obs, self._state, reward, done, info = self._step_fn(self._key, self._state, stacked)
        obs, total, local = np.asarray(obs), np.asarray(reward.total), np.asarray(reward.local)
        shared = {
            "global_reward": float(reward.global_),
            "residual_threat": float(info["residual_threat"]),
            "total_threat": float(info["total_threat"]),
            "guards_in_band": float(info["guards_in_band"]),
            "scenario_id": int(info["scenario_id"]),
        }
        self._info = shared
        terminated, truncated = bool(done.terminated), bool(done.truncated)
        agents = self.agents
        observations = {a: obs[i] for i, a in enumerate(agents)}
        rewards = {a: float(total[i]) for i, a in enumerate(agents)}
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated and not terminated)
        infos = {a: dict(shared, local_reward=float(local[i])) for i, a in enumerate(agents)}
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _check_actions(self, actions: dict[str, Any]) -> np.ndarray:
        """`actions: [N, 2]` float32 from the agents' dict, or a ValueError saying what is wrong."""
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict agent -> array of shape (2,), got {type(actions).__name__}")
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self.agents]
        if missing or unknown:
            raise ValueError(
                f"actions need exactly one entry per live agent; missing: {missing}, unknown: {unknown}; "
                f"live agents: {self.agents}"
            )
        rows = []
        shape = (self.env.action_dim,)
        for a in self.agents:
            try:
                row = np.asarray(actions[a], dtype=np.float32)
            except (TypeError, ValueError) as error:
                raise ValueError(f"action of {a} must be numeric with shape {shape}, got {actions[a]!r}") from error
            if row.shape != shape:
                raise ValueError(f"action of {a} must have shape {shape}, got shape {row.shape}")
            if not np.all(np.isfinite(row)):
                raise ValueError(f"action of {a} must be finite, got {row}")
            rows.append(row)
        return np.stack(rows)

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if self._state is None:
            raise RuntimeError("call reset() before render()")
        from demaddpg.envs.render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.env.params)
        return self._renderer.draw(self._state)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def parallel_env(scenario: str, render_mode: str | None = None, **overrides) -> EscortParallelEnv:
    """A PettingZoo `ParallelEnv` of `scenario` (any `ScenarioParams` field as an override)."""
    return EscortParallelEnv(scenario, render_mode=render_mode, **overrides)
