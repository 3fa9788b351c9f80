"""`demaddpg demo` (`make demo`): the scripted policies on every scenario, and one greedy GIF each.

Compares `noop`, `random` and `greedy` over the same episodes (common keys per scenario) and
writes the table to `demo/demo_table.md`, the animations to `demo/<scenario>_greedy.gif`.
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

T_975 = 1.959964
"""Normal 97.5% quantile: with hundreds of episodes Student's t is indistinguishable from it."""


def mean_ci(values: np.ndarray) -> tuple[float, float]:
    """Mean and half-width of its 95% confidence interval over episodes."""
    values = np.asarray(values, np.float64)
    half = T_975 * values.std(ddof=1) / np.sqrt(len(values)) if len(values) > 1 else float("nan")
    return float(values.mean()), float(half)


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
                "residual_threat": mean_ci(stats.residual_threat),
                "unprotected_threat": mean_ci(stats.unprotected_threat),
                "global_return": mean_ci(stats.global_return),
                "local_return": mean_ci(stats.local_return),
                "guards_in_band": mean_ci(stats.guards_in_band),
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


def demo(
    out_dir: Path = Path("demo"),
    episodes: int = 256,
    seed: int = 0,
    scenarios: tuple[str, ...] = SCENARIOS,
    policies: tuple[str, ...] = tuple(POLICIES),
    gifs: bool = True,
) -> list[dict]:
    """Compare the scripted policies on every scenario and animate the greedy one.

    Args:
        out_dir: Where the table (demo_table.md) and the GIFs go.
        episodes: Episodes per scenario and policy (the same keys for every policy).
        seed: Seed of the episode keys.
        scenarios: Scenarios to run.
        policies: Scripted policies to compare (noop, random, greedy).
        gifs: Write one greedy GIF per scenario.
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
    print(f"demo done in {time.perf_counter() - start:.0f} s; table in {out_dir / 'demo_table.md'}")
    return rows
