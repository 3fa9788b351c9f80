"""The run directory (SPEC §3): config.json, metrics.csv, TensorBoard, checkpoint.msgpack,
params.msgpack, actors.msgpack with policy.json, and final_eval.json, every file written atomically.
A run directory has one writer at a time (`writer_lock`), and every file read from it is checked
(`read_run_file`: an error names the file and what it should hold).

`checkpoint.msgpack` holds the complete `TrainState` after the last finished chunk (learners with
optimiser states and targets, replay with sum-tree, keys, the JAX envs' states), the metrics so
far and the training wall time; `params.msgpack` the final learners of every seed; `actors.msgpack`
their actors alone (what `training.policy` exports); `final_eval.json`, written last, marks a finished run.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import socket
import tempfile
import time
from contextlib import contextmanager
from typing import Callable, TypeVar

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from demaddpg.stats import summary_stats
from demaddpg.training.config import (GROUPS, OPTIONS, RECORDABLE_OPTIONS, RENAMED, TrainConfig, check_config,
                                      train_config)

T = TypeVar("T")

METRIC_COLUMNS = (
    "seed", "episode", "env_steps", "wall_time", "global_return", "local_return", "residual_threat",
    "train_global_return", "train_local_return", "critic_loss", "actor_loss", "local_critic_loss", "multiplier",
)
SCALARS = METRIC_COLUMNS[4:]
"""Metrics logged to TensorBoard, per seed and as the mean over seeds."""
CONFIG = "config.json"
CHECKPOINT = "checkpoint.msgpack"
CHECKPOINT_VERSION = 2
PARAMS = "params.msgpack"
ACTORS = "actors.msgpack"
"""The actors of every seed, stacked [S, ...]: what `training.policy` exports and re-evaluates."""
POLICY = "policy.json"
"""Which of the run's seeds actors.msgpack holds (`seed_indices`), and where they came from."""
FINAL_EVAL = "final_eval.json"
METRICS = "metrics.csv"
WRITER_LOCK = "writer.lock"
"""The lock file the run directory's one writer holds (an OS file lock: released when its process dies)."""
WRITER = "writer.json"
"""Who holds the writer lock (pid, host, since when); left behind only by a writer that died."""
SET_ASIDE = "set_aside"
"""`train --resume RUN --restart` moves the files of the abandoned attempt into RUN/set_aside/<time>/."""


class RunFileError(ValueError):
    """A file of a run or policy directory that cannot be read or does not hold what it should."""


class RunBusy(ValueError):
    """Another live process is writing the run directory."""


def current_umask() -> int:
    """The process's umask (read by setting it and putting it back: POSIX has no other way)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write(path: str, data: bytes | str) -> None:
    """Write `data` to `path` via a uniquely named temporary file beside it and `os.replace` (never a
    half-written file, and two writers never share a temporary file). The file gets the mode an ordinary
    write would give it, 0666 less the umask (mkstemp's own 0600 would hide it from the other users of a
    shared results directory)."""
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path) or ".", prefix=f".{os.path.basename(path)}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def read_run_file(path: str, parse: Callable[[bytes], T], expected: str) -> T:
    """`parse` of the bytes of `path`; RunFileError naming the file and what it should hold (`expected`)
    when it cannot be read or parsed."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as error:
        raise RunFileError(f"cannot read {path} ({error.strerror or error}); expected {expected}") from None
    try:
        return parse(data)
    except Exception as error:
        reason = " ".join(f"{type(error).__name__}: {error}".split())
        raise RunFileError(f"{path} does not hold {expected} ({reason})") from None


def config_to_json(config: TrainConfig) -> str:
    """The config as config.json holds it: one JSON object per option group (`{"run": {...}, "task": {...}}`)."""
    return json.dumps(dataclasses.asdict(config), indent=2)


def config_from_json(text: str | bytes, check: bool = True) -> TrainConfig:
    """The TrainConfig of a config.json's text (`config_from_dict` of its object)."""
    return config_from_dict(json.loads(text), check)


def config_from_dict(raw, check: bool = True) -> TrainConfig:
    """The TrainConfig of a parsed config.json, every option checked unless `check` is False (ValueError).
    Reads the grouped form that `config_to_json` writes and the flat one (`{"algo": ..., "actor_lr": ...}`)
    of the run directories written before the option groups."""
    if not isinstance(raw, dict):
        raise ValueError(f"a JSON object of options is expected, got {type(raw).__name__}")
    if any(isinstance(raw.get(group), dict) for group in GROUPS):  # the flat form's schedule and exploration are strings
        unknown = sorted(set(raw) - set(GROUPS))
        if unknown:
            raise ValueError(f"it has option groups this version does not know: {unknown} (valid groups: "
                             f"{', '.join(GROUPS)}; a run directory of another demaddpg?)")
        bad = sorted(name for name, value in raw.items() if not isinstance(value, dict))
        if bad:
            raise ValueError(f"its option groups {bad} are not JSON objects")
        flat = {}
        for group, fields in raw.items():
            known = {f.name: RENAMED.get((group, f.name), f.name) for f in dataclasses.fields(GROUPS[group])}
            unknown = sorted(set(fields) - set(known))
            if unknown:
                raise ValueError(f"its group {group!r} has options this version does not know: {unknown} "
                                 "(a run directory of a newer demaddpg?)")
            flat.update({known[name]: value for name, value in fields.items()})
        missing = [group for group in GROUPS if group not in raw]
        if missing:
            raise ValueError(f"its option groups {missing} are missing (a config.json holds all of {', '.join(GROUPS)})")
    else:
        flat = dict(raw)
    unknown = sorted(set(flat) - set(OPTIONS))
    if unknown:
        raise ValueError(f"it has options this version does not know: {unknown} "
                         "(a run directory of an older demaddpg?)")
    for name in ("hidden", "team"):  # JSON keeps tuples as lists
        if isinstance(flat.get(name), list):
            flat[name] = tuple(flat[name])
    config = train_config(**flat)
    if check:
        check_config(config)
    return config


def set_run_options(run_dir: str, **options) -> None:
    """Record new values of RECORDABLE_OPTIONS in an unfinished run's config.json, each checked (ValueError)."""
    if not set(options) <= set(RECORDABLE_OPTIONS):
        raise ValueError(f"only {list(RECORDABLE_OPTIONS)} may change in a run's config.json, "
                         f"not {sorted(set(options) - set(RECORDABLE_OPTIONS))}")
    config = read_config(run_dir).replace(**options)
    check_config(config)
    atomic_write(os.path.join(run_dir, CONFIG), config_to_json(config))


def read_config(run_dir: str) -> TrainConfig:
    """The resolved config a run directory was trained with (ValueError if it has none, RunFileError if it
    does not load)."""
    from demaddpg.validation import check_path

    check_path("run_dir", run_dir)
    path = os.path.join(run_dir, CONFIG)
    if not os.path.isfile(path):
        raise ValueError(f"{run_dir} is not a run directory: it has no {CONFIG}")
    return read_run_file(path, config_from_json, "the run's options as `demaddpg train` writes them (a JSON object)")


def new_run_directory(run_root: str, env_label: str, algo_label: str) -> str:
    """A new, unique `<run_root>/<scenario>__<algo>__<time>` directory (created; ValueError naming the path
    when it cannot be)."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = os.path.join(run_root, f"{env_label}__{algo_label}__{stamp}")
    suffix, unique = 1, path
    while os.path.exists(unique):
        suffix += 1
        unique = f"{path}-{suffix}"
    make_directory(unique)
    return unique


def make_directory(path: str) -> None:
    """`os.makedirs(path, exist_ok=True)`, with a ValueError naming the path where a file stands in the way."""
    try:
        os.makedirs(path, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        blocking = os.path.abspath(path)
        while not os.path.exists(blocking):  # the nearest existing ancestor: the file in the way
            blocking = os.path.dirname(blocking)
        raise ValueError(f"cannot create the directory {path}: {blocking} is a file, not a directory") from None
    except PermissionError as error:
        raise ValueError(f"cannot create the directory {path}: {error.strerror}") from None


WRITING: list[str] = []
"""The run directories this process holds the writer lock of now."""
WRITTEN: list[str] = []
"""Every run directory this process has held the writer lock of (the command line names them when interrupted)."""


def live_writer(run_dir: str) -> str | None:
    """Who is writing `run_dir` now ("pid P on HOST, since ..."), or None when no live process holds its lock."""
    from filelock import FileLock, Timeout

    if not os.path.isfile(os.path.join(run_dir, WRITER_LOCK)) or run_dir in WRITING:
        return None
    lock = FileLock(os.path.join(run_dir, WRITER_LOCK))
    try:
        lock.acquire(timeout=0)
    except Timeout:
        return _read_writer(os.path.join(run_dir, WRITER))
    lock.release()
    return None


@contextmanager
def writer_lock(run_dir: str, wait: float = 0.5):
    """Hold the run directory's writer lock for the duration: RunBusy naming the holder if another live
    process holds it; a lock left by a writer that died is taken over, with a note on stdout."""
    from filelock import FileLock, Timeout

    lock = FileLock(os.path.join(run_dir, WRITER_LOCK))
    writer_file = os.path.join(run_dir, WRITER)
    try:
        lock.acquire(timeout=wait)
    except Timeout:
        holder = _read_writer(writer_file)
        raise RunBusy(f"{run_dir} is being written by another process ({holder}); wait for it to finish or stop "
                      "it, then run this again") from None
    try:
        if os.path.exists(writer_file):
            print(f"note: took over {run_dir} from {_read_writer(writer_file)}, which is no longer running")
        atomic_write(writer_file, json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                                              "since": time.strftime("%Y-%m-%d %H:%M:%S")}))
        WRITING.append(run_dir)
        WRITTEN.append(run_dir)
        yield
    finally:
        if run_dir in WRITING:
            WRITING.remove(run_dir)
        if os.path.exists(writer_file):
            os.remove(writer_file)
        lock.release()


def _read_writer(path: str) -> str:
    try:
        with open(path) as f:
            holder = json.load(f)
        return f"pid {holder['pid']} on {holder['host']}, since {holder['since']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "a process that left no record of itself"


def has_progress(run_dir: str) -> bool:
    """Whether the run directory records training done (metrics rows or final parameters)."""
    metrics = os.path.join(run_dir, METRICS)
    if os.path.isfile(os.path.join(run_dir, PARAMS)):
        return True
    if not os.path.isfile(metrics):
        return False
    with open(metrics, "rb") as f:
        return len(f.read().splitlines()) > 1


def set_aside(run_dir: str) -> str:
    """Move every file of `run_dir` but its config.json and lock into RUN/set_aside/<time>/; returns that folder."""
    keep = {CONFIG, WRITER_LOCK, WRITER, SET_ASIDE}
    folder = os.path.join(run_dir, SET_ASIDE, time.strftime("%Y%m%d-%H%M%S"))
    suffix, unique = 1, folder
    while os.path.exists(unique):
        suffix += 1
        unique = f"{folder}-{suffix}"
    os.makedirs(unique)
    for name in sorted(os.listdir(run_dir)):
        if name not in keep:
            os.replace(os.path.join(run_dir, name), os.path.join(unique, name))
    return unique


def is_finished(run_dir: str) -> bool:
    """A run whose directory holds final_eval.json is complete."""
    return os.path.isfile(os.path.join(run_dir, FINAL_EVAL))


def _is_key(x) -> bool:
    return jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def _as_data(template):
    """Zeros shaped like a state template, typed PRNG keys as their raw uint32 key data."""
    return jax.tree.map(
        lambda t: np.zeros(jax.eval_shape(jax.random.key_data, t).shape if _is_key(t) else t.shape,
                           np.uint32 if _is_key(t) else t.dtype), template)


def checkpoint_bytes(state, chunks_done: int, history: list[dict], rows: list[dict], elapsed: float) -> bytes:
    """msgpack of a `TrainState`, the chunks done, the metrics so far and the training wall time.

    Typed PRNG keys are stored as their raw key data; replay storage only up to the filled size
    (the slots behind it are still the zeros the buffer was made with, and come back as zeros).
    """
    state = jax.device_get(jax.tree.map(lambda x: jax.random.key_data(x) if _is_key(x) else x, state))
    filled = int(np.max(state.buffer.size))
    state = state.replace(buffer=state.buffer.replace(data=jax.tree.map(lambda x: x[:, :filled], state.buffer.data)))
    payload = {"version": CHECKPOINT_VERSION, "chunks_done": chunks_done, "state": serialization.to_state_dict(state),
               "history": history, "rows": rows, "elapsed": elapsed}
    return serialization.msgpack_serialize(payload)


def state_from_bytes(data: bytes, template):
    """Inverse of `checkpoint_bytes` for a run whose state looks like `template` (ShapeDtypeStructs)
    -> (state, chunks_done, history, rows, elapsed)."""
    payload = serialization.msgpack_restore(data)
    if payload.get("version") != CHECKPOINT_VERSION:
        raise ValueError(f"checkpoint version {payload.get('version')!r} is not {CHECKPOINT_VERSION}: "
                         "it was written by another demaddpg version")
    as_data = _as_data(template)
    capacity = as_data.buffer.data.reward_global.shape[1]  # [S, C]

    def pad(x):
        x = np.asarray(x)
        return np.concatenate([x, np.zeros((x.shape[0], capacity - x.shape[1]) + x.shape[2:], x.dtype)], axis=1)

    raw = payload["state"]
    raw["buffer"]["data"] = jax.tree.map(pad, raw["buffer"]["data"])
    state = serialization.from_state_dict(as_data, raw)
    for want, got in zip(jax.tree.leaves(as_data), jax.tree.leaves(state)):
        if np.shape(want) != np.shape(got):
            raise ValueError(f"checkpoint does not fit this run: an array of shape {np.shape(got)} where "
                             f"{np.shape(want)} is expected")
    state = jax.tree.map(lambda t, x: jax.random.wrap_key_data(x) if _is_key(t) else jnp.asarray(x), template, state)
    history = [{k: np.asarray(v) for k, v in row.items()} for row in payload["history"]]
    return state, int(payload["chunks_done"]), history, list(payload["rows"]), float(payload["elapsed"])


def save_learner(path: str, learner) -> None:
    atomic_write(path, serialization.to_bytes(jax.device_get(learner)))


def write_actors(path: str, actors, seed_indices, source: str) -> None:
    """actors.msgpack (stacked over `seed_indices`) and policy.json in the directory `path`, atomically."""
    atomic_write(os.path.join(path, ACTORS), serialization.to_bytes(jax.device_get(actors)))
    atomic_write(os.path.join(path, POLICY), json.dumps(
        {"seed_indices": [int(i) for i in seed_indices], "source": source,
         "note": "actors only (no critics, optimisers or replay); seed i plays on seed_key_array(config)[i]"},
        indent=2))


def load_learner(path: str, template, expected: str = "the final learners of every seed (flax msgpack)"):
    """The learner (or any pytree) saved at `path`, shaped like `template` (ShapeDtypeStructs); RunFileError
    naming the file if it does not load or does not fit."""
    zeros = jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), template)

    def parse(data: bytes):
        loaded = serialization.from_bytes(zeros, data)
        for want, got in zip(jax.tree.leaves(zeros), jax.tree.leaves(loaded)):
            if np.shape(want) != np.shape(got):
                raise ValueError(f"an array of shape {np.shape(got)} where {np.shape(want)} is expected")
        return loaded

    return read_run_file(path, parse, expected + " of this run's shapes")


def metric_rows(metrics: dict, seeds: int, wall: float) -> list[dict]:
    """The metrics.csv rows (one per seed) of one evaluation point."""
    rows = []
    for s in range(seeds):
        row = {"seed": s, "wall_time": round(wall, 3)}
        for c in METRIC_COLUMNS:
            if c not in row:
                row[c] = float(metrics[c][s]) if c in metrics else float("nan")
        row["episode"], row["env_steps"] = int(row["episode"]), int(row["env_steps"])
        rows.append(row)
    return rows


def read_metrics(run_dir: str) -> list[dict]:
    """The rows of a run directory's metrics.csv (RunFileError naming it when it lacks METRIC_COLUMNS)."""
    def parse(data: bytes) -> list[dict]:
        reader = csv.DictReader(io.StringIO(data.decode()))
        missing = [c for c in ("seed", "episode", "env_steps") if c not in (reader.fieldnames or ())]
        if missing:
            raise ValueError(f"no column(s) {missing}")
        rows = list(reader)
        for row in rows:
            int(row["seed"]), int(row["episode"]), int(row["env_steps"])
        return rows

    return read_run_file(os.path.join(run_dir, METRICS), parse, f"the run's metrics (CSV with {', '.join(METRIC_COLUMNS)})")


def write_metrics_csv(path: str, rows: list[dict]) -> None:
    buf = io.StringIO()
    out = csv.DictWriter(buf, fieldnames=METRIC_COLUMNS)
    out.writeheader()
    out.writerows(rows)
    atomic_write(path, buf.getvalue())


def log_scalars(writer, metrics: dict, seeds: int, episode: int) -> None:
    for name in SCALARS:
        # Losses before learning starts, or a threat the env does not report, are all NaN: no point.
        if name in metrics and np.isfinite(metrics[name]).any():
            writer.add_scalar(f"mean/{name}", float(np.nanmean(metrics[name])), episode)
            for s in range(seeds):
                writer.add_scalar(f"seed_{s}/{name}", float(metrics[name][s]), episode)
    writer.flush()


def write_final_eval(run_dir: str, final_eval: dict, env_label: str, algo_label: str, episodes: int,
                     seeds: int, wall_time: float) -> None:
    final = {"scenario": env_label, "algo": algo_label, "episodes": episodes, "seeds": seeds,
             "wall_time": wall_time, **{k: summary_stats(v) for k, v in final_eval.items()}}
    atomic_write(os.path.join(run_dir, FINAL_EVAL), json.dumps(final, indent=2))
