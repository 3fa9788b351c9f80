"""`demaddpg sweep`: a preset's grid of training runs, restart-safe, on local processes or on a Ray cluster.

A sweep is a list of units of work, each an ordinary run directory with a fixed path, trained by
the one function `run_unit(unit) -> UnitResult` whatever the backend: in the driver process, in
a `concurrent.futures.ProcessPoolExecutor` of spawned workers (`--backend local`), or as one Ray
task per unit (`--backend ray`). How a cell's seeds become units is the layout:

- workers (`--workers W`): one unit per seed (`seed=k`, `seeds=1`), W single-threaded worker
  processes (XLA's CPU thread pools off), one per core;
- vmapped seeds (`--vmap-seeds`): one unit per cell, its S seeds vmapped in one process (`seeds=S`).

The sweep directory DIR holds:

    sweep.json                 the plan: preset, options, and every unit (id, run directory, config)
    status.json                the driver's record of each unit's last attempt (done, stopped or
                               failed with its error and traceback tail), written atomically
    started/<unit>.json        written by run_unit as it starts (host, pid, time)
    started/<unit>.lock        held (flock) by the process training the unit: never two at once,
                               and how --status tells running units
    cells/<scenario>/<variant>/seed<k>   (workers layout) or .../vmap<S> (vmapped seeds): run directories

A rerun with the same options skips finished units and resumes interrupted ones from their
checkpoints (`training.loop.train_in`); an error in one unit is recorded and the others go on.
On a Ray cluster DIR must be on a filesystem every node sees at the same path.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import multiprocessing
import os
import signal
import socket
import threading
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Annotated, Iterator, Literal

import tyro

from demaddpg.envs import SCENARIOS
from demaddpg.tools.sweep_presets import PRESETS, SweepPreset
from demaddpg.training import rundir
from demaddpg.training.config import TrainConfig

SINGLE_THREAD_XLA_FLAGS = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
"""XLA_FLAGS of a worker process in the workers layout: one core each, so W workers share W cores without contention."""
PLAN, STATUS, STARTED, CELLS = "sweep.json", "status.json", "started", "cells"
UNIT_STATES = ("done", "running", "failed", "interrupted", "pending")
TRACEBACK_TAIL = 3000
"""Characters of a failed unit's traceback kept in status.json (its end, where the error is)."""


@dataclass(frozen=True)
class Layout:
    """How the seeds of a cell are spread over processes."""

    vmap_seeds: bool
    """True: one unit per cell, its seeds vmapped in one process; False: one unit per seed, in single-threaded workers."""
    workers: int | None = None
    """Worker processes of the local backend in the workers layout; None: os.cpu_count()."""

    @property
    def name(self) -> str:
        return "vmap-seeds" if self.vmap_seeds else "workers"

    def worker_count(self) -> int:
        return self.workers if self.workers is not None else (os.cpu_count() or 1)


DEFAULT_CPU_LAYOUT = Layout(vmap_seeds=False, workers=None)
"""The layout on CPU: one single-threaded worker per core, each training its own seeds (pending the lead's
`bench train` measurement of workers against vmapped seeds)."""
GPU_LAYOUT = Layout(vmap_seeds=True)
"""The layout on an accelerator: a cell's seeds vmapped in one process."""


def default_layout() -> Layout:
    """`DEFAULT_CPU_LAYOUT` when JAX's default backend is the CPU, else `GPU_LAYOUT`."""
    import jax

    return DEFAULT_CPU_LAYOUT if jax.default_backend() == "cpu" else GPU_LAYOUT


@dataclass(frozen=True)
class Unit:
    """One unit of work: a run directory to train (and, for multi-scenario cells, evaluate per scenario)."""

    id: str
    """`<scenario>/<variant>/seed<k>` or `<scenario>/<variant>/vmap<S>`; also its path below DIR/cells."""
    scenario: str
    """The cell's scenario label (`a+b+c` for a scenario mix)."""
    variant: str
    """The cell's variant name."""
    config: TrainConfig
    """What the run directory trains (its seed and number of seeds included)."""
    run_dir: str
    """Absolute path of the run directory."""
    sweep_dir: str
    """Absolute path of the sweep directory."""
    eval_scenarios: tuple[str, ...] = ()
    """Scenarios the finished run is evaluated on one by one (`evaluate_run`); empty: final_eval.json says it all."""
    eval_episodes: int = 0
    """Episodes per seed of each of those evaluations."""


@dataclass(frozen=True)
class UnitResult:
    """What `run_unit` reports: picklable, so the same from a worker process or a Ray task."""

    id: str
    state: Literal["done", "stopped", "failed"]
    """done: trained and evaluated; stopped: checkpointed after `max_chunks`; failed: raised (see error)."""
    start_episode: int
    """Episodes already trained when the unit started (from a checkpoint; 0 for a fresh start)."""
    end_episode: int
    """Episodes trained when it returned."""
    started: float
    """Unix time it started (the same as in its started/ marker)."""
    wall_s: float
    host: str
    pid: int
    xla_flags: str
    """XLA_FLAGS of the process that ran it (the workers layout's single-threaded flags, or the driver's)."""
    error: str | None = None
    """`ExceptionType: message` of a failed unit."""
    traceback: str | None = None
    """The end of a failed unit's traceback."""


def eval_path(run_dir: str, scenario: str, episodes: int) -> str:
    """The file `evaluate_run(run_dir, episodes, scenario=scenario)` writes."""
    return os.path.join(run_dir, f"eval__{scenario}__{episodes}.json")


def unit_done(unit: Unit) -> bool:
    """Trained to the end (final_eval.json) and evaluated on each of its evaluation scenarios."""
    return rundir.is_finished(unit.run_dir) and all(
        os.path.isfile(eval_path(unit.run_dir, s, unit.eval_episodes)) for s in unit.eval_scenarios)


def episodes_done(run_dir: str) -> int:
    """Episodes trained so far according to the run's metrics.csv (0 without one)."""
    path = os.path.join(run_dir, "metrics.csv")
    if not os.path.isfile(path):
        return 0
    with open(path) as f:
        return max((int(row["episode"]) for row in csv.DictReader(f)), default=0)


def marker_path(sweep_dir: str, unit_id: str) -> str:
    """DIR/started/<unit>.json: who started the unit's last attempt, and when."""
    return os.path.join(sweep_dir, STARTED, unit_id.replace("/", "__") + ".json")


def lock_path(sweep_dir: str, unit_id: str) -> str:
    """DIR/started/<unit>.lock: held (flock) by the process training the unit, released when it ends or dies."""
    return os.path.join(sweep_dir, STARTED, unit_id.replace("/", "__") + ".lock")


class UnitBusy(RuntimeError):
    """Another process holds the unit's lock: it is training that very run directory."""


@contextmanager
def unit_lock(unit: Unit, attempts: int = 20):
    """Hold the unit's lock for the duration (UnitBusy if another live process holds it), so that a unit is
    never trained by two processes at once, e.g. a rerun while the workers of a killed driver still run.
    Tries for about a second, so that `--status`'s momentary probe never makes a starting unit fail."""
    import fcntl

    os.makedirs(os.path.join(unit.sweep_dir, STARTED), exist_ok=True)
    fd = os.open(lock_path(unit.sweep_dir, unit.id), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        for attempt in range(attempts):
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if attempt == attempts - 1:
                    holder = _read_json(marker_path(unit.sweep_dir, unit.id)) or {}
                    raise UnitBusy(f"{unit.id} is being trained by another process (pid {holder.get('pid', '?')} on "
                                   f"{holder.get('host', '?')}); wait for it or stop it, then rerun") from None
                time.sleep(0.05)
        yield
    finally:
        os.close(fd)  # releases the lock


def unit_running(unit: Unit) -> bool:
    """Whether a live process holds the unit's lock now."""
    import fcntl

    path = lock_path(unit.sweep_dir, unit.id)
    if not os.path.isfile(path):
        return False
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)


def run_unit(unit: Unit, max_chunks: int | None = None) -> UnitResult:
    """Train `unit` in its run directory (from scratch, or resumed from its checkpoint), then evaluate it on
    each of its evaluation scenarios. Every backend runs units through this function. An exception is
    returned as a failed result, so one unit's error never stops a pool or a Ray worker."""
    from demaddpg.training.evaluation import evaluate_run
    from demaddpg.training.loop import train_in

    started, host, pid = time.time(), socket.gethostname(), os.getpid()
    start_episode = episodes_done(unit.run_dir)
    error = tail = None
    try:
        with unit_lock(unit):
            rundir.atomic_write(marker_path(unit.sweep_dir, unit.id),
                                json.dumps({"id": unit.id, "started": started, "host": host, "pid": pid}))
            if not rundir.is_finished(unit.run_dir):
                train_in(unit.config, unit.run_dir, max_chunks=max_chunks)
            if rundir.is_finished(unit.run_dir):
                for scenario in unit.eval_scenarios:
                    if not os.path.isfile(eval_path(unit.run_dir, scenario, unit.eval_episodes)):
                        evaluate_run(unit.run_dir, episodes=unit.eval_episodes, scenario=scenario)
        state = "done" if unit_done(unit) else "stopped"
    except Exception as exc:  # recorded in status.json; the sweep goes on with the other units
        state, error, tail = "failed", f"{type(exc).__name__}: {exc}", traceback.format_exc()[-TRACEBACK_TAIL:]
    return UnitResult(unit.id, state, start_episode, episodes_done(unit.run_dir), started, time.time() - started,
                      host, pid, os.environ.get("XLA_FLAGS", ""), error, tail)


def _lost_result(unit: Unit, exc: BaseException, what: str) -> UnitResult:
    """The failed result of a unit whose process died (the backend raised instead of returning)."""
    marker = _read_json(marker_path(unit.sweep_dir, unit.id)) or {}
    return UnitResult(unit.id, "failed", 0, episodes_done(unit.run_dir), marker.get("started", time.time()), 0.0,
                      marker.get("host", "?"), marker.get("pid", -1), "",
                      f"{what}: {type(exc).__name__}: {exc} (rerun the sweep to resume it from its checkpoint)",
                      "".join(traceback.format_exception(exc))[-TRACEBACK_TAIL:])


# ----------------------------------------------------------------------------------------------
# The plan


def get_preset(preset: SweepPreset | str) -> SweepPreset:
    if isinstance(preset, SweepPreset):
        return preset
    if preset not in PRESETS:
        raise ValueError(f"unknown sweep preset {preset!r}; valid presets: {', '.join(PRESETS)}")
    return PRESETS[preset]


def check_request(preset: SweepPreset, episodes: int | None, seeds: int | None, scenarios: tuple[str, ...],
                  variants: tuple[str, ...], layout: Layout, max_chunks: int | None) -> None:
    """ValueError, naming the valid choices, for options no unit could run with."""
    for name in scenarios:
        if name not in SCENARIOS:
            raise ValueError(f"unknown scenario {name!r}; valid scenarios: {', '.join(SCENARIOS)}")
    names = [v.name for v in preset.variants]
    for name in variants:
        if name not in names:
            raise ValueError(f"preset {preset.name!r} has no variant {name!r}; its variants: {', '.join(names)}")
    for label, value in (("episodes", episodes), ("seeds", seeds), ("workers", layout.workers),
                         ("max_chunks", max_chunks)):
        if value is not None and value < 1:
            raise ValueError(f"{label} must be >= 1, got {value}")


def plan_units(preset: SweepPreset, out: str, layout: Layout, seeds: int | None = None, episodes: int | None = None,
               scenarios: tuple[str, ...] = (), variants: tuple[str, ...] = ()) -> list[Unit]:
    """The sweep's units, cell by cell (scenario-major, variants in the preset's order), seeds within a cell."""
    seeds = preset.seeds if seeds is None else seeds
    if episodes is not None:
        preset = dataclasses.replace(preset, episodes=episodes)
    sweep_dir = os.path.abspath(out)
    units = []
    for scenario in preset.cell_scenarios(tuple(scenarios)):
        for variant in preset.variants:
            if variants and variant.name not in variants:
                continue
            config = preset.cell_config(scenario, variant)
            evals = tuple(scenario.split("+")) if preset.multi_scenario else ()
            groups = ([(f"vmap{seeds}", {"seed": 0, "seeds": seeds})] if layout.vmap_seeds
                      else [(f"seed{k}", {"seed": k, "seeds": 1}) for k in range(seeds)])
            for group, seeding in groups:
                unit_id = f"{scenario}/{variant.name}/{group}"
                units.append(Unit(unit_id, scenario, variant.name, dataclasses.replace(config, **seeding),
                                  os.path.join(sweep_dir, CELLS, scenario, variant.name, group), sweep_dir, evals,
                                  config.final_eval_episodes if evals else 0))
    return units


def command_of(preset: SweepPreset, out: str, layout: Layout, episodes: int | None, seeds: int | None,
               scenarios: tuple[str, ...], variants: tuple[str, ...]) -> str:
    """The command line that reruns (finishes) this sweep."""
    parts = ["demaddpg sweep", f"--preset {preset.name}", f"--out {out}"]
    for flag, value in (("--episodes", episodes), ("--seeds", seeds)):
        if value is not None:
            parts.append(f"{flag} {value}")
    for flag, names in (("--scenarios", scenarios), ("--variants", variants)):
        if names:
            parts.append(f"{flag} {' '.join(names)}")
    parts.append("--vmap-seeds" if layout.vmap_seeds else f"--workers {layout.worker_count()}")
    return " ".join(parts)


def _unit_json(unit: Unit) -> dict:
    return {"id": unit.id, "scenario": unit.scenario, "variant": unit.variant,
            "path": os.path.relpath(unit.run_dir, unit.sweep_dir), "config": dataclasses.asdict(unit.config),
            "eval_scenarios": list(unit.eval_scenarios), "eval_episodes": unit.eval_episodes}


def _read_json(path: str) -> dict | None:
    if not os.path.isfile(path):
        return None
    with open(path) as f:
        return json.load(f)


def write_or_check_plan(out: str, preset: SweepPreset, layout: Layout, units: list[Unit], command: str) -> None:
    """Write DIR/sweep.json, or check that the one there plans exactly these units (ValueError if not)."""
    plan = {"preset": preset.name, "description": preset.description, "layout": layout.name, "command": command,
            "units": [_unit_json(u) for u in units]}
    if not os.path.isfile(os.path.join(out, PLAN)):
        os.makedirs(out, exist_ok=True)
        rundir.atomic_write(os.path.join(out, PLAN), json.dumps(plan, indent=2))
        return
    # Compared as parsed configs, as train_in compares a run's: an option added to TrainConfig since the
    # sweep began reads back as its default.
    saved, saved_units = load_units(out)
    if saved_units != units:
        raise ValueError(f"{out} holds another sweep (preset {saved['preset']!r}, {len(saved['units'])} units, "
                         f"{saved['layout']} layout); finish it with `{saved['command']}` or choose another --out")


def load_units(out: str) -> tuple[dict, list[Unit]]:
    """(sweep.json, its units) of the sweep directory `out` (ValueError if it is not one)."""
    plan = _read_json(os.path.join(out, PLAN))
    if plan is None:
        raise ValueError(f"{out} is not a sweep directory: it has no {PLAN}")
    sweep_dir = os.path.abspath(out)
    units = [Unit(u["id"], u["scenario"], u["variant"], rundir.config_from_json(json.dumps(u["config"])),
                  os.path.join(sweep_dir, u["path"]), sweep_dir, tuple(u["eval_scenarios"]), u["eval_episodes"])
             for u in plan["units"]]
    return plan, units


def cell_run_dirs(out: str) -> dict[tuple[str, str], list[str]]:
    """{(scenario, variant): the cell's run directories} of a sweep (one per seed in the workers layout,
    one with every seed vmapped otherwise): what a report pools over seeds."""
    cells: dict[tuple[str, str], list[str]] = {}
    for unit in load_units(out)[1]:
        cells.setdefault((unit.scenario, unit.variant), []).append(unit.run_dir)
    return cells


# ----------------------------------------------------------------------------------------------
# Backends: each yields (unit, run_unit's result) as units finish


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
def _environment(env: dict[str, str]):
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


def _in_process(units: list[Unit], max_chunks: int | None) -> Iterator[tuple[Unit, UnitResult]]:
    for unit in units:
        yield unit, run_unit(unit, max_chunks)


def _process_pool(units: list[Unit], workers: int, env: dict[str, str],
                  max_chunks: int | None) -> Iterator[tuple[Unit, UnitResult]]:
    # The environment stays set while the pool lives: it spawns its workers as units are submitted,
    # and each must see XLA_FLAGS before it imports jax.
    with _environment(env):
        executor = ProcessPoolExecutor(max_workers=min(workers, len(units)),
                                       mp_context=multiprocessing.get_context("spawn"))
        try:
            futures = {executor.submit(run_unit, unit, max_chunks): unit for unit in units}
            for future in as_completed(futures):
                unit = futures[future]
                try:
                    result = future.result()
                except Exception as exc:  # BrokenProcessPool: a worker died (killed, out of memory)
                    result = _lost_result(unit, exc, "its worker process died")
                yield unit, result
        except BaseException:  # interrupted (or the driver failed): stop the workers, drop the queued units
            # What Python 3.14's executor.terminate_workers() does; a unit stopped so resumes from its last
            # checkpoint (written atomically) on the next run.
            for process in list(executor._processes.values()):
                process.terminate()
            executor.shutdown(wait=False, cancel_futures=True)
            raise
        executor.shutdown(wait=True)


def _ray(units: list[Unit], env: dict[str, str], address: str | None, cpus_per_unit: float, gpus_per_unit: float,
         max_chunks: int | None) -> Iterator[tuple[Unit, UnitResult]]:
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
                result = _lost_result(refs[ref], exc, "its Ray task died")
            yield refs[ref], result
    finally:
        for ref in pending:
            ray.cancel(ref)
        if started_here:
            ray.shutdown()


# ----------------------------------------------------------------------------------------------
# The driver


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class StatusFile:
    """DIR/status.json: the driver's record of the sweep; only the driver writes it, atomically."""

    def __init__(self, out: str):
        self.path = os.path.join(out, STATUS)
        self.data = _read_json(self.path) or {"units": {}}

    def save(self) -> None:
        self.data["updated"] = time.time()
        rundir.atomic_write(self.path, json.dumps(self.data, indent=2))

    def begin(self) -> None:
        """Take the sweep over as its driver (ValueError while another driver on this host runs it)."""
        driver = self.data.get("driver")
        if self.driver_alive() and driver["host"] == socket.gethostname() and driver["pid"] != os.getpid():
            raise ValueError(f"another sweep driver (pid {driver['pid']}) is running this sweep; wait for it or stop it")
        self.data.update(active=True, driver={"host": socket.gethostname(), "pid": os.getpid(), "started": time.time()})
        self.save()

    def end(self) -> None:
        self.data["active"] = False
        self.save()

    def record(self, result: UnitResult) -> None:
        entry = self.data["units"].setdefault(result.id, {"attempts": 0})
        entry.update(dataclasses.asdict(result), attempts=entry["attempts"] + 1, finished=time.time())
        self.save()

    def driver_alive(self) -> bool:
        driver = self.data.get("driver")
        if not self.data.get("active") or driver is None:
            return False
        return driver["host"] != socket.gethostname() or _pid_alive(driver["pid"])


@dataclass
class SweepSummary:
    """What one `run_sweep` call did."""

    units: list[Unit]
    results: dict[str, UnitResult]
    """Unit id -> result, for the units run by this call."""
    skipped: list[str]
    """Units already done before this call (not run again)."""

    def ids(self, state: str) -> list[str]:
        return [uid for uid, r in self.results.items() if r.state == state]

    @property
    def failed(self) -> list[str]:
        return self.ids("failed")


def run_sweep(preset: SweepPreset | str, out: str, *, episodes: int | None = None, seeds: int | None = None,
              scenarios: tuple[str, ...] = (), variants: tuple[str, ...] = (), backend: str = "local",
              address: str | None = None, layout: Layout | None = None, cpus_per_unit: float = 1.0,
              gpus_per_unit: float = 0.0, max_chunks: int | None = None, progress: bool = True) -> SweepSummary:
    """Run (or finish) the sweep of `preset` in `out`: every unit not done yet, each through `run_unit`.

    `episodes`, `seeds`, `scenarios` and `variants` narrow or change the preset's grid; `layout`
    (default `default_layout()`) spreads seeds over units; `backend` is `local` (in this process
    for vmapped seeds, else a pool of `layout.workers` spawned processes) or `ray` (one task per
    unit, `cpus_per_unit` / `gpus_per_unit` each, on the cluster at `address` or a new local one);
    `max_chunks` stops every unit after that many chunks (a checkpoint the next call resumes from).
    """
    from tqdm import tqdm

    preset = get_preset(preset)
    layout = default_layout() if layout is None else layout
    if backend not in ("local", "ray"):
        raise ValueError(f"unknown backend {backend!r}; valid backends: local, ray")
    if address is not None and backend != "ray":
        raise ValueError("--address is the address of a Ray cluster: it needs --backend ray")
    check_request(preset, episodes, seeds, tuple(scenarios), tuple(variants), layout, max_chunks)
    units = plan_units(preset, out, layout, seeds, episodes, tuple(scenarios), tuple(variants))
    write_or_check_plan(out, preset, layout, units,
                        command_of(preset, out, layout, episodes, seeds, tuple(scenarios), tuple(variants)))
    todo = [u for u in units if not unit_done(u)]
    summary = SweepSummary(units, {}, [u.id for u in units if u not in todo])
    where = f"Ray ({address or 'local instance'})" if backend == "ray" else (
        "this process" if layout.vmap_seeds else f"{min(layout.worker_count(), max(len(todo), 1))} worker processes")
    print(f"sweep {preset.name}: {len(units)} units ({layout.name} layout), {len(summary.skipped)} already done, "
          f"{len(todo)} to run in {where}", flush=True)
    status = StatusFile(out)
    status.begin()
    results: Iterator[tuple[Unit, UnitResult]] = iter(())
    bar = tqdm(total=len(units), initial=len(summary.skipped), unit="unit", desc=f"sweep {preset.name}",
               disable=not progress)
    try:
        if todo and backend == "ray":
            results = _ray(todo, worker_environment(layout), address, cpus_per_unit, gpus_per_unit, max_chunks)
        elif todo and layout.vmap_seeds:
            results = _in_process(todo, max_chunks)
        elif todo:
            results = _process_pool(todo, layout.worker_count(), worker_environment(layout), max_chunks)
        for unit, result in results:
            if result.state == "done" and not unit_done(unit):
                result = dataclasses.replace(
                    result, state="failed",
                    error=f"finished on {result.host}, but {unit.run_dir} is not complete here: the sweep directory "
                          "must be on a filesystem every Ray node sees at the same path")
            summary.results[unit.id] = result
            status.record(result)
            bar.update(1)
            note = f": {result.error}" if result.error else ""
            tqdm.write(f"{result.state:8s} {unit.id} (episodes {result.start_episode} -> {result.end_episode}, "
                       f"{result.wall_s:.1f} s){note}")
    finally:
        if hasattr(results, "close"):
            results.close()  # stops the backend now, not when the generator is collected
        bar.close()
        status.end()
    return summary


# ----------------------------------------------------------------------------------------------
# --status and --list


@dataclass(frozen=True)
class UnitStatus:
    unit: Unit
    state: str
    """One of UNIT_STATES."""
    episodes: int
    """Episodes trained so far."""
    total_episodes: int | None
    """Episodes of the whole run (from its resolved config.json; None before it started)."""
    record: dict | None
    """Its entry in status.json (its last attempt), if any."""


def sweep_status(out: str) -> tuple[dict, list[UnitStatus]]:
    """(sweep.json, the state of every unit): done, running (a live process holds its lock), failed (its last
    attempt raised), interrupted (partly trained) or pending."""
    plan, units = load_units(out)
    status = StatusFile(out)
    out_list = []
    for unit in units:
        record = status.data["units"].get(unit.id)
        episodes = episodes_done(unit.run_dir)
        if unit_done(unit):
            state = "done"
        elif unit_running(unit):
            state = "running"
        elif record is not None and record.get("state") == "failed":
            state = "failed"
        elif episodes > 0:
            state = "interrupted"
        else:
            state = "pending"
        saved = _read_json(os.path.join(unit.run_dir, rundir.CONFIG))
        out_list.append(UnitStatus(unit, state, episodes, saved["episodes"] if saved else unit.config.episodes, record))
    return plan, out_list


def format_status(out: str) -> str:
    """`demaddpg sweep --status DIR`: a bar over cells, one line per unit, the errors, and the rerun command."""
    from tqdm import tqdm

    plan, statuses = sweep_status(out)
    cells: dict[tuple[str, str], list[str]] = {}
    for s in statuses:
        cells.setdefault((s.unit.scenario, s.unit.variant), []).append(s.state)
    cells_done = sum(all(state == "done" for state in states) for states in cells.values())
    width = max([len(s.unit.id) for s in statuses] + [4])
    lines = [f"sweep {plan['preset']!r} in {out}: {len(cells)} cells, {len(statuses)} units ({plan['layout']} layout)",
             tqdm.format_meter(cells_done, len(cells), 0, ncols=72, prefix="cells done",
                               bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt}"),
             f"  {'unit':{width}s}  {'state':11s} {'episodes':>13s} {'attempts':>8s} {'wall s':>8s}"]
    for s in statuses:
        total = "?" if s.total_episodes is None else str(s.total_episodes)
        attempts = s.record["attempts"] if s.record else 0
        wall = s.record.get("wall_s") if s.record and s.state != "running" else None
        wall = "" if wall is None else f"{wall:.1f}"
        lines.append(f"  {s.unit.id:{width}s}  {s.state:11s} {f'{s.episodes}/{total}':>13s} {attempts:>8d} {wall:>8s}")
    counts = {state: sum(s.state == state for s in statuses) for state in UNIT_STATES}
    lines.append("  " + ", ".join(f"{state} {n}" for state, n in counts.items()))
    for s in statuses:
        if s.state == "failed":
            lines.append(f"  failed {s.unit.id}: {s.record['error']} (traceback in {os.path.join(out, STATUS)})")
    if counts["done"] < len(statuses):
        lines.append(f"  to finish or resume: {plan['command']}")
    return "\n".join(lines)


def format_presets() -> str:
    """`demaddpg sweep --list`: every preset with its grid."""
    lines = []
    for preset in PRESETS.values():
        cells = len(preset.cell_scenarios()) * len(preset.variants)
        episodes = preset.episodes if preset.episodes is not None else preset.base.episodes
        if episodes is None:
            pie = not preset.multi_scenario and "pie_in_the_face" in preset.scenarios
            episodes = "20 000" + (" (10 000 on pie_in_the_face)" if pie else "")
        mix = "trained on all at once, evaluated on each" if preset.multi_scenario else "one cell each"
        lines += [f"{preset.name}: {preset.description}",
                  f"  variants:  {', '.join(v.name for v in preset.variants)}",
                  f"  scenarios: {', '.join(preset.scenarios)} ({mix})",
                  f"  {cells} cells x {preset.seeds} seeds, episodes: {episodes}", ""]
    return "\n".join(lines).rstrip()


# ----------------------------------------------------------------------------------------------
# The command line


@dataclass(frozen=True)
class SweepOptions:
    """`demaddpg sweep`: run a preset's grid (--preset, --out), list the presets (--list), or show a sweep (--status)."""

    preset: str | None = None
    """Named preset to run (see --list)."""
    out: str | None = None
    """Sweep directory: sweep.json, status.json and cells/<scenario>/<variant>/<seeds>/ run directories."""
    list_presets: Annotated[bool, tyro.conf.arg(name="list")] = False
    """List the presets and exit."""
    status: str | None = None
    """Show the state of the sweep in this directory (done / running / failed / interrupted / pending per unit) and exit."""
    episodes: int | None = None
    """Training episodes per seed of every cell (default: the preset's)."""
    seeds: int | None = None
    """Seeds per cell (default: the preset's)."""
    scenarios: tuple[str, ...] = ()
    """Scenarios instead of the preset's (for a multi-scenario preset: the mix trained on and evaluated on)."""
    variants: tuple[str, ...] = ()
    """Only these variants of the preset (e.g. de_maddpg+td3+per maddpg)."""
    backend: Literal["local", "ray"] = "local"
    """local: processes on this machine; ray: one Ray task per unit (needs demaddpg[ray])."""
    address: str | None = None
    """Address of the Ray cluster (`ray start --head` prints it); default: a new local Ray instance."""
    workers: int | None = None
    """Layout: one unit per seed, in this many single-threaded worker processes (local backend); default on CPU, with one per core."""
    vmap_seeds: bool = False
    """Layout: one unit per cell with its seeds vmapped in one process; default on GPU."""
    cpus_per_unit: float = 1.0
    """Ray: CPUs reserved per unit (raise it with --vmap-seeds on CPU nodes, whose XLA uses every core)."""
    gpus_per_unit: float = 0.0
    """Ray: GPUs reserved per unit (e.g. 1 with --vmap-seeds on GPU nodes)."""
    max_chunks: int | None = None
    """Stop every unit after this many chunks in this invocation (a checkpoint the next run resumes from)."""
    progress: bool = True
    """Show a progress bar over units."""

    def layout(self) -> Layout | None:
        if self.workers is not None and self.vmap_seeds:
            raise ValueError("--workers and --vmap-seeds are two layouts: give one of them")
        if self.vmap_seeds:
            return Layout(vmap_seeds=True)
        return None if self.workers is None else Layout(vmap_seeds=False, workers=self.workers)


def _interrupt(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def sweep_main(options: SweepOptions) -> int:
    """The `sweep` subcommand: prints what it did; returns the exit status (1 if a unit failed). ValueError on bad input."""
    modes = [options.list_presets, options.status is not None, options.preset is not None]
    if sum(modes) != 1:
        raise ValueError("give one of --list, --status DIR, or --preset NAME --out DIR")
    if options.list_presets:
        print(format_presets())
        return 0
    if options.status is not None:
        print(format_status(options.status))
        return 0
    get_preset(options.preset)
    if options.out is None:
        raise ValueError("--preset needs --out DIR, the sweep directory")
    # SIGTERM (a scheduler's or `kill`'s) unwinds like Ctrl-C: the workers are stopped and status.json closed.
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _interrupt) if in_main_thread else None
    try:
        summary = run_sweep(options.preset, options.out, episodes=options.episodes, seeds=options.seeds,
                            scenarios=options.scenarios, variants=options.variants, backend=options.backend,
                            address=options.address, layout=options.layout(), cpus_per_unit=options.cpus_per_unit,
                            gpus_per_unit=options.gpus_per_unit, max_chunks=options.max_chunks,
                            progress=options.progress)
    except KeyboardInterrupt:
        print(f"interrupted; `demaddpg sweep --status {options.out}` shows where it stopped, and the same command "
              "resumes it")
        return 130
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, previous)
    print(f"{len(summary.ids('done'))} done, {len(summary.ids('stopped'))} stopped after --max-chunks, "
          f"{len(summary.failed)} failed, {len(summary.skipped)} already done (skipped); "
          f"`demaddpg sweep --status {options.out}` shows every unit")
    return 1 if summary.failed else 0


__all__ = ["DEFAULT_CPU_LAYOUT", "GPU_LAYOUT", "Layout", "SweepOptions", "SweepSummary", "Unit", "UnitResult",
           "cell_run_dirs", "default_layout", "format_presets", "format_status", "plan_units", "run_sweep",
           "run_unit", "sweep_main", "sweep_status"]
