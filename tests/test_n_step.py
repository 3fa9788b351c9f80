"""The global critic's n-step targets (`--global-n-step`): hand-worked returns, the loss that
uses them, and a trainer that stores and learns from them."""

from __future__ import annotations


import jax
import jax.numpy as jnp
import numpy as np
import pytest

from demaddpg.algos import de_maddpg
from demaddpg.algos.replay import NStepTarget, n_step_targets
from demaddpg.training.config import train_config
from demaddpg.training.loop import make_trainer
from test_algos import GAMMA, B, constant_output, de_init, global_critic_loss, hand_batch, make_spec

pytestmark = pytest.mark.usefixtures("fast_compile")


def test_n_step_targets_stop_at_episode_ends_termination_and_the_segment_end():
    # One env, 5 steps: episode A = steps 0-1 (truncated), B = steps 2-3 (terminates at 3), C starts at 4.
    reward = jnp.array([1.0, 2.0, 3.0, 4.0, 5.0])[:, None]
    terminated = jnp.array([0.0, 0.0, 0.0, 1.0, 0.0])[:, None]
    episode_over = jnp.array([False, True, False, True, False])[:, None]
    next_obs = (10.0 + jnp.arange(5.0)).reshape(5, 1, 1, 1)  # s'_t is "10 + t"
    got = n_step_targets(reward, terminated, episode_over, next_obs, 0.5, 3)
    # t=0: 2 steps left in A: 1 + .5*2, bootstrap from s'_1 with .5^2.  t=1: 2, s'_1, .5.
    # t=2: 3 + .5*4, then B terminated: discount 0.  t=3: 4, discount 0.  t=4: segment ends: 5, s'_4, .5.
    np.testing.assert_allclose(got.reward[:, 0], [2.0, 2.0, 5.0, 4.0, 5.0])
    np.testing.assert_allclose(got.discount[:, 0], [0.25, 0.5, 0.0, 0.0, 0.5])
    np.testing.assert_allclose(got.next_obs[:, 0, 0, 0], [11.0, 11.0, 13.0, 13.0, 14.0])


def test_one_step_targets_are_the_transitions_own():
    reward, terminated = jnp.array([[1.0], [2.0]]), jnp.array([[1.0], [0.0]])
    next_obs = jnp.arange(2.0).reshape(2, 1, 1, 1)
    got = n_step_targets(reward, terminated, jnp.array([[True], [False]]), next_obs, 0.9, 1)
    np.testing.assert_allclose(got.reward, reward)
    np.testing.assert_allclose(got.discount, [[0.0], [0.9]])
    np.testing.assert_allclose(got.next_obs, next_obs)


def test_global_loss_bootstraps_from_the_n_step_target():
    spec = make_spec(target_noise=0.0)
    learner = de_init(spec, jax.random.key(0))
    learner = learner.replace(target_global_critic=constant_output(learner.target_global_critic, [0.7, -0.3]))
    online = constant_output(learner.global_critic, [0.2, 0.4])
    batch = hand_batch()
    batch = batch.replace(global_n_step=NStepTarget(jnp.array([3.0, -2.0]), batch.next_obs, jnp.array([0.0, 0.25])))
    loss, _ = global_critic_loss(spec, online, learner, batch, jnp.ones(B), jax.random.key(1))
    y = np.array([3.0, -2.0 + 0.25 * -0.3])  # the stored n-step reward and discount, not r_g and γ
    np.testing.assert_allclose(loss, np.mean((0.2 - y) ** 2) + np.mean((0.4 - y) ** 2), rtol=1e-6)
    one_step, _ = global_critic_loss(spec, online, learner, hand_batch(), jnp.ones(B), jax.random.key(1))
    assert not np.isclose(loss, one_step)
    assert GAMMA != 0.25


@pytest.mark.slow  # compiles and trains an n-step trainer
def test_trainer_stores_n_step_targets_and_trains():
    config = train_config(algo="de_maddpg", td3=True, per=True, episodes=8, num_envs=2, batch_size=32, hidden=(16,),
                         buffer_size=150, eval_every=4, eval_episodes=2, final_eval_episodes=2, learning_starts=50,
                         global_n_step=3, guided_fraction=0.5, progress=False)
    trainer = make_trainer(config)
    state = trainer.init(jax.random.key(0))
    for chunk in range(2):
        state, metrics = trainer.run_chunk(state, chunk)
    stored = jax.tree.map(lambda x: np.asarray(x[0]), state.buffer.data)
    size = int(state.buffer.size[0])
    assert size == 150 and np.all(np.isfinite(np.asarray(metrics["critic_loss"])))
    # Every stored discount is γ^m (m <= 3) or 0, and m = 1 targets equal the one-step ones.
    gammas = [config.algorithm.gamma**m for m in (1, 2, 3)] + [0.0]
    assert np.all(np.min(np.abs(stored.global_n_step.discount[:, None] - np.array(gammas)), axis=1) < 1e-6)
    assert np.any(np.isclose(stored.global_n_step.discount, config.algorithm.gamma**3))
    with pytest.raises(ValueError, match="de_maddpg"):
        make_trainer(config.replace(algo="maddpg"))


@pytest.mark.slow  # compiles a guided trainer
def test_guided_segments_follow_the_greedy_blocker_with_the_same_noise():
    from demaddpg.envs import make
    from demaddpg.envs.heuristics import greedy_policy
    from demaddpg.training.collectors import guided_actions

    env = make("shopping_mall")
    _, states = jax.vmap(env.reset)(jax.random.split(jax.random.key(0), 3))
    explored = jax.random.uniform(jax.random.key(1), (3, env.num_agents, env.action_dim), minval=-1, maxval=1)
    noise = 0.3 * jax.random.normal(jax.random.key(2), explored.shape)
    guided = jnp.array([True, False, True])
    got = np.asarray(guided_actions(env, states, explored, noise, guided, jnp.bool_(False)))
    for i in range(3):
        state = jax.tree.map(lambda x: x[i], states)
        expected = np.clip(np.asarray(greedy_policy(None, env, state, None)) + np.asarray(noise[i]), -1, 1)
        np.testing.assert_allclose(got[i], expected if guided[i] else np.asarray(explored[i]), rtol=1e-6, atol=1e-7)
    warm = guided_actions(env, states, explored, noise, guided, jnp.bool_(True))  # acting at random: untouched
    np.testing.assert_array_equal(np.asarray(warm), np.asarray(explored))


def test_guided_fraction_is_checked():
    with pytest.raises(ValueError, match="guided_fraction"):
        make_trainer(train_config(guided_fraction=1.5, episodes=8))
