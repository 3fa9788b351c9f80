"""The run directory (SPEC §3): config.json, metrics.csv, TensorBoard, checkpoint.msgpack,
params.msgpack, actors.msgpack with policy.json, and final_eval.json, every file written atomically.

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
import time

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from demaddpg.stats import summary_stats
from demaddpg.training.config import TrainConfig

METRIC_COLUMNS = (
    "seed", "episode", "env_steps", "wall_time", "global_return", "local_return", "residual_threat",
    "train_global_return", "train_local_return", "critic_loss", "actor_loss", "local_critic_loss",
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


def atomic_write(path: str, data: bytes | str) -> None:
    """Write `data` to `path` via a temporary file and `os.replace` (never a half-written file)."""
    tmp = f"{path}.tmp"
    with open(tmp, "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def config_to_json(config: TrainConfig) -> str:
    return json.dumps(dataclasses.asdict(config), indent=2)


def config_from_json(text: str) -> TrainConfig:
    raw = json.loads(text)
    known = {f.name for f in dataclasses.fields(TrainConfig)}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise ValueError(f"config.json has options this version does not know: {unknown} "
                         "(a run directory of an older demaddpg?)")
    raw["hidden"] = tuple(raw["hidden"])
    return TrainConfig(**raw)


def read_config(run_dir: str) -> TrainConfig:
    """The resolved config a run directory was trained with (ValueError if it has none)."""
    path = os.path.join(run_dir, CONFIG)
    if not os.path.isfile(path):
        raise ValueError(f"{run_dir} is not a run directory: it has no {CONFIG}")
    with open(path) as f:
        return config_from_json(f.read())


def new_run_directory(run_root: str, env_label: str, algo_label: str) -> str:
    """A new, unique `<run_root>/<scenario>__<algo>__<time>` directory (created)."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = os.path.join(run_root, f"{env_label}__{algo_label}__{stamp}")
    suffix, unique = 1, path
    while os.path.exists(unique):
        suffix += 1
        unique = f"{path}-{suffix}"
    os.makedirs(unique)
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


def load_learner(path: str, template):
    """The learner of every seed saved at `path`, shaped like `template` (ShapeDtypeStructs)."""
    with open(path, "rb") as f:
        return serialization.from_bytes(jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), template), f.read())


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
