"""`demaddpg demo` (`make demo`): the library's main job in a few minutes on 2 cores.

1. The scripted policies `noop`, `random` and `greedy` on every scenario over the same episodes
   (common keys per scenario): `demo/demo_table.md`, one greedy GIF per scenario.
2. A short live DE-MADDPG (TD3+PER) training run on Shopping Mall with its progress bar, then
   evaluated beside noop, random and greedy on the same episodes.
3. The committed learned guards of a longer run (`results/learned/`: actors and config),
   evaluated beside noop and greedy on the same keys and animated to `demo/learned.gif`.
"""

from __future__ import annotations

import time
from pathlib import Path

import jax
import numpy as np

from demaddpg.envs import make
from demaddpg.envs.heuristics import POLICIES, policy_fn
from demaddpg.envs.rollout import evaluate_policy
from demaddpg.envs.scenarios import SCENARIOS
from demaddpg.envs.render import render
from demaddpg.stats import normal_mean_ci


def policy_table(scenarios: tuple[str, ...], policies: tuple[str, ...], episodes: int, seed: int) -> list[dict]:
    """One row per (scenario, policy): means over `episodes` episodes with fixed keys
    (`fold_in(key(seed), scenario index)`, the same for every policy)."""
    rows = []
    for scenario in scenarios:
        env = make(scenario)
        key = jax.random.fold_in(jax.random.key(seed), SCENARIOS.index(scenario))
        for name in policies:
            stats = jax.tree.map(np.asarray, evaluate_policy(env, policy_fn(name), key, episodes))
            rows.append({
                "scenario": scenario,
                "policy": name,
                "episodes": episodes,
                "residual_threat": normal_mean_ci(stats.residual_threat),
                "unprotected_threat": normal_mean_ci(stats.unprotected_threat),
                "global_return": normal_mean_ci(stats.global_return),
                "local_return": normal_mean_ci(stats.local_return),
                "guards_in_band": normal_mean_ci(stats.guards_in_band),
            })
    return rows


def format_table(rows: list[dict]) -> str:
    """Markdown table of `policy_table` rows (mean ± 95% CI half-width)."""
    lines = [
        "| scenario | policy | residual threat / step | unprotected threat / step | global return | local return | guards in band |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        cells = [f"{r[c][0]:.4f} ± {r[c][1]:.4f}" for c in ("residual_threat", "unprotected_threat")]
        cells += [f"{r[c][0]:.3f} ± {r[c][1]:.3f}" for c in ("global_return", "local_return")]
        cells.append(f"{r['guards_in_band'][0]:.3f}")
        lines.append(f"| {r['scenario']} | {r['policy']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def live_training(out_dir: Path, episodes: int, seed: int) -> dict:
    """A short DE-MADDPG (TD3+PER) run on Shopping Mall, then `evaluate --baselines` of it."""
    from demaddpg.training import train_config, train_run
    from demaddpg.training.evaluation import evaluate_run, format_result

    config = train_config(algo="de_maddpg", td3=True, per=True, scenario="shopping_mall", seeds=1, seed=seed,
                         episodes=episodes, learning_starts=min(10_000, episodes * 25 // 4), eval_every=max(episodes // 4, 8),
                         final_eval_episodes=200, run_root=str(out_dir / "runs"))
    print(f"\nLive training: DE-MADDPG (TD3+PER) on shopping_mall, {episodes} episodes, 1 seed")
    run_dir = train_run(config)
    result = evaluate_run(run_dir, episodes=200, baselines=True)
    print(format_result(result))
    return result


def committed_policy(policy_dir: Path, out_dir: Path, episodes: int, seed: int, gifs: bool) -> list[dict] | None:
    """The committed learned guards beside noop and greedy on the same keys, and their GIF."""
    from demaddpg.training.policy import load_policy

    if not (policy_dir / "actors.msgpack").is_file():
        print(f"\n(no committed policy under {policy_dir}: skipped)")
        return None
    env, learned, config = load_policy(str(policy_dir))
    key = jax.random.fold_in(jax.random.key(seed), 1000)
    rows = []
    for name, policy in (("learned", learned), ("noop", policy_fn("noop")), ("greedy", policy_fn("greedy"))):
        stats = jax.tree.map(np.asarray, evaluate_policy(env, policy, key, episodes))
        rows.append({"scenario": config.scenario_label, "policy": name, "episodes": episodes,
                     **{m: normal_mean_ci(getattr(stats, m))
                        for m in ("residual_threat", "unprotected_threat", "global_return", "local_return",
                                  "guards_in_band")}})
    print(f"\nCommitted learned guards ({policy_dir}: {config.algo_label}, {config.schedule.episodes} episodes, "
          f"schedule {config.schedule.kind}) beside the scripted policies, {episodes} episodes on the same keys:")
    print(format_table(rows))
    if gifs:
        render(policy=config.algo_label, episodes=1, out=out_dir / "learned.gif", seed=seed, env=env,
               policy_function=learned)
    return rows


def demo(
    out_dir: Path = Path("demo"),
    episodes: int = 256,
    seed: int = 0,
    scenarios: tuple[str, ...] = SCENARIOS,
    policies: tuple[str, ...] = tuple(POLICIES),
    gifs: bool = True,
    train_episodes: int = 600,
    learned: Path = Path("results/learned"),
) -> list[dict]:
    """Compare the scripted policies on every scenario and animate the greedy one; train DE-MADDPG
    live for a few minutes; show the committed learned guards beside noop and greedy.

    Args:
        out_dir: Where the table (demo_table.md), the runs and the GIFs go.
        episodes: Episodes per scenario and policy (the same keys for every policy).
        seed: Seed of the episode keys.
        scenarios: Scenarios to run.
        policies: Scripted policies to compare (noop, random, greedy).
        gifs: Write one greedy GIF per scenario (and the learned guards').
        train_episodes: Episodes of the live DE-MADDPG run (0: skip it).
        learned: Directory of the committed policy (actors.msgpack + config.json).
    """
    unknown = [s for s in scenarios if s not in SCENARIOS]
    if unknown:
        raise ValueError(f"unknown scenario(s) {unknown}; valid scenarios: {', '.join(SCENARIOS)}")
    for name in policies:
        policy_fn(name)
    if episodes < 2:
        raise ValueError(f"episodes must be >= 2 (for a confidence interval), got {episodes}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    rows = policy_table(tuple(scenarios), tuple(policies), episodes, seed)
    table = format_table(rows)
    header = (f"Scripted policies, {episodes} episodes per scenario and policy (keys from seed {seed}, shared by "
              "the policies); threats are means per step, returns sums per episode (local: over guards too); "
              "± is the 95% CI half-width.")
    print(header)
    print(table)
    (out_dir / "demo_table.md").write_text(header + "\n\n" + table + "\n")
    if gifs:
        for scenario in scenarios:
            render(scenario=scenario, policy="greedy", episodes=1, out=out_dir / f"{scenario}_greedy.gif", seed=seed)
    if train_episodes > 0:
        live_training(out_dir, train_episodes, seed)
    committed_policy(Path(learned), out_dir, episodes, seed, gifs)
    print(f"demo done in {time.perf_counter() - start:.0f} s; table in {out_dir / 'demo_table.md'}")
    return rows
