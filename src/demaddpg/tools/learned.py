"""Small committed policies: a run's actors (one seed) with the config that made them.

`export_policy(run_dir, out_dir)` writes `config.json` and `actors.msgpack` (the actors only, a
few hundred kB; no critics, optimisers or replay); `load_policy(out_dir)` gives back the env,
the deterministic `Policy` and the config, for evaluation beside the scripted policies and for
animation. `make demo` uses the one under `results/learned/`.
"""

from __future__ import annotations

import os

import jax
import numpy as np
from flax import serialization

from demaddpg.training import rundir
from demaddpg.training.collectors import learned_policy
from demaddpg.training.config import TrainConfig, make_env
from demaddpg.training.loop import load_run_learner, make_trainer, state_template

ACTORS = "actors.msgpack"


def seed_actors(run_dir: str, seed_index: int = 0):
    """(trainer, actors of seed `seed_index`) of a finished run (ValueError for a seed it does not have)."""
    trainer, learner = load_run_learner(run_dir)
    if not 0 <= seed_index < trainer.config.seeds:
        raise ValueError(f"seed_index must be in [0, {trainer.config.seeds}), got {seed_index}")
    return trainer, jax.tree.map(lambda x: np.asarray(x[seed_index]), learner.actors)


def export_policy(run_dir: str, out_dir: str, seed_index: int = 0) -> str:
    """Write seed `seed_index`'s actors of a finished run and its config to `out_dir`."""
    trainer, actors = seed_actors(run_dir, seed_index)
    if trainer.config.env:
        raise ValueError("only runs on the built-in scenarios can be exported")
    os.makedirs(out_dir, exist_ok=True)
    rundir.atomic_write(os.path.join(out_dir, ACTORS), serialization.to_bytes(actors))
    rundir.atomic_write(os.path.join(out_dir, rundir.CONFIG), rundir.config_to_json(trainer.config))
    return out_dir


def load_policy(policy_dir: str):
    """(env, Policy, config) of an exported policy."""
    config: TrainConfig = rundir.read_config(policy_dir)
    trainer = make_trainer(config)
    template = jax.tree.map(lambda s: np.zeros(s.shape[1:], s.dtype), state_template(trainer).learner.actors)
    with open(os.path.join(policy_dir, ACTORS), "rb") as f:
        actors = serialization.from_bytes(template, f.read())
    return make_env(trainer.config), learned_policy(trainer.spec, actors), trainer.config
