"""Loss targets, actor gradients, gradient isolation and reductions between variants (SPEC §2)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from demaddpg.algos import de_maddpg, single_critic
from demaddpg.algos.buffer import Transition, buffer_add, buffer_init, sample_prioritised, update_priorities
from demaddpg.algos import common
from demaddpg.algos.common import AlgoSpec, smooth_target_actions, td_target
from demaddpg.algos.networks import actor_apply, critic_apply
from demaddpg.algos.update import update_phase

N, O, A, G, B = 2, 3, 2, 4, 2


pytestmark = pytest.mark.usefixtures("fast_compile")


def jit_spec(fn):
    """`fn(spec, ...)` jitted with the (hashable) spec static: eager dispatch is slow on CPU."""
    return jax.jit(fn, static_argnums=0)


init_learner = jit_spec(common.init_learner)
actor_losses = jit_spec(common.actor_losses)
agent_critic_loss = jit_spec(common.agent_critic_loss)
global_critic_loss = jit_spec(common.global_critic_loss)
update_actors = jit_spec(common.update_actors)
update_agent_critics = jit_spec(common.update_agent_critics)
update_global_critic = jit_spec(common.update_global_critic)
de_actor_step = jit_spec(de_maddpg.actor_step)
single_critic_step = jit_spec(single_critic.critic_step)
single_actor_step = jit_spec(single_critic.actor_step)
GAMMA = 0.9


def make_spec(**kw) -> AlgoSpec:
    base = dict(num_agents=N, obs_dim=O, action_dim=A, goal_dim=G, hidden=(8,), decomposed=True, centralised=False,
                twin=True, smoothing=True, per=False, uvfa=False, critic_steps=2, actor_steps=1, batch_size=B,
                gamma=GAMMA, tau=0.5)
    base.update(kw)
    return AlgoSpec(**base)


def random_batch(key, size=B) -> Transition:
    k = jax.random.split(key, 6)
    return Transition(
        obs=jax.random.normal(k[0], (size, N, O)), actions=jax.random.uniform(k[1], (size, N, A), minval=-1, maxval=1),
        reward_global=jax.random.normal(k[2], (size,)), reward_local=jax.random.normal(k[3], (size, N)),
        reward_total=jax.random.normal(k[4], (size, N)), next_obs=jax.random.normal(k[5], (size, N, O)),
        terminated=jnp.zeros((size,)), goal=jnp.tile(jnp.eye(G)[1], (size, 1)),
    )


def constant_output(params, values):
    """Stacked critics whose output is exactly `values` (zero output kernel, bias = value)."""
    out = params["params"]["output"]
    values = jnp.asarray(values, jnp.float32).reshape(out["bias"].shape)
    return {"params": {**params["params"], "output": {"kernel": jnp.zeros_like(out["kernel"]), "bias": values}}}


def hand_batch() -> Transition:
    """Two samples: the first ends by termination, the second is a truncation (terminated = 0)."""
    batch = random_batch(jax.random.key(3))
    return batch.replace(reward_global=jnp.array([1.0, -0.5]), reward_local=jnp.array([[0.0, -1.0], [-1.0, 0.0]]),
                         terminated=jnp.array([1.0, 0.0]))


def test_td_target_bootstraps_through_truncation_only():
    y = td_target(jnp.array([1.0, -0.5]), jnp.array([1.0, 0.0]), jnp.array([3.0, 3.0]), GAMMA)
    np.testing.assert_allclose(y, [1.0, -0.5 + GAMMA * 3.0])


def test_global_target_uses_twin_minimum_and_termination():
    spec = make_spec(smoothing=False)
    learner = init_learner(spec, jax.random.key(0))
    learner = learner.replace(target_global_critic=constant_output(learner.target_global_critic, [0.7, -0.3]))
    online = constant_output(learner.global_critic, [0.2, 0.4])
    batch = hand_batch()
    loss, td = global_critic_loss(spec, online, learner, batch, jnp.ones(B), jax.random.key(1))
    y = np.array([1.0, -0.5 + GAMMA * -0.3])  # min(0.7, -0.3) = -0.3; no bootstrap after termination
    expected = np.mean((0.2 - y) ** 2) + np.mean((0.4 - y) ** 2)
    np.testing.assert_allclose(loss, expected, rtol=1e-6)
    np.testing.assert_allclose(td, (np.abs(0.2 - y) + np.abs(0.4 - y)) / 2, rtol=1e-6)


def test_local_target_uses_local_reward():
    spec = make_spec()
    learner = init_learner(spec, jax.random.key(0))
    learner = learner.replace(target_critics=constant_output(learner.target_critics, [[2.0], [-1.0]]))
    online = constant_output(learner.critics, [[0.5], [0.0]])
    batch = hand_batch()
    loss, _ = agent_critic_loss(spec, online, learner, batch, batch.reward_local, jnp.ones(B), jax.random.key(1))
    y0 = np.array([0.0, -1.0 + GAMMA * 2.0])
    y1 = np.array([-1.0, 0.0 + GAMMA * -1.0])
    np.testing.assert_allclose(loss, np.mean((0.5 - y0) ** 2) + np.mean((0.0 - y1) ** 2), rtol=1e-6)


def test_target_policy_smoothing_is_clipped():
    actions = jnp.array([[0.8, -0.2], [0.0, -0.9]])
    key = jax.random.key(7)
    smoothed = smooth_target_actions(key, actions, sigma=100.0, clip=0.5)
    noise = np.clip(100.0 * np.asarray(jax.random.normal(key, actions.shape)), -0.5, 0.5)
    np.testing.assert_allclose(smoothed, np.clip(np.asarray(actions) + noise, -1.0, 1.0), rtol=1e-6)
    assert np.all(np.abs(noise) == 0.5)  # σ = 100: every draw hits the clip
    assert np.all(np.abs(smoothed) <= 1.0)


def test_per_importance_weights_in_loss():
    spec = make_spec(smoothing=False, twin=False, per=True)
    learner = init_learner(spec, jax.random.key(0))
    learner = learner.replace(target_global_critic=constant_output(learner.target_global_critic, [0.0]))
    online = constant_output(learner.global_critic, [0.5])
    batch = hand_batch()
    example = jax.tree.map(lambda x: x[0], batch)
    buffer = buffer_add(buffer_init(example, 2, prioritised=True), batch)
    alpha, eps = 0.6, 1e-6
    buffer = update_priorities(buffer, jnp.array([0, 1]), jnp.array([1.0, 3.0]), alpha, eps)
    beta = 0.5
    sampled, slots, weights = sample_prioritised(buffer, jax.random.key(2), 64, beta)
    p = (np.array([1.0, 3.0]) + eps) ** alpha
    prob = p / p.sum()
    w_all = (2 * prob) ** -beta
    np.testing.assert_allclose(weights, w_all[np.asarray(slots)] / w_all[np.asarray(slots)].max(), rtol=1e-5)
    loss, _ = global_critic_loss(spec, online, learner, sampled, weights, jax.random.key(1))
    y = np.array([1.0, -0.5])[np.asarray(slots)]
    np.testing.assert_allclose(loss, np.mean(np.asarray(weights) * (0.5 - y) ** 2), rtol=1e-5)


def test_actor_gradient_is_sum_of_critic_action_gradients():
    spec = make_spec(uvfa=True)
    learner = init_learner(spec, jax.random.key(4))
    batch = random_batch(jax.random.key(5))
    grads = jax.jit(jax.grad(lambda p: jnp.sum(common.actor_losses(spec, p, learner, batch))))(learner.actors)

    actor_model, critic_model = spec.actor_model, spec.critic_model
    q_global = lambda s_a: critic_apply(critic_model, jax.tree.map(lambda x: x[0], learner.global_critic), s_a)
    for i in range(N):
        actor_i = jax.tree.map(lambda x: x[i], learner.actors)
        local_i = jax.tree.map(lambda x: x[i, 0], learner.critics)
        expected = jax.tree.map(jnp.zeros_like, actor_i)
        for j in range(B):
            o, g = batch.obs[j], batch.goal[j]
            a_i, pull = jax.vjp(lambda p: actor_apply(actor_model, p, o[i]), actor_i)

            def global_of(ai):
                joint = batch.actions[j].at[i].set(ai)
                return q_global(jnp.concatenate([o.reshape(-1), joint.reshape(-1), g]))

            def local_of(ai):
                return critic_apply(critic_model, local_i, jnp.concatenate([o[i], ai, g]))

            dq = jax.grad(global_of)(a_i) + jax.grad(local_of)(a_i)
            (g_theta,) = pull(-dq / B)
            expected = jax.tree.map(jnp.add, expected, g_theta)
        got = jax.tree.map(lambda x: x[i], grads)
        for e, g_ in zip(jax.tree.leaves(expected), jax.tree.leaves(got)):
            np.testing.assert_allclose(g_, e, rtol=1e-4, atol=1e-6)


def _changed(before, after) -> list[bool]:
    return [not np.array_equal(x, y) for x, y in zip(jax.tree.leaves(before), jax.tree.leaves(after))]


def test_gradient_isolation():
    spec = make_spec()
    learner = init_learner(spec, jax.random.key(0))
    batch = random_batch(jax.random.key(1))
    ones = jnp.ones(B)

    after, _, _ = update_global_critic(spec, learner, batch, ones, jax.random.key(2))
    assert all(_changed(learner.global_critic, after.global_critic))
    for name in ("actors", "target_actors", "critics", "target_critics"):
        assert not any(_changed(getattr(learner, name), getattr(after, name))), name

    after, _, _ = update_agent_critics(spec, learner, batch, batch.reward_local, ones, jax.random.key(2))
    assert any(_changed(learner.critics, after.critics))
    for name in ("actors", "global_critic", "target_global_critic"):
        assert not any(_changed(getattr(learner, name), getattr(after, name))), name

    after, _ = update_actors(spec, learner, batch)
    for name in ("critics", "global_critic", "target_critics", "target_global_critic"):
        assert not any(_changed(getattr(learner, name), getattr(after, name))), name
    # Agent i's loss reaches actor i only.
    jac = jax.jit(jax.jacrev(lambda p: common.actor_losses(spec, p, learner, batch)))(learner.actors)
    for leaf in jax.tree.leaves(jac):
        per_pair = np.abs(np.asarray(leaf)).reshape(N, N, -1).sum(-1)  # [loss i, actor j]
        assert np.all(per_pair[~np.eye(N, dtype=bool)] == 0.0)
        assert np.all(per_pair[np.eye(N, dtype=bool)] > 0.0)


def filled_buffer(key, prioritised: bool, size: int = 64):
    batch = random_batch(key, size)
    return buffer_add(buffer_init(jax.tree.map(lambda x: x[0], batch), size, prioritised), batch)


def assert_trees_equal(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(x, y)


def test_matd3_reduces_to_maddpg():
    maddpg = make_spec(decomposed=False, centralised=True, twin=False, smoothing=False, critic_steps=2, actor_steps=2,
                       batch_size=16)
    matd3 = dataclasses.replace(maddpg, twin=True, smoothing=True, critic_steps=4)
    reduced = dataclasses.replace(matd3, twin=False, smoothing=False, critic_steps=matd3.actor_steps)
    assert reduced == maddpg
    buffer = filled_buffer(jax.random.key(0), prioritised=False)
    key = jax.random.key(9)
    out_a = jax.jit(lambda l: update_phase(maddpg, l, buffer, key, 0.4, 1))(init_learner(maddpg, jax.random.key(1)))
    out_b = jax.jit(lambda l: update_phase(reduced, l, buffer, key, 0.4, 1))(init_learner(reduced, jax.random.key(1)))
    assert_trees_equal(out_a[0], out_b[0])
    twin_out = jax.jit(lambda l: update_phase(matd3, l, buffer, key, 0.4, 1))(init_learner(matd3, jax.random.key(1)))
    assert twin_out[0].critics["params"]["output"]["bias"].shape == (N, 2, 1)


def test_de_maddpg_without_global_term_is_independent_ddpg_on_local_reward():
    de = make_spec(global_term=False, twin=False, smoothing=False)
    ddpg = dataclasses.replace(de, decomposed=False, global_term=True)
    learner = init_learner(de, jax.random.key(0))
    batch = random_batch(jax.random.key(1), 16)
    local_batch = batch.replace(reward_total=batch.reward_local)  # ddpg on r_l (α = 0)
    out_de, _ = de_actor_step(de, learner, batch, jax.random.key(2))
    l2 = learner.replace(global_critic=None, target_global_critic=None, global_opt=None)
    l2, _, _ = single_critic_step(ddpg, l2, local_batch, jnp.ones(16), jax.random.key(2))
    out_ddpg, _ = single_actor_step(ddpg, l2, local_batch, jax.random.key(3))
    for name in ("actors", "critics", "target_actors", "target_critics"):
        for x, y in zip(jax.tree.leaves(getattr(out_de, name)), jax.tree.leaves(getattr(out_ddpg, name))):
            np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-7)
    with_global, _ = de_actor_step(dataclasses.replace(de, global_term=True), learner, batch, jax.random.key(2))
    assert any(_changed(out_de.actors, with_global.actors))


@pytest.mark.parametrize("per", [False, True])
def test_update_phase_runs_and_changes_priorities(per):
    spec = make_spec(per=per, batch_size=16)
    buffer = filled_buffer(jax.random.key(0), prioritised=per)
    learner = init_learner(spec, jax.random.key(1))
    new, new_buffer, losses = jax.jit(lambda l, b: update_phase(spec, l, b, jax.random.key(3), 0.4, 2))(learner, buffer)
    assert np.isfinite(losses["critic_loss"]) and np.isfinite(losses["actor_loss"])
    assert all(_changed(learner.actors, new.actors))
    if per:
        assert not np.array_equal(buffer.priorities.nodes, new_buffer.priorities.nodes)
        assert float(new_buffer.max_priority) >= 1.0
