"""Loss targets, actor gradients, gradient isolation, the phase schedule and reductions between
variants (SPEC §2), each against numbers computed independently of the update code."""

from __future__ import annotations


import jax
import jax.numpy as jnp
import numpy as np
import pytest

from demaddpg.algos import baselines, de_maddpg
from demaddpg.algos.common import AlgoSpec, policy_actions, smooth_target_actions, td_target
from demaddpg.algos.networks import actor_apply, critic_apply
from demaddpg.algos.options import AlgorithmOptions
from demaddpg.algos.replay import Transition, prioritised_replay, uniform_replay

N, O, A, G, B = 2, 3, 2, 4, 2
GAMMA = 0.9

pytestmark = pytest.mark.usefixtures("fast_compile")


def jit_spec(fn):
    """`fn(spec, ...)` jitted with the (hashable) spec static: eager dispatch is slow on CPU."""
    return jax.jit(fn, static_argnums=0)


de_init = jit_spec(de_maddpg.init)
base_init = jit_spec(baselines.init)
global_critic_loss = jit_spec(de_maddpg.global_critic_loss)
local_critic_loss = jit_spec(de_maddpg.local_critic_loss)
global_critic_step = jit_spec(de_maddpg.global_critic_step)
local_and_actor_step = jit_spec(de_maddpg.local_and_actor_step)
base_critic_loss = jit_spec(baselines.critic_loss)


def make_spec(**kw) -> AlgoSpec:
    algorithm = AlgorithmOptions(algo="de_maddpg", hidden=(8,), td3=True, gamma=GAMMA, tau=0.5)
    spec = AlgoSpec(algorithm, num_agents=N, obs_dim=O, action_dim=A, goal_dim=G, critic_steps=2, actor_steps=1,
                    batch_size=B)
    return spec.replace(**kw)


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
                         reward_total=jnp.array([[0.5, -0.5], [-0.25, 0.25]]), terminated=jnp.array([1.0, 0.0]))


def test_td_target_bootstraps_through_truncation_only():
    y = td_target(jnp.array([1.0, -0.5]), jnp.array([1.0, 0.0]), jnp.array([3.0, 3.0]), GAMMA)
    np.testing.assert_allclose(y, [1.0, -0.5 + GAMMA * 3.0])


def test_global_target_uses_twin_minimum_and_termination():
    spec = make_spec(target_noise=0.0)
    learner = de_init(spec, jax.random.key(0))
    learner = learner.replace(target_global_critic=constant_output(learner.target_global_critic, [0.7, -0.3]))
    online = constant_output(learner.global_critic, [0.2, 0.4])
    loss, td = global_critic_loss(spec, online, learner, hand_batch(), jnp.ones(B), jax.random.key(1))
    y = np.array([1.0, -0.5 + GAMMA * -0.3])  # min(0.7, -0.3) = -0.3; no bootstrap after termination
    np.testing.assert_allclose(loss, np.mean((0.2 - y) ** 2) + np.mean((0.4 - y) ** 2), rtol=1e-6)
    np.testing.assert_allclose(td, (np.abs(0.2 - y) + np.abs(0.4 - y)) / 2, rtol=1e-6)


def test_local_target_uses_local_reward():
    spec = make_spec()
    learner = de_init(spec, jax.random.key(0))
    learner = learner.replace(target_local_critics=constant_output(learner.target_local_critics, [2.0, -1.0]))
    online = constant_output(learner.local_critics, [0.5, 0.0])
    loss = local_critic_loss(spec, online, learner, hand_batch())
    y0 = np.array([0.0, -1.0 + GAMMA * 2.0])
    y1 = np.array([-1.0, 0.0 + GAMMA * -1.0])
    np.testing.assert_allclose(loss, np.mean((0.5 - y0) ** 2) + np.mean((0.0 - y1) ** 2), rtol=1e-6)


def test_clipped_local_targets_stay_in_the_return_range_of_their_rewards():
    # GAMMA 0.9 and rewards in {0, -1}: returns lie in [-10, 0]. Target critics at +30 and -40 put
    # the unclipped targets outside it on both sides.
    spec = make_spec(local_target_range=(-1.0 / (1.0 - GAMMA), 0.0))
    learner = de_init(spec, jax.random.key(0))
    learner = learner.replace(target_local_critics=constant_output(learner.target_local_critics, [30.0, -40.0]))
    online = constant_output(learner.local_critics, [0.5, -2.0])
    loss = local_critic_loss(spec, online, learner, hand_batch())
    # r_l per agent: (0, -1) and (-1, 0); sample 0 terminates. Agent 0: y = (0, -1 + 0.9*30 = 26 -> 0);
    # agent 1: y = (-1, 0 + 0.9*-40 = -36 -> -10).
    y0, y1 = np.array([0.0, 0.0]), np.array([-1.0, -10.0])
    np.testing.assert_allclose(loss, np.mean((0.5 - y0) ** 2) + np.mean((-2.0 - y1) ** 2), rtol=1e-6)
    unclipped = local_critic_loss(make_spec(), online, learner, hand_batch())
    assert not np.isclose(unclipped, loss)


def test_clip_local_targets_resolves_to_the_reward_range_and_is_checked():
    from demaddpg.envs import make
    from demaddpg.training.config import train_config, resolve
    from demaddpg.training.schedule import algo_spec, make_plan

    env = make("shopping_mall")
    for repeat, low in ((1, -20.0), (5, -100.0)):  # gamma 0.95: -k / (1 - gamma)
        config = resolve(train_config(clip_local_targets=True, action_repeat=repeat, episodes=4000))
        spec = algo_spec(config, make_plan(config, env.max_steps), 4, env.obs_dim, 2, env.goal_dim)
        np.testing.assert_allclose(spec.local_target_range, (low, 0.0), rtol=1e-6)
    assert algo_spec(resolve(train_config(episodes=4000)), make_plan(resolve(train_config(episodes=4000)), 25), 4,
                     env.obs_dim, 2, env.goal_dim).local_target_range is None
    with pytest.raises(ValueError, match="--clip-local-targets applies to de_maddpg"):
        resolve(train_config(algo="maddpg", clip_local_targets=True))


def test_baseline_target_uses_entangled_reward_and_twin_minimum():
    spec = make_spec(algo="maddpg", td3=True, target_noise=0.0)
    learner = base_init(spec, jax.random.key(0))
    learner = learner.replace(target_critics=constant_output(learner.target_critics, [[1.0, 3.0], [-2.0, 0.5]]))
    online = constant_output(learner.critics, [[0.0, 0.1], [0.2, 0.3]])
    loss, td = base_critic_loss(spec, online, learner, hand_batch(), jnp.ones(B), jax.random.key(1))
    y = [np.array([0.5, -0.25 + GAMMA * 1.0]), np.array([-0.5, 0.25 + GAMMA * -2.0])]  # r_total, min over twins
    q = [[0.0, 0.1], [0.2, 0.3]]
    expected = sum(np.mean((q[i][k] - y[i]) ** 2) for i in range(N) for k in range(2))
    np.testing.assert_allclose(loss, expected, rtol=1e-6)
    np.testing.assert_allclose(td, np.mean([np.abs(q[i][k] - y[i]) for i in range(N) for k in range(2)], axis=0),
                               rtol=1e-6)


def test_target_policy_smoothing_is_clipped():
    actions = jnp.array([[0.8, -0.2], [0.0, -0.9]])
    key = jax.random.key(7)
    smoothed = smooth_target_actions(key, actions, sigma=100.0, clip=0.5)
    noise = np.clip(100.0 * np.asarray(jax.random.normal(key, actions.shape)), -0.5, 0.5)
    np.testing.assert_allclose(smoothed, np.clip(np.asarray(actions) + noise, -1.0, 1.0), rtol=1e-6)
    assert np.all(np.abs(noise) == 0.5)  # σ = 100: every draw hits the clip
    assert np.all(np.abs(smoothed) <= 1.0)


def test_per_importance_weights_in_loss():
    spec = make_spec(td3=False, per=True)
    learner = de_init(spec, jax.random.key(0))
    learner = learner.replace(target_global_critic=constant_output(learner.target_global_critic, [0.0]))
    online = constant_output(learner.global_critic, [0.5])
    batch = hand_batch()
    alpha, eps, beta = 0.6, 1e-6, 0.5
    replay = prioritised_replay(2, 64, alpha, eps)
    buffer = replay.add(replay.init(jax.tree.map(lambda x: x[0], batch)), batch)
    buffer = replay.update_priorities(buffer, jnp.array([0, 1]), jnp.array([1.0, 3.0]))
    sampled, slots, weights = replay.sample(buffer, jax.random.key(2), beta)
    p = (np.array([1.0, 3.0]) + eps) ** alpha
    w_all = (2 * p / p.sum()) ** -beta
    np.testing.assert_allclose(weights, w_all[np.asarray(slots)] / w_all[np.asarray(slots)].max(), rtol=1e-5)
    loss, _ = global_critic_loss(spec, online, learner, sampled, weights, jax.random.key(1))
    y = np.array([1.0, -0.5])[np.asarray(slots)]
    np.testing.assert_allclose(loss, np.mean(np.asarray(weights) * (0.5 - y) ** 2), rtol=1e-5)


def test_uniform_replay_returns_unit_weights_and_ignores_priorities():
    batch = random_batch(jax.random.key(0), 8)
    replay = uniform_replay(8, 16)
    buffer = replay.add(replay.init(jax.tree.map(lambda x: x[0], batch)), batch)
    assert buffer.priorities is None
    sample = replay.sample(buffer, jax.random.key(1), 0.4)
    np.testing.assert_array_equal(sample.weights, np.ones(16))
    np.testing.assert_array_equal(sample.batch.reward_global, np.asarray(batch.reward_global)[np.asarray(sample.slots)])
    assert replay.update_priorities(buffer, sample.slots, jnp.ones(16)) is buffer


def test_actor_gradient_is_sum_of_critic_action_gradients():
    spec = make_spec(uvfa=True)
    learner = de_init(spec, jax.random.key(4))
    batch = random_batch(jax.random.key(5))
    grads = jax.jit(jax.grad(lambda p: de_maddpg.actor_loss(spec, p, learner, batch)))(learner.actors)

    actor_model, critic_model = spec.actor_model, spec.critic_model
    q_global = lambda s_a: critic_apply(critic_model, jax.tree.map(lambda x: x[0], learner.global_critic), s_a)
    for i in range(N):
        actor_i = jax.tree.map(lambda x: x[i], learner.actors)
        local_i = jax.tree.map(lambda x: x[i], learner.local_critics)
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


def test_global_weight_scales_only_the_global_term():
    spec = make_spec()
    learner = de_init(spec, jax.random.key(4))
    batch = random_batch(jax.random.key(5))
    q_global, q_local = de_maddpg.actor_objectives(spec, learner.actors, learner, batch)
    weighted = de_maddpg.actor_loss(spec.replace(global_weight=3.0), learner.actors, learner, batch)
    np.testing.assert_allclose(weighted, -np.sum(3.0 * np.asarray(q_global) + np.asarray(q_local)), rtol=1e-6)


def test_in_a_mixed_game_only_the_teams_actors_ascend_the_global_critic():
    """`global_team` (False, True): agent 0, an opponent, ascends its local critic alone, agent 1 both critics. The
    loss is −Σ_i (m_i Q_g + Q_l,i) and agent 0's actor gradient equals the gradient of −Q_l,0 alone, computed by hand
    through the local critic (and differs from the whole team's)."""
    spec = make_spec(uvfa=True, global_team=(False, True))
    learner = de_init(spec, jax.random.key(4))
    batch = random_batch(jax.random.key(5))
    q_global, q_local = de_maddpg.actor_objectives(spec, learner.actors, learner, batch)
    loss = de_maddpg.actor_loss(spec, learner.actors, learner, batch)
    np.testing.assert_allclose(loss, -(q_global[1] + q_local[0] + q_local[1]), rtol=1e-6)
    grads = jax.jit(jax.grad(lambda p: de_maddpg.actor_loss(spec, p, learner, batch)))(learner.actors)
    everyone = jax.jit(jax.grad(lambda p: de_maddpg.actor_loss(make_spec(uvfa=True), p, learner, batch)))(learner.actors)
    actor_0 = jax.tree.map(lambda x: x[0], learner.actors)
    local_0 = jax.tree.map(lambda x: x[0], learner.local_critics)
    expected = jax.tree.map(jnp.zeros_like, actor_0)
    for j in range(B):
        o, g = batch.obs[j], batch.goal[j]
        a_0, pull = jax.vjp(lambda p: actor_apply(spec.actor_model, p, o[0]), actor_0)
        dq = jax.grad(lambda a: critic_apply(spec.critic_model, local_0, jnp.concatenate([o[0], a, g])))(a_0)
        (g_theta,) = pull(-dq / B)
        expected = jax.tree.map(jnp.add, expected, g_theta)
    for e, got, all_ in zip(jax.tree.leaves(expected), jax.tree.leaves(jax.tree.map(lambda x: x[0], grads)),
                            jax.tree.leaves(jax.tree.map(lambda x: x[0], everyone))):
        np.testing.assert_allclose(got, e, rtol=1e-4, atol=1e-6)
    assert any(not np.allclose(a, e, atol=1e-6) for a, e in zip(
        jax.tree.leaves(jax.tree.map(lambda x: x[0], everyone)), jax.tree.leaves(expected)))
    for got, all_ in zip(jax.tree.leaves(jax.tree.map(lambda x: x[1], grads)),
                         jax.tree.leaves(jax.tree.map(lambda x: x[1], everyone))):
        np.testing.assert_allclose(got, all_, rtol=1e-5, atol=1e-7)  # the team's actor: as without opponents


def test_value_scale_and_grad_norm_balance_divide_each_critic_by_its_own_scale():
    spec = make_spec()
    learner = de_init(spec, jax.random.key(4))
    batch = random_batch(jax.random.key(5), 8)
    own = policy_actions(spec, learner.actors, batch.obs)
    q_global, q_local = (np.asarray(q) for q in de_maddpg.critic_values(spec, learner, batch, own))  # [N, B]
    value = de_maddpg.actor_loss(spec.replace(critic_balance="value-scale"), learner.actors, learner, batch)
    expected = -np.sum(q_global.mean(-1) / (q_global.std(-1) + 1e-6) + q_local.mean(-1) / (q_local.std(-1) + 1e-6))
    np.testing.assert_allclose(value, expected, rtol=1e-5)
    # grad-norm: mean over the batch of |dQ/da_i| at the policy action, by direct differentiation per sample.
    norms = np.zeros((2, N))
    for i in range(N):
        for b in range(8):
            for c, pick in enumerate((0, 1)):
                f = lambda a: de_maddpg.critic_values(spec, learner, batch, own.at[b, i].set(a))[pick][i, b]
                norms[c, i] += np.linalg.norm(jax.grad(f)(own[b, i])) / 8
    grad = de_maddpg.actor_loss(spec.replace(critic_balance="grad-norm"), learner.actors, learner, batch)
    expected = -np.sum(q_global.mean(-1) / (norms[0] + 1e-6) + q_local.mean(-1) / (norms[1] + 1e-6))
    np.testing.assert_allclose(grad, expected, rtol=1e-4)


def _changed(before, after) -> list[bool]:
    return [not np.array_equal(x, y) for x, y in zip(jax.tree.leaves(before), jax.tree.leaves(after))]


def test_gradient_isolation():
    spec = make_spec()
    learner = de_init(spec, jax.random.key(0))
    batch = random_batch(jax.random.key(1))

    after, _, _ = global_critic_step(spec, learner, batch, jnp.ones(B), jax.random.key(2))
    assert all(_changed(learner.global_critic, after.global_critic))
    for name in ("actors", "target_actors", "local_critics", "target_local_critics"):
        assert not any(_changed(getattr(learner, name), getattr(after, name))), name

    after, _ = local_and_actor_step(spec, learner, batch)
    assert all(_changed(learner.local_critics, after.local_critics))
    assert all(_changed(learner.actors, after.actors))
    for name in ("global_critic", "target_global_critic", "global_critic_opt"):
        assert not any(_changed(getattr(learner, name), getattr(after, name))), name
    # Agent i's loss reaches actor i only.
    per_agent = lambda p: -sum(de_maddpg.actor_objectives(spec, p, learner, batch))
    jac = jax.jit(jax.jacrev(per_agent))(learner.actors)
    for leaf in jax.tree.leaves(jac):
        per_pair = np.abs(np.asarray(leaf)).reshape(N, N, -1).sum(-1)  # [loss i, actor j]
        assert np.all(per_pair[~np.eye(N, dtype=bool)] == 0.0)
        assert np.all(per_pair[np.eye(N, dtype=bool)] > 0.0)


def filled(replay, key, size: int = 64):
    batch = random_batch(key, size)
    return replay.add(replay.init(jax.tree.map(lambda x: x[0], batch)), batch)


def adam_count(opt_state) -> np.ndarray:
    """Steps taken by every network of a stack: optax's Adam keeps a per-network counter."""
    return np.asarray(opt_state[1][0].count)


def test_matd3_with_identical_twins_no_smoothing_and_delay_one_is_maddpg():
    """Twin critics that start equal stay equal (each twin's loss term only moves that twin), their
    minimum is either, σ = 0 smoothing is no smoothing, and delay 1 is MADDPG's schedule."""
    maddpg = make_spec(algo="maddpg", td3=False, critic_steps=2, actor_steps=2, batch_size=16)
    matd3 = maddpg.replace(algo="matd3", td3=True, target_noise=0.0)
    replay = uniform_replay(64, 16)
    buffer = filled(replay, jax.random.key(0))
    single = base_init(maddpg, jax.random.key(1))
    twin = base_init(matd3, jax.random.key(1))
    duplicate = lambda tree: jax.tree.map(lambda x: jnp.concatenate([x, x], axis=1), tree)  # [N, 1] -> [N, 2]
    twin = twin.replace(actors=single.actors, target_actors=single.target_actors, actor_opt=single.actor_opt,
                        critics=duplicate(single.critics), target_critics=duplicate(single.target_critics),
                        critic_opt=duplicate(single.critic_opt))
    key = jax.random.key(9)
    out_single, _, _ = jax.jit(lambda l: baselines.train_phase(maddpg, replay, l, buffer, key, 0.4))(single)
    out_twin, _, _ = jax.jit(lambda l: baselines.train_phase(matd3, replay, l, buffer, key, 0.4))(twin)
    for x, y in zip(jax.tree.leaves(out_single.actors), jax.tree.leaves(out_twin.actors)):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)
    for k in range(2):
        twin_k = jax.tree.map(lambda x: x[:, k:k + 1], out_twin.critics)
        for x, y in zip(jax.tree.leaves(out_single.critics), jax.tree.leaves(twin_k)):
            np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)
    smoothed = matd3.replace(target_noise=0.2)
    out_smoothed, _, _ = jax.jit(lambda l: baselines.train_phase(smoothed, replay, l, buffer, key, 0.4))(twin)
    assert any(_changed(out_twin.critics, out_smoothed.critics))


@pytest.mark.parametrize("critic_steps, actor_steps", [(4, 2), (2, 4)])
def test_de_maddpg_phase_makes_the_scheduled_steps(critic_steps, actor_steps):
    """Per-episode (4 global : 2 local) and interval (1 : 2 per 4 env steps, here doubled) schedules."""
    spec = make_spec(critic_steps=critic_steps, actor_steps=actor_steps, batch_size=16)
    replay = uniform_replay(64, 16)
    learner = de_init(spec, jax.random.key(1))
    new, _, losses = jax.jit(lambda l: de_maddpg.train_phase(spec, replay, l, filled(replay, jax.random.key(0)),
                                                             jax.random.key(3), 0.4))(learner)
    np.testing.assert_array_equal(adam_count(new.global_critic_opt), [critic_steps] * 2)
    np.testing.assert_array_equal(adam_count(new.local_critic_opt), [actor_steps] * N)
    np.testing.assert_array_equal(adam_count(new.actor_opt), [actor_steps] * N)
    assert all(np.isfinite(v) for v in jax.device_get(losses).values())


def test_de_maddpg_phase_is_two_global_steps_then_one_local_step():
    """The policy delay: a phase of 2 global and 1 local + actor step equals those steps by hand,
    in that order, with the phase's documented key use."""
    spec = make_spec(td3=False, per=True, critic_steps=2, actor_steps=1, batch_size=16)
    replay = prioritised_replay(64, 16)
    buffer = filled(replay, jax.random.key(0))
    learner = de_init(spec, jax.random.key(1))
    key, beta = jax.random.key(3), 0.4
    got, got_buffer, _ = jax.jit(lambda l, b: de_maddpg.train_phase(spec, replay, l, b, key, beta))(learner, buffer)

    from demaddpg.algos.replay import sample_uniform

    (round_key,) = jax.random.split(key, 1)
    k_global, k_local = jax.random.split(round_key)
    expected, expected_buffer = learner, buffer
    for step_key in jax.random.split(k_global, 2):
        k_sample, k_smooth = jax.random.split(step_key)
        batch, slots, weights = replay.sample(expected_buffer, k_sample, beta)
        before = expected
        expected, td_abs, _ = global_critic_step(spec, expected, batch, weights, k_smooth)
        # The stored priority is (|δ| + ε)^α of the critic *before* its step.
        _, td_check = global_critic_loss(spec, before.global_critic, before, batch, weights, k_smooth)
        np.testing.assert_allclose(td_abs, td_check, rtol=1e-6)
        expected_buffer = replay.update_priorities(expected_buffer, slots, td_abs)
        leaves = np.asarray(expected_buffer.priorities.nodes)[expected_buffer.priorities.num_leaves:]
        unique = np.unique(np.asarray(slots), return_index=True)[1]
        np.testing.assert_allclose(leaves[np.asarray(slots)[unique]],
                                   (np.asarray(td_abs)[unique] + 1e-6) ** 0.6, rtol=1e-5)
    (local_key,) = jax.random.split(k_local, 1)
    expected, _ = local_and_actor_step(spec, expected, sample_uniform(expected_buffer, local_key, 16).batch)
    for x, y in zip(jax.tree.leaves(expected), jax.tree.leaves(got)):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(expected_buffer.priorities.nodes, got_buffer.priorities.nodes, rtol=1e-5)


def test_baseline_phase_delays_the_actor_and_reuses_the_last_critic_batch():
    spec = make_spec(algo="matd3", td3=True, critic_steps=4, actor_steps=2, batch_size=16)
    replay = uniform_replay(64, 16)
    learner = base_init(spec, jax.random.key(1))
    new, _, _ = jax.jit(lambda l: baselines.train_phase(spec, replay, l, filled(replay, jax.random.key(0)),
                                                        jax.random.key(3), 0.4))(learner)
    np.testing.assert_array_equal(adam_count(new.critic_opt), np.full((N, 2), 4))
    np.testing.assert_array_equal(adam_count(new.actor_opt), [2] * N)
    with pytest.raises(ValueError, match=r"critic steps \(3\) to be a multiple of actor steps \(2\)"):
        baselines.train_phase(spec.replace(critic_steps=3), replay, learner,
                              filled(replay, jax.random.key(0)), jax.random.key(3), 0.4)


def test_ddpg_critics_read_own_observation_and_maddpg_the_joint_one():
    ddpg, maddpg = make_spec(algo="ddpg", td3=False), make_spec(algo="maddpg", td3=False)
    width = lambda spec: base_init(spec, jax.random.key(0)).critics["params"]["hidden_0"]["kernel"].shape[-2]
    assert width(ddpg) == O + A and width(maddpg) == N * (O + A)
    uvfa = maddpg.replace(uvfa=True)
    assert width(uvfa) == N * (O + A) + G
