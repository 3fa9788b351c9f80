"""What a run carries between chunks (`TrainState`) and the trainer's pure functions (`Trainer`)."""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
from flax import struct

from demaddpg.algos.common import AlgoSpec
from demaddpg.algos.replay import ReplayState
from demaddpg.training import streams
from demaddpg.training.config import TrainConfig
from demaddpg.training.schedule import Plan


@struct.dataclass
class TrainState:
    """The complete training state of every seed (leading axis [S]) after some segments.

    Continuing from it is the same as never having stopped (for own PettingZoo envs: whose
    episodes restart at every chunk from seeds derived from the run key)."""

    learner: Any
    """The algorithm's `Learner` (networks, targets, optimiser states)."""
    buffer: ReplayState
    key: jax.Array
    """[S] training key stream: exploration noise and minibatches."""
    eval_key: jax.Array
    """[S] periodic-evaluation key stream (salted with the chunk index)."""
    collector: Any
    """What the collector carries across chunks: env states, observations and running returns of
    the JAX envs; `None` for own PettingZoo envs (their episodes restart at every chunk)."""
    segment: jax.Array
    """[] int32: segments (rollout + training phase) done, the same for every seed."""


class HostPlay(NamedTuple):
    """What `evaluate --baselines` plays on an own PettingZoo env (`collectors.host_trainer`)."""

    agents: tuple[str, ...]
    """The env's agents, in the order of the agent axis."""
    baselines: tuple[str, ...]
    """The yardsticks it has (`host_env.host_policies`): random, and noop where every Box holds 0."""
    play: Callable[..., Any]
    """`play(actors [S], keys [S], episodes, baseline=None) -> host_env.HostEpisodes [S, E]`: the learned
    policies, or the yardstick `baseline`, on each seed's evaluation episodes."""


class Trainer(NamedTuple):
    """A run's pure pieces, PureJaxRL style: `init(run_key)`, `run_chunk(state, chunk)`, `final_eval(state, run_key)`."""

    config: TrainConfig
    """The resolved config."""
    plan: Plan
    spec: AlgoSpec
    init: Callable[[jax.Array], TrainState]
    """`init(run_key) -> TrainState` of every seed."""
    run_chunk: Callable[[TrainState, int], tuple[TrainState, dict]]
    """`run_chunk(state, chunk) -> (state, metrics)`: chunk `chunk`'s segments, then an evaluation;
    metrics are [S] arrays (evaluation, training returns, mean losses). The state passed in is
    donated (JAX envs): read or save it before."""
    evaluate: Callable[[Any, jax.Array, int], dict]
    """`evaluate(actors [S], keys [S], episodes) -> per-seed means` of the deterministic policies."""
    env_label: str
    """Scenario label, or the own env's name."""
    env: Any = None
    """The JAX env the collector steps (a built-in `Env` or an own `JaxEnv`); None for own PettingZoo envs."""
    host: HostPlay | None = None
    """Own PettingZoo envs: their evaluation episodes, learned or a yardstick's (None for JAX envs)."""

    def final_eval(self, state: TrainState, run_key: jax.Array) -> dict:
        """Per-seed evaluation of the final policies on the FINAL_EVAL key stream -> [S] arrays."""
        keys = streams.streams(streams.seed_keys(run_key, self.config.run.seeds), streams.FINAL_EVAL)
        return self.evaluate(state.learner.actors, keys, self.config.evaluation.final_eval_episodes)
