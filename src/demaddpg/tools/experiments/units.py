"""A sweep's unit of work and the one function that trains it, whatever the backend.

A unit is an ordinary run directory with a fixed path: one seed of a cell (the workers layout) or
all its seeds vmapped (`--vmap-seeds`), see `Layout`. `run_unit` trains it from scratch or from its
checkpoint, evaluates it where its cell asks for that, and returns a picklable `UnitResult`; a lock
file (flock) keeps two processes from ever training one unit at once.
"""

from __future__ import annotations

import csv
import json
import os
import socket
import time
import traceback
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Literal

from demaddpg.training import rundir
from demaddpg.training.config import TrainConfig

PLAN, STATUS, STARTED, CELLS = "sweep.json", "status.json", "started", "cells"
"""The files and folders of a sweep directory (see `demaddpg.tools.experiments`)."""
UNIT_STATES = ("done", "running", "failed", "interrupted", "pending")
"""What `--status` tells of a unit."""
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
    """One unit of work: a run directory to train (and, for multi-scenario cells, evaluate per scenario; for
    cells of a preset that evaluates against the baselines, evaluate beside noop, random and greedy)."""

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
    eval_baselines: bool = False
    """Those evaluations also play the scripted baselines on the same episodes (`evaluate --baselines`)."""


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


def eval_path(unit: Unit, scenario: str) -> str:
    """The file of the unit's evaluation on `scenario` (`evaluate_run` writes it)."""
    from demaddpg.training.evaluation import eval_file

    return eval_file(unit.run_dir, scenario, unit.eval_episodes, baselines=unit.eval_baselines)


def unit_done(unit: Unit) -> bool:
    """Trained to the end (final_eval.json) and evaluated on each of its evaluation scenarios."""
    return rundir.is_finished(unit.run_dir) and all(os.path.isfile(eval_path(unit, s)) for s in unit.eval_scenarios)


def episodes_done(run_dir: str) -> int:
    """Episodes trained so far according to the run's metrics.csv (0 without one)."""
    path = os.path.join(run_dir, "metrics.csv")
    if not os.path.isfile(path):
        return 0
    with open(path) as f:
        return max((int(row["episode"]) for row in csv.DictReader(f)), default=0)


def training_pace(run_dir: str, points: int = 4) -> tuple[float | None, float | None]:
    """(training wall time so far in s, episodes per s over the last `points` evaluation points) from the run's
    metrics.csv; its wall time counts training only, across resumes. None where it cannot tell (fewer than two
    points for the pace)."""
    path = os.path.join(run_dir, "metrics.csv")
    if not os.path.isfile(path):
        return None, None
    walls: dict[int, float] = {}
    with open(path) as f:
        for row in csv.DictReader(f):
            if row.get("wall_time") not in (None, ""):
                walls[int(row["episode"])] = float(row["wall_time"])  # one row per seed, the same time
    if not walls:
        return None, None
    recent = sorted(walls.items())[-points:]
    (first_episode, first_wall), (last_episode, last_wall) = recent[0], recent[-1]
    pace = (last_episode - first_episode) / (last_wall - first_wall) if last_wall > first_wall else None
    return last_wall, pace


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
                    holder = read_json(marker_path(unit.sweep_dir, unit.id)) or {}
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
                    if not os.path.isfile(eval_path(unit, scenario)):
                        evaluate_run(unit.run_dir, episodes=unit.eval_episodes,
                                     scenario=None if unit.config.task.env else scenario, baselines=unit.eval_baselines)
        state = "done" if unit_done(unit) else "stopped"
    except Exception as exc:  # recorded in status.json; the sweep goes on with the other units
        state, error, tail = "failed", f"{type(exc).__name__}: {exc}", traceback.format_exc()[-TRACEBACK_TAIL:]
    return UnitResult(unit.id, state, start_episode, episodes_done(unit.run_dir), started, time.time() - started,
                      host, pid, os.environ.get("XLA_FLAGS", ""), error, tail)


def lost_result(unit: Unit, exc: BaseException, what: str) -> UnitResult:
    """The failed result of a unit whose process died (the backend raised instead of returning)."""
    marker = read_json(marker_path(unit.sweep_dir, unit.id)) or {}
    return UnitResult(unit.id, "failed", 0, episodes_done(unit.run_dir), marker.get("started", time.time()), 0.0,
                      marker.get("host", "?"), marker.get("pid", -1), "",
                      f"{what}: {type(exc).__name__}: {exc} (rerun the sweep to resume it from its checkpoint)",
                      "".join(traceback.format_exception(exc))[-TRACEBACK_TAIL:])


def read_json(path: str, fields: dict[str, type] | None = None) -> dict | None:
    """The JSON object at `path`, or None where there is none. RunFileError naming the file when it is not JSON,
    not an object, or lacks one of `fields` ({name: type}) or holds it as another type."""
    if not os.path.isfile(path):
        return None
    data = rundir.read_run_file(path, json.loads, "a JSON object written by `demaddpg sweep`")
    problem = shape_problem(data, fields or {})
    if problem:
        raise rundir.RunFileError(f"{path} is not what `demaddpg sweep` writes: {problem}")
    return data


_JSON_NAMES = {dict: "an object", list: "an array", str: "a string", int: "an integer", float: "a number",
               bool: "a boolean", type(None): "null"}


def shape_problem(data, fields: dict[str, type], where: str = "") -> str | None:
    """What keeps `data` from being an object with `fields` ({name: type}), or None."""
    if not isinstance(data, dict):
        return f"{where or 'it'} is {_JSON_NAMES.get(type(data), 'a value')}, not an object"
    missing = [name for name in fields if name not in data]
    if missing:
        return f"{where or 'it'} lacks {', '.join(map(repr, missing))}"
    wrong = [f"{name!r} is {_JSON_NAMES.get(type(data[name]), 'a value')}, not {_JSON_NAMES[kind]}"
             for name, kind in fields.items()
             if not isinstance(data[name], kind)]
    return f"{where + ': ' if where else ''}{'; '.join(wrong)}" if wrong else None

__all__ = ["CELLS", "DEFAULT_CPU_LAYOUT", "GPU_LAYOUT", "Layout", "PLAN", "STARTED", "STATUS", "UNIT_STATES", "Unit",
           "UnitBusy", "UnitResult", "default_layout", "episodes_done", "eval_path", "lock_path", "lost_result",
           "marker_path", "read_json", "run_unit", "shape_problem", "training_pace", "unit_done", "unit_lock",
           "unit_running"]
