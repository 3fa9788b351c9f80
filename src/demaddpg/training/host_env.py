"""The boundary to the user's own PettingZoo environments (SPEC §2 "Own environments").

Any `pettingzoo.ParallelEnv` with `Box` observations and `Box` or `Discrete` actions trains through the host collector of
`demaddpg.training.collectors`: `EnvInterface` is what the learner sees of it, `step_env` one
step reduced to the learner's view, `host_episodes` a policy's episodes (a deterministic evaluation's, or those
of `host_policies`, the random and noop yardsticks of `evaluate --baselines`).

Rewards: global r_g = mean over agents of `infos[agent]["global_reward"]` (the agents that report
it) and, when no agent reports one, the mean of the agents' rewards; local r_l,i = agent i's
reward, which is also the reward of the single-critic baselines. An episode ends when every
agent is terminated or truncated (all at the same step: the team is one learner), or after
`episode_steps` steps; `terminations` stop the bootstrap, truncations do not.

Agents whose observations are shorter than the longest are zero-padded at the end (obs are
flattened first); actions are padded to the widest agent's (`algos.actions` masks the padding).
Continuous policies act in [-1, 1], which is mapped linearly onto each agent's action `Box` bounds
(so those must be finite); a `Discrete` agent acts a one-hot and the env receives its index.

Shape legend: N agents, O (padded) observation, A action.
"""

from __future__ import annotations

import functools
import importlib
import os
import sys
from dataclasses import dataclass
from typing import Callable, NamedTuple

import jax
import numpy as np


@dataclass(frozen=True)
class EnvInterface:
    """What the learner sees of a ParallelEnv: agent order, padded sizes, action kinds and bounds."""

    agents: tuple[str, ...]
    obs_sizes: tuple[int, ...]
    """Flattened observation size of each agent (before padding to `obs_dim`)."""
    action_dim: int
    """The widest agent's action size (`action_sizes` padded to it)."""
    low: np.ndarray
    """[N, A] lower bounds of the continuous agents' Boxes (0 where unused)."""
    high: np.ndarray
    """[N, A] upper action bounds."""
    goal_dim: int = 1
    """Own environments have no scenario goal: a constant one-hot of size 1 (UVFA is refused)."""
    action_sizes: tuple[int, ...] = ()
    """Each agent's action size: its Box's length, or its number of discrete choices."""
    discrete: tuple[bool, ...] = ()
    """Which agents have `Discrete` action spaces (they act a one-hot over their choices, `algos.actions`)."""

    @property
    def num_agents(self) -> int:
        return len(self.agents)

    @property
    def obs_dim(self) -> int:
        return max(self.obs_sizes)

    @staticmethod
    def of(env) -> EnvInterface:
        """Inspect `env` (ValueError for anything the learner cannot handle)."""
        from gymnasium import spaces

        agents = tuple(env.possible_agents)
        if not agents:
            raise ValueError("the environment has no possible_agents")
        obs_sizes, sizes, discrete, bounds = [], [], [], []
        for agent in agents:
            obs_space, act_space = env.observation_space(agent), env.action_space(agent)
            if not isinstance(obs_space, spaces.Box):
                raise ValueError(f"observation space of {agent} is {type(obs_space).__name__}; only Box "
                                 "observations are supported")
            obs_sizes.append(int(np.prod(obs_space.shape)))
            if isinstance(act_space, spaces.Discrete):
                sizes.append(int(act_space.n))
                discrete.append(True)
                bounds.append(None)
                continue
            if not isinstance(act_space, spaces.Box):
                raise ValueError(f"action space of {agent} is {type(act_space).__name__}; Box and Discrete action "
                                 "spaces are supported")
            if len(act_space.shape) != 1:
                raise ValueError(f"action space of {agent} must be 1-D, got shape {act_space.shape}")
            if not (np.all(np.isfinite(act_space.low)) and np.all(np.isfinite(act_space.high))):
                raise ValueError(f"action space of {agent} must have finite bounds, got {act_space}")
            sizes.append(int(act_space.shape[0]))
            discrete.append(False)
            bounds.append((np.asarray(act_space.low, np.float32), np.asarray(act_space.high, np.float32)))
        from demaddpg.envs.jax_env import padded_bounds

        low, high = padded_bounds(sizes, bounds)
        return EnvInterface(agents, tuple(obs_sizes), max(sizes), low, high, action_sizes=tuple(sizes),
                            discrete=tuple(discrete))

    def obs_array(self, obs: dict) -> np.ndarray:
        """`[N, O]` float32: each agent's flattened observation, zero-padded to `obs_dim`."""
        out = np.zeros((self.num_agents, self.obs_dim), np.float32)
        for i, agent in enumerate(self.agents):
            if agent not in obs:
                raise ValueError(f"the environment returned no observation for {agent}")
            out[i, : self.obs_sizes[i]] = np.asarray(obs[agent], np.float32).ravel()
        return out

    def env_actions(self, actions: np.ndarray) -> dict:
        """Policy actions `[N, A]` -> the env's dict: a continuous agent's first entries in [-1, 1] mapped onto
        its Box bounds, a discrete agent's choice (the one-hot's index)."""
        out = {}
        for i, agent in enumerate(self.agents):
            size = self.action_sizes[i] if self.action_sizes else self.action_dim
            a = actions[i, :size]
            if self.discrete and self.discrete[i]:
                out[agent] = int(np.argmax(a))
            else:
                out[agent] = self.low[i, :size] + (a + 1.0) * 0.5 * (self.high[i, :size] - self.low[i, :size])
        return out


@dataclass(frozen=True)
class StepOutcome:
    """One env step reduced to the learner's view."""

    next_obs: np.ndarray
    """[N, O] observation reached (before any reset)."""
    reward_global: float
    reward_local: np.ndarray
    """[N]"""
    terminated: bool
    over: bool
    """The episode ended (termination, truncation or the `episode_steps` limit)."""
    residual_threat: float
    """`infos[agent]["residual_threat"]` when the env reports it, else NaN."""


def step_env(env, interface: EnvInterface, actions: np.ndarray, t: int, episode_steps: int) -> StepOutcome:
    """Step `env` with policy actions `[N, A]`; `t` counts the steps taken in this episode before it."""
    obs, rewards, terminations, truncations, infos = env.step(interface.env_actions(actions))
    for name, table in (("reward", rewards), ("termination", terminations), ("truncation", truncations)):
        missing = [a for a in interface.agents if a not in table]
        if missing:
            raise ValueError(f"the environment returned no {name} for {missing}")
    local = np.array([rewards[a] for a in interface.agents], np.float32)
    infos = infos or {}
    reported = [infos[a]["global_reward"] for a in interface.agents if "global_reward" in infos.get(a, {})]
    reward_global = float(np.mean(reported)) if reported else float(local.mean())
    ended = [bool(terminations[a]) or bool(truncations[a]) for a in interface.agents]
    if any(ended) and not all(ended):
        early = [a for a, e in zip(interface.agents, ended) if e]
        raise ValueError(f"agents {early} ended the episode while others continue; training needs every agent "
                         "to end it at the same step")
    terminated = any(bool(terminations[a]) for a in interface.agents)
    threat = [infos[a]["residual_threat"] for a in interface.agents if "residual_threat" in infos.get(a, {})]
    return StepOutcome(
        next_obs=interface.obs_array(obs), reward_global=reward_global, reward_local=local, terminated=terminated,
        over=all(ended) or t + 1 >= episode_steps, residual_threat=float(np.mean(threat)) if threat else float("nan"),
    )


def reset_seed(key: jax.Array) -> int:
    """A `reset(seed=...)` integer drawn from `key`."""
    return int(jax.random.randint(key, (), 0, np.iinfo(np.int32).max))


class HostEpisodes(NamedTuple):
    """Per-episode results of `host_episodes`, each `[E]` float64 (`agent_returns` `[E, N]`), as
    `envs.rollout.EpisodeStats` holds them; stacked over seeds, `[S, E]`."""

    global_return: np.ndarray
    """Σ_t r_g"""
    local_return: np.ndarray
    """Σ_i Σ_t r_l,i"""
    residual_threat: np.ndarray
    """the mean over steps of `infos[agent]["residual_threat"]` (NaN where the env reports none)"""
    agent_returns: np.ndarray
    """[E, N] Σ_t r_l,i of each agent"""


def host_episodes(env, interface: EnvInterface, policy: Callable[[jax.Array, np.ndarray], np.ndarray], key: jax.Array,
                  episodes: int, episode_steps: int) -> HostEpisodes:
    """`policy(step_key, obs [N, O]) -> actions [N, A]` on `episodes` episodes seeded from `key`. Episode k resets
    with `reset_seed(k)` whatever the policy, so every policy given the same key plays the same episodes; its
    step keys are split from `fold_in(k, 1)` (a deterministic policy ignores them)."""
    g, l, threat, agents = [], [], [], []
    for k in jax.random.split(key, episodes):
        obs, _ = env.reset(seed=reset_seed(k))
        obs = interface.obs_array(obs)
        step_keys = jax.random.split(jax.random.fold_in(k, 1), episode_steps)
        ret_g, ret_agents, threats = 0.0, np.zeros(interface.num_agents, np.float64), []
        for t in range(episode_steps):
            out = step_env(env, interface, policy(step_keys[t], obs), t, episode_steps)
            ret_g += out.reward_global
            ret_agents += out.reward_local
            threats.append(out.residual_threat)
            obs = out.next_obs
            if out.over:
                break
        g.append(ret_g)
        l.append(ret_agents.sum())
        agents.append(ret_agents)
        threat.append(np.mean(threats))
    return HostEpisodes(np.asarray(g), np.asarray(l), np.asarray(threat), np.asarray(agents))


def host_policies(interface: EnvInterface) -> dict[str, Callable[[jax.Array, np.ndarray], np.ndarray]]:
    """The yardsticks of an own PettingZoo env, as `host_episodes` policies: `random` (uniform in each Box, a uniform
    choice for each discrete agent), and `noop` where every Box holds 0 (discrete choice 0), as on own JAX envs."""
    from demaddpg.envs.jax_env import holds_zero_action, random_policy_action, zero_policy_action

    sizes, discrete = interface.action_sizes, interface.discrete
    uniform = jax.jit(lambda key: random_policy_action(key, sizes, discrete, interface.action_dim))
    policies = {"random": lambda key, obs: np.asarray(uniform(key))}
    if holds_zero_action(interface.low, interface.high, sizes, discrete):
        zero = zero_policy_action(interface.low, interface.high, sizes, discrete)
        policies["noop"] = lambda key, obs: zero
    return policies


def load_factory(path: str) -> Callable[[], object]:
    """The env factory named `package.module:factory`, importable from the current directory as under
    `python -m` (ValueError saying what is missing); `host_trainer` checks the envs it makes."""
    module_name, _, attr = path.partition(":")
    if not module_name or not attr:
        raise ValueError(f"--env must be package.module:factory, got {path!r}")
    if os.getcwd() not in sys.path and "" not in sys.path:
        sys.path.append(os.getcwd())
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise ValueError(f"cannot import {module_name!r} for --env {path}: {error} (looked in the current "
                         f"directory {os.getcwd()} and on sys.path; add the module's folder to PYTHONPATH or run "
                         "from it)") from error
    except Exception as error:
        raise ValueError(f"importing {module_name!r} for --env {path} raised {_one_line(error)}") from error
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise ValueError(f"{module_name} has no callable {attr!r} (--env {path})")
    return factory


def own_factory(config) -> Callable[[], object]:
    """The factory of `config.task.env` with its `--env-kwargs` bound: `jaxmarl:NAME` or `package.module:factory`."""
    import functools

    from demaddpg.envs.jax_env import JAXMARL_PREFIX, jaxmarl_factory

    path = config.task.env
    factory = (jaxmarl_factory(path[len(JAXMARL_PREFIX):]) if path.startswith(JAXMARL_PREFIX)
               else load_factory(path))
    kwargs = config.factory_kwargs()
    if not kwargs:
        return factory
    bound = functools.partial(factory, **kwargs)
    bound.__name__ = getattr(factory, "__name__", "own_env")
    return bound


@functools.lru_cache(maxsize=16)
def _jax_env(path: str, kwargs: str, reward: str, episode_steps: int, env_fn, team: tuple[str, ...] = ()):
    from demaddpg.envs.jax_env import JaxEnv, is_jax_env

    try:
        env = env_fn()
    except Exception as error:
        raise ValueError(f"the env factory {path} raised {_one_line(error)}") from error
    if not is_jax_env(env):
        _UNUSED_PROBES[env_fn] = env
        return None
    return JaxEnv(env, path.rsplit(":", 1)[-1], episode_steps, reward, tuple(team))


_UNUSED_PROBES: dict = {}
"""The PettingZoo env made to tell its kind, per factory, until `take_probe` hands it to the host collector."""


def take_probe(env_fn):
    """The env `own_jax_env` made of `env_fn` to tell its kind, once (None after that)."""
    return _UNUSED_PROBES.pop(env_fn, None)


def own_jax_env(config, env_fn: Callable[[], object] | None = None):
    """The `envs.jax_env.JaxEnv` of a resolved own-env config when its factory (`env_fn`, default
    `cached_own_factory(config)`) makes a JaxMARL-style env, else None (a PettingZoo env: the host collector).
    One object per factory and options, so jitted code compiles once per process."""
    factory = env_fn if env_fn is not None else cached_own_factory(config)
    return _jax_env(config.task.env, repr(sorted(config.task.env_kwargs.items())), config.task.env_reward,
                    int(config.task.episode_steps or 25), factory, tuple(config.task.team))


_FACTORIES: dict[tuple[str, str], Callable[[], object]] = {}


def cached_own_factory(config) -> Callable[[], object]:
    """`own_factory(config)`, the same object for every config naming the same env and --env-kwargs."""
    key = (config.task.env, repr(sorted(config.task.env_kwargs.items())))
    if key not in _FACTORIES:
        _FACTORIES[key] = own_factory(config)
    return _FACTORIES[key]


PARALLEL_ENV_API = ("possible_agents", "reset", "step", "observation_space", "action_space")
"""What the host collector calls of a `pettingzoo.ParallelEnv`."""


def checked_factory(env_fn: Callable[[], object], name: str) -> Callable[[], object]:
    """`env_fn` whose every env is checked: ValueError naming the factory when it raises, returns something
    that is not a `pettingzoo.ParallelEnv`, or an env whose spaces the learner cannot handle."""
    def make():
        try:
            env = env_fn()
        except Exception as error:
            raise ValueError(f"the env factory {name} raised {_one_line(error)}") from error
        missing = [a for a in PARALLEL_ENV_API if not hasattr(env, a)]
        if missing:
            shown = repr(env)
            shown = shown if len(shown) <= 80 else shown[:77] + "..."
            raise ValueError(f"the env factory {name} returned {type(env).__name__} {shown}, not a "
                             f"pettingzoo.ParallelEnv (it has no {', '.join(missing)})")
        try:
            EnvInterface.of(env)
        except Exception as error:
            raise ValueError(f"the env factory {name} returned an env the learner cannot train on: "
                             f"{_one_line(error)}") from error
        return env

    make.__name__ = getattr(env_fn, "__name__", "own_env")
    return make


def _one_line(error: BaseException) -> str:
    """The error on one line; our own ValueErrors without their type name."""
    text = str(error) if isinstance(error, ValueError) else f"{type(error).__name__}: {error}"
    return " ".join(text.split())
