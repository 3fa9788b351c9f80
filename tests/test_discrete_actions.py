"""Discrete and unequal agents (issue 31): the straight-through Gumbel-softmax, the categorical's sampling
frequencies, and padding that never reaches an action or a gradient, in every learner."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from demaddpg.algos import algorithm
from demaddpg.algos import common as algos_common
from demaddpg.algos.actions import NEG_INF, action_masks, sample_one_hot, straight_through_sample
from demaddpg.algos.common import AlgoSpec, actor_actions, exploration_actions, policy_actions, target_actions
from demaddpg.algos.options import AlgorithmOptions
from demaddpg.algos.replay import Transition

pytestmark = pytest.mark.usefixtures("fast_compile")


def test_the_straight_through_sample_is_a_one_hot_whose_gradient_is_the_softmaxs():
    key = jax.random.PRNGKey(3)
    logits = jnp.array([[0.3, -1.2, 2.0, 0.5], [1.0, 1.0, -0.5, 0.0]])
    mask = jnp.ones_like(logits)
    weights = jnp.array([[1.0, -2.0, 0.5, 3.0], [0.2, 0.7, -1.0, 0.4]])
    sample = straight_through_sample(key, logits, mask)
    gumbel = jax.random.gumbel(key, logits.shape)  # the same noise, drawn by hand
    np.testing.assert_array_equal(sample, jax.nn.one_hot(jnp.argmax(logits + gumbel, -1), 4))
    got = jax.grad(lambda z: jnp.sum(weights * straight_through_sample(key, z, mask)))(logits)
    want = jax.grad(lambda z: jnp.sum(weights * jax.nn.softmax(z + gumbel, axis=-1)))(logits)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)
    assert np.abs(got).sum() > 0


def test_sampled_choices_follow_the_logits_and_never_a_padded_one():
    probs = np.array([0.5, 0.3, 0.15, 0.05])
    logits = jnp.concatenate([jnp.log(jnp.asarray(probs)), jnp.zeros(2)])  # two padded choices
    mask = jnp.asarray(action_masks((4,), 6))[0]
    n = 200_000
    samples = jax.vmap(lambda k: sample_one_hot(k, logits, mask))(jax.random.split(jax.random.PRNGKey(0), n))
    freq = np.asarray(samples.mean(0))
    assert freq[4] == freq[5] == 0.0
    # each frequency within 4 binomial standard errors of its probability
    np.testing.assert_array_less(np.abs(freq[:4] - probs), 4 * np.sqrt(probs * (1 - probs) / n))
    straight = jax.vmap(lambda k: straight_through_sample(k, logits, mask))(jax.random.split(jax.random.PRNGKey(1), 50_000))
    np.testing.assert_allclose(np.asarray(straight.mean(0))[:4], probs, atol=0.01)


# A speaker (discrete, 3 choices, 3 observations) and a listener (continuous, 2 of 5 entries, 11 observations)
OBS_SIZES, SIZES, DISCRETE = (3, 11), (3, 2), (True, False)
O, A = 11, 5  # the listener's observations; A padded beyond both agents' sizes


LEARNERS = [("ddpg", False), pytest.param("maddpg", False, marks=pytest.mark.slow),
            pytest.param("matd3", True, marks=pytest.mark.slow), ("de_maddpg", True)]
"""Every learner; MADDPG and MATD3 in the slow suite (DDPG and DE-MADDPG cover both critic kinds fast)."""


def spec_of(algo: str, td3: bool, discrete_target: str = "sample") -> AlgoSpec:
    options = AlgorithmOptions(algo=algo, td3=td3, hidden=(16,), discrete_target=discrete_target)
    return AlgoSpec(algorithm=options, num_agents=2, obs_dim=O, action_dim=A, goal_dim=1, critic_steps=2,
                    actor_steps=1, batch_size=8, action_sizes=SIZES, discrete=DISCRETE)


def padded_batch(key, b=8) -> Transition:
    k_obs, k_next, k_act, k_rew = jax.random.split(key, 4)
    obs_mask = jnp.asarray(action_masks(OBS_SIZES, O))  # zero past each agent's own observation
    obs = jax.random.normal(k_obs, (b, 2, O)) * obs_mask
    next_obs = jax.random.normal(k_next, (b, 2, O)) * obs_mask
    speaker = jax.nn.one_hot(jax.random.randint(k_act, (b,), 0, 3), A)
    listener = jnp.pad(jax.random.uniform(k_act, (b, 2), minval=-1, maxval=1), ((0, 0), (0, A - 2)))
    rewards = jax.random.normal(k_rew, (b, 2))
    return Transition(obs=obs, actions=jnp.stack([speaker, listener], 1), reward_global=rewards.mean(-1),
                      reward_local=rewards, reward_total=rewards, next_obs=next_obs, terminated=jnp.zeros((b,)),
                      goal=jnp.ones((b, 1)))


def assert_padding_unused(actions):
    a = np.asarray(actions)
    assert np.all(a[..., 0, 3:] == 0) and np.all(a[..., 1, 2:] == 0)
    np.testing.assert_array_equal(a[..., 0, :3].sum(-1), 1.0)  # the speaker's one-hot
    assert set(np.unique(a[..., 0, :3])) <= {0.0, 1.0}
    assert np.all(np.abs(a[..., 1, :2]) <= 1.0)


@pytest.mark.parametrize("algo, td3", LEARNERS)
def test_padding_never_reaches_an_action_or_a_gradient(algo, td3):
    spec = spec_of(algo, td3)
    module = algorithm(algo)
    learner = module.init(spec, jax.random.PRNGKey(0))
    batch = padded_batch(jax.random.PRNGKey(1))
    key = jax.random.PRNGKey(2)
    for actions in (policy_actions(spec, learner.actors, batch.obs), actor_actions(spec, learner.actors, batch.obs, key),
                    target_actions(spec, learner.target_actors, batch.next_obs, key),
                    exploration_actions(spec, learner.actors, batch.obs, key, False, jnp.ones((8, 2, A))),
                    exploration_actions(spec, learner.actors, batch.obs, key, True, -jnp.ones((8, 2, A)))):
        assert_padding_unused(actions)

    actor_grads = jax.grad(module.actor_loss, argnums=1)(spec, learner.actors, learner, batch, key)
    first = actor_grads["params"]["hidden_0"]["kernel"]  # [N, O, H]
    out = actor_grads["params"]["output"]  # kernel [N, H, A], bias [N, A]
    assert np.all(np.asarray(first[0, 3:]) == 0)  # the speaker's padded observations
    assert np.all(np.asarray(out["kernel"][0, :, 3:]) == 0) and np.all(np.asarray(out["bias"][0, 3:]) == 0)
    assert np.all(np.asarray(out["kernel"][1, :, 2:]) == 0) and np.all(np.asarray(out["bias"][1, 2:]) == 0)
    assert np.abs(np.asarray(out["kernel"][0, :, :3])).sum() > 0 and np.abs(np.asarray(out["kernel"][1, :, :2])).sum() > 0

    critics = learner.global_critic if algo == "de_maddpg" else learner.critics
    if algo == "de_maddpg":
        grads, _ = jax.grad(module.global_critic_loss, argnums=1, has_aux=True)(
            spec, critics, learner, batch, jnp.ones((8,)), key)
        kernel = np.asarray(grads["params"]["hidden_0"]["kernel"][0])  # [D, H] of the first twin: s, then a_1..a_N
        obs_rows, action_rows = kernel[:2 * O].reshape(2, O, -1), kernel[2 * O:2 * O + 2 * A].reshape(2, A, -1)
    else:
        grads, _ = jax.grad(module.critic_loss, argnums=1, has_aux=True)(spec, critics, learner, batch, jnp.ones((8,)), key)
        kernel = np.asarray(grads["params"]["hidden_0"]["kernel"][:, 0])  # [N, D, H]
        if algo == "ddpg":
            obs_rows, action_rows = kernel[:, :O], kernel[:, O:O + A]
            obs_rows, action_rows = obs_rows[0:1], action_rows[0:1]  # agent 0's own (o_0, a_0)
        else:
            obs_rows = kernel[0, :2 * O].reshape(2, O, -1)
            action_rows = kernel[0, 2 * O:2 * O + 2 * A].reshape(2, A, -1)
    assert np.all(obs_rows[0, 3:] == 0) and np.all(action_rows[0, 3:] == 0)
    if action_rows.shape[0] > 1:
        assert np.all(action_rows[1, 2:] == 0)
    assert np.abs(obs_rows[0, :3]).sum() > 0


# Availability masks in the observation (SMAX, Hanabi): 2 agents of 4 choices, 3 observations, then the mask.
AVAIL_O, CHOICES = 3, 4


def available_spec(algo: str, td3: bool) -> AlgoSpec:
    options = AlgorithmOptions(algo=algo, td3=td3, hidden=(16,))
    return AlgoSpec(algorithm=options, num_agents=2, obs_dim=AVAIL_O + CHOICES, action_dim=CHOICES, goal_dim=1,
                    critic_steps=2, actor_steps=1, batch_size=8, action_sizes=(CHOICES, CHOICES), discrete=(True, True),
                    available_in_obs=True)


def masked_obs(key, b=8):
    """[B, 2, O + 4]: random features, then a random mask with choice 0 always open and agent 0's choice 3 never."""
    k_obs, k_mask = jax.random.split(key)
    mask = jax.random.bernoulli(k_mask, 0.5, (b, 2, CHOICES)).astype(jnp.float32).at[..., 0].set(1.0)
    mask = mask.at[:, 0, 3].set(0.0)
    return jnp.concatenate([jax.random.normal(k_obs, (b, 2, AVAIL_O)), mask], axis=-1)


@pytest.mark.parametrize("algo, td3", LEARNERS)
def test_an_unavailable_choice_is_never_taken_sampled_or_differentiated(algo, td3):
    spec = available_spec(algo, td3)
    module = algorithm(algo)
    learner = module.init(spec, jax.random.PRNGKey(0))
    obs, next_obs = masked_obs(jax.random.PRNGKey(1)), masked_obs(jax.random.PRNGKey(2))
    key = jax.random.PRNGKey(3)
    for actions, seen in ((policy_actions(spec, learner.actors, obs), obs), (actor_actions(spec, learner.actors, obs, key), obs),
                          (target_actions(spec, learner.target_actors, next_obs, key), next_obs),
                          (exploration_actions(spec, learner.actors, obs, key, False, jnp.zeros((8, 2, CHOICES))), obs),
                          (exploration_actions(spec, learner.actors, obs, key, True, jnp.zeros((8, 2, CHOICES))), obs)):
        a = np.asarray(actions)
        np.testing.assert_array_equal(a.sum(-1), 1.0)
        assert np.all(a * (1.0 - np.asarray(seen[..., -CHOICES:])) == 0), "an unavailable choice was taken"

    actions = jax.nn.one_hot(jnp.zeros((8, 2), int), CHOICES)  # choice 0: open everywhere
    rewards = jax.random.normal(jax.random.PRNGKey(4), (8, 2))
    batch = Transition(obs=obs, actions=actions, reward_global=rewards.mean(-1), reward_local=rewards,
                       reward_total=rewards, next_obs=next_obs, terminated=jnp.zeros((8,)), goal=jnp.ones((8, 1)))
    out = jax.grad(module.actor_loss, argnums=1)(spec, learner.actors, learner, batch, key)["params"]["output"]
    # agent 0's choice 3 is closed in every state: no gradient reaches its logit; its open choices get some
    assert np.all(np.asarray(out["kernel"][0, :, 3]) == 0) and np.all(np.asarray(out["bias"][0, 3]) == 0)
    assert np.abs(np.asarray(out["kernel"][0, :, :3])).sum() > 0 and np.abs(np.asarray(out["kernel"][1])).sum() > 0


def test_exploring_at_random_draws_uniformly_among_the_open_choices():
    """Acting at random, an agent with choices {0, 2} open draws each half the time (40 000 draws, within 4 SE)."""
    spec = available_spec("ddpg", False)
    learner = algorithm("ddpg").init(spec, jax.random.PRNGKey(0))
    obs = jnp.concatenate([jnp.zeros((2, AVAIL_O)), jnp.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 1.0, 1.0]])], -1)
    draws = jax.vmap(lambda k: exploration_actions(spec, learner.actors, obs, k, True, jnp.zeros((2, CHOICES))))(
        jax.random.split(jax.random.PRNGKey(5), 40_000))
    freq = np.asarray(draws.mean(0))
    np.testing.assert_array_less(np.abs(freq - [[0.5, 0, 0.5, 0], [0, 1 / 3, 1 / 3, 1 / 3]]),
                                 4 * np.sqrt(0.25 / 40_000) + 1e-9)


TARGET_CASES = [("ddpg", False, True), ("de_maddpg", True, False), ("matd3", True, True)]
"""(algo, td3, smoothed): the single critic's target, DE-MADDPG's unsmoothed local target, and MATD3's smoothed one."""


@pytest.mark.parametrize("algo, td3, smoothed", TARGET_CASES)
def test_a_discrete_agents_td_target_action_is_a_sample_of_its_target_policy(algo, td3, smoothed):
    """openai/maddpg's `target_act`: over 20 000 keys the speaker's a' takes each choice as often as the target
    policy's softmax says (within 4 SE); the continuous listener's is its target policy's action, smoothed only
    where TD3 smooths. With `discrete_target="greedy"` the speaker's is its argmax wherever TD3 does not smooth."""
    spec = spec_of(algo, td3)
    learner = algorithm(algo).init(spec, jax.random.PRNGKey(0))
    next_obs = padded_batch(jax.random.PRNGKey(1), b=1).next_obs  # [1, 2, O]
    logits = np.asarray(jax.jit(lambda a, o: algos_common.actor_outputs(spec, a, o))(learner.target_actors, next_obs))
    probs = np.exp(logits[0, 0, :3] - logits[0, 0, :3].max())
    probs /= probs.sum()
    n = 20_000
    draw = jax.jit(jax.vmap(lambda s, k: target_actions(s, learner.target_actors, next_obs, k, smoothed), (None, 0)),
                   static_argnums=0)
    keys = jax.random.split(jax.random.PRNGKey(2), n)
    sampled = np.asarray(draw(spec, keys))[:, 0]  # [n, 2, A]
    freq = sampled[:, 0, :3].mean(0)
    np.testing.assert_array_less(np.abs(freq - probs), 4 * np.sqrt(probs * (1 - probs) / n) + 1e-9)
    listener = np.asarray(policy_actions(spec, learner.target_actors, next_obs))[0, 1]
    if smoothed and td3:
        assert np.std(sampled[:, 1, :2], axis=0).min() > 0.05  # TD3's noise on the continuous agent
    else:
        np.testing.assert_allclose(sampled[:, 1], np.broadcast_to(listener, sampled[:, 1].shape), atol=1e-6)

    greedy_spec = spec_of(algo, td3, discrete_target="greedy")
    greedy = np.asarray(draw(greedy_spec, keys[:2000]))[:, 0, 0, :3]
    if smoothed and td3:  # TD3's smoothing reads as the same sample
        assert len({int(c) for c in greedy.argmax(-1)}) > 1
    else:
        np.testing.assert_array_equal(greedy, np.broadcast_to(np.eye(3)[logits[0, 0, :3].argmax()], greedy.shape))


def test_de_maddpgs_local_critics_learn_the_sampled_target():
    """y_i = r_l,i + γ Q'_l,i(o'_i, a'_i) with a' drawn by `target_actions(..., smoothed=False)` from the loss's key:
    the loss equals that hand-built MSE, and differs from the greedy target's for some key."""
    from demaddpg.algos import de_maddpg
    spec = spec_of("de_maddpg", True)
    learner = de_maddpg.init(spec, jax.random.PRNGKey(0))
    batch = padded_batch(jax.random.PRNGKey(1))

    def by_hand(next_a):
        next_q = de_maddpg.apply_local(spec, learner.target_local_critics,
                                       algos_common.local_inputs(spec, batch.next_obs, next_a, batch.goal))
        y = batch.reward_local.T + spec.algorithm.gamma * (1 - batch.terminated[None]) * next_q
        q = de_maddpg.apply_local(spec, learner.local_critics,
                                  algos_common.local_inputs(spec, batch.obs, batch.actions, batch.goal))
        return float(jnp.sum(jnp.mean((q - y) ** 2, axis=-1)))

    greedy = by_hand(policy_actions(spec, learner.target_actors, batch.next_obs))
    differs = False
    for seed in range(4):
        key = jax.random.PRNGKey(10 + seed)
        loss = float(de_maddpg.local_critic_loss(spec, learner.local_critics, learner, batch, key))
        want = by_hand(target_actions(spec, learner.target_actors, batch.next_obs, key, smoothed=False))
        np.testing.assert_allclose(loss, want, rtol=1e-5)
        differs |= abs(loss - greedy) > 1e-6
    assert differs
    greedy_spec = spec_of("de_maddpg", True, discrete_target="greedy")
    np.testing.assert_allclose(float(de_maddpg.local_critic_loss(greedy_spec, learner.local_critics, learner, batch,
                                                                 jax.random.PRNGKey(10))), greedy, rtol=1e-5)
