"""`demaddpg ablate RUN --agent K [K ...] --features A:B`: does a learned policy use part of its agents' observations?

The run's deterministic policies play the held-out episodes of `demaddpg evaluate` (the TEST key stream of
evaluation seed `seed`) twice: intact, and with features `[A, B)` of the observation of each agent K named ablated
before every action of every agent's actor (the critics play no part at evaluation). Two ablations:

- `zero`: the features are 0.
- `donor`: the features are those agent K observes at the same step of another episode, the *donor*, which the
  same policy plays in lockstep from its own reset (`donor_key`); the donor's features are realistic values that
  carry nothing about this episode. On MPE speaker-listener, `--agent 1 --features 8:11` hands the listener the
  message of another episode's speaker, i.e. a target drawn independently of its own (the same one a third of
  the time).

The paired difference intact − ablated over the same episodes (CI over seeds, or over episodes for one seed) is
what the features are worth to the policy: about 0 when it ignores them. Scripted yardsticks (random and noop on
own JAX envs, noop on the built-in scenes) play the same episodes. Writes
`ablation__agent<K>[-<K'>...]__<A>-<B>__<episodes>[__seed<S>].json` into the run directory. On the built-in
scenes, `--agent 0 1 2 3 --features 8:28` is every guard's view of the 5 bystanders nearest the VIP (SPEC §1.4).

Shape legend: S seeds, E episodes, N agents, O (padded) observation size.
"""

from __future__ import annotations

import json
import os
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from demaddpg.envs.heuristics import policy_fn
from demaddpg.training import rundir, streams
from demaddpg.training.collectors import EVAL_METRICS, learned_policy
from demaddpg.training.config import make_env
from demaddpg.training.evaluation import (check_episodes_and_seed, learned_episodes, paired_differences, policy_summary,
                                         scripted_episodes)
from demaddpg.training.policy import load_run_actors

MODES = ("zero", "donor")
METRICS = ("global_return", "local_return")
CHANGES = ("feature_shift", "action_shift")
DONOR_SALT = 7919
"""The donor of the episode with key k resets and steps from `fold_in(k, DONOR_SALT)`."""


def donor_key(episode_key: jax.Array) -> jax.Array:
    """The key of the donor episode played beside the episode of `episode_key`."""
    return jax.random.fold_in(episode_key, DONOR_SALT)


def feature_mask(num_agents: int, obs_dim: int, agents: tuple[int, ...], start: int, stop: int) -> jax.Array:
    """[N, O] True at features [start, stop) of the observations of `agents`."""
    rows = np.isin(np.arange(num_agents), agents)[:, None]
    cols = (np.arange(obs_dim)[None] >= start) & (np.arange(obs_dim)[None] < stop)
    return jnp.asarray(rows & cols)


class AblatedStats(NamedTuple):
    """Per-episode results of an ablated policy ([E], or [S, E] over seeds), its returns named as `EpisodeStats`'."""

    global_return: jax.Array
    local_return: jax.Array
    feature_shift: jax.Array
    """Mean over steps of the largest change the ablation made to a feature (0: they already held those values;
    for a one-hot message, the share of steps at which it changed)."""
    action_shift: jax.Array
    """Mean over steps of the largest change it made to an action entry, against the intact observation in the
    same state (for discrete agents, the share of steps at which some choice changed)."""


def ablated_returns(env, policy, key: jax.Array, mask: jax.Array, mode: str) -> AblatedStats:
    """One episode of `policy` whose observations are ablated at `mask` [N, O]. The episode draws its keys as
    `rollout.episode` does, so with an all-False mask it is the very episode `evaluate` plays; steps after a
    termination are not counted."""
    if mode not in MODES:
        raise ValueError(f"unknown ablation {mode!r}; valid: {', '.join(MODES)}")
    key_reset, key_steps = jax.random.split(key)
    donor_reset, donor_steps = jax.random.split(donor_key(key))

    def one_step(carry, keys):
        obs, state, donor_obs, donor_state = carry
        (key_act, key_env), (donor_act, donor_env) = jax.random.split(keys[0]), jax.random.split(keys[1])
        ablated = jnp.where(mask, jnp.zeros_like(obs) if mode == "zero" else donor_obs, obs)
        actions = policy(key_act, env, state, ablated)
        changed = (jnp.max(jnp.abs(ablated - obs)), jnp.max(jnp.abs(actions - policy(key_act, env, state, obs))))
        obs, state, reward, done, _ = env.step(key_env, state, actions)
        # the donor is played intact and never ends early: its features must exist at every step
        donor_obs, donor_state, _, _, _ = env.step(donor_env, donor_state, policy(donor_act, env, donor_state, donor_obs))
        return (obs, state, donor_obs, donor_state), (reward.global_, reward.local, done.terminated) + changed

    steps = jnp.stack([jax.random.split(key_steps, env.max_steps), jax.random.split(donor_steps, env.max_steps)], 1)
    start = (*env.reset(key_reset), *env.reset(donor_reset))
    _, (global_, local, terminated, features, actions) = jax.lax.scan(one_step, start, steps)
    alive = ((jnp.cumsum(terminated) - terminated) == 0).astype(jnp.float32)
    return AblatedStats(jnp.sum(alive * global_), jnp.sum(alive[:, None] * local),
                        jnp.sum(alive * features) / jnp.sum(alive), jnp.sum(alive * actions) / jnp.sum(alive))


@partial(jax.jit, static_argnums=(0, 1, 4, 5))
def _ablated_episodes(spec, env, actors, keys, episodes: int, mode: str, mask):
    def one_seed(a, k):
        return jax.vmap(lambda e: ablated_returns(env, learned_policy(spec, a), e, mask, mode))(
            jax.random.split(k, episodes))

    return jax.vmap(one_seed)(actors, keys)


def parse_features(text: str) -> tuple[int, int]:
    """'A:B' -> (A, B): features A to B − 1 (ValueError naming the form)."""
    parts = text.split(":")
    if len(parts) != 2 or not all(p.strip().lstrip("-").isdigit() for p in parts):
        raise ValueError(f"--features must be START:STOP (features START to STOP − 1), got {text!r}")
    return int(parts[0]), int(parts[1])


def ablation_file(run_dir: str, agents: tuple[int, ...], start: int, stop: int, episodes: int, seed: int) -> str:
    name = f"ablation__agent{'-'.join(map(str, agents))}__{start}-{stop}__{episodes}" + (f"__seed{seed}" if seed else "")
    return os.path.join(run_dir, name + ".json")


def _env_and_yardsticks(trainer, config):
    """(the env the run's policies play, {name: scripted Policy} on the same episodes)."""
    if config.task.env:
        if trainer.env is None:
            raise ValueError(f"ablate needs an env that runs in JAX; {config.task.env} is a PettingZoo env, "
                             "stepped from Python")
        from demaddpg.envs.jax_env import own_env_policies

        return trainer.env, own_env_policies(trainer.env)
    if config.task.action_repeat != 1 or config.task.action_space != "force":  # noop acts with forces every step
        return make_env(config), {}
    return make_env(config), {"noop": policy_fn("noop")}


def ablate_run(run_dir: str, agents: tuple[int, ...], features: tuple[int, int], episodes: int = 1000, seed: int = 0,
               modes: tuple[str, ...] = MODES) -> dict:
    """The run's policies intact and with `features` of `agents`' observations ablated in each of `modes`, on the
    held-out episodes of evaluation seed `seed`; writes `ablation_file(...)` and returns it."""
    check_episodes_and_seed(episodes, seed)
    unknown = [m for m in modes if m not in MODES]
    if unknown or not modes:
        raise ValueError(f"unknown ablation {', '.join(unknown) or '(none given)'}; valid: {', '.join(MODES)}")
    run = load_run_actors(run_dir)
    trainer, config = run.trainer, run.trainer.config
    env, yardsticks = _env_and_yardsticks(trainer, config)
    names = tuple(getattr(env, "agents", ())) or tuple(f"guard_{i}" for i in range(env.num_agents))  # PettingZoo's names
    bad = [a for a in agents if not (isinstance(a, int) and 0 <= a < env.num_agents)]
    if bad or not agents or len(set(agents)) < len(agents):
        raise ValueError(f"--agent must be distinct agents in [0, {env.num_agents}) ({', '.join(names)}), "
                         f"got {' '.join(map(str, agents)) or 'none'}")
    agents = tuple(sorted(agents))
    size = min(getattr(env, "obs_sizes", (env.obs_dim,) * env.num_agents)[a] for a in agents)
    observers = ", ".join(names[a] for a in agents)
    start, stop = features
    if not 0 <= start < stop <= size:
        raise ValueError(f"--features must satisfy 0 <= START < STOP <= {size} ({observers} observe{'s' * (len(agents) == 1)} "
                         f"{size} features{' at least' * (len(agents) > 1)}), got {start}:{stop}")
    keys = streams.streams(run.seed_keys, streams.TEST, seed)
    mask = feature_mask(env.num_agents, env.obs_dim, agents, start, stop)
    intact = learned_episodes(trainer.spec, env, run.actors, keys, episodes)
    result = {"run_dir": run_dir, "algo": config.algo_label, "variant": config.variant_label, "trained_on": trainer.env_label, "agents": list(agents),
              "agent_names": [names[a] for a in agents], "features": [start, stop], "episodes": episodes, "seed": seed,
              "seeds": len(run.seed_indices), "seed_indices": list(run.seed_indices),
              "policies": {"learned": policy_summary(intact, METRICS)}, "worth": {}, "changed": {}}
    for mode in modes:
        ablated = _ablated_episodes(trainer.spec, env, run.actors, keys, episodes, mode, mask)
        result["policies"][f"learned, {mode}"] = policy_summary(ablated, METRICS)
        result["changed"][mode] = policy_summary(ablated, CHANGES)
        result["worth"][mode] = paired_differences(intact, ablated, METRICS)
    for name, policy in yardsticks.items():
        result["policies"][name] = policy_summary(scripted_episodes(env, policy, keys, episodes), METRICS)
    rundir.atomic_write(ablation_file(run_dir, agents, start, stop, episodes, seed), json.dumps(result, indent=2))
    return result


POOLED_FIELDS = ("algo", "trained_on", "agents", "features", "episodes", "seed")
"""What the ablations pooled by `pool_ablations` must share: one experiment, ablated alike."""


def pool_ablations(results: list[dict]) -> dict:
    """One result over every seed of several `ablate_run` results of one experiment (as `evaluate`'s pooling):
    per-seed values concatenated, mean ± 95% CI over all seeds, the worth of the features from the per-seed
    differences intact − ablated."""
    if len(results) < 2:
        raise ValueError(f"pooling needs at least two results, got {len(results)}")
    for name in POOLED_FIELDS:
        if len({str(r[name]) for r in results}) > 1:
            raise ValueError(f"cannot pool ablations that differ in {name}: " + ", ".join(
                f"{r['run_dir']}: {r[name]!r}" for r in results))
    if any(set(r["policies"]) != set(results[0]["policies"]) for r in results):
        raise ValueError("cannot pool ablations with different modes or yardsticks")
    concat = lambda *path: np.asarray([v for r in results for v in _at(r, path)["per_seed"]], np.float64)
    pooled = {**{name: results[0][name] for name in POOLED_FIELDS + ("agent_names", "variant") if name in results[0]},
              "run_dir": [r["run_dir"] for r in results], "seeds": sum(r["seeds"] for r in results),
              "seed_indices": [r["seed_indices"] for r in results],
              "policies": {p: {m: rundir.summary_stats(concat("policies", p, m)) for m in METRICS}
                           for p in results[0]["policies"]},
              "worth": {}, "changed": {}}
    for mode in results[0]["worth"]:
        diffs = {m: concat("policies", "learned", m) - concat("policies", f"learned, {mode}", m) for m in METRICS}
        pooled["worth"][mode] = {**{m: {"mean": float(d.mean()), "ci95": rundir.summary_stats(d)["ci95"]}
                                    for m, d in diffs.items()}, "ci_over": "seeds"}
        pooled["changed"][mode] = {m: rundir.summary_stats(concat("changed", mode, m)) for m in CHANGES}
    return pooled


def _at(tree: dict, path: tuple[str, ...]) -> dict:
    for key in path:
        tree = tree[key]
    return tree


def _cell(stats: dict) -> str:
    if stats["mean"] is None:
        return "n/a"
    return f"{round(stats['mean'], 3) or 0.0:.3f}" + ("" if stats["ci95"] is None else f" ± {stats['ci95']:.3f}")


def format_ablation(result: dict) -> str:
    start, stop = result["features"]
    lines = [f"{result.get('variant', result['algo'])} on {result['trained_on']}: features {start}:{stop} of {', '.join(result['agent_names'])}'s "
             f"observation{'s' * (len(result['agent_names']) > 1)} ablated ({result['episodes']} episodes x {result['seeds']} seeds; ± 95% CI over "
             f"{'seeds' if result['seeds'] >= 2 else 'episodes'})",
             f"  {'policy':<22}{'global return':>24}{'local return':>24}"]
    for name, stats in result["policies"].items():
        lines.append(f"  {name:<22}" + "".join(f"{_cell(stats[m]):>24}" for m in METRICS))
    for mode, worth in result["worth"].items():
        lines.append(f"  {'intact − ' + mode:<22}" + "".join(f"{_cell(worth[m]):>24}" for m in METRICS))
    for mode, changed in result["changed"].items():
        lines.append(f"  {mode}: the largest change per step, mean over steps: of a feature {_shift(changed['feature_shift'])}"
                     f", of an action entry {_shift(changed['action_shift'])} (a one-hot that changes counts 1)")
    return "\n".join(lines)


def _shift(stats: dict) -> str:
    return f"{stats['mean']:.3g}" + ("" if stats["ci95"] is None else f" ± {stats['ci95']:.2g}")


__all__ = ["MODES", "ablate_run", "ablated_returns", "donor_key", "feature_mask", "format_ablation", "parse_features"]
