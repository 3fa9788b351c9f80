"""The independent key streams folded out of each seed's key (all in one place).

Seed s of a run with seed `config.run.seed` has the key `split(key(config.run.seed), seeds)[s]`; each
use below folds in its own stream number, so evaluation keys never overlap training keys.
"""

from __future__ import annotations

import jax

TRAIN, EVAL, FINAL_EVAL, INIT, TEST, HOST_RESET = 0, 1, 2, 3, 4, 5
"""TRAIN: exploration and minibatches; EVAL: periodic evaluation (salted with the chunk); FINAL_EVAL:
final_eval.json; INIT: networks and first env states; TEST: `demaddpg evaluate` (salted with its
--seed); HOST_RESET: reset seeds of own PettingZoo envs (salted with the chunk)."""


def seed_keys(run_key: jax.Array, seeds: int) -> jax.Array:
    """[S] per-seed keys of a run."""
    return jax.random.split(run_key, seeds)


def stream(seed_key: jax.Array, number: int, *salts: int) -> jax.Array:
    """Key of stream `number` of one seed, optionally salted (e.g. with a chunk index)."""
    key = jax.random.fold_in(seed_key, number)
    for salt in salts:
        key = jax.random.fold_in(key, salt)
    return key


def streams(seed_keys_: jax.Array, number: int, *salts: int) -> jax.Array:
    """`stream` of every seed: [S] keys."""
    return jax.vmap(lambda k: stream(k, number, *salts))(seed_keys_)
