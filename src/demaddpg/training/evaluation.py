"""`demaddpg evaluate RUN_DIR`: a run's deterministic policies on held-out keys (SPEC §3), with the
scripted policies on the same episode keys as the yardstick.

Per seed: means over `episodes` of the global return, the local return and the per-step residual
threat T (on the built-in scenarios also the unprotected threat T0: with nothing blocked; T0 − T is
what the guards block by line of sight, while a lower T0 means that the bystanders stand farther
from the VIP, e.g. stopped or kept off by the guards); across seeds: mean ± 95% Student-t
half-width. With `baselines`, noop, random and greedy play the very episodes the learned policy played (same keys, so the same scenes and bystander
draws), and `paired` holds learned − baseline with its 95% CI: over seeds when the run has
several (the per-seed mean differences), else over episodes. A run with `action_repeat` k > 1
or `action_space` goal plays its episodes in its own env while the scripted policies act with
forces every step; both start from the same scenes (with k > 1 the bystanders' later draws use the
step keys differently).
"""

from __future__ import annotations

import json
import os
from functools import partial

import jax
import numpy as np

from demaddpg.envs.heuristics import POLICIES, policy_fn
from demaddpg.envs.rollout import episode_stats
from demaddpg.training import rundir, streams
from demaddpg.training.collectors import EVAL_METRICS, learned_policy
from demaddpg.training.config import OPTIONS, RECORDABLE_OPTIONS, SCENARIOS, TrainConfig, make_env
from demaddpg.training.policy import load_run_actors


def _ci95(values: np.ndarray) -> float | None:
    return rundir.summary_stats(values)["ci95"]


@partial(jax.jit, static_argnums=(0, 1, 4))
def learned_episodes(spec, env, actors, keys, episodes: int):
    """Per-episode stats of every seed's learned policy: [S, E] each."""
    return jax.vmap(lambda a, k: episode_stats(env, learned_policy(spec, a), k, episodes))(actors, keys)


@partial(jax.jit, static_argnums=(0, 1, 3))
def scripted_episodes(env, policy, keys, episodes: int):
    """Per-episode stats of a scripted policy on every seed's keys: [S, E] each."""
    return jax.vmap(lambda k: episode_stats(env, policy, k, episodes))(keys)


BUILT_IN_METRICS = EVAL_METRICS + ("unprotected_threat", "vip_progress")
"""What `evaluate` reports on the built-in scenarios (own envs: EVAL_METRICS); `vip_progress` is no reward: the
share of the VIP's way to its goal it covered, which tells escorting guards from guards that hold it back."""


AGENT_METRIC = "local_return__{agent}"
"""An own env's per-agent metric: agent i's local return Σ_t r_l,i (under `--env-reward infos` its own env reward;
in a mixed game such as simple_adversary, each side's return, which the summed local return mixes)."""


def _metric(per_episode, name: str):
    """[S, E] of `name` from `EpisodeStats` (an attribute) or from `with_agent_returns`' dict."""
    return per_episode[name] if isinstance(per_episode, dict) else getattr(per_episode, name)


def with_agent_returns(per_episode, agents) -> dict:
    """EVAL_METRICS of [S, E] `EpisodeStats`, and each agent's local return as `AGENT_METRIC` (own envs)."""
    out = {m: np.asarray(getattr(per_episode, m)) for m in EVAL_METRICS}
    returns = np.asarray(per_episode.agent_returns)  # [S, E, N]
    out.update({AGENT_METRIC.format(agent=a): returns[..., i] for i, a in enumerate(agents)})
    return out


def policy_summary(per_episode, metrics=BUILT_IN_METRICS) -> dict:
    """{metric: {mean, ci95, per_seed}} from [S, E] per-episode stats (CI over seeds)."""
    return {m: rundir.summary_stats(np.asarray(_metric(per_episode, m)).mean(axis=1)) for m in metrics}


def paired_differences(learned, baseline, metrics=BUILT_IN_METRICS) -> dict:
    """learned − baseline on the same episodes: mean and 95% CI over seeds (S >= 2) or over episodes."""
    out = {}
    for m in metrics:
        diff = np.asarray(_metric(learned, m), np.float64) - np.asarray(_metric(baseline, m), np.float64)  # [S, E]
        over = diff.mean(axis=1) if diff.shape[0] >= 2 else diff[0]
        out[m] = {"mean": float(diff.mean()) if np.all(np.isfinite(diff)) else None, "ci95": _ci95(over)}
    out["ci_over"] = "seeds" if np.asarray(_metric(learned, EVAL_METRICS[0])).shape[0] >= 2 else "episodes"
    return out


def check_episodes_and_seed(episodes: int, seed: int) -> None:
    """ValueError naming `--episodes` or `--seed` where it is not an integer in its range."""
    from demaddpg.validation import EVAL_EPISODES, SEED

    for name, value, rule in (("episodes", episodes, EVAL_EPISODES), ("seed", seed, SEED)):
        if not isinstance(value, int) or isinstance(value, bool) or not rule.test(value):
            raise ValueError(f"--{name} must be an integer {rule.allowed}, got {value!r}")


def eval_file(run_dir: str, scenario: str, episodes: int, seed: int = 0, baselines: bool = False) -> str:
    """Where `evaluate_run` writes: `eval__<scenario>__<episodes>[__seed<S>][__baselines].json` (seed 0 unnamed,
    so the files written before `--seed` was named keep their names)."""
    name = f"eval__{scenario}__{episodes}" + (f"__seed{seed}" if seed else "") + ("__baselines" if baselines else "")
    return os.path.join(run_dir, name + ".json")


def evaluate_run(run_dir: str, episodes: int = 1000, scenario: str | None = None, seed: int = 0,
                 baselines: bool = False) -> dict:
    """Evaluate the final actors of a run or policy directory (and, with `baselines`, noop / random / greedy on
    the same keys) on the test episodes of evaluation seed `seed`; writes `eval_file(...)` there and returns it."""
    check_episodes_and_seed(episodes, seed)
    if scenario is not None and scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; valid scenarios: {', '.join(SCENARIOS)}")
    run = load_run_actors(run_dir)
    trainer, actors, config = run.trainer, run.actors, run.trainer.config
    if config.task.env and scenario is not None:
        raise ValueError("--scenario applies to runs on the built-in scenarios, not to own envs")
    keys = streams.streams(run.seed_keys, streams.TEST, seed)
    target = config if scenario is None else config.replace(scenario=scenario, scenarios="")
    result = {"run_dir": run_dir, "algo": config.algo_label, "variant": config.variant_label, "trained_on": trainer.env_label,
              "scenario": target.scenario_label, "episodes": episodes, "seed": seed,
              "seeds": len(run.seed_indices), "seed_indices": list(run.seed_indices)}
    if config.task.env:
        # An own env, JAX or PettingZoo: the learned policies and (with `baselines`) random and noop on the same keys.
        if trainer.env is None:
            agents, yardsticks = trainer.host.agents, trainer.host.baselines
            play = lambda name: trainer.host.play(actors, keys, episodes, name)
        else:
            from demaddpg.envs.jax_env import own_env_policies

            agents, policies = trainer.env.agents, own_env_policies(trainer.env)
            yardsticks = tuple(policies)
            play = lambda name: learned_episodes(trainer.spec, trainer.env, actors, keys, episodes) if name is None \
                else scripted_episodes(trainer.env, policies[name], keys, episodes)
        metrics = EVAL_METRICS + tuple(AGENT_METRIC.format(agent=a) for a in agents)
        learned = with_agent_returns(play(None), agents)
        result["agents"] = list(agents)
        result["policies"] = {"learned": policy_summary(learned, metrics)}
        if baselines:
            result["paired"] = {}
            for name in yardsticks:
                scripted = with_agent_returns(play(name), agents)
                result["policies"][name] = policy_summary(scripted, metrics)
                result["paired"][name] = paired_differences(learned, scripted, metrics)
    else:
        env = make_env(target)
        learned = learned_episodes(trainer.spec, env, actors, keys, episodes)
        result["policies"] = {"learned": policy_summary(learned)}
        if baselines:
            # The scripted policies act with forces every step whatever the learner's action repeat and space:
            # the yardstick stays the task's.
            scripted_env = make_env(target.replace(action_repeat=1, action_space="force"))
            result["paired"] = {}
            for name in POLICIES:
                scripted = scripted_episodes(scripted_env, policy_fn(name), keys, episodes)
                result["policies"][name] = policy_summary(scripted)
                result["paired"][name] = paired_differences(learned, scripted)
    rundir.atomic_write(eval_file(run_dir, target.scenario_label, episodes, seed, baselines), json.dumps(result, indent=2))
    return result


POOLED_FIELDS = ("algo", "trained_on", "scenario", "episodes", "seed")
"""What the results pooled by `pool_results` must share: one experiment, evaluated alike."""


def check_same_experiment(run_dirs: list[str]) -> None:
    """ValueError naming the options in which the runs differ, beyond how they were run (run seed, number of
    seeds, run root, progress bar, checkpoint interval, final-evaluation size)."""
    neutral = {name: TrainConfig().option(name) for name in ("seed", "seeds", "run_root", "progress") + RECORDABLE_OPTIONS}
    configs = [rundir.read_config(d) for d in run_dirs]
    first = configs[0].replace(**neutral)
    for run_dir, config in zip(run_dirs[1:], configs[1:]):
        other = config.replace(**neutral)
        if other != first:
            differ = [name for name in OPTIONS if first.option(name) != other.option(name)]
            raise ValueError(f"cannot pool {run_dirs[0]} and {run_dir}: they are different experiments "
                             f"(they differ in {', '.join(differ)})")


def pool_results(results: list[dict]) -> dict:
    """One result over every seed of several `evaluate_run` results of the same experiment (run directories of
    one config trained with different run seeds): each policy's per-seed means concatenated, mean ± 95% CI over
    all seeds, and the paired differences from the per-seed differences of the policies' per-seed means (equal to
    the per-seed means of the per-episode differences, the episodes of a seed being the same for every policy)."""
    if len(results) < 2:
        raise ValueError(f"pooling needs at least two results, got {len(results)}")
    results = [{"seed": 0, **r} for r in results]  # files written before `--seed` evaluated on seed 0's keys
    for name in POOLED_FIELDS:
        values = [r[name] for r in results]
        if len(set(map(str, values))) > 1:
            raise ValueError(f"cannot pool runs that differ in {name}: " + ", ".join(
                f"{r['run_dir']}: {r[name]!r}" for r in results))
    policies = [set(r["policies"]) for r in results]
    if any(p != policies[0] for p in policies):
        raise ValueError("cannot pool runs evaluated with different policies (give --baselines to all or none)")
    concat = lambda policy, metric: [v for r in results for v in r["policies"][policy][metric]["per_seed"]]
    pooled = {**{name: results[0][name] for name in POOLED_FIELDS}, **{k: results[0][k] for k in ("variant", "agents") if k in results[0]},
              "run_dir": [r["run_dir"] for r in results],
              "seeds": sum(r["seeds"] for r in results),
              "seed_indices": [r.get("seed_indices", list(range(r["seeds"]))) for r in results]}
    metrics = [m for m in results[0]["policies"]["learned"] if all(m in r["policies"]["learned"] for r in results)]
    pooled["policies"] = {policy: {m: rundir.summary_stats(concat(policy, m)) for m in metrics}
                          for policy in results[0]["policies"]}
    if "paired" in results[0]:
        pooled["paired"] = {}
        for name in results[0]["paired"]:
            diffs = {m: np.asarray(concat("learned", m), np.float64) - np.asarray(concat(name, m), np.float64)
                     for m in metrics}
            pooled["paired"][name] = {m: {"mean": float(d.mean()), "ci95": _ci95(d)} for m, d in diffs.items()}
            pooled["paired"][name]["ci_over"] = "seeds"
    return pooled


def _cell(stats: dict, digits: int) -> str:
    if stats["mean"] is None:
        return "n/a"
    spread = "" if stats["ci95"] is None else f" ± {stats['ci95']:.{digits}f}"
    return f"{stats['mean']:.{digits}f}{spread}"


def format_result(result: dict) -> str:
    """A table: one row per policy, and learned − baseline paired differences."""
    ci = "over seeds" if result["seeds"] >= 2 else "one seed: CI over episodes for paired differences only"
    runs = "" if isinstance(result["run_dir"], str) else f", pooled over {len(result['run_dir'])} runs"
    lines = [f"{result.get('variant', result['algo'])} trained on {result['trained_on']}, evaluated on {result['scenario']} "
             f"({result['episodes']} episodes x {result['seeds']} seeds{runs}; ± 95% CI {ci})"]
    metrics = [m for m in BUILT_IN_METRICS if m in result["policies"]["learned"]]
    digits = lambda m: 4 if m.endswith("threat") else 3
    lines.append(f"  {'policy':10s} " + " ".join(f"{m.replace('_', ' '):>22s}" for m in metrics))
    for name, stats in result["policies"].items():
        lines.append(f"  {name:10s} " + " ".join(f"{_cell(stats[m], digits(m)):>22s}" for m in metrics))
    for name, diff in result.get("paired", {}).items():
        lines.append(f"  {'− ' + name:10s} " + " ".join(f"{_cell(diff[m], digits(m)):>22s}" for m in metrics))
    if result.get("paired"):
        lines.append(f"  (− rows: learned minus that policy on the same episodes, CI over {next(iter(result['paired'].values()))['ci_over']})")
    agents = [a for a in result.get("agents", ()) if AGENT_METRIC.format(agent=a) in result["policies"]["learned"]]
    if agents:
        lines.append("  each agent's local return (Σ_t r_l,i; a mixed game's sides apart)")
        lines.append(f"  {'policy':10s} " + " ".join(f"{a:>22s}" for a in agents))
        rows = [*result["policies"].items(), *(("− " + n, d) for n, d in result.get("paired", {}).items())]
        for name, stats in rows:
            lines.append(f"  {name:10s} " + " ".join(f"{_cell(stats[AGENT_METRIC.format(agent=a)], 3):>22s}" for a in agents))
    return "\n".join(lines)
