"""Learning checks (slow): DE-MADDPG beats random on the dense local reward, and the `protect`
preset beats doing nothing on the global reward of a scene easy enough to learn in minutes, by
several standard errors of the paired difference."""

from __future__ import annotations


import jax
import numpy as np
import pytest

from demaddpg.envs.heuristics import policy_fn
from demaddpg.envs.rollout import episode_stats
from demaddpg.training import train_config, make_env, make_trainer, train
from demaddpg.training.collectors import learned_policy
from demaddpg.training.config import PRESETS

pytestmark = pytest.mark.slow

BUDGET = dict(num_envs=8, batch_size=256, learning_starts=1000, eval_episodes=64, final_eval_episodes=256,
              progress=False)
"""A budget sized to the small checks below (every test here starts from it)."""
BASE = train_config(algo="de_maddpg", td3=True, seeds=1, **BUDGET)

EASY_SCENE = {
    # One bystander standing still 0.3 from a VIP held still, at 65°, 25° from guard 0's start
    # (no contact, not blocked): unprotected it threatens 0.01 ** (0.3 / 0.4) = 0.0316 every
    # step, i.e. −0.79 per episode; guard 0 blocks it after moving about 0.05.
    "num_bystanders": "1", "num_visible": "1", "bystander_start": "((0.1268, 0.2719),)",
    "vip_start": "(0.0, 0.0)", "vip_force": "0.0", "walker_force": "0.0", "occlusion": "'body'",
}


def rollout_returns(env, policy, key, episodes: int = 256):
    """Mean global and local return of `policy(key, obs) -> actions` over `episodes` episodes."""

    def episode(key):
        k_reset, k_run = jax.random.split(key)
        obs, state = env.reset(k_reset)

        def step(carry, k):
            obs, state = carry
            k_act, k_env = jax.random.split(k)
            obs, state, reward, _, _ = env.step(k_env, state, policy(k_act, obs))
            return (obs, state), (reward.global_, reward.local.sum())

        _, (g, l) = jax.lax.scan(step, (obs, state), jax.random.split(k_run, env.max_steps))
        return g.sum(), l.sum()

    g, l = jax.jit(jax.vmap(episode))(jax.random.split(key, episodes))
    return float(g.mean()), float(l.mean())


def test_local_return_beats_random_on_shopping_mall():
    config = BASE.replace(scenario="shopping_mall", episodes=480, eval_every=160)
    result = train(make_trainer(config), jax.random.key(0))
    env = make_env(config)
    random = lambda k, obs: jax.random.uniform(k, (env.num_agents, 2), minval=-1.0, maxval=1.0)
    _, random_local = rollout_returns(env, random, jax.random.key(1))
    learned_local = float(result.final_eval["local_return"][0])
    # Random guards leave the band almost at once (≈ −80 of the worst −100); trained ones stay in it.
    assert learned_local > random_local + 0.3 * abs(random_local), (learned_local, random_local)


def test_protect_preset_beats_noop_on_easy_scene_by_several_standard_errors():
    # The preset as users get it (TD3+PER, 5-step global targets, clipped local targets), only the
    # budget shrunk to the scene; judged on 256 evaluation episodes that noop plays on the same keys.
    config = PRESETS["protect"].replace(**BUDGET, seeds=3, scenario="shopping_mall", episodes=1600,
                                 eval_every=320, env_overrides=EASY_SCENE)
    trainer = make_trainer(config)
    result = train(trainer, jax.random.key(0))
    env = make_env(config)
    key = jax.random.key(1)
    learned = jax.jit(jax.vmap(lambda a: episode_stats(env, learned_policy(trainer.spec, a), key, 256)))(
        result.state.learner.actors)
    noop = jax.jit(lambda: episode_stats(env, policy_fn("noop"), key, 256))()
    noop_global = float(noop.global_return.mean())
    assert noop_global < -0.5, noop_global  # the scene really threatens the VIP when nobody moves
    gain = np.asarray(learned.global_return, np.float64).mean(axis=1) - noop_global  # [S], same episodes
    standard_error = gain.std(ddof=1) / np.sqrt(gain.size)
    # Measured (this config, key 0): gains 0.678, 0.689, 0.682 of noop's −0.783 (greedy −0.032); the
    # paper's one-step, unclipped TD3+PER on the same budget and keys: see docs/findings.md §8.
    assert np.all(gain > 0.5 * abs(noop_global)), (gain, noop_global)
    assert gain.mean() > 3.0 * standard_error, (gain, standard_error)
    # ... while the guards keep the band: a guard out of it loses 1 per step, here at most half a step per episode.
    assert np.asarray(learned.local_return).mean() > -0.5, learned.local_return.mean(axis=1)
