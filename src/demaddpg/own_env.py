"""Training on the user's own PettingZoo environments (SPEC §2 "Own environments").

`train_parallel_env(env_fn, config, key, episode_steps)` trains any `pettingzoo.ParallelEnv`
whose spaces are `Box`es: a host loop steps `config.seeds * config.num_envs` instances of the
env with numpy actions from the jitted policy, stores the transitions in the same replay buffer
as the JAX loop and runs the same jitted training phase (`update_phase`), on the same schedule.

Rewards: global r_g = mean over agents of `infos[agent]["global_reward"]` (the agents that report
it) and, when no agent reports one, the mean of the agents' rewards; local r_l,i = agent i's
reward, which is also the reward of the single-critic baselines. An episode ends when every
agent is terminated or truncated (all at the same step: the team is one learner), or after
`episode_steps` steps; `terminations` stop the bootstrap, truncations do not.

Agents whose observations are shorter than the longest are zero-padded at the end (obs are
flattened first); all agents must share one action shape. Policies act in [-1, 1], which is
mapped linearly onto each agent's action `Box` bounds (so those must be finite).

Shape legend: S seeds, E envs per seed, N agents, O (padded) observation, A action, T steps.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from demaddpg.algos.buffer import ReplayBuffer, Transition, buffer_add, buffer_init
from demaddpg.algos.common import Learner, init_learner, policy_actions
from demaddpg.algos.update import algo_spec, update_phase
from demaddpg.config import TrainConfig, resolve_schedule
from demaddpg.train import (
    EVAL_STREAM, FINAL_EVAL_STREAM, INIT_STREAM, TRAIN_STREAM, atomic_write, config_to_json, log_scalars,
    metric_rows, run_directory, save_params, write_final_eval, write_metrics_csv,
)

RESET_STREAM = 5
"""Key stream of the seeds passed to the training envs' `reset(seed=...)`."""
NOT_USED = ("scenarios", "num_guards", "num_bystanders", "occlusion", "alpha", "env_overrides", "uvfa")
"""TrainConfig fields that only mean something for the built-in scenarios."""


@dataclass(frozen=True)
class EnvInterface:
    """What the learner sees of a ParallelEnv: agent order, padded sizes and action bounds."""

    agents: tuple[str, ...]
    obs_sizes: tuple[int, ...]
    """Flattened observation size of each agent (before padding to `obs_dim`)."""
    action_dim: int
    low: np.ndarray
    """[N, A] lower action bounds."""
    high: np.ndarray
    """[N, A] upper action bounds."""
    goal_dim: int = 1
    """Own environments have no scenario goal: a constant one-hot of size 1 (UVFA is refused)."""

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
        obs_sizes, lows, highs, shapes = [], [], [], set()
        for agent in agents:
            obs_space, act_space = env.observation_space(agent), env.action_space(agent)
            for kind, space in (("observation", obs_space), ("action", act_space)):
                if not isinstance(space, spaces.Box):
                    raise ValueError(f"{kind} space of {agent} is {type(space).__name__}; only Box spaces are supported")
            obs_sizes.append(int(np.prod(obs_space.shape)))
            if len(act_space.shape) != 1:
                raise ValueError(f"action space of {agent} must be 1-D, got shape {act_space.shape}")
            if not (np.all(np.isfinite(act_space.low)) and np.all(np.isfinite(act_space.high))):
                raise ValueError(f"action space of {agent} must have finite bounds, got {act_space}")
            shapes.add(act_space.shape)
            lows.append(np.asarray(act_space.low, np.float32))
            highs.append(np.asarray(act_space.high, np.float32))
        if len(shapes) != 1:
            raise ValueError(f"every agent needs the same action shape, got {sorted(shapes)}")
        return EnvInterface(agents, tuple(obs_sizes), lows[0].shape[0], np.stack(lows), np.stack(highs))

    def obs_array(self, obs: dict) -> np.ndarray:
        """`[N, O]` float32: each agent's flattened observation, zero-padded to `obs_dim`."""
        out = np.zeros((self.num_agents, self.obs_dim), np.float32)
        for i, agent in enumerate(self.agents):
            if agent not in obs:
                raise ValueError(f"the environment returned no observation for {agent}")
            out[i, : self.obs_sizes[i]] = np.asarray(obs[agent], np.float32).ravel()
        return out

    def env_actions(self, actions: np.ndarray) -> dict:
        """Policy actions `[N, A]` in [-1, 1] -> the env's dict, mapped onto each agent's bounds."""
        scaled = self.low + (actions + 1.0) * 0.5 * (self.high - self.low)
        return {agent: scaled[i] for i, agent in enumerate(self.agents)}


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


def _seed_of(key: jax.Array) -> int:
    """A `reset(seed=...)` integer drawn from `key`."""
    return int(jax.random.randint(key, (), 0, np.iinfo(np.int32).max))


@dataclass
class OwnEnvResult:
    learner: Learner
    """Final learner of every seed (leading axis [S])."""
    buffer: ReplayBuffer
    """Final replay of every seed (leading axis [S])."""
    history: list[dict]
    """One dict of numpy arrays ([S] each) per evaluation point."""
    final_eval: dict
    """Per-seed final evaluation: global_return, local_return, residual_threat ([S] each)."""
    run_dir: str | None
    """The run directory written, when a run root was given."""


def resolve_own(config: TrainConfig, episode_steps: int) -> TrainConfig:
    """`resolve_schedule` for an own environment, refusing options of the built-in scenarios."""
    default = TrainConfig()
    used = [name for name in NOT_USED if getattr(config, name) != getattr(default, name)]
    if used:
        raise ValueError(f"options {used} only apply to the built-in scenarios, not to an own environment")
    return resolve_schedule(config, episode_steps)


def evaluate_own(env, interface: EnvInterface, policy: Callable[[np.ndarray], np.ndarray], key: jax.Array,
                 episodes: int, episode_steps: int) -> dict:
    """Deterministic `policy(obs [N, O]) -> actions [N, A]` on `episodes` episodes seeded from `key`.

    Means over episodes of Σ_t r_g, Σ_t Σ_i r_l,i and the per-step residual threat (NaN unless
    the env reports `residual_threat`).
    """
    g, l, threat = [], [], []
    for k in jax.random.split(key, episodes):
        obs, _ = env.reset(seed=_seed_of(k))
        obs = interface.obs_array(obs)
        ret_g = ret_l = 0.0
        threats = []
        for t in range(episode_steps):
            out = step_env(env, interface, policy(obs), t, episode_steps)
            ret_g += out.reward_global
            ret_l += float(out.reward_local.sum())
            threats.append(out.residual_threat)
            obs = out.next_obs
            if out.over:
                break
        g.append(ret_g)
        l.append(ret_l)
        threat.append(np.mean(threats))
    return {"global_return": np.float32(np.mean(g)), "local_return": np.float32(np.mean(l)),
            "residual_threat": np.float32(np.mean(threat))}


def train_parallel_env(env_fn: Callable[[], object], config: TrainConfig, key: jax.Array, episode_steps: int,
                       run_root: str | None = None) -> OwnEnvResult:
    """Train `config.algo` on the ParallelEnv made by `env_fn()` (called S * E + 1 times).

    `episode_steps` is the env's episode length limit: it sizes the budget (`config.episodes`
    episodes per seed of that many steps, as many transitions as the JAX loop stores), the
    default `learning_starts` and the chunks, and the host loop truncates episodes that reach it.
    With `run_root` the SPEC §3 run directory is written (config.json with an `own_env` entry,
    metrics.csv, TensorBoard, params.msgpack, final_eval.json).
    """
    config = resolve_own(config, episode_steps)
    envs = [env_fn() for _ in range(config.seeds * config.num_envs)]
    eval_env = env_fn()
    interface = EnvInterface.of(envs[0])
    for env in envs[1:] + [eval_env]:
        other = EnvInterface.of(env)
        if other.agents != interface.agents or other.obs_sizes != interface.obs_sizes:
            raise ValueError("env_fn must make the same environment every call (agents and spaces differ)")
    spec = algo_spec(config, interface)
    s_count, e_count, n, a = config.seeds, config.num_envs, interface.num_agents, interface.action_dim
    segment_transitions = e_count * config.train_every
    segments_per_chunk = config.eval_every * episode_steps // segment_transitions
    capacity = min(config.buffer_size, config.episodes * episode_steps)
    goal = np.ones((interface.goal_dim,), np.float32)

    seed_keys = jax.random.split(key, s_count)
    learner = jax.jit(jax.vmap(lambda k: init_learner(spec, jax.random.fold_in(k, INIT_STREAM))))(seed_keys)
    example = Transition(
        obs=jnp.zeros((n, interface.obs_dim)), actions=jnp.zeros((n, a)), reward_global=jnp.zeros(()),
        reward_local=jnp.zeros((n,)), reward_total=jnp.zeros((n,)), next_obs=jnp.zeros((n, interface.obs_dim)),
        terminated=jnp.zeros(()), goal=jnp.zeros((interface.goal_dim,)),
    )
    buffer = jax.vmap(lambda _: buffer_init(example, capacity, spec.per))(jnp.arange(s_count))
    train_keys = jax.vmap(lambda k: jax.random.fold_in(k, TRAIN_STREAM))(seed_keys)
    reset_keys = [jax.random.fold_in(k, RESET_STREAM) for k in seed_keys]

    @jax.jit
    def act(actors, obs, keys, warm):
        """Exploration actions as in the JAX loop. obs: [S, E, N, O] -> ([S, E, N, A], keys [S])."""

        def one(actors, obs, key):
            key, k_random, k_noise = jax.random.split(key, 3)
            policy = policy_actions(spec, actors, obs)
            explore = jnp.clip(policy + config.exploration_noise * jax.random.normal(k_noise, policy.shape), -1.0, 1.0)
            random = jax.random.uniform(k_random, policy.shape, minval=-1.0, maxval=1.0)
            return jnp.where(warm, random, explore), key

        return jax.vmap(one)(actors, obs, keys)

    store = jax.jit(jax.vmap(buffer_add), donate_argnums=(0,))

    @jax.jit
    def train_phase(learner, buffer, keys, beta):
        def one(learner, buffer, key):
            key, k_update = jax.random.split(key)
            learner, buffer, losses = update_phase(spec, learner, buffer, k_update, beta, e_count)
            return learner, buffer, key, losses

        return jax.vmap(one)(learner, buffer, keys)

    deterministic = jax.jit(lambda actors, obs: policy_actions(spec, actors, obs))

    def next_reset_seed(s: int) -> int:
        reset_keys[s], k = jax.random.split(reset_keys[s])
        return _seed_of(k)

    obs = np.zeros((s_count, e_count, n, interface.obs_dim), np.float32)
    for i, env in enumerate(envs):
        first, _ = env.reset(seed=next_reset_seed(i // e_count))
        obs[i // e_count, i % e_count] = interface.obs_array(first)
    steps_in_episode = np.zeros((s_count, e_count), np.int64)
    return_g = np.zeros((s_count, e_count))
    return_l = np.zeros((s_count, e_count))

    run_dir = writer = None
    rows: list[dict] = []
    name = str(getattr(envs[0], "metadata", {}).get("name", type(envs[0]).__name__))
    if run_root is not None:
        from tensorboardX import SummaryWriter

        run_dir = run_directory(run_root, name, config.algo_label)
        saved = json.loads(config_to_json(dataclasses.replace(config, scenario=name, run_root=run_root)))
        saved["own_env"] = {"name": name, "agents": list(interface.agents), "obs_sizes": list(interface.obs_sizes),
                            "action_dim": a, "episode_steps": episode_steps}
        atomic_write(os.path.join(run_dir, "config.json"), json.dumps(saved, indent=2))
        writer = SummaryWriter(os.path.join(run_dir, "tensorboard"))

    def evaluate(stream: int, salt: int, episodes: int) -> dict:
        per_seed = []
        for s in range(s_count):
            actors = jax.tree.map(lambda x: x[s], learner.actors)
            k = jax.random.fold_in(jax.random.fold_in(seed_keys[s], stream), salt)
            per_seed.append(evaluate_own(eval_env, interface, lambda o: np.asarray(deterministic(actors, o)), k,
                                         episodes, episode_steps))
        return {m: np.array([r[m] for r in per_seed]) for m in per_seed[0]}

    start, history, segment = time.time(), [], 0
    for chunk in range(config.episodes // config.eval_every):
        ended_g, ended_l, ended_count, losses = np.zeros(s_count), np.zeros(s_count), np.zeros(s_count), []
        for _ in range(segments_per_chunk):
            warm = segment * segment_transitions < config.learning_starts
            batch = {f: [] for f in ("obs", "actions", "reward_global", "reward_local", "next_obs", "terminated")}
            for _ in range(config.train_every):
                actions, train_keys = act(learner.actors, obs, train_keys, warm)
                actions = np.asarray(actions)
                step = {f: np.zeros((s_count, e_count) + shape, np.float32) for f, shape in
                        (("next_obs", (n, interface.obs_dim)), ("reward_global", ()), ("reward_local", (n,)),
                         ("terminated", ()))}
                step["obs"], step["actions"] = obs.copy(), actions
                for i, env in enumerate(envs):
                    s, e = divmod(i, e_count)
                    out = step_env(env, interface, actions[s, e], int(steps_in_episode[s, e]), episode_steps)
                    step["next_obs"][s, e] = out.next_obs
                    step["reward_global"][s, e] = out.reward_global
                    step["reward_local"][s, e] = out.reward_local
                    step["terminated"][s, e] = out.terminated
                    return_g[s, e] += out.reward_global
                    return_l[s, e] += out.reward_local.sum()
                    steps_in_episode[s, e] += 1
                    obs[s, e] = out.next_obs
                    if out.over:
                        ended_g[s] += return_g[s, e]
                        ended_l[s] += return_l[s, e]
                        ended_count[s] += 1
                        return_g[s, e] = return_l[s, e] = steps_in_episode[s, e] = 0
                        fresh, _ = env.reset(seed=next_reset_seed(s))
                        obs[s, e] = interface.obs_array(fresh)
                for f in batch:
                    batch[f].append(step[f])
            # [T, S, E, ...] -> [S, T * E, ...]: time-major within a segment, as the JAX loop stores it.
            flat = {f: np.stack(v, 1).reshape((s_count, -1) + v[0].shape[2:]) for f, v in batch.items()}
            transitions = Transition(
                obs=flat["obs"], actions=flat["actions"], reward_global=flat["reward_global"],
                reward_local=flat["reward_local"], reward_total=flat["reward_local"], next_obs=flat["next_obs"],
                terminated=flat["terminated"], goal=np.broadcast_to(goal, flat["terminated"].shape + goal.shape),
            )
            buffer = store(buffer, transitions)
            segment += 1
            stored = segment * segment_transitions
            if stored >= config.learning_starts:
                episodes_stored = stored / episode_steps
                beta = config.per_beta_start + (1.0 - config.per_beta_start) * min(
                    1.0, episodes_stored / config.per_beta_episodes)
                learner, buffer, train_keys, phase_losses = train_phase(learner, buffer, train_keys, jnp.float32(beta))
                losses.append(jax.device_get(phase_losses))
        metrics = evaluate(EVAL_STREAM, chunk, config.eval_episodes)
        metrics["train_global_return"] = ended_g / np.maximum(ended_count, 1)
        metrics["train_local_return"] = ended_l / np.maximum(ended_count, 1)
        for loss_name in (losses[0] if losses else {}):
            metrics[loss_name] = np.mean([np.asarray(p[loss_name]) for p in losses], axis=0)
        episode = (chunk + 1) * config.eval_every
        metrics["episode"] = np.full((s_count,), episode)
        metrics["env_steps"] = np.full((s_count,), episode * episode_steps)
        history.append(metrics)
        if run_dir is not None:
            rows.extend(metric_rows(metrics, s_count, time.time() - start))
            write_metrics_csv(os.path.join(run_dir, "metrics.csv"), rows)
            log_scalars(writer, metrics, s_count, episode)

    final = evaluate(FINAL_EVAL_STREAM, 0, config.final_eval_episodes)
    if run_dir is not None:
        writer.close()
        save_params(os.path.join(run_dir, "params.msgpack"), learner)
        write_final_eval(run_dir, final, name, config.algo_label, config.final_eval_episodes, s_count,
                         time.time() - start)
    return OwnEnvResult(learner=learner, buffer=buffer, history=history, final_eval=final, run_dir=run_dir)
