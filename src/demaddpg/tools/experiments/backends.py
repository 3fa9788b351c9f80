"""Where units run: each backend yields (unit, `run_unit`'s result) as units finish.

In the driver process (vmapped seeds), in a `ProcessPoolExecutor` of spawned single-threaded
workers (the workers layout), or as one Ray task per unit (`--backend ray`).
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from typing import Iterator

from demaddpg.tools.experiments.units import Layout, Unit, UnitResult, lost_result, run_unit

SINGLE_THREAD_XLA_FLAGS = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
"""XLA_FLAGS of a worker process in the workers layout: one core each, so W workers share W cores without contention."""


def worker_environment(layout: Layout) -> dict[str, str]:
    """Environment of the processes that run units: single-threaded XLA in the workers layout, and the
    driver's own JAX compilation settings (persistent cache, optimisation level), so every worker
    compiles as the driver would and identical programs are compiled once."""
    import jax

    env = {}
    if not layout.vmap_seeds:
        env["XLA_FLAGS"] = " ".join(f for f in (os.environ.get("XLA_FLAGS", ""), SINGLE_THREAD_XLA_FLAGS) if f)
    cache = jax.config.jax_compilation_cache_dir
    if cache:
        env["JAX_COMPILATION_CACHE_DIR"] = os.path.abspath(cache)
        env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = str(jax.config.jax_persistent_cache_min_compile_time_secs)
        env["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = str(jax.config.jax_persistent_cache_min_entry_size_bytes)
    if jax.config.read("jax_disable_most_optimizations"):
        env["JAX_DISABLE_MOST_OPTIMIZATIONS"] = "1"
    return env


@contextmanager
def environment(env: dict[str, str]):
    """`os.environ` with `env` set (inherited by the processes spawned meanwhile), restored after."""
    saved = {name: os.environ.get(name) for name in env}
    os.environ.update(env)
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def in_process(units: list[Unit], max_chunks: int | None) -> Iterator[tuple[Unit, UnitResult]]:
    """The units one after the other in this process (the vmapped-seeds layout)."""
    for unit in units:
        yield unit, run_unit(unit, max_chunks)


def process_pool(units: list[Unit], workers: int, env: dict[str, str],
                  max_chunks: int | None) -> Iterator[tuple[Unit, UnitResult]]:
    """The units in a pool of `workers` spawned processes with `env` set (the workers layout)."""
    # The environment stays set while the pool lives: it spawns its workers as units are submitted,
    # and each must see XLA_FLAGS before it imports jax.
    with environment(env):
        executor = ProcessPoolExecutor(max_workers=min(workers, len(units)),
                                       mp_context=multiprocessing.get_context("spawn"))
        try:
            futures = {executor.submit(run_unit, unit, max_chunks): unit for unit in units}
            for future in as_completed(futures):
                unit = futures[future]
                try:
                    result = future.result()
                except Exception as exc:  # BrokenProcessPool: a worker died (killed, out of memory)
                    result = lost_result(unit, exc, "its worker process died")
                yield unit, result
        except BaseException:  # interrupted (or the driver failed): stop the workers, drop the queued units
            # What Python 3.14's executor.terminate_workers() does; a unit stopped so resumes from its last
            # checkpoint (written atomically) on the next run.
            for process in list(executor._processes.values()):
                process.terminate()
            executor.shutdown(wait=False, cancel_futures=True)
            raise
        executor.shutdown(wait=True)


def ray_tasks(units: list[Unit], env: dict[str, str], address: str | None, cpus_per_unit: float,
              gpus_per_unit: float, max_chunks: int | None) -> Iterator[tuple[Unit, UnitResult]]:
    """One Ray task per unit with `env` set, on the cluster at `address` or a new local instance (ValueError
    without Ray or without a reachable cluster)."""
    try:
        import ray
    except ImportError as error:
        raise ValueError("--backend ray needs Ray: pip install 'demaddpg[ray]'") from error
    started_here = not ray.is_initialized()
    if started_here:
        try:
            ray.init(address=address)  # None: a new local instance (or the cluster in RAY_ADDRESS)
        except (ConnectionError, RuntimeError) as error:
            raise ValueError(f"cannot start or reach Ray at {address or 'a new local instance'}: {error}") from error
    pending = []
    try:
        task = ray.remote(run_unit).options(num_cpus=cpus_per_unit, num_gpus=gpus_per_unit,
                                            runtime_env={"env_vars": env} if env else None)
        refs = {task.remote(unit, max_chunks): unit for unit in units}
        pending = list(refs)
        while pending:
            (ref,), pending = ray.wait(pending, num_returns=1)
            try:
                result = ray.get(ref)
            except Exception as exc:  # the task's worker or node died
                result = lost_result(refs[ref], exc, "its Ray task died")
            yield refs[ref], result
    finally:
        for ref in pending:
            ray.cancel(ref)
        if started_here:
            ray.shutdown()


__all__ = ["SINGLE_THREAD_XLA_FLAGS", "in_process", "process_pool", "ray_tasks", "worker_environment"]
