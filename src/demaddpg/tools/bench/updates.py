"""Throughput of the learners: update phases/s per variant, and prioritised-replay back ends.

`demaddpg bench updates`: one training phase (SPEC §2 schedule, E = 1) on a filled buffer at
the given batch size, timed after compilation (best of `repeats` timings of `phases` phases).
Beside phases/s it prints the phase's matmul FLOP rate as a fraction of this machine's own rate
for one jitted 2048 x 2048 float32 matmul measured in the same run, so the figure means the same
on any machine. A phase's FLOPs are its matrix products' (2·M·N·K each) counted on its jaxpr,
scan bodies times their length; XLA's cost analysis counts a loop body only once. `demaddpg bench replay`: PER sample + priority
update inside `lax.scan`, Flashbax's prioritised flat buffer against `demaddpg.algos.sumtree`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from jax.extend import core as jax_core

from demaddpg.algos import algorithm
from demaddpg.algos.replay import Transition, sample_uniform
from demaddpg.algos.sumtree import sumtree_init, sumtree_sample, sumtree_set
from demaddpg.training.collectors import make_replay
from demaddpg.training.config import make_env, resolve, variant_config
from demaddpg.training.schedule import algo_spec, make_plan

VARIANTS = ("ddpg", "maddpg", "matd3", "de_maddpg", "de_maddpg+td3", "de_maddpg+per", "de_maddpg+td3+per")


@dataclass(frozen=True)
class UpdatesBench:
    """Update phases per second of every variant (after compilation)."""

    batch_size: int = 2048
    """Minibatch size."""
    phases: int = 10
    """Timed phases per variant."""
    variants: str = ",".join(VARIANTS)
    """Comma-separated variants (algo[+td3][+per][+uvfa])."""
    scenario: str = "shopping_mall"
    """Scenario giving the observation and agent sizes."""
    capacity: int = 100_000
    """Filled buffer slots sampled from."""
    repeats: int = 3
    """Timings of `phases` phases per variant; the best is reported (this machine's runs vary)."""
    breakdown: bool = False
    """Also time a DE-MADDPG phase's parts alone on a fixed minibatch: where the phase's time goes."""
    global_critic: str = "mlp"
    """DE-MADDPG variants: their global critic (mlp, entity, los; `train --global-critic`)."""
    actor_features: str = "none"
    """DE-MADDPG variants: what their actors read besides the observation (none, los; `train --actor-features`)."""


@dataclass(frozen=True)
class ReplayBench:
    """Prioritised sample + priority update: Flashbax vs the project's sum-tree."""

    batch_size: int = 2048
    """Minibatch size."""
    log2_capacity: int = 20
    """Buffer holds 2**log2_capacity filled slots."""
    iterations: int = 20
    """Sample + update rounds inside one lax.scan."""


def random_transitions(key, size: int, n: int, o: int, a: int, g: int) -> Transition:
    k = jax.random.split(key, 5)
    return Transition(
        obs=jax.random.normal(k[0], (size, n, o)), actions=jax.random.uniform(k[1], (size, n, a), minval=-1, maxval=1),
        reward_global=-jax.random.uniform(k[2], (size,)), reward_local=-jnp.round(jax.random.uniform(k[3], (size, n))),
        reward_total=-jax.random.uniform(k[2], (size, n)), next_obs=jax.random.normal(k[4], (size, n, o)),
        terminated=jnp.zeros((size,)), goal=jnp.zeros((size, g)).at[:, 1].set(1.0),
    )


def _dot_flops(eqn) -> float:
    (lhs_contract, _), (lhs_batch, _) = eqn.params["dimension_numbers"]
    lhs, rhs = (v.aval.shape for v in eqn.invars)
    out = eqn.outvars[0].aval.shape
    contracted = math.prod(lhs[d] for d in lhs_contract)
    return 2.0 * math.prod(out) * contracted


def matmul_flops(jaxpr) -> float:
    """FLOPs of every `dot_general` of a (closed) jaxpr: scan bodies count `length` times, a cond its
    dearest branch, other sub-jaxprs (jit, custom derivatives) once; while loops (whose trip count a
    jaxpr does not hold) count once, and raise if their body multiplies matrices."""
    jaxpr = getattr(jaxpr, "jaxpr", jaxpr)
    total = 0.0
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        if name == "dot_general":
            total += _dot_flops(eqn)
        elif name == "scan":
            total += eqn.params["length"] * matmul_flops(eqn.params["jaxpr"])
        elif name == "cond":
            total += max(matmul_flops(branch) for branch in eqn.params["branches"])
        elif name == "while":
            if matmul_flops(eqn.params["body_jaxpr"]):
                raise ValueError("a while loop multiplies matrices: its trip count is unknown to the FLOP count")
        else:
            total += sum(matmul_flops(sub) for sub in jax_core.jaxprs_in_params(eqn.params))
    return total


def matmul_rate(size: int = 2048, repeats: int = 5) -> float:
    """FLOP/s of one jitted size x size float32 matmul on this machine (best of `repeats` runs of 10)."""
    x = jax.random.normal(jax.random.key(0), (size, size), jnp.float32)
    product = jax.jit(lambda a: a @ a)
    jax.block_until_ready(product(x))
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(10):
            y = product(x)
        jax.block_until_ready(y)
        best = min(best, (time.perf_counter() - start) / 10)
    return 2.0 * size**3 / best


def bench_updates(args: UpdatesBench) -> tuple[list[dict], list[dict]]:
    """(one row per variant, one row per timed part of a DE-MADDPG phase with `breakdown`)."""
    machine_rate = matmul_rate()
    rows, parts = [], []
    for variant in args.variants.split(","):
        networks = ({"global_critic": args.global_critic, "actor_features": args.actor_features}
                    if variant.startswith("de_maddpg") else {})
        config = resolve(variant_config(variant, **networks).replace(scenario=args.scenario,
                                             batch_size=args.batch_size, num_envs=1,
                                             episodes=args.capacity // 25 + 1, learning_starts=args.batch_size))
        env = make_env(config)
        plan = make_plan(config, env.max_steps)
        spec = algo_spec(config, plan, env.num_agents, env.obs_dim, env.action_dim, env.goal_dim)
        algo, replay = algorithm(config.algorithm.algo), make_replay(config, spec, args.capacity)
        data = random_transitions(jax.random.key(0), args.capacity, env.num_agents, env.obs_dim, env.action_dim, env.goal_dim)
        buffer = replay.add(replay.init(jax.tree.map(lambda x: x[0], data)), data)
        learner = jax.jit(lambda k: algo.init(spec, k))(jax.random.key(1))
        phase = jax.jit(lambda l, b, k: algo.train_phase(spec, replay, l, b, k, jnp.float32(0.4)), donate_argnums=(0, 1))
        flops = matmul_flops(jax.make_jaxpr(phase)(learner, buffer, jax.random.key(2)))
        start = time.perf_counter()
        learner, buffer, _ = jax.block_until_ready(phase(learner, buffer, jax.random.key(2)))
        compile_s = time.perf_counter() - start
        seconds = np.inf
        for repeat in range(args.repeats):
            start = time.perf_counter()
            for i in range(args.phases):
                learner, buffer, _ = phase(learner, buffer, jax.random.key(3 + repeat * args.phases + i))
            jax.block_until_ready(learner)
            seconds = min(seconds, (time.perf_counter() - start) / args.phases)
        if args.breakdown and config.algorithm.algo == "de_maddpg":
            parts.extend(de_maddpg_parts(variant, spec, replay, learner, buffer, machine_rate, args.repeats))
        rows.append({"variant": variant, "phases_per_s": 1.0 / seconds, "ms_per_phase": 1e3 * seconds,
                     "gflop_per_phase": flops / 1e9, "gflop_per_s": flops / seconds / 1e9,
                     "of_matmul_rate": flops / seconds / machine_rate, "matmul_gflop_per_s": machine_rate / 1e9,
                     "critic_steps": spec.critic_steps, "actor_steps": spec.actor_steps, "compile_s": compile_s})
    return rows, parts


def _best_seconds(fn, args: tuple, repeats: int, calls: int = 20) -> float:
    jax.block_until_ready(fn(*args))
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            out = fn(*args)
        jax.block_until_ready(out)
        best = min(best, (time.perf_counter() - start) / calls)
    return best


def de_maddpg_parts(variant: str, spec, replay, learner, buffer, machine_rate: float, repeats: int) -> list[dict]:
    """One row per part of a DE-MADDPG phase, each jitted alone: ms per call, calls per phase, share."""
    from demaddpg.algos import de_maddpg

    sample = replay.sample(buffer, jax.random.key(0), jnp.float32(0.4))
    parts = {
        "sample (global critic)": (jax.jit(lambda b, k: replay.sample(b, k, jnp.float32(0.4))),
                                   (buffer, jax.random.key(1)), spec.critic_steps),
        "global critic step": (jax.jit(lambda l, b, w, k: de_maddpg.global_critic_step(spec, l, b, w, k)),
                               (learner, sample.batch, sample.weights, jax.random.key(2)), spec.critic_steps),
        "priority update": (jax.jit(replay.update_priorities, donate_argnums=0),
                            None, spec.critic_steps),
        "sample (uniform)": (jax.jit(lambda b, k: sample_uniform(b, k, spec.batch_size)),
                             (buffer, jax.random.key(3)), spec.actor_steps),
        "local critic + actor step": (jax.jit(lambda l, b: de_maddpg.local_and_actor_step(spec, l, b)),
                                      (learner, sample.batch), spec.actor_steps),
    }
    rows = []
    for name, (fn, fn_args, calls) in parts.items():
        if fn_args is None:  # donated: time on a private copy so `buffer` stays valid
            state = jax.tree.map(jnp.copy, buffer)
            jax.block_until_ready(state := fn(state, sample.slots, sample.weights))
            start = time.perf_counter()
            for _ in range(20):
                state = fn(state, sample.slots, sample.weights)
            jax.block_until_ready(state)
            seconds = (time.perf_counter() - start) / 20
            flops = 0.0
        else:
            seconds = _best_seconds(fn, fn_args, repeats)
            flops = matmul_flops(jax.make_jaxpr(fn)(*fn_args))
        rows.append({"variant": variant, "part": name, "calls_per_phase": calls, "ms_per_call": 1e3 * seconds,
                     "ms_per_phase": 1e3 * seconds * calls, "gflop_per_s": flops / seconds / 1e9,
                     "of_matmul_rate": flops / seconds / machine_rate})
    return rows


def _time_scan(fn, state, iterations: int) -> float:
    run = jax.jit(lambda s, k: jax.lax.scan(fn, s, jax.random.split(k, iterations))[0])
    jax.block_until_ready(run(state, jax.random.key(0)))
    start = time.perf_counter()
    jax.block_until_ready(run(state, jax.random.key(1)))
    return (time.perf_counter() - start) / iterations


def bench_replay(args: ReplayBench) -> list[dict]:
    import flashbax as fbx

    capacity, size = 1 << args.log2_capacity, args.batch_size
    item = {"x": jnp.zeros((), jnp.float32)}
    rows = []

    lanes = capacity // 4  # Flashbax needs max_length // add_batch_size > 2: fill in 4 adds

    def fill(buffer):
        state = buffer.init(item)
        for part in range(4):
            state = buffer.add(state, {"x": jnp.arange(part * lanes, (part + 1) * lanes, dtype=jnp.float32)})
        return state

    uniform = fbx.make_flat_buffer(max_length=capacity, min_length=size, sample_batch_size=size, add_batch_size=lanes)
    state = fill(uniform)

    def uniform_step(state, key):
        return state, uniform.sample(state, key).experience

    rows.append({"backend": "flashbax flat (uniform)", "ms": 1e3 * _time_scan(uniform_step, state, args.iterations)})

    prioritised = fbx.make_prioritised_flat_buffer(max_length=capacity, min_length=size, sample_batch_size=size,
                                                   add_batch_size=lanes, priority_exponent=0.6)
    state = fill(prioritised)

    def flashbax_step(state, key):
        sample = prioritised.sample(state, key)
        new = jnp.abs(sample.experience.first["x"]) * 1e-6 + 1e-6
        return prioritised.set_priorities(state, sample.indices, new), None

    rows.append({"backend": "flashbax prioritised flat", "ms": 1e3 * _time_scan(flashbax_step, state, args.iterations)})

    tree = sumtree_set(sumtree_init(capacity), jnp.arange(capacity), jnp.ones((capacity,)))

    def own_step(tree, key):
        slots = sumtree_sample(tree, key, size)
        return sumtree_set(tree, slots, (slots.astype(jnp.float32) * 1e-6 + 1e-6) ** 0.6), None

    rows.append({"backend": "demaddpg sum-tree", "ms": 1e3 * _time_scan(own_step, tree, args.iterations)})
    return rows


def print_table(rows: list[dict]) -> None:
    keys = list(rows[0])
    fmt = lambda v: f"{v:.3f}" if isinstance(v, float) else str(v)
    widths = [max(len(k), *(len(fmt(r[k])) for r in rows)) for k in keys]
    print("  ".join(k.ljust(w) for k, w in zip(keys, widths)))
    for r in rows:
        print("  ".join(fmt(r[k]).ljust(w) for k, w in zip(keys, widths)))
    np.set_printoptions()
