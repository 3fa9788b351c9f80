"""The two collectors and the one step they share.

Both collectors build a `Trainer` (`jax_trainer`, `host_trainer`) whose chunks alternate
*collect a segment* and `store_and_train` (append the segment to every seed's replay and, once
learning has started, run one training phase), exploring with the same `explore`. Only
collection differs:
- the JAX collector steps the built-in envs (`step_autoreset`, vmapped over E envs and S seeds)
  inside one jitted chunk;
- the host collector steps S * E instances of an own PettingZoo `ParallelEnv` from Python and
  calls the jitted `store_and_train` once per segment. Every chunk starts fresh episodes from
  reset seeds derived from the run key and the chunk index, so a resumed run collects what an
  uninterrupted one would (exactly, for envs that are deterministic given their reset seed);
  the episode running at a chunk's end is cut there, its transitions stored as collected.

Shape legend: S seeds, E envs per seed, N agents, O observation, A action, T segment steps.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from demaddpg.algos import algorithm, prioritised_replay, uniform_replay
from demaddpg.algos.common import ACTOR_SALT, AlgoSpec, exploration_actions, policy_actions
from demaddpg.algos.replay import Replay, Transition, example_transition, n_step_targets
from demaddpg.envs.heuristics import greedy_policy
from demaddpg.envs.rollout import episode_stats
from demaddpg.training import streams
from demaddpg.training.config import TrainConfig, make_env
from demaddpg.training.schedule import Plan, algo_spec, make_plan, per_beta
from demaddpg.training.state import HostPlay, TrainState, Trainer

EVAL_METRICS = ("global_return", "local_return", "residual_threat")


def make_replay(config: TrainConfig, spec: AlgoSpec, capacity: int) -> Replay:
    if config.algorithm.per:
        return prioritised_replay(capacity, spec.batch_size, config.replay.per_alpha, config.replay.per_eps)
    return uniform_replay(capacity, spec.batch_size)


def explore(spec: AlgoSpec, config: TrainConfig, actors, obs: jax.Array, key: jax.Array, acting_randomly,
            noise: jax.Array):
    """Exploration actions of one seed -> (actions, key, noise): uniform in [-1, 1]² while acting at
    random (before learning_starts), else the policy plus noise, clipped to [-1, 1]. obs: [..., N, O].

    `gaussian` noise is N(0, σ) afresh every step; `ou` noise is an Ornstein-Uhlenbeck process
    n <- (1 − θ) n + σ N(0, 1) carried in `noise` ([..., N, A], zero at each episode's start), whose
    steps persist, so a guard drifts to new places instead of jittering around its policy's path.
    A discrete agent explores by sampling its policy's categorical (uniformly while acting at random)."""
    key, k_random, k_noise = jax.random.split(key, 3)
    policy = policy_actions(spec, actors, obs)
    step = config.exploration.exploration_noise * jax.random.normal(k_noise, policy.shape)
    noise = (1.0 - config.exploration.ou_theta) * noise + step if config.exploration.kind == "ou" else step
    noisy = jnp.clip(policy + noise, -1.0, 1.0)
    uniform = jax.random.uniform(k_random, policy.shape, minval=-1.0, maxval=1.0)
    actions = jnp.where(acting_randomly, uniform, noisy)
    if spec.masked_actions:  # unlike agents: padding masked, discrete agents sample their categorical
        actions = exploration_actions(spec, actors, obs, jax.random.fold_in(k_random, ACTOR_SALT), acting_randomly,
                                      actions)
    return actions, key, noise


def measuring_lane_actions(spec: AlgoSpec, actors, obs: jax.Array, explored: jax.Array, acting_randomly) -> jax.Array:
    """`explored: [E, N, A]` with env 0's replaced by the deterministic policy's on its `obs: [E, N, O]` (once
    learning has started): `--constraint-measure deterministic`'s lane, whose episodes measure the local return of
    the policy that is evaluated."""
    deterministic = policy_actions(spec, actors, obs[:1])[0]
    return explored.at[0].set(jnp.where(acting_randomly, explored[0], deterministic))


def constraint_episodes(ended: jax.Array, local_returns: jax.Array, measure: str) -> tuple[jax.Array, jax.Array]:
    """The finished episodes a segment's multiplier step counts -> (how many, their local returns' sum).
    ended: [T, E] bool; local_returns: [T, E], each finished episode's local return where it ended (0 elsewhere);
    measure: exploring (every env) or deterministic (env 0 only)."""
    if measure == "deterministic":
        ended, local_returns = ended[:, :1], local_returns[:, :1]
    return ended.sum(), local_returns.sum()


def guided_actions(env, env_state, explored: jax.Array, noise: jax.Array, guided: jax.Array, acting_randomly):
    """Actions of E envs where the `guided: [E]` ones follow the scripted greedy blocker plus the same
    exploration noise `noise: [E, N, A]` (clipped to [-1, 1]); the others, and every env while acting
    at random, keep `explored: [E, N, A]`."""
    blocker = jnp.clip(jax.vmap(lambda s: greedy_policy(None, env, s, None))(env_state) + noise, -1.0, 1.0)
    return jnp.where((guided & ~acting_randomly)[:, None, None], blocker, explored)


def make_store_and_train(config: TrainConfig, plan: Plan, spec: AlgoSpec, replay: Replay) -> Callable:
    """`store_and_train(state, transitions [S, T*E]) -> (state, losses [S], trained)`: append every
    seed's segment, then run one training phase if learning has started (losses NaN if not)."""
    algo = algorithm(config.algorithm.algo)

    def train_seed(learner, buffer, key, beta):
        key, k_phase = jax.random.split(key)
        learner, buffer, losses = algo.train_phase(spec, replay, learner, buffer, k_phase, beta)
        return learner, buffer, key, losses

    # Jitted so that the shape probe below and the cond trace it once (jit's trace cache); inside the chunk it inlines.
    train_seeds = jax.jit(jax.vmap(train_seed, in_axes=(0, 0, 0, None)))

    @jax.jit
    def store_and_train(state: TrainState, transitions: Transition):
        buffer = jax.vmap(replay.add)(state.buffer, transitions)
        beta = per_beta(config, plan, state.segment)
        trained = plan.trains_after(state.segment)
        loss_shapes = jax.eval_shape(train_seeds, state.learner, buffer, state.key, beta)[3]

        def skip(learner, buffer, key, beta):
            return learner, buffer, key, jax.tree.map(lambda s: jnp.full(s.shape, jnp.nan, s.dtype), loss_shapes)

        # `trained` is the same for every seed, so under the seeds' vmap the cond stays a real branch.
        learner, buffer, key, losses = jax.lax.cond(trained, train_seeds, skip, state.learner, buffer, state.key, beta)
        return state.replace(learner=learner, buffer=buffer, key=key, segment=state.segment + 1), losses, trained

    return store_and_train


def capacity_of(config: TrainConfig, plan: Plan) -> int:
    return min(config.replay.buffer_size, plan.total_transitions)


@struct.dataclass
class Accumulator:
    """Sums over a chunk's segments, per seed."""

    episodes: jax.Array
    global_sum: jax.Array
    local_sum: jax.Array
    losses: dict
    trained: jax.Array
    """[] phases that trained."""

    def add(self, episodes, global_sum, local_sum, losses: dict, trained) -> Accumulator:
        losses = {k: self.losses[k] + jnp.where(trained, v, 0.0) for k, v in losses.items()}
        return Accumulator(self.episodes + episodes, self.global_sum + global_sum, self.local_sum + local_sum,
                           losses, self.trained + trained.astype(jnp.int32))

    def metrics(self) -> dict:
        """Mean training returns of the finished episodes and mean losses (NaN before learning)."""
        count = jnp.maximum(self.episodes, 1)
        phases = jnp.where(self.trained > 0, self.trained, jnp.nan)
        return {"train_global_return": self.global_sum / count, "train_local_return": self.local_sum / count,
                **{k: v / phases for k, v in self.losses.items()}}


def empty_accumulator(loss_shapes: dict, seeds: int) -> Accumulator:
    zeros = jnp.zeros((seeds,), jnp.float32)
    return Accumulator(zeros, zeros, zeros, {k: jnp.zeros(s.shape, s.dtype) for k, s in loss_shapes.items()},
                       jnp.zeros((), jnp.int32))


# ---------------------------------------------------------------------------------------------
# The JAX collector: built-in scenarios, everything inside one jitted chunk


@struct.dataclass
class EnvCarry:
    """One seed's E parallel envs between segments."""

    env_state: object
    """[E] env states."""
    obs: jax.Array
    """[E, N, O] current observations."""
    return_global: jax.Array
    """[E] running global return of the current episodes."""
    return_local: jax.Array
    """[E] running local return (Σ_i r_l,i) of the current episodes."""
    noise: jax.Array
    """[E, N, A] exploration-noise state (Ornstein-Uhlenbeck; unused by Gaussian noise)."""


def learned_policy(spec: AlgoSpec, actors):
    """The deterministic policy of `actors` as an env `Policy` (key, env, state, obs) -> actions."""
    return lambda key, env, state, obs: policy_actions(spec, actors, obs)


def evaluate_jax(spec: AlgoSpec, env, actors, keys: jax.Array, episodes: int) -> dict:
    """Deterministic policies of every seed on `episodes` episodes each. actors: [S, ...], keys: [S] -> [S] means."""

    def one_seed(a, k):
        stats = episode_stats(env, learned_policy(spec, a), k, episodes)
        return {name: getattr(stats, name).mean() for name in EVAL_METRICS}

    return jax.vmap(one_seed)(actors, keys)


def jax_trainer(config: TrainConfig, env=None) -> Trainer:
    """The trainer of a resolved config on its built-in scenario(s), or on `env`, an own JAX env
    (`envs.jax_env.JaxEnv`) that steps as they do."""
    env = make_env(config) if env is None else env
    plan = make_plan(config, env.max_steps)
    plan = dataclasses.replace(plan, notes=plan.notes + getattr(env, "notes", ()))
    spec = algo_spec(config, plan, env.num_agents, env.obs_dim, env.action_dim, env.goal_dim,
                     actions=(getattr(env, "action_sizes", ()), getattr(env, "discrete", ())),
                     team=getattr(env, "team_mask", ()), available_in_obs=getattr(env, "available_in_obs", False))
    algo = algorithm(config.algorithm.algo)
    replay = make_replay(config, spec, capacity_of(config, plan))
    store_and_train = make_store_and_train(config, plan, spec, replay)
    e = config.schedule.num_envs
    threat_heads = config.de_maddpg.global_heads == "threat"  # the blocked threat T0 − T is stored beside r_g

    def init_seed(seed_key):
        k_init, k_reset = jax.random.split(streams.stream(seed_key, streams.INIT))
        obs, env_state = jax.vmap(env.reset)(jax.random.split(k_reset, e))
        example = example_transition(env.num_agents, env.obs_dim, env.action_dim, env.goal_dim,
                                     n_step=config.de_maddpg.global_n_step > 1, blocked=threat_heads)
        carry = EnvCarry(env_state, obs, jnp.zeros((e,)), jnp.zeros((e,)), jnp.zeros((e, env.num_agents, env.action_dim)))
        return (algo.init(spec, k_init), replay.init(example), streams.stream(seed_key, streams.TRAIN),
                streams.stream(seed_key, streams.EVAL), carry)

    @jax.jit
    def init(run_key):
        learner, buffer, key, eval_key, carry = jax.vmap(init_seed)(streams.seed_keys(run_key, config.run.seeds))
        return TrainState(learner, buffer, key, eval_key, carry, jnp.zeros((), jnp.int32))

    def rollout_seed(actors, carry: EnvCarry, key, acting_randomly):
        """`segment_steps` steps of one seed's E envs -> (carry, key, transitions [T*E], finished-episode sums)."""
        if config.exploration.guided_fraction > 0.0:
            key, k_guided = jax.random.split(key)
            guided = jax.random.uniform(k_guided, (e,)) < config.exploration.guided_fraction  # [E], for the whole segment

        def step(state, _):
            carry, key = state
            actions, key, noise = explore(spec, config, actors, carry.obs, key, acting_randomly, carry.noise)
            if config.exploration.guided_fraction > 0.0:
                actions = guided_actions(env, carry.env_state, actions, noise, guided, acting_randomly)
            if config.de_maddpg.constraint_measure == "deterministic":
                actions = measuring_lane_actions(spec, actors, carry.obs, actions, acting_randomly)
            key, k_env = jax.random.split(key)
            goal = jax.vmap(env.goal)(carry.env_state)
            obs, env_state, reward, done, info = jax.vmap(env.step_autoreset)(jax.random.split(k_env, e),
                                                                              carry.env_state, actions)
            transition = Transition(
                obs=carry.obs, actions=actions, reward_global=reward.global_, reward_local=reward.local,
                reward_total=reward.total, next_obs=info["final_obs"],
                terminated=done.terminated.astype(jnp.float32), goal=goal,
                reward_blocked=info["total_threat"] - info["residual_threat"] if threat_heads else None,
            )
            ret_g = carry.return_global + reward.global_
            ret_l = carry.return_local + reward.local.sum(-1)
            ended = done.episode_over
            carry = EnvCarry(env_state, obs, jnp.where(ended, 0.0, ret_g), jnp.where(ended, 0.0, ret_l),
                             jnp.where(ended[:, None, None], 0.0, noise))
            return (carry, key), (transition, ended, ret_g * ended, ret_l * ended)

        (carry, key), (transitions, ended, ret_g, ret_l) = jax.lax.scan(step, (carry, key), None,
                                                                        length=plan.segment_steps)
        if config.de_maddpg.global_n_step > 1:
            transitions = transitions.replace(global_n_step=n_step_targets(
                transitions.reward_global, transitions.terminated, ended, transitions.next_obs, config.algorithm.gamma,
                config.de_maddpg.global_n_step, transitions.reward_blocked))
        flat = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), transitions)  # time-major [T*E]
        measured = constraint_episodes(ended, ret_l, config.de_maddpg.constraint_measure)
        return carry, key, flat, (ended.sum(), ret_g.sum(), ret_l.sum()), measured

    rollout_seeds = jax.jit(jax.vmap(rollout_seed, in_axes=(0, 0, 0, None)))  # traced once: see `chunk`
    evaluate_seeds = jax.jit(lambda actors, keys, episodes: evaluate_jax(spec, env, actors, keys, episodes),
                             static_argnums=2)

    def chunk(state: TrainState, chunk_index, num_segments):
        def segment(_, carry):
            state, acc = carry
            collector, key, transitions, (episodes, g, l), (measured, measured_local) = rollout_seeds(
                state.learner.actors, state.collector, state.key, plan.acting_randomly(state.segment))
            if config.de_maddpg.local_constraint is not None:  # the multiplier follows the local return measured
                from demaddpg.algos.de_maddpg import update_multiplier

                counted = jnp.where(plan.acting_randomly(state.segment), 0, measured)  # not the random warm-up's
                learner = jax.vmap(lambda lr, n, s: update_multiplier(spec, lr, n, s))(state.learner, counted,
                                                                                      measured_local)
                state = state.replace(learner=learner)
            state, losses, trained = store_and_train(state.replace(collector=collector, key=key), transitions)
            return state, acc.add(episodes, g, l, losses, trained)

        loss_shapes = jax.eval_shape(store_and_train, state, jax.eval_shape(
            rollout_seeds, state.learner.actors, state.collector, state.key, True)[2])[1]
        state, acc = jax.lax.fori_loop(0, num_segments, segment, (state, empty_accumulator(loss_shapes, config.run.seeds)))
        eval_keys = jax.vmap(lambda k: jax.random.fold_in(k, chunk_index))(state.eval_key)
        extra = {} if getattr(state.learner, "multiplier", None) is None else {"multiplier": state.learner.multiplier}
        return state, {**evaluate_jax(spec, env, state.learner.actors, eval_keys, config.evaluation.eval_episodes),
                       **acc.metrics(), **extra}

    chunk_jit = jax.jit(chunk, donate_argnums=0)

    def run_chunk(state: TrainState, chunk_index: int):
        return chunk_jit(state, jnp.int32(chunk_index), jnp.int32(plan.chunk_length(chunk_index)))

    return Trainer(config=config, plan=plan, spec=spec, init=init, run_chunk=run_chunk, evaluate=evaluate_seeds,
                   env_label=config.scenario_label, env=env)


# ---------------------------------------------------------------------------------------------
# The host collector: own PettingZoo ParallelEnvs stepped from Python


def host_trainer(config: TrainConfig, env_fn: Callable[[], object], first_env=None) -> Trainer:
    """The trainer of a resolved own-env config (`config.task.episode_steps` set) on envs made by `env_fn()`
    (called S * E + 1 times: the training envs and one evaluation env; once less when `first_env`, an env
    `env_fn` made already, is handed in to be the first training env)."""
    from demaddpg.training.host_env import (EnvInterface, HostEpisodes, checked_factory, host_episodes, host_policies,
                                            reset_seed, step_env)

    s_count, e_count, episode_steps = config.run.seeds, config.schedule.num_envs, config.task.episode_steps
    if config.de_maddpg.local_constraint is not None:
        raise ValueError("--local-constraint adapts its multiplier inside the jitted collector: the built-in scenes "
                         "and own JAX envs, not a PettingZoo env stepped from Python")
    if config.task.team:
        raise ValueError("--team applies to own JAX envs; a PettingZoo env names its team's reward itself "
                         "(infos[agent]['global_reward'])")
    env_fn = checked_factory(env_fn, config.task.env)
    envs = [checked_factory(lambda: first_env, config.task.env)()] if first_env is not None else []
    envs += [env_fn() for _ in range(s_count * e_count - len(envs))]
    eval_env = env_fn()
    interface = EnvInterface.of(envs[0])
    for other_env in envs[1:] + [eval_env]:
        other = EnvInterface.of(other_env)
        if (other.agents, other.obs_sizes, other.action_sizes, other.discrete) != (
                interface.agents, interface.obs_sizes, interface.action_sizes, interface.discrete):
            raise ValueError("env_fn must make the same environment every call (agents and spaces differ)")
    plan = make_plan(config, episode_steps)
    n, o, a, g = interface.num_agents, interface.obs_dim, interface.action_dim, interface.goal_dim
    spec = algo_spec(config, plan, n, o, a, g, actions=(interface.action_sizes, interface.discrete))
    algo = algorithm(config.algorithm.algo)
    replay = make_replay(config, spec, capacity_of(config, plan))
    store_and_train = jax.jit(make_store_and_train(config, plan, spec, replay), donate_argnums=0)
    act = jax.jit(jax.vmap(lambda actors, obs, key, random, noise: explore(spec, config, actors, obs, key, random, noise),
                           in_axes=(0, 0, 0, None, 0)))
    deterministic = jax.jit(lambda actors, obs: policy_actions(spec, actors, obs))
    goal = np.ones((g,), np.float32)

    def init_seed(seed_key):
        example = example_transition(n, o, a, g)
        return (algo.init(spec, streams.stream(seed_key, streams.INIT)), replay.init(example),
                streams.stream(seed_key, streams.TRAIN), streams.stream(seed_key, streams.EVAL),
                streams.stream(seed_key, streams.HOST_RESET))

    @jax.jit
    def init(run_key):
        learner, buffer, key, eval_key, reset_key = jax.vmap(init_seed)(streams.seed_keys(run_key, s_count))
        return TrainState(learner, buffer, key, eval_key, reset_key, jnp.zeros((), jnp.int32))

    yardsticks = host_policies(interface)

    def play(actors, keys, episodes: int, baseline: str | None = None) -> HostEpisodes:
        """[S, E] episodes of each seed's deterministic learned policy (`baseline` None) or of the yardstick
        `baseline` (`host_policies`) on that seed's keys: the same episodes either way."""
        per_seed = []
        for s in range(len(keys)):
            seed_actors = jax.tree.map(lambda x: x[s], actors)
            policy = (lambda _, ob: np.asarray(deterministic(seed_actors, ob))) if baseline is None else yardsticks[baseline]
            per_seed.append(host_episodes(eval_env, interface, policy, keys[s], episodes, episode_steps))
        return HostEpisodes(*(np.stack(field) for field in zip(*per_seed)))

    def evaluate(actors, keys, episodes: int) -> dict:
        played = play(actors, keys, episodes)
        return {m: getattr(played, m).mean(axis=1).astype(np.float32) for m in EVAL_METRICS}

    def run_chunk(state: TrainState, chunk_index: int):
        env_keys = [list(jax.random.split(jax.random.fold_in(state.collector[s], chunk_index), e_count))
                    for s in range(s_count)]

        def next_seed(s, e):
            env_keys[s][e], k = jax.random.split(env_keys[s][e])
            return reset_seed(k)

        obs = np.zeros((s_count, e_count, n, o), np.float32)
        for i, env in enumerate(envs):
            s, e = divmod(i, e_count)
            obs[s, e] = interface.obs_array(env.reset(seed=next_seed(s, e))[0])
        t_in_episode = np.zeros((s_count, e_count), np.int64)
        noise = np.zeros((s_count, e_count, n, a), np.float32)
        return_g, return_l = np.zeros((s_count, e_count)), np.zeros((s_count, e_count))
        finished, sum_g, sum_l = np.zeros(s_count), np.zeros(s_count), np.zeros(s_count)
        losses, trained_phases = {}, 0
        for _ in range(plan.chunk_length(chunk_index)):
            acting_randomly = bool(plan.acting_randomly(int(state.segment)))
            fields = {f: np.zeros((plan.segment_steps, s_count, e_count) + shape, np.float32) for f, shape in (
                ("obs", (n, o)), ("actions", (n, a)), ("reward_global", ()), ("reward_local", (n,)),
                ("next_obs", (n, o)), ("terminated", ()))}
            for t in range(plan.segment_steps):
                actions, keys, noise = act(state.learner.actors, obs, state.key, acting_randomly, noise)
                state = state.replace(key=keys)
                actions, noise = np.asarray(actions), np.array(noise)
                fields["obs"][t], fields["actions"][t] = obs, actions
                for i, env in enumerate(envs):
                    s, e = divmod(i, e_count)
                    out = step_env(env, interface, actions[s, e], int(t_in_episode[s, e]), episode_steps)
                    fields["next_obs"][t, s, e] = out.next_obs
                    fields["reward_global"][t, s, e] = out.reward_global
                    fields["reward_local"][t, s, e] = out.reward_local
                    fields["terminated"][t, s, e] = out.terminated
                    return_g[s, e] += out.reward_global
                    return_l[s, e] += out.reward_local.sum()
                    t_in_episode[s, e] += 1
                    obs[s, e] = out.next_obs
                    if out.over:
                        finished[s] += 1
                        sum_g[s] += return_g[s, e]
                        sum_l[s] += return_l[s, e]
                        return_g[s, e] = return_l[s, e] = t_in_episode[s, e] = 0
                        noise[s, e] = 0.0
                        obs[s, e] = interface.obs_array(env.reset(seed=next_seed(s, e))[0])
            # [T, S, E, ...] -> [S, T * E, ...]: time-major within a segment, as the JAX collector stores it.
            flat = {f: np.swapaxes(v, 0, 1).reshape((s_count, -1) + v.shape[3:]) for f, v in fields.items()}
            transitions = Transition(
                obs=flat["obs"], actions=flat["actions"], reward_global=flat["reward_global"],
                reward_local=flat["reward_local"], reward_total=flat["reward_local"], next_obs=flat["next_obs"],
                terminated=flat["terminated"], goal=np.broadcast_to(goal, flat["terminated"].shape + goal.shape),
            )
            state, phase_losses, trained = store_and_train(state, transitions)
            if bool(trained):
                trained_phases += 1
                for k, v in jax.device_get(phase_losses).items():
                    losses[k] = losses.get(k, 0.0) + np.asarray(v)
        eval_keys = [jax.random.fold_in(state.eval_key[s], chunk_index) for s in range(s_count)]
        metrics = evaluate(state.learner.actors, eval_keys, config.evaluation.eval_episodes)
        count = np.maximum(finished, 1)
        metrics.update(train_global_return=sum_g / count, train_local_return=sum_l / count,
                       **{k: v / trained_phases for k, v in losses.items()})
        return state, metrics

    name = config.task.env or str(getattr(envs[0], "metadata", {}).get("name", type(envs[0]).__name__))
    return Trainer(config=config, plan=plan, spec=spec, init=init, run_chunk=run_chunk, evaluate=evaluate,
                   env_label=name.rsplit(":", 1)[-1], host=HostPlay(interface.agents, tuple(yardsticks), play))
