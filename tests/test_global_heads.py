"""`--global-heads threat`: the global critic learns r_g = −T0 + (T0 − T) as two heads, the unprotected
threat's and the blocked threat's, each by its own TD target; Q_g is their sum. Hand-worked targets and
losses, the n-step sums, the actors climbing the sum, the stored blocked threat, and the refusals."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_algos import GAMMA, B, constant_output, de_init, global_critic_loss, hand_batch, make_spec

from demaddpg.algos import de_maddpg
from demaddpg.algos.common import central_inputs, global_bootstrap
from demaddpg.algos.replay import NStepTarget, n_step_targets
from demaddpg.envs import observation_layout
from demaddpg.training.config import make_env, resolve, train_config
from demaddpg.training.loop import make_trainer

pytestmark = pytest.mark.usefixtures("fast_compile")

BLOCKED = jnp.array([0.25, 0.1])
"""T0 − T of hand_batch's two samples (its r_g: 1.0, −0.5; the first terminates)."""


def threat_spec(**kw):
    return make_spec(target_noise=0.0, global_heads="threat", **kw)


def test_each_head_has_its_own_target_from_the_target_twin_of_the_lower_sum():
    spec = threat_spec()
    assert spec.global_heads == 2
    learner = de_init(spec, jax.random.key(0))
    # Target twins' heads (−T0 part, blocked part): twin 0 (−2.0, 0.5) sums to −1.5, twin 1 (−1.0, −0.8) to −1.8,
    # so twin 1 bootstraps both heads, though twin 0's first head is the lower one.
    learner = learner.replace(target_global_critic=constant_output(learner.target_global_critic,
                                                                   [[-2.0, 0.5], [-1.0, -0.8]]))
    online = constant_output(learner.global_critic, [[0.1, 0.2], [0.3, -0.1]])
    batch = hand_batch().replace(reward_blocked=BLOCKED)
    weights = jnp.array([0.5, 2.0])
    loss, td = global_critic_loss(spec, online, learner, batch, weights, jax.random.key(1))
    discount = np.array([0.0, GAMMA])  # the first sample terminated
    y_unprotected = np.array([1.0 - 0.25, -0.5 - 0.1]) + discount * -1.0  # r_g − (T0 − T) = −T0
    y_blocked = np.array([0.25, 0.1]) + discount * -0.8
    q = np.array([[0.1, 0.2], [0.3, -0.1]])  # [K, H]
    w = np.asarray(weights)
    expected = sum(np.mean(w * (q[k, 0] - y_unprotected) ** 2) + np.mean(w * (q[k, 1] - y_blocked) ** 2)
                   for k in range(2))
    np.testing.assert_allclose(loss, expected, rtol=1e-6)
    # PER's priority: |δ| of Q_g (the heads' sum), averaged over the twins.
    y_sum = y_unprotected + y_blocked
    np.testing.assert_allclose(td, (np.abs(0.3 - y_sum) + np.abs(0.2 - y_sum)) / 2, rtol=1e-6)
    # The heads' targets add up to the one-head target of r_g bootstrapped from that twin's Q_g.
    np.testing.assert_allclose(y_sum, np.array([1.0, -0.5]) + discount * -1.8, rtol=1e-6)


def test_one_head_with_the_same_sums_is_not_the_same_loss():
    """The split matters: one head fitting Q_g's targets is another loss on the same critic outputs."""
    spec = make_spec(target_noise=0.0)
    learner = de_init(spec, jax.random.key(0))
    learner = learner.replace(target_global_critic=constant_output(learner.target_global_critic, [-1.5, -1.8]))
    online = constant_output(learner.global_critic, [0.3, 0.2])
    one, _ = global_critic_loss(spec, online, learner, hand_batch(), jnp.ones(B), jax.random.key(1))
    y = np.array([1.0, -0.5 + GAMMA * -1.8])
    np.testing.assert_allclose(one, np.mean((0.3 - y) ** 2) + np.mean((0.2 - y) ** 2), rtol=1e-6)
    two_spec = threat_spec()
    two = de_init(two_spec, jax.random.key(0))
    two = two.replace(target_global_critic=constant_output(two.target_global_critic, [[-2.0, 0.5], [-1.0, -0.8]]))
    split, _ = global_critic_loss(two_spec, constant_output(two.global_critic, [[0.1, 0.2], [0.3, -0.1]]), two,
                                  hand_batch().replace(reward_blocked=BLOCKED), jnp.ones(B), jax.random.key(1))
    assert not np.isclose(split, one)


def test_the_bootstrap_splits_r_g_into_its_two_parts_one_step_and_n_step():
    batch = hand_batch().replace(reward_blocked=BLOCKED)
    rewards, _, discount = global_bootstrap(batch, GAMMA)
    np.testing.assert_allclose(rewards, [[0.75, 0.25], [-0.6, 0.1]], rtol=1e-6)
    np.testing.assert_allclose(rewards.sum(-1), batch.reward_global, rtol=1e-6)
    np.testing.assert_allclose(discount, [0.0, GAMMA])
    plain, _, _ = global_bootstrap(hand_batch(), GAMMA)
    np.testing.assert_allclose(plain, [[1.0], [-0.5]])
    n_step = batch.replace(global_n_step=NStepTarget(jnp.array([3.0, -2.0]), batch.next_obs, jnp.array([0.0, 0.25]),
                                                     jnp.array([0.5, 0.4])))
    rewards, _, discount = global_bootstrap(n_step, GAMMA)
    np.testing.assert_allclose(rewards, [[2.5, 0.5], [-2.4, 0.4]], rtol=1e-6)
    np.testing.assert_allclose(discount, [0.0, 0.25])


def test_the_n_step_blocked_threat_is_summed_over_the_same_steps_as_the_reward():
    # As test_n_step's hand-worked segment: episode A = steps 0-1, B = steps 2-3 (terminates), C = step 4.
    reward = jnp.array([1.0, 2.0, 3.0, 4.0, 5.0])[:, None]
    blocked = jnp.array([0.1, 0.2, 0.3, 0.4, 0.5])[:, None]
    terminated = jnp.array([0.0, 0.0, 0.0, 1.0, 0.0])[:, None]
    episode_over = jnp.array([False, True, False, True, False])[:, None]
    next_obs = (10.0 + jnp.arange(5.0)).reshape(5, 1, 1, 1)
    got = n_step_targets(reward, terminated, episode_over, next_obs, 0.5, 3, blocked)
    np.testing.assert_allclose(got.reward[:, 0], [2.0, 2.0, 5.0, 4.0, 5.0])
    np.testing.assert_allclose(got.blocked[:, 0], [0.1 + 0.5 * 0.2, 0.2, 0.3 + 0.5 * 0.4, 0.4, 0.5], rtol=1e-6)
    assert n_step_targets(reward, terminated, episode_over, next_obs, 0.5, 3).blocked is None


def test_the_actors_climb_the_sum_of_the_heads():
    spec = threat_spec()
    learner = de_init(spec, jax.random.key(0))
    batch = hand_batch()
    own = jax.random.uniform(jax.random.key(2), batch.actions.shape, minval=-1, maxval=1)
    q_global, _ = jax.jit(de_maddpg.critic_values, static_argnums=0)(spec, learner, batch, own)
    critic = jax.tree.map(lambda x: x[0], learner.global_critic)
    for i in range(spec.num_agents):
        joint = batch.actions.at[:, i].set(own[:, i])
        heads = spec.global_critic_model.apply(critic, central_inputs(spec, batch.obs, joint, batch.goal))  # [B, 2]
        assert heads.shape == (B, 2)
        np.testing.assert_allclose(q_global[i], heads.sum(-1), rtol=1e-5, atol=1e-6)


@pytest.mark.slow  # issue 20's research tools: 10-18 s each cold; the fast suite keeps their unit tests
def test_a_trainer_stores_the_blocked_threat_and_trains_both_heads():
    """Guided by the scripted blocker, the stored T0 − T is positive in some steps and never negative
    nor above T0 = (T0 − T) − r_g; the n-step sums hold it too."""
    config = train_config(algo="de_maddpg", scenario="random_landmarks", episodes=6, num_envs=2,
                          batch_size=16, hidden=(8,), buffer_size=150, eval_every=6, eval_episodes=1,
                          final_eval_episodes=1, learning_starts=50, global_heads="threat", global_n_step=2,
                          guided_fraction=1.0, env_overrides={"layout": "reference"}, progress=False)
    trainer = make_trainer(config)
    state = trainer.init(jax.random.key(0))
    assert state.learner.global_critic["params"]["output"]["bias"].shape == (1, 1, 2)  # [seeds, twins, heads]
    state, metrics = trainer.run_chunk(state, 0)
    stored = jax.tree.map(lambda x: np.asarray(x[0]), state.buffer.data)
    size = int(state.buffer.size[0])
    blocked, r_g = stored.reward_blocked[:size], stored.reward_global[:size]
    unprotected = blocked - r_g  # T0
    assert np.all(blocked >= 0.0) and np.all(blocked <= unprotected + 1e-7) and np.all(unprotected <= 1.0)
    # T0 again, from the observation reached: 1 − Π_k (1 − p_k) over the visible bystanders' attack chances
    # (what the reward saw, when every threatening bystander is visible; never more than the true T0).
    chances = observation_layout(make_env(config)).bystander_features(jnp.asarray(stored.next_obs[:size]))[..., 0]
    seen = 1.0 - np.prod(1.0 - np.asarray(chances), axis=-1)
    assert np.all(seen <= unprotected + 1e-5)
    assert np.mean(np.isclose(seen, unprotected, atol=1e-5)) > 0.9 and np.mean(unprotected > 0.01) > 0.5
    assert np.mean(blocked > 0) > 0.05  # the greedy blocker blocks
    n_step = stored.global_n_step
    assert np.all(n_step.blocked[:size] >= blocked - 1e-7)  # a sum of non-negative terms from its own step on
    assert np.all(np.isfinite(np.asarray(metrics["critic_loss"])))


@pytest.mark.parametrize("bad, why", [
    (dict(algo="maddpg"), "global-heads threat applies to de_maddpg only"),
    (dict(env="somewhere.envs:make_env"), "global-heads threat applies to the built-in scenarios only"),
    (dict(action_repeat=2), "global-heads threat needs --action-repeat 1"),
    (dict(global_heads="three"), "global_heads must be one of one, threat, got 'three'"),
])
def test_the_threat_heads_are_refused_where_they_do_not_apply(bad, why):
    config = train_config(algo="de_maddpg", global_heads="threat", episodes=8, batch_size=32, learning_starts=50)
    with pytest.raises(ValueError, match=why):
        resolve(config.replace(**bad))
