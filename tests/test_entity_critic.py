"""The relational global critic (`--global-critic entity`): the entities it reads back out of the
observation, its symmetries, the actor's per-agent values, and a run that trains with it."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from demaddpg.algos import de_maddpg
from demaddpg.algos.networks import EntityCritic
from demaddpg.envs import ObservationLayout, make, observe
from demaddpg.envs.line_of_sight import observation_entities
from demaddpg.training.config import train_config, resolve
from demaddpg.training.loop import make_trainer
from demaddpg.training.schedule import algo_spec, make_plan

from critic_checks import assert_each_actor_value_swaps_in_its_own_action_alone

pytestmark = pytest.mark.usefixtures("fast_compile")
# The training test runs with XLA's optimisations on: with them off (`fast_compile`), XLA's CPU
# backend returns NaN gradients for the pair layer that the optimised and the op-by-op (eager)
# programs both compute finite and equal.


def moved_state(seed: int = 0):
    """A Shopping Mall state a few steps in, so that every velocity is nonzero."""
    env = make("shopping_mall")
    _, state = env.reset(jax.random.key(seed))
    for k in jax.random.split(jax.random.key(seed + 1), 3):
        actions = jax.random.uniform(k, (env.num_agents, env.action_dim), minval=-1, maxval=1)
        _, state, *_ = env.step(k, state, actions)
    return env, state


def test_the_entities_are_the_states_positions_around_the_vip():
    env, state = moved_state()
    p = env.params
    e = observation_entities(observe(p, state), p.num_visible)
    np.testing.assert_allclose(e["guard_pos"], state.guard_pos - state.vip_pos, atol=1e-6)
    np.testing.assert_allclose(e["guard_vel"], state.guard_vel, atol=1e-6)
    nearest = np.argsort(np.linalg.norm(np.asarray(state.bystander_pos - state.vip_pos), axis=-1))[:p.num_visible]
    np.testing.assert_allclose(e["bystander_pos"], np.asarray(state.bystander_pos - state.vip_pos)[nearest], atol=1e-6)
    np.testing.assert_allclose(e["bystander_vel"], np.asarray(state.bystander_vel)[nearest], atol=1e-6)
    np.testing.assert_allclose(e["vip_pos"], state.vip_pos, atol=1e-6)
    np.testing.assert_allclose(e["vip_vel"], state.vip_vel, atol=1e-6)
    assert np.all(np.abs(np.asarray(state.guard_vel)) > 0)


def entity_setup(distances: bool = True):
    env, state = moved_state(3)
    p = env.params
    model = EntityCritic(num_agents=p.num_guards, obs_dim=p.obs_dim, action_dim=2,
                         layout=ObservationLayout(p.num_guards, p.num_visible), hidden=(16, 16), distances=distances)
    obs = observe(p, state)
    actions = jax.random.uniform(jax.random.key(9), (p.num_guards, 2), minval=-1, maxval=1)
    params = model.init(jax.random.key(0), jnp.zeros((p.num_guards * (p.obs_dim + 2),)))
    q = lambda o, a: float(model.apply(params, jnp.concatenate([o.reshape(-1), a.reshape(-1)]))[0])
    return env, state, obs, actions, q


@pytest.mark.parametrize("distances", [True, False])
def test_relabelling_the_guards_leaves_the_value_unchanged(distances):
    env, state, obs, actions, q = entity_setup(distances)
    order = np.array([2, 0, 3, 1])
    relabelled = dataclasses.replace(state, guard_pos=state.guard_pos[order], guard_vel=state.guard_vel[order])
    permuted_obs = observe(env.params, relabelled)
    assert not np.allclose(permuted_obs, obs)
    assert q(permuted_obs, actions[order]) == pytest.approx(q(obs, actions), rel=1e-5, abs=1e-6)
    # ... but which guard takes which action matters.
    assert q(obs, actions[order]) != pytest.approx(q(obs, actions), rel=1e-4)


def test_the_visible_bystanders_order_does_not_matter_and_their_places_do():
    env, state, obs, actions, q = entity_setup()
    m = env.params.num_visible
    near = np.asarray(obs[:, 8:8 + 4 * m]).reshape(-1, m, 4)
    swapped = np.array(obs).copy()
    swapped[:, 8:8 + 4 * m] = near[:, [1, 0] + list(range(2, m))].reshape(-1, 4 * m)
    assert q(jnp.asarray(swapped), actions) == pytest.approx(q(obs, actions), rel=1e-5, abs=1e-6)
    moved = np.array(obs).copy()
    moved[:, 8] += 0.05  # bystander 0 moves, as every guard sees it
    assert q(jnp.asarray(moved), actions) != pytest.approx(q(obs, actions), rel=1e-4)


def test_a_wrong_layout_is_refused():
    model = EntityCritic(num_agents=4, obs_dim=33, action_dim=2, layout=ObservationLayout(4, 5), hidden=(8,))
    with pytest.raises(ValueError, match="obs_dim 8 \\+ 4\\*5 \\+ 2\\*\\(4-1\\) = 34, got 33"):
        model.init(jax.random.key(0), jnp.zeros((4 * 35,)))


def entity_spec():
    config = resolve(train_config(algo="de_maddpg", td3=True, scenario="random_landmarks", global_critic="entity",
                                 hidden=(16, 16), episodes=200, learning_starts=2048))
    env = make("random_landmarks")
    return algo_spec(config, make_plan(config, env.max_steps), env.num_agents, env.obs_dim, env.action_dim,
                     env.goal_dim), env


@pytest.mark.slow  # a jacobian through the relational critic: a minute to compile
def test_the_actors_values_swap_in_each_agents_own_action_alone():
    spec, env = entity_spec()
    assert spec.num_visible == env.params.num_visible and isinstance(spec.global_critic_model, EntityCritic)
    assert_each_actor_value_swaps_in_its_own_action_alone(spec, env, batch_size=6)


@pytest.fixture
def optimised():
    previous = jax.config.read("jax_disable_most_optimizations")
    jax.config.update("jax_disable_most_optimizations", False)
    yield
    jax.config.update("jax_disable_most_optimizations", previous)


@pytest.mark.slow  # trains with the relational critic, optimised: a minute and a half
def test_a_run_trains_with_the_entity_critic_and_the_option_is_checked(optimised):
    config = train_config(algo="de_maddpg", td3=True, per=True, episodes=8, num_envs=2, batch_size=32, hidden=(16,),
                         buffer_size=150, eval_every=4, eval_episodes=2, final_eval_episodes=2, learning_starts=50,
                         global_critic="entity", progress=False)
    trainer = make_trainer(config)
    state = trainer.init(jax.random.key(0))
    before = jax.tree.map(np.array, state.learner.global_critic)  # run_chunk donates its input
    assert "pair_guard" in before["params"]
    for chunk in range(2):
        state, metrics = trainer.run_chunk(state, chunk)
    assert np.all(np.isfinite(np.asarray(metrics["critic_loss"])))
    moved = jax.tree.map(lambda a, b: float(jnp.abs(a - b).max()), before, state.learner.global_critic)
    assert max(jax.tree.leaves(moved)) > 0
    for bad in (dict(algo="maddpg"), dict(global_critic="attention")):
        with pytest.raises(ValueError, match="global.critic"):
            make_trainer(config.replace(**bad))


def test_the_entity_critic_is_refused_where_it_does_not_apply():
    config = train_config(algo="de_maddpg", global_critic="entity", episodes=8, batch_size=32, learning_starts=50)
    for bad in (dict(algo="maddpg"), dict(global_critic="attention")):
        with pytest.raises(ValueError, match="global.critic"):
            resolve(config.replace(**bad))
