"""The boundary to JAX-native multi-agent environments (JaxMARL's `MultiAgentEnv` interface), SPEC §2
"Own environments".

`JaxEnv` wraps such an env (`reset(key)`, `step_env(key, state, actions)` or `step(...)` over dicts keyed
by agent, `observation_space(agent)`, `action_space(agent)`) into the interface of the built-in scenes
(`reset`, `step`, `step_autoreset`, `goal`, array-shaped observations, actions and rewards), so it trains
inside the jitted collector exactly as they do: envs and seeds vmapped, `lax.scan`, no host round trip.

Agents may differ. Observations are flattened and zero-padded to the longest (`obs_dim`); actions are
`[N, A]` with A the largest action size: a continuous agent of size a_i uses its first a_i entries in
[-1, 1], mapped linearly onto its `Box` bounds; a discrete agent of n_i choices sends a one-hot over its
first n_i entries, and the env receives its index. The actors never write the padding
(`algos.common.policy_actions` masks it).

Rewards (`REWARD_READINGS`): `infos` reads r_g as the mean over agents of `info["global_reward"]` when the
env reports it, else as the agents' mean reward, and r_l,i as agent i's reward (the reward the
single-critic learners train on), as the PettingZoo path does. `spread` is the dual-reward reading of MPE
simple_spread: its reward is `local_ratio · (−own collisions) + (1 − local_ratio) · (−Σ_l min_i |x_i − l|)`,
so r_g is the shared coverage term and r_l,i agent i's collision term (single-critic learners then train
on the env's own reward, the mix).

Episodes end by truncation after `max_steps` steps (the env's own `done` before then is a termination).

Shape legend: N agents, O (padded) observation, A (padded) action.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from demaddpg.envs.core import Done, Reward, step_then_reset


@struct.dataclass
class JaxEnvState:
    inner: object
    """The wrapped env's own state."""
    t: jax.Array
    """[] int32: steps taken in this episode."""


def _space_kind(space) -> str:
    name = type(space).__name__
    if name in ("Discrete",) or (hasattr(space, "n") and not hasattr(space, "low")):
        return "discrete"
    if hasattr(space, "low") and hasattr(space, "high") and hasattr(space, "shape"):
        return "box"
    return name


def padded_bounds(sizes: list[int], bounds: list) -> tuple[np.ndarray, np.ndarray]:
    """[N, A] lower and upper bounds of each agent's Box (None for a discrete agent: zeros), padded with zeros to
    the widest agent's size A."""
    low, high = np.zeros((len(sizes), max(sizes)), np.float32), np.zeros((len(sizes), max(sizes)), np.float32)
    for i, b in enumerate(bounds):
        if b is not None:
            low[i, :sizes[i]], high[i, :sizes[i]] = b
    return low, high


def simple_spread_terms(env, inner_state, rewards: jax.Array) -> tuple[jax.Array, jax.Array]:
    """MPE simple_spread's two reward terms at `inner_state` -> (r_g: [], r_l: [N]): the coverage term
    −Σ_l min_i |x_i − l| and each agent's collision term −Σ_{j≠i} [i and j collide]."""
    n = env.num_agents
    pos = inner_state.p_pos
    agents, landmarks = pos[:n], pos[n:]
    coverage = -jnp.sum(jnp.min(jnp.linalg.norm(agents[None, :, :] - landmarks[:, None, :], axis=-1), axis=1))
    dist = jnp.linalg.norm(agents[:, None, :] - agents[None, :, :], axis=-1)
    rad = jnp.asarray(env.rad)[:n]
    collide = jnp.asarray(env.collide)[:n]
    touching = (dist < rad[:, None] + rad[None, :]) & collide[:, None] & collide[None, :] & ~jnp.eye(n, dtype=bool)
    return coverage, -jnp.sum(touching, axis=1).astype(jnp.float32)


def action_mask_method(env) -> str | None:
    """The env's method that reports available actions (JaxMARL's `get_avail_actions`, overridden by SMAX and
    JaxNav, or Hanabi's `get_legal_moves`), or None where it has none."""
    if callable(getattr(env, "get_legal_moves", None)):
        return "get_legal_moves"
    owner = next((base for base in type(env).__mro__ if "get_avail_actions" in vars(base)), None)
    # Every JaxMARL env inherits MultiAgentEnv's declaration, which reports nothing; only an override reports masks.
    return None if owner is None or owner.__name__ == "MultiAgentEnv" else "get_avail_actions"


def team_of(agents: tuple[str, ...], team: tuple[str, ...]) -> tuple[bool, ...]:
    """[N] whether each agent is on the team: its name is, or starts with, an entry of `team` (every agent where
    `team` is empty); ValueError naming the agents where an entry matches none."""
    if not team:
        return (True,) * len(agents)
    for entry in team:
        if not any(a.startswith(entry) for a in agents):
            raise ValueError(f"--team {entry!r} names no agent (an agent's name or a prefix of it); the agents: "
                             f"{', '.join(agents)}")
    return tuple(any(a.startswith(entry) for entry in team) for a in agents)


def _infos_reading(env, inner_state, rewards: jax.Array, infos: dict, agents,
                   team_mask: tuple[bool, ...]) -> tuple[jax.Array, jax.Array]:
    """(r_g, r_l): r_g the team's mean of info['global_reward'] where the env reports it per agent (or once), else the
    team's mean reward; r_l,i agent i's reward."""
    members = [i for i, on in enumerate(team_mask) if on]
    reported = [jnp.asarray(infos[agents[i]]["global_reward"], jnp.float32) for i in members
                if isinstance(infos.get(agents[i]), dict) and "global_reward" in infos[agents[i]]]
    if "global_reward" in infos and not reported:
        reported = [jnp.mean(jnp.asarray(infos["global_reward"], jnp.float32))]
    return (jnp.mean(jnp.stack(reported)) if reported else rewards[np.asarray(members)].mean()), rewards


REWARD_READINGS = {
    "infos": "r_g: info['global_reward'] (its mean over agents) where the env reports it, else the agents' mean "
             "reward; r_l,i: agent i's reward",
    "spread": "MPE simple_spread: r_g the coverage term −Σ_l min_i |x_i − l|, r_l,i agent i's collision term",
}
"""How r_g and r_l,i are read off an env's rewards (`--env-reward`)."""


@dataclass(frozen=True, eq=False)
class JaxEnv:
    """A JaxMARL-style env seen as the built-in scenes are (hashable by identity: jitted functions take it
    as a static argument)."""

    env: object
    name: str
    max_steps: int
    """Episode length: every episode is truncated here."""
    reward: str = "infos"
    """A key of REWARD_READINGS."""
    team: tuple[str, ...] = ()
    """The agents (names or name prefixes) whose mean reward is r_g (`--team`); () for every agent."""
    agents: tuple[str, ...] = field(init=False)
    team_mask: tuple[bool, ...] = field(init=False)
    """[N] which agents form the team (all where `team` is empty)."""
    obs_sizes: tuple[int, ...] = field(init=False)
    action_sizes: tuple[int, ...] = field(init=False)
    """Each agent's action size: its Box's length, or its number of discrete choices."""
    discrete: tuple[bool, ...] = field(init=False)
    low: np.ndarray = field(init=False)
    """[N, A] lower bounds of the continuous agents' Boxes (0 where unused)."""
    high: np.ndarray = field(init=False)
    notes: tuple[str, ...] = field(init=False)
    """What a run on this env should know: that it reports available actions, which the actors obey."""
    mask_method: str | None = field(init=False)
    """The env's method that reports available actions (`action_mask_method`), or None."""

    def __post_init__(self):
        agents = tuple(getattr(self.env, "agents", ()) or ())
        if not agents:
            raise ValueError(f"{self.name} has no agents (a JaxMARL MultiAgentEnv lists them in .agents)")
        if self.reward not in REWARD_READINGS:
            raise ValueError(f"unknown env reward reading {self.reward!r}; valid: {', '.join(REWARD_READINGS)}")
        if self.reward == "spread" and not all(hasattr(self.env, a) for a in ("rad", "collide", "local_ratio")):
            raise ValueError(f"--env-reward spread reads MPE simple_spread's state; {self.name} is not simple_spread")
        obs_sizes, sizes, discrete, bounds = [], [], [], []
        for agent in agents:
            obs_space, act_space = self.env.observation_space(agent), self.env.action_space(agent)
            if _space_kind(obs_space) != "box":
                raise ValueError(f"observation space of {agent} is {type(obs_space).__name__}; observations must be Boxes")
            obs_sizes.append(int(np.prod(obs_space.shape)))
            kind = _space_kind(act_space)
            if kind == "discrete":
                sizes.append(int(act_space.n))
                discrete.append(True)
                bounds.append(None)
            elif kind == "box":
                if len(act_space.shape) != 1:
                    raise ValueError(f"action space of {agent} must be 1-D, got shape {act_space.shape}")
                low = np.broadcast_to(np.asarray(act_space.low, np.float32), act_space.shape)
                high = np.broadcast_to(np.asarray(act_space.high, np.float32), act_space.shape)
                if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
                    raise ValueError(f"action space of {agent} must have finite bounds")
                sizes.append(int(act_space.shape[0]))
                discrete.append(False)
                bounds.append((low, high))
            else:
                raise ValueError(f"action space of {agent} is {kind}; Box and Discrete spaces are supported")
        low, high = padded_bounds(sizes, bounds)
        team_mask = team_of(agents, self.team)
        notes = ()
        method = action_mask_method(self.env)
        if method is not None:
            notes = (f"{self.name} reports available actions ({method}): each agent's observation ends with its "
                     f"availability mask ({max(sizes)} entries), and the actors choose, sample and differentiate "
                     "available actions only",)
        for name, value in (("agents", agents), ("obs_sizes", tuple(obs_sizes)), ("action_sizes", tuple(sizes)),
                            ("discrete", tuple(discrete)), ("low", low), ("high", high), ("notes", notes),
                            ("team_mask", team_mask), ("mask_method", method)):
            object.__setattr__(self, name, value)

    num_agents = property(lambda self: len(self.agents))
    available_in_obs = property(lambda self: self.mask_method is not None)
    """Whether every observation ends with the agent's availability mask (`available`)."""
    obs_dim = property(lambda self: max(self.obs_sizes) + (self.action_dim if self.available_in_obs else 0))
    action_dim = property(lambda self: max(self.action_sizes))
    goal_dim = 1
    """No scenario goal: a constant one-hot of size 1 (UVFA is refused)."""

    def obs_array(self, obs: dict, inner=None) -> jax.Array:
        """`[N, O]`: each agent's flattened observation, zero-padded to the longest, then (`available_in_obs`) the
        availability mask of the env's state `inner`."""
        longest = max(self.obs_sizes)
        rows = jnp.stack([jnp.pad(jnp.ravel(jnp.asarray(obs[a], jnp.float32)), (0, longest - s))
                          for a, s in zip(self.agents, self.obs_sizes)])
        return jnp.concatenate([rows, self.available(inner)], axis=-1) if self.available_in_obs else rows

    def available(self, inner) -> jax.Array:
        """`[N, A]` float32: 1 where agent i may take choice k in the env's state `inner` (a continuous agent: its
        entries), 0 elsewhere and on the padding."""
        reported = getattr(self.env, self.mask_method)(inner)
        rows = []
        for i, agent in enumerate(self.agents):
            size = self.action_sizes[i]
            row = jnp.asarray(reported[agent], jnp.float32).ravel()[:size] if self.discrete[i] else jnp.ones((size,))
            rows.append(jnp.pad(row, (0, self.action_dim - size)))
        return jnp.stack(rows)

    def env_actions(self, actions: jax.Array) -> dict:
        """Policy actions `[N, A]` -> the env's dict: discrete agents' indices, continuous agents' Box values."""
        out = {}
        for i, agent in enumerate(self.agents):
            a = actions[i, :self.action_sizes[i]]
            if self.discrete[i]:
                out[agent] = jnp.argmax(a).astype(jnp.int32)
            else:
                low, high = self.low[i, :self.action_sizes[i]], self.high[i, :self.action_sizes[i]]
                out[agent] = low + (a + 1.0) * 0.5 * (high - low)
        return out

    def goal(self, state: JaxEnvState) -> jax.Array:
        return jnp.ones((1,), jnp.float32)

    @functools.partial(jax.jit, static_argnums=0)
    def reset(self, key: jax.Array):
        obs, inner = self.env.reset(key)
        return self.obs_array(obs, inner), JaxEnvState(inner, jnp.zeros((), jnp.int32))

    @functools.partial(jax.jit, static_argnums=0)
    def step(self, key: jax.Array, state: JaxEnvState, actions: jax.Array):
        """One step -> (obs [N, O], state, Reward, Done, info); the episode is truncated at `max_steps`."""
        step = getattr(self.env, "step_env", None) or self.env.step
        obs, inner, rewards, dones, infos = step(key, state.inner, self.env_actions(actions))
        own = jnp.stack([jnp.asarray(rewards[a], jnp.float32) for a in self.agents])
        if self.reward == "spread":
            global_, local = simple_spread_terms(self.env, inner, own)
        else:
            global_, local = _infos_reading(self.env, inner, own, infos if isinstance(infos, dict) else {}, self.agents,
                                            self.team_mask)
        t = state.t + 1
        ended = jnp.asarray(dones["__all__"] if "__all__" in dones else jnp.all(jnp.stack(
            [jnp.asarray(dones[a]) for a in self.agents])), bool)
        done = Done(terminated=ended & (t < self.max_steps), truncated=t >= self.max_steps)
        info = {"residual_threat": jnp.float32(jnp.nan), "total_threat": jnp.float32(jnp.nan)}
        return self.obs_array(obs, inner), JaxEnvState(inner, t), Reward(global_, local, own), done, info

    @functools.partial(jax.jit, static_argnums=0)
    def step_autoreset(self, key: jax.Array, state: JaxEnvState, actions: jax.Array):
        """`step`, then a fresh episode where this one ended; `info["final_obs"]` keeps the observation reached."""
        return step_then_reset(self, key, state, actions)


    @property
    def has_zero_action(self) -> bool:
        """Every continuous agent's Box holds 0 (discrete agents' choice 0 is MPE's no-op)."""
        return holds_zero_action(self.low, self.high, self.action_sizes, self.discrete)

    def zero_action(self) -> jax.Array:
        """[N, A] policy actions that the env receives as its zero action (`zero_policy_action`)."""
        return jnp.asarray(zero_policy_action(self.low, self.high, self.action_sizes, self.discrete))

    def random_action(self, key: jax.Array, obs: jax.Array | None = None) -> jax.Array:
        """[N, A] uniform policy actions (`random_policy_action`), among the available ones of `obs` [N, O] where
        the env reports them."""
        available = obs[:, -self.action_dim:] if self.available_in_obs and obs is not None else None
        return random_policy_action(key, self.action_sizes, self.discrete, self.action_dim, available)


def holds_zero_action(low: np.ndarray, high: np.ndarray, sizes, discrete) -> bool:
    """Whether every continuous agent's Box holds 0 (a discrete agent's choice 0 is MPE's no-op). low, high: [N, A]."""
    return all(d or (np.all(low[i, :s] <= 0) and np.all(high[i, :s] >= 0)) for i, (d, s) in enumerate(zip(discrete, sizes)))


def zero_policy_action(low: np.ndarray, high: np.ndarray, sizes, discrete) -> np.ndarray:
    """[N, A] float32 policy actions (in [-1, 1], mapped linearly onto each Box) that the env receives as its zero
    action: 0 in every Box, choice 0 for a discrete agent; the padding 0."""
    n, width = low.shape
    span = np.where(high > low, high - low, 1.0)
    continuous = np.where(np.arange(width)[None] < np.asarray(sizes)[:, None], -1.0 - 2.0 * low / span, 0.0)
    one_hot = np.eye(width, dtype=np.float32)[np.zeros(n, int)]
    return np.where(np.asarray(discrete)[:, None], one_hot, continuous).astype(np.float32)


def random_policy_action(key: jax.Array, sizes, discrete, width: int, available: jax.Array | None = None) -> jax.Array:
    """[N, A] uniform policy actions: uniform in each Box, a uniform choice (one-hot) for each discrete agent, among
    the choices `available` ([N, A], 1 where open) marks where it is given."""
    k_box, k_choice = jax.random.split(key)
    n = len(sizes)
    mask = jnp.asarray(np.arange(width)[None] < np.asarray(sizes)[:, None], jnp.float32)
    box = jax.random.uniform(k_box, (n, width), minval=-1.0, maxval=1.0) * mask
    if available is None:
        choice = jax.random.randint(k_choice, (n,), 0, jnp.asarray(sizes))
    else:
        choice = jax.random.categorical(k_choice, jnp.where(available * mask > 0, 0.0, -1e9))  # as algos.actions.NEG_INF
    return jnp.where(jnp.asarray(discrete)[:, None], jax.nn.one_hot(choice, width), box)


def own_env_policies(env: JaxEnv) -> dict[str, Callable]:
    """The yardsticks of an own JAX env, as `envs.heuristics` Policies: `random`, and `noop` where the env has a
    zero action (`has_zero_action`)."""
    policies = {"random": lambda key, env_, state, obs: env.random_action(key, obs)}
    if env.has_zero_action:
        zero = env.zero_action()
        policies["noop"] = lambda key, env_, state, obs: zero
    return policies


JAXMARL_PREFIX = "jaxmarl:"


def is_jax_env(env) -> bool:
    """Whether `env` has JaxMARL's MultiAgentEnv interface (and is not a PettingZoo ParallelEnv)."""
    if hasattr(env, "possible_agents"):
        return False
    return all(hasattr(env, a) for a in ("agents", "reset", "step", "observation_space", "action_space"))


def jaxmarl_factory(name: str) -> Callable[..., object]:
    """`jaxmarl.make(name, **kwargs)` as a factory (ValueError when jaxmarl is missing or has no such env)."""
    import contextlib
    import io

    try:
        with contextlib.redirect_stdout(io.StringIO()):  # its import prints a line of its own
            import jaxmarl
            from jaxmarl.registration import registered_envs
    except ImportError as error:
        raise ValueError(f"--env {JAXMARL_PREFIX}{name} needs JaxMARL: pip install 'demaddpg[jaxmarl]' ({error})") from None
    if name not in registered_envs:
        raise ValueError(f"JaxMARL has no environment {name!r}; valid: {', '.join(sorted(registered_envs))}")
    factory = functools.partial(jaxmarl.make, name)
    factory.__name__ = name
    return factory


__all__ = ["JAXMARL_PREFIX", "JaxEnv", "action_mask_method", "holds_zero_action", "random_policy_action", "zero_policy_action", "team_of", "padded_bounds", "JaxEnvState", "REWARD_READINGS", "is_jax_env", "jaxmarl_factory", "own_env_policies",
           "simple_spread_terms"]
