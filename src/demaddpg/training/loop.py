"""The one training driver: chunks -> metrics -> run directory, for built-in and own environments.

`make_trainer(config)` builds the run's pure pieces (`Trainer`: `init`, `run_chunk`,
`final_eval`) with the JAX collector, or with the host collector for an own PettingZoo env
(`config.task.env = "package.module:factory"`, or `env_fn=`). `train(trainer, key)` runs them;
`train_run` / `resume_run` do the same inside a SPEC §3 run directory, checkpointing after every
chunk (or every `checkpoint_every` chunks), so an interrupted run continues from its last checkpoint and
ends where an uninterrupted run ends.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Callable

import jax
import numpy as np

from demaddpg.training import rundir, streams
from demaddpg.training.collectors import host_trainer, jax_trainer
from demaddpg.training.config import TrainConfig, resolve
from demaddpg.training.state import Trainer, TrainState


def resolve_with(config: TrainConfig, env_fn: Callable[[], object] | None = None) -> TrainConfig:
    """`resolve(config)`, an own env given as `env_fn` alone named after the function."""
    if env_fn is not None and not config.task.env:
        config = config.replace(env=getattr(env_fn, "__name__", "own_env"))
    return resolve(config)


def make_trainer(config: TrainConfig, env_fn: Callable[[], object] | None = None) -> Trainer:
    """The trainer of `config` (validated here, before anything compiles).

    With `config.task.env` (`jaxmarl:NAME` or `package.module:factory`) or `env_fn`, it trains on that own env:
    a JaxMARL-style `MultiAgentEnv` inside the jitted collector, a PettingZoo `ParallelEnv` through the host
    collector; otherwise on the built-in scenario(s).
    """
    config = resolve_with(config, env_fn)
    if not config.task.env:
        return built_in_trainer(config)
    from demaddpg.training.host_env import cached_own_factory, own_jax_env, take_probe

    factory = env_fn if env_fn is not None else cached_own_factory(config)
    jax_env = own_jax_env(config, factory)
    if jax_env is not None:
        return jax_trainer(config, jax_env)
    return host_trainer(config, factory, first_env=take_probe(factory))


KEPT_TRAINERS = 8
"""How many built-in trainers a process keeps for `built_in_trainer` (each holds its compiled programs)."""

_kept_trainers: OrderedDict[str, Trainer] = OrderedDict()


def built_in_trainer(config: TrainConfig) -> Trainer:
    """`jax_trainer(config)` of a resolved config on the built-in scenarios, the same pieces again for a config
    that differs only in how its run is kept (run seed, run root, progress bar, checkpoint interval), so that
    training, resuming and evaluating one experiment in one process trace and compile its programs once."""
    neutral = config.replace(seed=0, run_root="runs", progress=False, checkpoint_every=1)
    key = json.dumps(dataclasses.asdict(neutral), sort_keys=True)
    trainer = _kept_trainers.pop(key, None) or jax_trainer(config)
    _kept_trainers[key] = trainer
    while len(_kept_trainers) > KEPT_TRAINERS:
        _kept_trainers.popitem(last=False)
    return trainer._replace(config=config)


@dataclass
class Progress:
    """Where a run stands after `chunks_done` chunks: pass it back to `train` to continue."""

    chunks_done: int
    state: TrainState
    history: list[dict]
    """One dict of numpy arrays ([S] each) per evaluation point so far."""


@dataclass
class TrainResult:
    progress: Progress
    final_eval: dict | None
    """Per-seed final evaluation ([S] arrays); None when the run stopped before its last chunk."""

    @property
    def finished(self) -> bool:
        return self.final_eval is not None

    @property
    def state(self) -> TrainState:
        return self.progress.state

    @property
    def history(self) -> list[dict]:
        return self.progress.history


def _stop_chunk(num_chunks: int, done: int, max_chunks: int | None) -> int:
    """The number of chunks done when a call that starts after `done` of `num_chunks` stops (`max_chunks` in it)."""
    return num_chunks if max_chunks is None else min(num_chunks, done + max_chunks)


def _check_max_chunks(max_chunks: int | None) -> None:
    if max_chunks is not None and max_chunks < 1:
        raise ValueError(f"max_chunks must be >= 1, got {max_chunks}")


def train(trainer: Trainer, key: jax.Array, on_chunk: Callable[[dict, Progress], None] | None = None,
          start: Progress | None = None, max_chunks: int | None = None) -> TrainResult:
    """Run the chunks of the experiment of run key `key`, then the final evaluation.

    `start` continues a saved `Progress` (same config and key); `max_chunks` stops after that many
    chunks of this call (no final evaluation unless the run is done). `on_chunk(metrics,
    progress)` sees every evaluation point and the state right after it; that state is donated
    to the next chunk, so read or save it there.
    """
    _check_max_chunks(max_chunks)
    plan, seeds = trainer.plan, trainer.config.run.seeds
    progress = start if start is not None else Progress(0, trainer.init(key), [])
    stop = _stop_chunk(plan.num_chunks, progress.chunks_done, max_chunks)
    for chunk in range(progress.chunks_done, stop):
        state, metrics = trainer.run_chunk(progress.state, chunk)
        metrics = {k: np.asarray(v) for k, v in jax.device_get(metrics).items()}
        segments = plan.segments_before(chunk) + plan.chunk_length(chunk)
        metrics["episode"] = np.full((seeds,), plan.episodes_done(segments))
        metrics["env_steps"] = np.full((seeds,), segments * plan.segment_transitions)
        progress = Progress(chunk + 1, state, progress.history + [metrics])
        if on_chunk is not None:
            on_chunk(metrics, progress)
    if progress.chunks_done < plan.num_chunks:
        return TrainResult(progress, None)
    final = jax.device_get(trainer.final_eval(progress.state, key))
    return TrainResult(progress, {k: np.asarray(v) for k, v in final.items()})


def make_train(config: TrainConfig, env_fn: Callable[[], object] | None = None) -> Callable[[jax.Array], TrainResult]:
    """PureJaxRL style: `make_train(config)(key) -> TrainResult`."""
    trainer = make_trainer(config, env_fn)
    return lambda key: train(trainer, key)


def seed_key_array(config: TrainConfig) -> jax.Array:
    """[S] per-seed keys of the run `config` describes."""
    return streams.seed_keys(jax.random.key(config.run.seed), config.run.seeds)


def state_template(trainer: Trainer) -> TrainState:
    """Shapes and dtypes (`jax.ShapeDtypeStruct` leaves) of the trainer's `TrainState`."""
    return jax.eval_shape(trainer.init, jax.random.key(0))


def load_checkpoint(run_dir: str, trainer: Trainer) -> tuple[Progress, list[dict], float]:
    """The last checkpoint of `run_dir` -> (progress, metrics.csv rows, training wall time in s); RunFileError
    naming the file, and what to do, when it does not load."""
    path = os.path.join(run_dir, rundir.CHECKPOINT)
    template = state_template(trainer)
    try:
        state, chunks, history, rows, elapsed = rundir.read_run_file(
            path, lambda data: rundir.state_from_bytes(data, template),
            "the training state of this run after its last chunk (flax msgpack)")
    except rundir.RunFileError as error:
        raise rundir.RunFileError(f"{error}; {RESTART_ADVICE.format(run_dir=run_dir)}") from None
    return Progress(chunks, state, history), rows, elapsed


RESTART_ADVICE = ("to train this run again from episode 0, keeping the old files aside, run "
                  "`demaddpg train --resume {run_dir} --restart`")


def load_run_learner(run_dir: str, env_fn: Callable[[], object] | None = None):
    """(trainer, learner of every seed) of a finished run directory (ValueError if it has no parameters)."""
    config = rundir.read_config(run_dir)
    path = os.path.join(run_dir, rundir.PARAMS)
    if not os.path.isfile(path):
        advice = (f"finish it with `demaddpg train --resume {run_dir}`"
                  if os.path.isfile(os.path.join(run_dir, rundir.CHECKPOINT)) else "it holds no checkpoint either")
        raise ValueError(f"{run_dir} has no final parameters ({rundir.PARAMS}); {advice}")
    trainer = make_trainer(config, env_fn)
    return trainer, rundir.load_learner(path, state_template(trainer).learner)


def train_run(config: TrainConfig, env_fn: Callable[[], object] | None = None, max_chunks: int | None = None) -> str:
    """Train `config` in a new SPEC §3 run directory under `config.run.run_root`; returns its path.

    With `max_chunks` the run stops after that many chunks, leaving a checkpoint that
    `resume_run` continues from. Nothing is created before every option is checked.
    """
    _check_max_chunks(max_chunks)
    trainer = make_trainer(config, env_fn)
    config = trainer.config
    path = rundir.new_run_directory(config.run.run_root, trainer.env_label, config.algo_label)
    try:
        with rundir.writer_lock(path):
            rundir.atomic_write(os.path.join(path, rundir.CONFIG), rundir.config_to_json(config))
            _drive(trainer, path, None, [], 0.0, max_chunks)
    except BaseException:
        if not os.path.isfile(os.path.join(path, rundir.CHECKPOINT)) and not rundir.has_progress(path):
            import shutil

            shutil.rmtree(path, ignore_errors=True)  # nothing to resume: leave no half-made directory
        raise
    return path


def train_in(config: TrainConfig, run_dir: str, env_fn: Callable[[], object] | None = None,
             max_chunks: int | None = None) -> str:
    """Train `config` in the fixed directory `run_dir`: from scratch when it holds no run, else resumed
    from its checkpoint (ValueError if the saved config differs), and left alone when finished.
    For grids of runs whose directory names say what they are. `max_chunks` as in `resume_run`."""
    _check_max_chunks(max_chunks)
    wanted = resolve_with(config, env_fn)
    rundir.make_directory(run_dir)
    with rundir.writer_lock(run_dir):
        if os.path.isfile(os.path.join(run_dir, rundir.CONFIG)):
            saved = rundir.read_config(run_dir)
            if wanted.replace(run_root=saved.run.run_root, progress=saved.run.progress) != saved:
                raise ValueError(f"{run_dir} holds a run of another config; remove it or choose another directory")
            _continue(run_dir, env_fn, max_chunks, progress_bar=config.run.progress)
        else:
            rundir.atomic_write(os.path.join(run_dir, rundir.CONFIG), rundir.config_to_json(wanted))
            _continue(run_dir, env_fn, max_chunks)
    return run_dir


def resume_run(run_dir: str, env_fn: Callable[[], object] | None = None, max_chunks: int | None = None,
               progress_bar: bool | None = None, restart: bool = False) -> str:
    """Continue the interrupted run in `run_dir` from its last checkpoint; a finished run is left as it is.
    Returns `run_dir`.

    A run that has no checkpoint yet starts from episode 0 only if it has recorded nothing either; one whose
    metrics or checkpoint would be lost is refused (RunFileError), unless `restart`, which moves its files
    into RUN/set_aside/<time>/ and trains it again from episode 0. The run's own config.json decides
    everything; `progress_bar` only overrides the progress bar. Own-env runs made from Python need their
    `env_fn` again (CLI runs re-import `--env`). The run directory's writer lock is held throughout.
    """
    _check_max_chunks(max_chunks)
    rundir.read_config(run_dir)
    if os.path.isfile(os.path.join(run_dir, rundir.POLICY)) and not any(
            os.path.isfile(os.path.join(run_dir, name)) for name in (rundir.CHECKPOINT, rundir.PARAMS)):
        raise rundir.RunFileError(
            f"{run_dir} is a policy directory (actors only, as `demaddpg export` writes them), not a run to resume; "
            f"evaluate it with `demaddpg evaluate {run_dir}`, or train a new run with `demaddpg train` and its options")
    if rundir.is_finished(run_dir):
        if restart:
            raise rundir.RunFileError(f"{run_dir} is finished (final_eval.json exists); --restart retrains interrupted "
                                      "runs only: train a new run instead, so the finished one stays as it is")
        return run_dir
    with rundir.writer_lock(run_dir):
        _continue(run_dir, env_fn, max_chunks, progress_bar, restart)
    return run_dir


def _continue(run_dir: str, env_fn, max_chunks: int | None, progress_bar: bool | None = None,
              restart: bool = False) -> None:
    """The body of `resume_run`, for a caller that holds the writer lock."""
    config = rundir.read_config(run_dir)
    if rundir.is_finished(run_dir):
        return
    if progress_bar is not None:
        config = config.replace(progress=progress_bar)
    trainer = make_trainer(config, env_fn)
    if restart:
        print(f"note: restarting {run_dir} from episode 0; its earlier files are in {rundir.set_aside(run_dir)}")
    checkpoint = os.path.join(run_dir, rundir.CHECKPOINT)
    if os.path.isfile(checkpoint):
        start, rows, elapsed = load_checkpoint(run_dir, trainer)
    elif rundir.has_progress(run_dir):
        raise rundir.RunFileError(f"{run_dir} has training results ({rundir.METRICS}) but no {rundir.CHECKPOINT} to "
                                  f"continue from, so resuming would silently start over; restore the checkpoint, "
                                  f"or {RESTART_ADVICE.format(run_dir=run_dir)}")
    else:
        start, rows, elapsed = None, [], 0.0
    _drive(trainer, run_dir, start, rows, elapsed, max_chunks)


def _drive(trainer: Trainer, run_dir: str, start: Progress | None, rows: list[dict], elapsed: float,
           max_chunks: int | None) -> None:
    """Train from `start`, checkpointing every `checkpoint_every` chunks, and finish the run directory when done.

    At a checkpoint the checkpoint is written first, then metrics.csv, then the TensorBoard points of the
    chunks since the last one: an interruption between them loses at most those points, and metrics.csv
    is always rewritten from the checkpoint's rows, so a resumed run never duplicates a row or a point,
    and nothing is recorded that the checkpoint does not hold.
    """
    from tensorboardX import SummaryWriter
    from tqdm import tqdm

    config, plan = trainer.config, trainer.plan
    rows = list(rows)
    metrics_path = os.path.join(run_dir, rundir.METRICS)
    if start is not None:
        rundir.write_metrics_csv(metrics_path, rows)
    for note in plan.notes:
        print(f"note: {note}")
    writer = SummaryWriter(os.path.join(run_dir, "tensorboard"))
    begin = time.time()
    done = 0 if start is None else start.chunks_done
    total_episodes = plan.episodes_done(plan.total_segments)
    bar = tqdm(total=total_episodes, initial=plan.episodes_done(plan.segments_before(done)), unit="ep",
               disable=not config.run.progress, desc=config.algo_label)

    last = _stop_chunk(plan.num_chunks, done, max_chunks)
    unlogged: list[dict] = []  # the chunks' metrics since the last checkpoint, for TensorBoard

    def on_chunk(metrics: dict, progress: Progress) -> None:
        wall = elapsed + time.time() - begin
        episode = int(metrics["episode"][0])
        rows.extend(rundir.metric_rows(metrics, config.run.seeds, wall))
        unlogged.append(metrics)
        if progress.chunks_done % config.run.checkpoint_every == 0 or progress.chunks_done == last:
            rundir.atomic_write(os.path.join(run_dir, rundir.CHECKPOINT), rundir.checkpoint_bytes(
                progress.state, progress.chunks_done, progress.history, rows, wall))
            rundir.write_metrics_csv(metrics_path, rows)
            for logged in unlogged:
                rundir.log_scalars(writer, logged, config.run.seeds, int(logged["episode"][0]))
            unlogged.clear()
        steps = (int(metrics["env_steps"][0]) - plan.segments_before(done) * plan.segment_transitions) * config.run.seeds
        bar.update(episode - bar.n)
        bar.set_postfix({"steps/s": f"{steps / max(time.time() - begin, 1e-9):.0f}",
                         "G": f"{np.nanmean(metrics['train_global_return']):.2f}",
                         "L": f"{np.nanmean(metrics['train_local_return']):.2f}",
                         "evalG": f"{np.nanmean(metrics['global_return']):.2f}"})

    result = train(trainer, jax.random.key(config.run.seed), on_chunk, start=start, max_chunks=max_chunks)
    bar.close()
    writer.close()
    if not result.finished:
        return
    rundir.save_learner(os.path.join(run_dir, rundir.PARAMS), result.state.learner)
    rundir.write_actors(run_dir, result.state.learner.actors, range(config.run.seeds), run_dir)
    rundir.write_final_eval(run_dir, result.final_eval, trainer.env_label, config.algo_label,
                            config.evaluation.final_eval_episodes, config.run.seeds, elapsed + time.time() - begin)


__all__ = ["Progress", "TrainResult", "load_checkpoint", "load_run_learner", "make_train", "make_trainer",
           "resume_run", "seed_key_array", "state_template", "train", "train_in", "train_run"]
