"""The PettingZoo parallel interface over the JAX core (issue 3)."""

import warnings

import jax
import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.test import parallel_api_test
from pettingzoo.test.seed_test import parallel_seed_test

from demaddpg.envs import make
from demaddpg.envs.pettingzoo_env import parallel_env
from demaddpg.envs.scenarios import SCENARIOS


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_parallel_api_test_passes_without_warnings(scenario):
    env = parallel_env(scenario)
    assert isinstance(env, ParallelEnv)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        parallel_api_test(env, num_cycles=60)


def test_seeding_is_deterministic():
    parallel_seed_test(lambda: parallel_env("street"), num_cycles=30)


def test_spaces_and_agents():
    env = parallel_env("shopping_mall", num_guards=3)
    assert env.possible_agents == ["guard_0", "guard_1", "guard_2"]
    obs_space, act_space = env.observation_space("guard_1"), env.action_space("guard_1")
    assert isinstance(obs_space, spaces.Box) and obs_space.shape == (8 + 20 + 4,) and obs_space.dtype == np.float32
    assert isinstance(act_space, spaces.Box) and act_space.shape == (2,)
    np.testing.assert_array_equal(act_space.low, -1.0)
    np.testing.assert_array_equal(act_space.high, 1.0)


def test_steps_follow_the_jax_core_with_the_documented_key_chain():
    seed, scenario = 5, "pie_in_the_face"
    env = parallel_env(scenario)
    core = make(scenario)
    obs, infos = env.reset(seed=seed)
    key = jax.random.key(seed)
    key, reset_key = jax.random.split(key)
    core_obs, state = core.reset(reset_key)
    core_step = jax.jit(core.step)
    for i, agent in enumerate(env.agents):
        np.testing.assert_allclose(obs[agent], np.asarray(core_obs[i]), atol=1e-6)
        assert obs[agent].dtype == np.float32
    rng = np.random.default_rng(0)
    for t in range(core.max_steps):
        actions = rng.uniform(-1, 1, (4, 2)).astype(np.float32)
        obs, rewards, terms, truncs, infos = env.step({f"guard_{i}": actions[i] for i in range(4)})
        key, step_key = jax.random.split(key)
        core_obs, state, reward, done, info = core_step(step_key, state, actions)
        alpha = core.params.alpha
        for i in range(4):
            agent = f"guard_{i}"
            np.testing.assert_allclose(obs[agent], np.asarray(core_obs[i]), atol=1e-5)
            expected = alpha * float(reward.global_) + (1 - alpha) * float(reward.local[i])
            assert rewards[agent] == pytest.approx(expected, abs=1e-6)
            assert infos[agent]["global_reward"] == pytest.approx(float(reward.global_), abs=1e-6)
            assert infos[agent]["global_reward"] == pytest.approx(-infos[agent]["residual_threat"], abs=1e-6)
            assert infos[agent]["local_reward"] == float(reward.local[i])
            assert infos[agent]["total_threat"] == pytest.approx(float(info["total_threat"]), abs=1e-6)
            assert infos[agent]["total_threat"] >= infos[agent]["residual_threat"] - 1e-6
        assert not any(terms.values())
        assert all(truncs.values()) == (t == core.max_steps - 1)
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_same_seed_same_episode_and_unseeded_resets_differ():
    a, b = parallel_env("random_landmarks"), parallel_env("random_landmarks")
    obs_a, _ = a.reset(seed=3)
    obs_b, _ = b.reset(seed=3)
    np.testing.assert_array_equal(obs_a["guard_0"], obs_b["guard_0"])
    next_a, _ = a.reset()
    assert not np.array_equal(next_a["guard_0"], obs_a["guard_0"]), "an unseeded reset continues the key chain"
    fresh, _ = parallel_env("random_landmarks").reset()
    assert fresh["guard_0"].shape == (34,)


def test_bad_actions_raise_clear_errors():
    env = parallel_env("street")
    env.reset(seed=0)
    good = {a: np.zeros(2, np.float32) for a in env.agents}
    with pytest.raises(ValueError, match=r"missing: \['guard_3'\]"):
        env.step({a: v for a, v in good.items() if a != "guard_3"})
    with pytest.raises(ValueError, match=r"unknown: \['guard_9'\]"):
        env.step(dict(good, guard_9=np.zeros(2)))
    with pytest.raises(ValueError, match=r"shape \(2,\), got shape \(3,\)"):
        env.step(dict(good, guard_1=np.zeros(3)))
    with pytest.raises(ValueError, match="numeric"):
        env.step(dict(good, guard_1="left"))
    with pytest.raises(ValueError, match="finite"):
        env.step(dict(good, guard_0=np.array([np.nan, 0.0])))
    with pytest.raises(ValueError, match="dict"):
        env.step([np.zeros(2)] * 4)
    env.step(good)  # the rejected calls left the episode untouched
    with pytest.raises(RuntimeError, match="reset"):
        parallel_env("street").step(good)
    with pytest.raises(ValueError, match="render_mode"):
        parallel_env("street", render_mode="human")
    with pytest.raises(ValueError, match="valid scenarios"):
        parallel_env("moon")


def test_rgb_array_render():
    env = parallel_env("shopping_mall", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (400, 400, 3) and frame.dtype == np.uint8
    from demaddpg.envs.render import COLOURS, Renderer

    # The frame is the core renderer's drawing of the env's current state, guards and VIP included.
    np.testing.assert_array_equal(frame, Renderer(env.env.params).draw(env._state))
    guard = np.array([int(COLOURS["guard"][i:i + 2], 16) for i in (1, 3, 5)])
    assert np.all(np.abs(frame.astype(int) - guard) <= 12, axis=-1).sum() > 100
    env.close()
    with pytest.warns(UserWarning, match="render_mode"):
        assert parallel_env("shopping_mall").render() is None
