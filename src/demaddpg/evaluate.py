"""`demaddpg evaluate RUN_DIR`: deterministic policies of a finished run on held-out keys (SPEC §3).

Per seed: mean over `episodes` of the global return, the local return and the per-step residual
threat; across seeds: mean ± 95% Student-t confidence half-width. Also on a scenario other than
the one trained (`--scenario`: every scenario shares the observation layout).
"""

from __future__ import annotations

import dataclasses
import json
import os

import jax

from demaddpg.config import SCENARIOS, resolve
from demaddpg.train import Trainer, atomic_write, load_learner, read_config, summary_stats

TEST_STREAM = 4
"""Key stream of `evaluate`: disjoint from training, periodic and final evaluation keys."""


def evaluate_run(run_dir: str, episodes: int = 1000, scenario: str | None = None, seed: int = 0) -> dict:
    """Evaluate the final parameters of `run_dir`; writes `eval__<scenario>__<episodes>.json` there."""
    config = read_config(run_dir)
    if scenario is not None and scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; valid scenarios: {', '.join(SCENARIOS)}")
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    params = os.path.join(run_dir, "params.msgpack")
    if not os.path.isfile(params):
        raise ValueError(f"{run_dir} has no final parameters yet (an interrupted run?); "
                         f"finish it with `demaddpg train --resume {run_dir}`")
    learner = load_learner(params, config)
    target = config if scenario is None else dataclasses.replace(config, scenario=scenario, scenarios="")
    trainer = Trainer(resolve(target))
    seed_keys = trainer.seed_keys(jax.random.key(config.seed))
    keys = jax.vmap(lambda k: jax.random.fold_in(jax.random.fold_in(k, TEST_STREAM), seed))(seed_keys)
    per_seed = trainer.evaluate(learner.actors, keys, episodes)
    result = {
        "run_dir": run_dir, "algo": config.algo_label, "trained_on": config.scenario_label,
        "scenario": target.scenario_label, "episodes": episodes, "seeds": config.seeds,
        **{k: summary_stats(v) for k, v in jax.device_get(per_seed).items()},
    }
    name = f"eval__{target.scenario_label}__{episodes}.json"
    atomic_write(os.path.join(run_dir, name), json.dumps(result, indent=2))
    return result


def format_result(result: dict) -> str:
    lines = [f"{result['algo']} trained on {result['trained_on']}, evaluated on {result['scenario']} "
             f"({result['episodes']} episodes x {result['seeds']} seeds; ± 95% CI over seeds)"]
    for name in ("global_return", "local_return", "residual_threat"):
        stats = result[name]
        spread = "(one seed: no CI)" if stats["ci95"] is None else f"± {stats['ci95']:.4f}"
        lines.append(f"  {name:16s} {stats['mean']:9.4f} {spread}")
    return "\n".join(lines)
