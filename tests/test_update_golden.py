"""The update phases give the same losses and parameters as the committed reference (to float
tolerance): speed work on the algorithm files must not change what they compute.

`tests/data/update_golden.npz` holds, for every variant, the mean losses and every parameter
leaf after two training phases on a fixed buffer, computed by the straightforward formulation
(DE-MADDPG's actor objective evaluating Q_g,1 on N explicit joint actions) before the faster one
replaced it. Regenerate only when an update is meant to change: `python tests/test_update_golden.py`.
"""

from __future__ import annotations

import os
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from demaddpg.algos import algorithm
from demaddpg.algos.common import AlgoSpec
from demaddpg.algos.options import AlgorithmOptions
from demaddpg.algos.replay import Transition, prioritised_replay, uniform_replay

GOLDEN = os.path.join(os.path.dirname(__file__), "data", "update_golden.npz")
N, O, A, G, CAPACITY, BATCH = 3, 5, 2, 4, 256, 64
VARIANTS = {
    "de_maddpg+td3+per": dict(algo="de_maddpg", td3=True, per=True, critic_steps=4, actor_steps=2),
    "de_maddpg+uvfa": dict(algo="de_maddpg", td3=False, per=False, uvfa=True, critic_steps=4, actor_steps=2),
    "maddpg+per": dict(algo="maddpg", td3=False, per=True, critic_steps=2, actor_steps=2),
    "matd3": dict(algo="matd3", td3=True, per=False, critic_steps=4, actor_steps=2),
}


def _spec(fields: dict) -> AlgoSpec:
    spec = AlgoSpec(AlgorithmOptions(hidden=(16, 16)), num_agents=N, obs_dim=O, action_dim=A, goal_dim=G, critic_steps=1,
                    actor_steps=1, batch_size=BATCH)
    return spec.replace(**fields)


def _buffer(replay):
    k = jax.random.split(jax.random.key(7), 6)
    data = Transition(
        obs=jax.random.normal(k[0], (CAPACITY, N, O)),
        actions=jax.random.uniform(k[1], (CAPACITY, N, A), minval=-1, maxval=1),
        reward_global=-jax.random.uniform(k[2], (CAPACITY,)), reward_local=-jnp.round(jax.random.uniform(k[3], (CAPACITY, N))),
        reward_total=-jax.random.uniform(k[4], (CAPACITY, N)), next_obs=jax.random.normal(k[5], (CAPACITY, N, O)),
        terminated=(jnp.arange(CAPACITY) % 25 == 24).astype(jnp.float32), goal=jnp.tile(jnp.eye(G)[2], (CAPACITY, 1)),
    )
    return replay.add(replay.init(jax.tree.map(lambda x: x[0], data)), data)


def run_variant(name: str) -> dict[str, np.ndarray]:
    """Losses of two phases and every parameter leaf after them, as flat named arrays."""
    spec = _spec(VARIANTS[name])
    algo = algorithm(spec.algorithm.algo)
    replay = prioritised_replay(CAPACITY, BATCH) if spec.algorithm.per else uniform_replay(CAPACITY, BATCH)
    learner, buffer = algo.init(spec, jax.random.key(1)), _buffer(replay)
    phase = jax.jit(lambda l, b, k: algo.train_phase(spec, replay, l, b, k, jnp.float32(0.5)))
    out = {}
    for i in range(2):
        learner, buffer, losses = phase(learner, buffer, jax.random.key(10 + i))
        out.update({f"{name}/phase{i}/{k}": np.asarray(v) for k, v in losses.items()})
    for path, leaf in jax.tree_util.tree_leaves_with_path(learner):
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            out[f"{name}/learner{jax.tree_util.keystr(path)}"] = np.asarray(leaf)
    return out


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_phase_matches_the_reference_formulation(name):
    golden = np.load(GOLDEN)
    got = run_variant(name)
    expected = {k: golden[k] for k in golden.files if k.startswith(name + "/")}
    assert sorted(got) == sorted(expected), "the learner's structure changed: regenerate the fixture on purpose"
    for key, value in expected.items():
        np.testing.assert_allclose(got[key], value, rtol=2e-4, atol=2e-5, err_msg=key)


if __name__ == "__main__":
    arrays = {}
    for variant in VARIANTS:
        arrays.update(run_variant(variant))
    np.savez_compressed(GOLDEN, **arrays)
    print(f"wrote {len(arrays)} arrays to {GOLDEN}", file=sys.stderr)
