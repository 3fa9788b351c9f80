"""The jitted training loop: E parallel envs per seed, seeds vmapped, chunks of `lax.scan`.

`make_train(config)(key)` runs a whole experiment. Inside one jitted chunk (`eval_every`
episodes) every seed repeatedly collects `train_every` steps of its E envs (`step_autoreset`),
appends them to its replay buffer and, once `learning_starts` transitions are stored, runs one
training phase (`update_phase`); the chunk ends with a deterministic evaluation on held-out
keys. Host code only logs, checkpoints and updates the progress bar between chunks.

Run directories (`train_run`): after every chunk `checkpoint.msgpack` holds the complete training
state (`TrainProgress`: every seed's learner with optimiser states and targets, replay with
sum-tree, env states, observations, keys, running returns, plus the metrics so far), written
atomically; `resume_run` continues an interrupted run from it and ends bit-for-bit where an
uninterrupted run ends (same compiled chunk, same inputs). Own PettingZoo environments train
through the host loop of `demaddpg.own_env`.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import io
import json
import os
import time
from dataclasses import dataclass
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization, struct

from demaddpg.algos.buffer import ReplayBuffer, Transition, buffer_add, buffer_init
from demaddpg.algos.common import AlgoSpec, Learner, init_learner, policy_actions
from demaddpg.algos.update import algo_spec, update_phase
from demaddpg.config import TrainConfig, make_env, resolve

TRAIN_STREAM, EVAL_STREAM, FINAL_EVAL_STREAM, INIT_STREAM = 0, 1, 2, 3
"""Independent key streams folded out of each seed's key: evaluation keys are never used in training."""


@struct.dataclass
class RunnerState:
    """Everything one seed carries between training phases."""

    learner: Learner
    buffer: ReplayBuffer
    env_state: object
    """Env states of the E parallel envs (leading axis [E])."""
    obs: jax.Array
    """[E, N, O] current observations."""
    key: jax.Array
    eval_key: jax.Array
    return_global: jax.Array
    """[E] running global return of the current episodes."""
    return_local: jax.Array
    """[E] running local return (Σ_i r_l,i) of the current episodes."""


@dataclass
class TrainProgress:
    """The complete training state after `chunks_done` chunks: continuing from it is bit-for-bit
    the same as never having stopped."""

    chunks_done: int
    segment: jax.Array
    """[] int32: (rollout, training phase) segments done per seed."""
    states: RunnerState
    """Every seed's state (leading axis [S])."""
    history: list[dict]
    """One dict of numpy arrays ([S] each) per evaluation point so far."""


@dataclass
class TrainResult:
    state: RunnerState
    """Final state of every seed (leading axis [S])."""
    history: list[dict]
    """One dict of numpy arrays ([S] each) per evaluation point."""
    final_eval: dict | None
    """Per-seed final evaluation: global_return, local_return, residual_threat ([S] each);
    None when the run stopped (`max_chunks`) before its last chunk."""
    progress: TrainProgress
    """Where the run stands: pass it back as `start` to continue a stopped run."""

    @property
    def finished(self) -> bool:
        return self.final_eval is not None


def evaluate_policy(spec: AlgoSpec, env, actors, key: jax.Array, episodes: int) -> dict:
    """Deterministic policy (no exploration noise) on `episodes` parallel episodes of one seed.

    Returns means over episodes of the global return Σ_t r_g, the local return Σ_t Σ_i r_l,i and
    the per-step residual threat (steps after a termination are not counted).
    """
    k_reset, k_steps = jax.random.split(key)
    obs, state = jax.vmap(env.reset)(jax.random.split(k_reset, episodes))

    def step(carry, k):
        obs, state, alive = carry
        actions = policy_actions(spec, actors, obs)
        obs, state, reward, done, info = jax.vmap(env.step)(jax.random.split(k, episodes), state, actions)
        out = (alive * reward.global_, alive * reward.local.sum(-1), alive * info["residual_threat"], alive)
        alive = alive * (1.0 - done.terminated.astype(jnp.float32))
        return (obs, state, alive), out

    alive = jnp.ones((episodes,), jnp.float32)
    _, (r_g, r_l, threat, counted) = jax.lax.scan(step, (obs, state, alive), jax.random.split(k_steps, env.max_steps))
    return {
        "global_return": r_g.sum(0).mean(),
        "local_return": r_l.sum(0).mean(),
        "residual_threat": (threat.sum(0) / counted.sum(0)).mean(),
    }


class Trainer:
    """The pure pieces of a run (init, chunk, evaluation), jitted and vmapped over seeds."""

    def __init__(self, config: TrainConfig):
        self.config = config = resolve(config)
        self.env = env = make_env(config)
        self.spec = algo_spec(config, env)
        self.segment_transitions = config.num_envs * config.train_every
        self.segments_per_chunk = config.eval_every * env.max_steps // self.segment_transitions
        self.num_chunks = config.episodes // config.eval_every
        self.capacity = min(config.buffer_size, config.episodes * env.max_steps)
        self.run_chunk = jax.jit(self._chunk, donate_argnums=(0,))
        self.init = jax.jit(jax.vmap(self._init_seed))
        self._evaluators: dict[int, Callable] = {}

    def _init_seed(self, key: jax.Array) -> RunnerState:
        config, env, spec = self.config, self.env, self.spec
        k_init, k_reset = jax.random.split(jax.random.fold_in(key, INIT_STREAM))
        obs, env_state = jax.vmap(env.reset)(jax.random.split(k_reset, config.num_envs))
        n, o, a = env.num_agents, env.obs_dim, env.action_dim
        example = Transition(
            obs=jnp.zeros((n, o)), actions=jnp.zeros((n, a)), reward_global=jnp.zeros(()),
            reward_local=jnp.zeros((n,)), reward_total=jnp.zeros((n,)), next_obs=jnp.zeros((n, o)),
            terminated=jnp.zeros(()), goal=jnp.zeros((env.goal_dim,)),
        )
        return RunnerState(
            learner=init_learner(spec, k_init),
            buffer=buffer_init(example, self.capacity, spec.per),
            env_state=env_state,
            obs=obs,
            key=jax.random.fold_in(key, TRAIN_STREAM),
            eval_key=jax.random.fold_in(key, EVAL_STREAM),
            return_global=jnp.zeros((config.num_envs,)),
            return_local=jnp.zeros((config.num_envs,)),
        )

    def _rollout(self, state: RunnerState, warm: jax.Array):
        """`train_every` steps of the E envs with exploration (uniform random while `warm`)."""
        config, env, spec = self.config, self.env, self.spec
        e = config.num_envs

        def step(state: RunnerState, _):
            key, k_random, k_noise, k_env = jax.random.split(state.key, 4)
            policy = policy_actions(spec, state.learner.actors, state.obs)
            explore = jnp.clip(policy + config.exploration_noise * jax.random.normal(k_noise, policy.shape), -1.0, 1.0)
            random = jax.random.uniform(k_random, policy.shape, minval=-1.0, maxval=1.0)
            actions = jnp.where(warm, random, explore)
            goal = jax.vmap(env.goal)(state.env_state)
            obs, env_state, reward, done, info = jax.vmap(env.step_autoreset)(
                jax.random.split(k_env, e), state.env_state, actions)
            transition = Transition(
                obs=state.obs, actions=actions, reward_global=reward.global_, reward_local=reward.local,
                reward_total=reward.total, next_obs=info["final_obs"],
                terminated=done.terminated.astype(jnp.float32), goal=goal,
            )
            ret_g = state.return_global + reward.global_
            ret_l = state.return_local + reward.local.sum(-1)
            ended = done.terminated | done.truncated
            state = state.replace(
                key=key, obs=obs, env_state=env_state,
                return_global=jnp.where(ended, 0.0, ret_g), return_local=jnp.where(ended, 0.0, ret_l))
            return state, (transition, ended, ret_g, ret_l)

        state, (transitions, ended, ret_g, ret_l) = jax.lax.scan(step, state, None, length=config.train_every)
        flat = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), transitions)
        state = state.replace(buffer=buffer_add(state.buffer, flat))
        return state, {"episodes": ended.sum(), "global_sum": (ret_g * ended).sum(), "local_sum": (ret_l * ended).sum()}

    def _train_phase(self, state: RunnerState, beta: jax.Array):
        key, k_update = jax.random.split(state.key)
        learner, buffer, losses = update_phase(self.spec, state.learner, state.buffer, k_update, beta, self.config.num_envs)
        return state.replace(learner=learner, buffer=buffer, key=key), losses

    def _evaluate_seeds(self, actors, keys: jax.Array, episodes: int) -> dict:
        """`evaluate_policy` of every seed. actors: [S, N, ...], keys: [S]."""
        return jax.vmap(lambda a, k: evaluate_policy(self.spec, self.env, a, k, episodes))(actors, keys)

    def evaluate(self, actors, keys: jax.Array, episodes: int) -> dict:
        """Jitted `_evaluate_seeds` (compiled once per episode count)."""
        if episodes not in self._evaluators:
            self._evaluators[episodes] = jax.jit(lambda a, k: self._evaluate_seeds(a, k, episodes))
        return self._evaluators[episodes](actors, keys)

    def _chunk(self, states: RunnerState, segment: jax.Array, chunk: jax.Array):
        """`segments_per_chunk` (rollout, training phase) pairs for every seed, then an evaluation."""
        config = self.config
        train_phases = jax.vmap(self._train_phase, in_axes=(0, None))

        def body(carry, _):
            states, segment = carry
            warm = segment * self.segment_transitions < config.learning_starts
            states, rollout = jax.vmap(self._rollout, in_axes=(0, None))(states, warm)
            stored = (segment + 1) * self.segment_transitions
            episodes = stored / self.env.max_steps
            beta = config.per_beta_start + (1.0 - config.per_beta_start) * jnp.minimum(1.0, episodes / config.per_beta_episodes)
            # One schedule for all seeds: `ready` is unbatched, so the cond stays a real branch under vmap.
            loss_shapes = jax.eval_shape(train_phases, states, beta)[1]
            skip = lambda s, b: (s, jax.tree.map(lambda x: jnp.full(x.shape, jnp.nan, x.dtype), loss_shapes))
            states, losses = jax.lax.cond(stored >= config.learning_starts, train_phases, skip, states, beta)
            return (states, segment + 1), (rollout, losses)

        (states, segment), (rollout, losses) = jax.lax.scan(body, (states, segment), None, length=self.segments_per_chunk)
        eval_keys = jax.vmap(lambda k: jax.random.fold_in(k, chunk))(states.eval_key)
        evaluation = self._evaluate_seeds(states.learner.actors, eval_keys, config.eval_episodes)
        count = rollout["episodes"].sum(0)
        metrics = {
            **evaluation,
            "train_global_return": rollout["global_sum"].sum(0) / jnp.maximum(count, 1),
            "train_local_return": rollout["local_sum"].sum(0) / jnp.maximum(count, 1),
            **{k: jnp.nanmean(v, axis=0) for k, v in losses.items()},
        }
        return states, segment, metrics

    def seed_keys(self, key: jax.Array) -> jax.Array:
        return jax.random.split(key, self.config.seeds)

    def train(self, key: jax.Array, on_chunk: Callable[[dict, TrainProgress], None] | None = None,
              start: TrainProgress | None = None, max_chunks: int | None = None) -> TrainResult:
        """Run the chunks of the experiment of run key `key`, then the final evaluation.

        `start` continues from a saved `TrainProgress` (of the same config and key); `max_chunks`
        stops after that many chunks of this call (no final evaluation unless the run is done).
        `on_chunk(metrics, progress)` sees every evaluation point and the state right after it;
        that state (like `start.states`) is donated to the next chunk, so read or save it there.
        """
        _check_max_chunks(max_chunks)
        if start is None:
            start = TrainProgress(0, jnp.zeros((), jnp.int32), self.init(self.seed_keys(key)), [])
        states, segment, history = start.states, jnp.asarray(start.segment, jnp.int32), list(start.history)
        stop = self.num_chunks if max_chunks is None else min(self.num_chunks, start.chunks_done + max_chunks)
        progress = start
        for chunk in range(start.chunks_done, stop):
            states, segment, metrics = self.run_chunk(states, segment, jnp.int32(chunk))
            metrics = {k: np.asarray(v) for k, v in jax.device_get(metrics).items()}
            episode = (chunk + 1) * self.config.eval_every
            metrics["episode"] = np.full((self.config.seeds,), episode)
            metrics["env_steps"] = np.full((self.config.seeds,), episode * self.env.max_steps)
            history.append(metrics)
            progress = TrainProgress(chunk + 1, segment, states, list(history))
            if on_chunk is not None:
                on_chunk(metrics, progress)
        if progress.chunks_done < self.num_chunks:
            return TrainResult(state=states, history=history, final_eval=None, progress=progress)
        final_keys = jax.vmap(lambda k: jax.random.fold_in(k, FINAL_EVAL_STREAM))(self.seed_keys(key))
        final = self.evaluate(states.learner.actors, final_keys, self.config.final_eval_episodes)
        final = {k: np.asarray(v) for k, v in jax.device_get(final).items()}
        return TrainResult(state=states, history=history, final_eval=final, progress=progress)

    def progress_template(self) -> TrainProgress:
        """Shapes and dtypes (`jax.ShapeDtypeStruct` leaves) of a `TrainProgress` of this run."""
        keys = jax.eval_shape(self.seed_keys, jax.random.key(0))
        return TrainProgress(0, jax.ShapeDtypeStruct((), jnp.int32), jax.eval_shape(self.init, keys), [])


@functools.lru_cache(maxsize=8)
def _trainer_for(config_json: str) -> Trainer:
    return Trainer(config_from_json(config_json))


def cached_trainer(config: TrainConfig) -> Trainer:
    """A `Trainer` of `config`, shared by every call in this process with an equal config.

    Its functions are pure, so sharing only saves compiling them again (e.g. when one process
    stops a run and resumes it); display-only fields (`progress`, `run_root`) are not part of the key.
    """
    return _trainer_for(config_to_json(dataclasses.replace(resolve(config), progress=False, run_root="")))


def make_train(config: TrainConfig, on_chunk: Callable | None = None) -> Callable[[jax.Array], TrainResult]:
    """`train(key) -> TrainResult` for a config (validated here, before anything compiles)."""
    trainer = Trainer(config)

    def train(key: jax.Array) -> TrainResult:
        return trainer.train(key, on_chunk)

    train.trainer = trainer
    return train


# ---------------------------------------------------------------------------------------------
# Run directory (SPEC §3)

METRIC_COLUMNS = (
    "seed", "episode", "env_steps", "wall_time", "global_return", "local_return", "residual_threat",
    "train_global_return", "train_local_return", "critic_loss", "actor_loss",
)
SCALARS = ("global_return", "local_return", "residual_threat", "train_global_return", "train_local_return",
           "critic_loss", "actor_loss")
"""Metrics logged to TensorBoard, per seed and as the mean over seeds."""
CHECKPOINT = "checkpoint.msgpack"
"""Complete training state after the last finished chunk (rewritten atomically after each)."""
CHECKPOINT_VERSION = 1
FINAL_EVAL = "final_eval.json"
"""Written last: its presence marks a finished run."""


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
    if "own_env" in raw:
        raise ValueError(f"this run trained on an own PettingZoo environment ({raw['own_env'].get('name')}); "
                         "only runs of the built-in scenarios can be evaluated or resumed from their directory")
    raw["hidden"] = tuple(raw["hidden"])
    return TrainConfig(**raw)


def read_config(run_dir: str) -> TrainConfig:
    """The resolved config a run directory was trained with (ValueError if it has none)."""
    path = os.path.join(run_dir, "config.json")
    if not os.path.isfile(path):
        raise ValueError(f"{run_dir} is not a run directory: it has no config.json")
    with open(path) as f:
        return config_from_json(f.read())


def run_directory(run_root: str, scenario_label: str, algo_label: str) -> str:
    """A new, unique `<run_root>/<scenario>__<algo>__<time>` directory (created)."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = os.path.join(run_root, f"{scenario_label}__{algo_label}__{stamp}")
    suffix, unique = 1, path
    while os.path.exists(unique):
        suffix += 1
        unique = f"{path}-{suffix}"
    os.makedirs(unique)
    return unique


def save_params(path: str, learner: Learner) -> None:
    atomic_write(path, serialization.to_bytes(jax.device_get(learner)))


def load_learner(path: str, config: TrainConfig) -> Learner:
    """Learner of every seed ([S] leading axis) saved by a run of `config`."""
    config = resolve(config)
    env = make_env(config)
    spec = algo_spec(config, env)
    template = jax.eval_shape(jax.vmap(lambda k: init_learner(spec, k)), jax.random.split(jax.random.key(0), config.seeds))
    template = jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), template)
    with open(path, "rb") as f:
        return serialization.from_bytes(template, f.read())


def _check_max_chunks(max_chunks: int | None) -> None:
    if max_chunks is not None and max_chunks < 1:
        raise ValueError(f"max_chunks must be >= 1, got {max_chunks}")


def _is_key(x) -> bool:
    return jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def checkpoint_bytes(progress: TrainProgress, rows: list[dict], elapsed: float) -> bytes:
    """msgpack of the complete training state, the metrics.csv rows so far and the training wall time.

    Typed PRNG keys are stored as their raw key data; replay storage only up to the filled size
    (the slots behind it are still the zeros `buffer_init` made, and come back as zeros).
    """
    states = jax.device_get(jax.tree.map(lambda x: jax.random.key_data(x) if _is_key(x) else x, progress.states))
    filled = int(np.max(states.buffer.size))
    states = states.replace(buffer=states.buffer.replace(data=jax.tree.map(lambda x: x[:, :filled], states.buffer.data)))
    payload = {
        "version": CHECKPOINT_VERSION, "chunks_done": progress.chunks_done,
        "segment": np.asarray(progress.segment), "states": serialization.to_state_dict(states),
        "history": progress.history, "rows": rows, "elapsed": elapsed,
    }
    return serialization.msgpack_serialize(payload)


def progress_from_bytes(data: bytes, template: TrainProgress) -> tuple[TrainProgress, list[dict], float]:
    """Inverse of `checkpoint_bytes` for a run shaped like `template` -> (progress, rows, elapsed)."""
    payload = serialization.msgpack_restore(data)
    if payload.get("version") != CHECKPOINT_VERSION:
        raise ValueError(f"checkpoint version {payload.get('version')!r} is not {CHECKPOINT_VERSION}")
    as_data = jax.tree.map(
        lambda t: np.zeros(jax.eval_shape(jax.random.key_data, t).shape if _is_key(t) else t.shape,
                           np.uint32 if _is_key(t) else t.dtype), template.states)
    capacity = as_data.buffer.data.reward_global.shape[1]  # [S, C]

    def pad(x):
        x = np.asarray(x)
        return np.concatenate([x, np.zeros((x.shape[0], capacity - x.shape[1]) + x.shape[2:], x.dtype)], axis=1)

    raw = payload["states"]
    raw["buffer"]["data"] = jax.tree.map(pad, raw["buffer"]["data"])
    states = serialization.from_state_dict(as_data, raw)
    for want, got in zip(jax.tree.leaves(as_data), jax.tree.leaves(states)):
        if np.shape(want) != np.shape(got):
            raise ValueError(f"checkpoint does not fit this run: an array of shape {np.shape(got)} where "
                             f"{np.shape(want)} is expected")
    states = jax.tree.map(lambda t, x: jax.random.wrap_key_data(x) if _is_key(t) else jnp.asarray(x),
                          template.states, states)
    history = [{k: np.asarray(v) for k, v in row.items()} for row in payload["history"]]
    progress = TrainProgress(int(payload["chunks_done"]), jnp.asarray(payload["segment"], jnp.int32), states, history)
    return progress, list(payload["rows"]), float(payload["elapsed"])


def load_checkpoint(run_dir: str, trainer: Trainer | None = None) -> tuple[TrainProgress, list[dict], float]:
    """The last checkpoint of `run_dir` -> (progress, metrics.csv rows, training wall time in s)."""
    trainer = Trainer(read_config(run_dir)) if trainer is None else trainer
    with open(os.path.join(run_dir, CHECKPOINT), "rb") as f:
        return progress_from_bytes(f.read(), trainer.progress_template())


def summary_stats(values) -> dict:
    """Mean and 95% Student-t confidence half-width over seeds (`None` with one seed: JSON has no NaN)."""
    from scipy import stats

    values = np.asarray(values, dtype=np.float64)
    mean = float(values.mean())
    if values.size < 2:
        return {"mean": mean, "ci95": None, "per_seed": values.tolist()}
    half = float(stats.t.ppf(0.975, values.size - 1) * values.std(ddof=1) / np.sqrt(values.size))
    return {"mean": mean, "ci95": half, "per_seed": values.tolist()}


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


def write_final_eval(run_dir: str, final_eval: dict, scenario_label: str, algo_label: str, episodes: int,
                     seeds: int, wall_time: float) -> None:
    final = {"scenario": scenario_label, "algo": algo_label, "episodes": episodes, "seeds": seeds,
             "wall_time": wall_time, **{k: summary_stats(v) for k, v in final_eval.items()}}
    atomic_write(os.path.join(run_dir, FINAL_EVAL), json.dumps(final, indent=2))


def is_finished(run_dir: str) -> bool:
    """A run whose directory holds final_eval.json is complete."""
    return os.path.isfile(os.path.join(run_dir, FINAL_EVAL))


def train_run(config: TrainConfig, max_chunks: int | None = None) -> str:
    """Train `config` in a new SPEC §3 run directory; returns its path.

    With `max_chunks` the run stops after that many chunks, leaving a checkpoint that
    `resume_run` continues from.
    """
    _check_max_chunks(max_chunks)
    config = resolve(config)
    trainer = cached_trainer(config)
    run_dir = run_directory(config.run_root, config.scenario_label, config.algo_label)
    atomic_write(os.path.join(run_dir, "config.json"), config_to_json(config))
    _run(trainer, config, run_dir, None, [], 0.0, max_chunks)
    return run_dir


def resume_run(run_dir: str, max_chunks: int | None = None, progress: bool | None = None) -> str:
    """Continue the interrupted run in `run_dir` from its last checkpoint (from the start when it
    has none yet); a finished run is left as it is. Returns `run_dir`.

    The run's own config.json decides everything; `progress` only overrides the progress bar.
    """
    _check_max_chunks(max_chunks)
    config = read_config(run_dir)
    if is_finished(run_dir):
        return run_dir
    if progress is not None:
        config = dataclasses.replace(config, progress=progress)
    trainer = cached_trainer(config)
    if os.path.isfile(os.path.join(run_dir, CHECKPOINT)):
        start, rows, elapsed = load_checkpoint(run_dir, trainer)
    else:
        start, rows, elapsed = None, [], 0.0
    _run(trainer, config, run_dir, start, rows, elapsed, max_chunks)
    return run_dir


def _run(trainer: Trainer, config: TrainConfig, run_dir: str, start: TrainProgress | None, rows: list[dict], elapsed: float,
         max_chunks: int | None) -> None:
    """Train from `start`, checkpointing after every chunk, and finish the run directory when done.

    After each chunk the checkpoint is written first, then metrics.csv, then TensorBoard: an
    interruption between them loses at most that chunk's TensorBoard points, and the metrics.csv
    rows are always rewritten from the checkpoint, so a resumed run never duplicates a row.
    """
    from tensorboardX import SummaryWriter
    from tqdm import tqdm

    rows = list(rows)
    metrics_path = os.path.join(run_dir, "metrics.csv")
    if start is not None:
        write_metrics_csv(metrics_path, rows)
    writer = SummaryWriter(os.path.join(run_dir, "tensorboard"))
    begin = time.time()
    done = 0 if start is None else start.chunks_done
    bar = tqdm(total=config.episodes, initial=done * config.eval_every, unit="ep", disable=not config.progress,
               desc=config.algo_label)

    def on_chunk(metrics: dict, progress: TrainProgress) -> None:
        wall = elapsed + time.time() - begin
        episode = int(metrics["episode"][0])
        rows.extend(metric_rows(metrics, config.seeds, wall))
        atomic_write(os.path.join(run_dir, CHECKPOINT), checkpoint_bytes(progress, rows, wall))
        write_metrics_csv(metrics_path, rows)
        log_scalars(writer, metrics, config.seeds, episode)
        steps = (episode - done * config.eval_every) * trainer.env.max_steps * config.seeds
        bar.update(config.eval_every)
        bar.set_postfix({"steps/s": f"{steps / max(time.time() - begin, 1e-9):.0f}",
                         "G": f"{np.mean(metrics['train_global_return']):.2f}",
                         "L": f"{np.mean(metrics['train_local_return']):.2f}",
                         "evalG": f"{np.mean(metrics['global_return']):.2f}"})

    result = trainer.train(jax.random.key(config.seed), on_chunk, start=start, max_chunks=max_chunks)
    bar.close()
    writer.close()
    if not result.finished:
        return
    save_params(os.path.join(run_dir, "params.msgpack"), result.state.learner)
    write_final_eval(run_dir, result.final_eval, config.scenario_label, config.algo_label,
                     config.final_eval_episodes, config.seeds, elapsed + time.time() - begin)
