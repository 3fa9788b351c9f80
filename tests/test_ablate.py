"""`demaddpg ablate`: a policy's return with part of an observation zeroed or taken from a donor episode, checked
with scripted speaker-listener policies whose use of the message is known."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

jaxmarl = pytest.importorskip("jaxmarl")

from demaddpg.envs.jax_env import JaxEnv  # noqa: E402
from demaddpg.envs.rollout import episode, episode_stats  # noqa: E402
from demaddpg.tools.research.ablate import (ablated_returns, donor_key, feature_mask, format_ablation,  # noqa: E402
                                            parse_features, pool_ablations)

pytestmark = pytest.mark.usefixtures("fast_compile")

ENV = JaxEnv(jaxmarl.make("MPE_simple_speaker_listener_v4"), "speaker_listener", 25)
MESSAGE = (8, 11)
"""The listener's observation: velocity (2), the 3 landmarks' offsets (6), the speaker's message (3)."""
KEYS = jax.random.split(jax.random.key(3), 6)


def one_hot(index, width=5):
    return jax.nn.one_hot(index, width)


def speaker_says(goal):
    """The speaker's row: message `goal` (one-hot over its 3 choices, padded to the 5 of the action array)."""
    return one_hot(goal)


def listener_reading(obs):
    """The listener's row: no-op until a message arrives, then the move numbered after it (choices 1 to 3)."""
    message = obs[1, MESSAGE[0]:MESSAGE[1]]
    return jnp.where(jnp.sum(message) > 0, one_hot(jnp.argmax(message) + 1), one_hot(0))


def honest(key, env, state, obs):
    return jnp.stack([speaker_says(jnp.argmax(obs[0, :3])), listener_reading(obs)])


def with_listener_still(key, env, state, obs):
    return jnp.stack([speaker_says(jnp.argmax(obs[0, :3])), one_hot(0)])


def speaking_of(goal):
    return lambda key, env, state, obs: jnp.stack([speaker_says(goal), listener_reading(obs)])


def episode_returns(policy, key):
    _, rewards, _, _ = episode(ENV, policy, key)
    return jnp.sum(rewards.global_), jnp.sum(rewards.local)


def message_mask():
    return feature_mask(ENV.num_agents, ENV.obs_dim, (1,), *MESSAGE)


@jax.jit
def message_ablated(keys):
    """Each key's episode of `honest` with the listener's message zeroed, and with a donor's."""
    return tuple(jax.vmap(lambda k: ablated_returns(ENV, honest, k, message_mask(), mode))(keys)
                 for mode in ("zero", "donor"))


@jax.jit
def references(keys, donor_goals):
    """Each key's episode with the listener standing still, and with the speaker naming the donor's target."""
    still = jax.vmap(lambda k: episode_returns(with_listener_still, k))(keys)
    donors = jax.vmap(lambda k, g: episode_returns(speaking_of(g), k))(keys, donor_goals)
    return still, donors


def goal_of(reset_key):
    return int(ENV.reset(reset_key)[1].inner.goal)


@pytest.mark.parametrize("mode", ["zero", "donor"])
def test_an_empty_ablation_replays_the_episodes_evaluate_plays(mode):
    nothing = jnp.zeros((ENV.num_agents, ENV.obs_dim), bool)
    ablated = jax.jit(jax.vmap(lambda k: ablated_returns(ENV, honest, k, nothing, mode)))(jax.random.split(KEYS[0], 8))
    intact = jax.jit(lambda k: episode_stats(ENV, honest, k, 8))(KEYS[0])
    np.testing.assert_array_equal(ablated.global_return, intact.global_return)
    np.testing.assert_array_equal(ablated.local_return, intact.local_return)
    np.testing.assert_array_equal(ablated.feature_shift, 0.0)
    np.testing.assert_array_equal(ablated.action_shift, 0.0)


def test_zeroing_the_message_leaves_a_listener_that_waits_for_one_standing_still():
    zero, _ = message_ablated(KEYS)
    (still_global, still_local), _ = references(KEYS, jnp.zeros(len(KEYS), jnp.int32))
    np.testing.assert_allclose(zero.global_return, still_global, rtol=1e-6)
    np.testing.assert_allclose(zero.local_return, still_local, rtol=1e-6)
    # the message is all zeros at the reset only: each of the other 24 steps was changed, and the listener's move
    np.testing.assert_allclose(zero.feature_shift, 24 / 25, rtol=1e-6)
    np.testing.assert_allclose(zero.action_shift, 24 / 25, rtol=1e-6)


def test_a_donor_hands_the_listener_the_message_of_another_episodes_speaker():
    own = np.array([goal_of(jax.random.split(k)[0]) for k in KEYS])
    donor = np.array([goal_of(jax.random.split(donor_key(k))[0]) for k in KEYS])
    assert 0 < np.sum(own != donor) < len(KEYS)  # both cases are checked
    _, ablated = message_ablated(KEYS)
    _, (global_, local) = references(KEYS, jnp.asarray(donor))  # the same episodes, the speaker naming the donor's target
    np.testing.assert_allclose(ablated.global_return, global_, rtol=1e-6)
    np.testing.assert_allclose(ablated.local_return, local, rtol=1e-6)
    np.testing.assert_allclose(ablated.feature_shift, np.where(own != donor, 24 / 25, 0.0), rtol=1e-6)
    np.testing.assert_allclose(ablated.action_shift, np.where(own != donor, 24 / 25, 0.0), rtol=1e-6)


def test_features_are_given_as_start_colon_stop():
    assert parse_features("8:11") == (8, 11)
    for text in ("8", "8-11", "a:b", "1:2:3"):
        with pytest.raises(ValueError, match="START:STOP"):
            parse_features(text)
    mask = np.asarray(feature_mask(2, 11, (1,), 8, 11))
    assert mask.sum() == 3 and mask[1, 8:].all() and not mask[0].any()
    every_guard = np.asarray(feature_mask(4, 34, (0, 1, 2, 3), 8, 28))
    assert every_guard.sum() == 4 * 20 and every_guard[:, 8:28].all() and not every_guard[:, 28:].any()


def ablation(run_dir, intact, zeroed, shift, features=(8, 11)):
    """An `ablate_run` result of per-seed global returns (local: the same, doubled) and zero's feature shifts."""
    summary = lambda xs: {"global_return": {"per_seed": xs}, "local_return": {"per_seed": [2 * x for x in xs]}}
    return {"run_dir": run_dir, "algo": "maddpg", "trained_on": "speaker_listener", "agents": [1],
            "agent_names": ["listener_0"], "features": list(features), "episodes": 1000, "seed": 0,
            "seeds": len(intact), "seed_indices": list(range(len(intact))),
            "policies": {"learned": summary(intact), "learned, zero": summary(zeroed)}, "worth": {"zero": {}},
            "changed": {"zero": {"feature_shift": {"per_seed": shift}, "action_shift": {"per_seed": shift}}}}


def test_ablations_of_one_experiment_pool_over_all_their_seeds():
    pooled = pool_ablations([ablation("a", [-15.0, -16.0], [-15.5, -17.0], [0.9, 1.0]),
                             ablation("b", [-14.0], [-16.0], [0.8])])
    assert pooled["seeds"] == 3 and pooled["run_dir"] == ["a", "b"]
    worth = pooled["worth"]["zero"]["global_return"]  # per seed: 0.5, 1.0, 2.0
    assert worth["mean"] == pytest.approx(3.5 / 3)
    assert worth["ci95"] == pytest.approx(stats.t.ppf(0.975, 2) * stats.tstd([0.5, 1.0, 2.0]) / math.sqrt(3))
    assert pooled["worth"]["zero"]["local_return"]["mean"] == pytest.approx(7 / 3)
    assert pooled["changed"]["zero"]["feature_shift"]["mean"] == pytest.approx(0.9)
    assert "intact − zero" in format_ablation(pooled)
    with pytest.raises(ValueError, match="differ in features"):
        pool_ablations([ablation("a", [-15.0], [-15.5], [0.9]), ablation("b", [-14.0], [-16.0], [0.8], features=(0, 2))])
    with pytest.raises(ValueError, match="at least two"):
        pool_ablations([ablation("a", [-15.0], [-15.5], [0.9])])
