"""Environment throughput, `demaddpg bench env` (the learners' benchmarks are in `bench.updates`).

Times a jitted `lax.scan` rollout of E parallel environments (auto-reset, uniform random
actions drawn inside the scan) per scenario, compile time measured and printed apart, and the
PettingZoo single-environment host loop.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from demaddpg.envs import make
from demaddpg.envs.core import Env
from demaddpg.envs.scenarios import SCENARIOS


@functools.partial(jax.jit, static_argnums=(0, 2, 3))
def scan_rollout(env: Env, key: jax.Array, num_envs: int, steps: int) -> jax.Array:
    """Run `steps` auto-reset steps of `num_envs` parallel envs with uniform random actions;
    returns the number of episodes finished (`num_envs · steps // max_steps` for 25-step
    episodes), which also keeps the whole rollout live for the compiler."""
    key_reset, key_steps = jax.random.split(key)
    _, state = jax.vmap(env.reset)(jax.random.split(key_reset, num_envs))

    def one_step(state, step_key):
        key_act, key_env = jax.random.split(step_key)
        actions = jax.random.uniform(key_act, (num_envs, env.num_agents, env.action_dim), minval=-1.0, maxval=1.0)
        _, state, _, done, _ = jax.vmap(env.step_autoreset)(jax.random.split(key_env, num_envs), state, actions)
        return state, jnp.sum(done.episode_over, dtype=jnp.int32)

    _, finished = jax.lax.scan(one_step, state, jax.random.split(key_steps, steps))
    return jnp.sum(finished)


def time_scan(env: Env, num_envs: int, steps: int, repeats: int, seed: int = 0) -> dict:
    """`{"compile_s", "run_s", "steps_per_s", "episodes"}` of `scan_rollout`: compile (first
    call) timed apart, then the best of `repeats` timed calls."""
    key = jax.random.key(seed)
    start = time.perf_counter()
    episodes = int(scan_rollout(env, key, num_envs, steps).block_until_ready())
    compile_s = time.perf_counter() - start
    best = np.inf
    for r in range(repeats):
        start = time.perf_counter()
        scan_rollout(env, jax.random.fold_in(key, r + 1), num_envs, steps).block_until_ready()
        best = min(best, time.perf_counter() - start)
    return {"compile_s": compile_s, "run_s": best, "steps_per_s": num_envs * steps / best, "episodes": episodes}


def time_pettingzoo(scenario: str, steps: int, seed: int = 0) -> dict:
    """`{"compile_s", "run_s", "steps_per_s"}` of the PettingZoo single-env host loop with
    sampled actions; the first episode (compiling reset and step) is timed apart."""
    from demaddpg.envs.pettingzoo_env import parallel_env

    env = parallel_env(scenario)
    for agent in env.possible_agents:
        env.action_space(agent).seed(seed)

    def run(num_steps: int, episode_seed: int | None) -> None:
        env.reset(seed=episode_seed)
        for _ in range(num_steps):
            if not env.agents:
                env.reset()
            env.step({a: env.action_space(a).sample() for a in env.agents})

    start = time.perf_counter()
    run(env.env.max_steps, seed)
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    run(steps, None)
    run_s = time.perf_counter() - start
    env.close()
    return {"compile_s": compile_s, "run_s": run_s, "steps_per_s": steps / run_s}


@dataclass(frozen=True)
class EnvBench:
    """Environment steps per second: jitted scan rollouts of E envs and the PettingZoo loop."""

    scenarios: tuple[str, ...] = SCENARIOS
    """Scenarios to time."""
    num_envs: tuple[int, ...] = (1, 64, 1024)
    """Numbers E of parallel environments."""
    steps: int = 250
    """Scan length (steps of every env per timed call)."""
    repeats: int = 3
    """Timed calls per setting; the best counts."""
    pettingzoo_steps: int = 500
    """Steps of the PettingZoo single-env loop (0 skips it)."""
    seed: int = 0
    """Key of the rollouts."""


def run_env_bench(config: EnvBench) -> list[dict]:
    """`bench_env` with the fields of `config`."""
    return bench_env(**dataclasses.asdict(config))


def bench_env(
    scenarios: tuple[str, ...] = SCENARIOS,
    num_envs: tuple[int, ...] = (1, 64, 1024),
    steps: int = 250,
    repeats: int = 3,
    pettingzoo_steps: int = 500,
    seed: int = 0,
) -> list[dict]:
    """Environment steps per second, per scenario: jitted `lax.scan` rollouts of E parallel envs
    (compile time apart) and the PettingZoo single-env loop; prints a Markdown table.

    Args:
        scenarios: Scenarios to time.
        num_envs: Numbers E of parallel environments.
        steps: Scan length (steps of every env per timed call).
        repeats: Timed calls per setting; the best counts.
        pettingzoo_steps: Steps of the PettingZoo loop (0 skips it).
        seed: Key of the rollouts.
    """
    unknown = [s for s in scenarios if s not in SCENARIOS]
    if unknown:
        raise ValueError(f"unknown scenario(s) {unknown}; valid scenarios: {', '.join(SCENARIOS)}")
    if min(num_envs, default=1) < 1 or steps < 1 or repeats < 1 or pettingzoo_steps < 0:
        raise ValueError("num_envs, steps and repeats must be >= 1 and pettingzoo_steps >= 0, got "
                         f"num_envs={num_envs}, steps={steps}, repeats={repeats}, pettingzoo_steps={pettingzoo_steps}")
    print(f"jax {jax.__version__} on {jax.devices()[0].platform} ({len(jax.devices())} device(s)); "
          f"scan of {steps} steps per call, best of {repeats}")
    header = "| scenario | loop | E | compile s | env-steps/s |"
    print(header)
    print("|---|---|---:|---:|---:|")
    rows = []
    for scenario in scenarios:
        env = make(scenario)
        for e in num_envs:
            row = {"scenario": scenario, "loop": "jax scan", "num_envs": e, **time_scan(env, e, steps, repeats, seed)}
            rows.append(row)
            print(f"| {scenario} | jax scan | {e} | {row['compile_s']:.2f} | {row['steps_per_s']:,.0f} |", flush=True)
        if pettingzoo_steps:
            row = {"scenario": scenario, "loop": "pettingzoo", "num_envs": 1, **time_pettingzoo(scenario, pettingzoo_steps, seed)}
            rows.append(row)
            print(f"| {scenario} | pettingzoo | 1 | {row['compile_s']:.2f} | {row['steps_per_s']:,.0f} |", flush=True)
    return rows
