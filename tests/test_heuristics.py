"""The greedy blocking policy, the policy registry and the rollout evaluator (issue 3)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from demaddpg.envs import make, threat
from demaddpg.envs.heuristics import (
    POLICIES, blocking_points, greedy_actions, greedy_assignment, policy_fn, slot_points,
)
from demaddpg.envs.rollout import evaluate_policy
from demaddpg.envs.scenarios import SCENARIOS

DISTANCES = (0.3, 0.35, 0.39)
BEARINGS_DEG = (20, 45, 135, 160, 225, 315)


def _still_scene(rule: str):
    """One bystander, a VIP at the origin held still, walkers without force."""
    return make("shopping_mall", num_bystanders=1, num_visible=1, bystander_start=((0.35, 0.0),), vip_force=0.0,
                walker_force=0.0, vip_start=(0.0, 0.0), vip_goal=(0.0, -1.0), occlusion=rule)


def _ring(radius: float) -> np.ndarray:
    angles = 2 * np.pi * np.arange(1, 5) / 4
    return radius * np.stack([np.cos(angles), np.sin(angles)], -1)


@pytest.mark.parametrize("rule", ["center", "body"])
def test_assigned_guard_blocks_within_15_steps(rule):
    """Guards start on their slots (0.3) or on a ring 0.6 out; bystanders 0.3–0.39 away."""
    env = _still_scene(rule)
    p = env.params
    _, base = env.reset(jax.random.key(0))
    scenes = [((d * np.cos(np.deg2rad(b)), d * np.sin(np.deg2rad(b))), ring)
              for d in DISTANCES for b in BEARINGS_DEG for ring in (0.3, 0.6)]
    bystanders = jnp.asarray([b for b, _ in scenes], jnp.float32)[:, None, :]  # [S, 1, 2]
    guard_starts = jnp.asarray(np.stack([_ring(r) for _, r in scenes]), jnp.float32)  # [S, N, 2]

    def run(bystander, guards):
        state = base.replace(bystander_pos=bystander, guard_pos=guards)

        def one_step(state, key):
            _, state, _, _, info = env.step(key, state, greedy_actions(p, state))
            return state, info["residual_threat"]

        state, residual = jax.lax.scan(one_step, state, jax.random.split(jax.random.key(1), 15))
        return state, residual

    final, residual = jax.jit(jax.vmap(run))(bystanders, guard_starts)
    target, assigned = jax.vmap(lambda s: greedy_assignment(p, s))(final)
    for s in range(len(scenes)):
        state = jax.tree.map(lambda x: x[s], final)
        vip, bystander = np.asarray(state.vip_pos), np.asarray(state.bystander_pos[0])
        d = np.linalg.norm(bystander - vip)
        assert np.linalg.norm(vip) < 1e-3, "the VIP is held still (no guard rammed it)"
        assert 0.2 < d < 0.4, f"scene {scenes[s]}: the bystander was shoved to {d:.3f}, not blocked"
        guards = np.flatnonzero(np.asarray(assigned[s]) == 0)
        assert len(guards) == 1, f"scene {scenes[s]}: exactly one guard blocks the bystander, got {guards}"
        point = vip + np.clip(d - 0.14, 0.2, 0.3) * (bystander - vip) / d  # the blocking point
        gap = np.linalg.norm(np.asarray(state.guard_pos[guards[0]]) - point)
        assert gap < 0.02, f"scene {scenes[s]}: guard {guards[0]} is {gap:.3f} from its blocking point"
        assert float(residual[s, -1]) == 0.0
        # the zero is the guard's doing: without guards the bystander would still threaten
        assert float(threat.unprotected_threat(state.vip_pos, state.bystander_pos)) > 0.0
        assert not bool(threat.blocked_by(state.vip_pos, state.guard_pos[:0] + 10.0, state.bystander_pos, rule=rule)[0])


def test_blocking_points_follow_the_formula():
    p = make("shopping_mall").params
    vip = jnp.array([0.1, -0.2])
    directions = np.array([[1.0, 0.0], [0.0, 1.0], [-0.6, 0.8]])
    d = np.array([0.3, 0.37, 0.5])
    bystanders = np.asarray(vip) + d[:, None] * directions
    expected = np.asarray(vip) + np.array([0.2, 0.23, 0.3])[:, None] * directions
    np.testing.assert_allclose(np.asarray(blocking_points(p, vip, jnp.asarray(bystanders, jnp.float32))), expected,
                               atol=1e-6)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_targets_never_inside_the_band_edge_and_no_duplicates(scenario):
    env = make(scenario)
    p = env.params

    def scene(key):
        _, state = env.reset(key)

        def one_step(state, step_key):
            act_key, env_key = jax.random.split(step_key)
            actions = jax.random.uniform(act_key, (p.num_guards, 2), minval=-1, maxval=1)
            _, state, _, _, _ = env.step(env_key, state, actions)
            # targets are placed around where the VIP will be next step
            return state, greedy_assignment(p, state) + (state.vip_pos + p.dt * state.vip_vel,)

        _, out = jax.lax.scan(one_step, state, jax.random.split(key, 10))
        return out

    target, assigned, vip = jax.jit(jax.vmap(scene))(jax.random.split(jax.random.key(3), 64))
    target, assigned, vip = np.asarray(target), np.asarray(assigned), np.asarray(vip)
    radius = np.linalg.norm(target - vip[..., None, :], axis=-1)
    assert radius.min() >= 0.2 - 1e-5
    assert radius.max() <= 0.4 + 1e-5
    flat = assigned.reshape(-1, p.num_guards)
    for row in flat:
        taken = row[row >= 0]
        assert len(taken) == len(set(taken.tolist()))
    assert (flat >= 0).any(), "some bystander came close enough to be assigned"


def test_two_threats_get_two_guards_nearest_first():
    env = make("shopping_mall", num_bystanders=2, num_visible=2, bystander_start=((0.35, 0.0), (0.0, -0.38)),
               vip_start=(0.0, 0.0), vip_goal=(0.0, -1.0), vip_force=0.0, walker_force=0.0)
    p = env.params
    _, state = env.reset(jax.random.key(0))
    guards = jnp.array([[0.5, 0.1], [0.45, 0.05], [-0.3, -0.3], [-0.6, 0.6]], jnp.float32)
    state = state.replace(guard_pos=guards)
    target, assigned = greedy_assignment(p, state)
    # bystander 0 (0.35 away) threatens more: the nearest guard to its point (0.21, 0) is guard 1
    assert assigned.tolist() == [-1, 0, 1, -1]
    np.testing.assert_allclose(np.asarray(target[1]), [0.21, 0.0], atol=1e-6)
    np.testing.assert_allclose(np.asarray(target[2]), [0.0, -0.24], atol=1e-6)
    np.testing.assert_allclose(np.asarray(target)[[0, 3]], np.asarray(slot_points(p, state.vip_pos))[[0, 3]], atol=1e-6)


def test_greedy_under_vmap_matches_single_calls_and_scans():
    env = make("random_landmarks")
    p = env.params
    keys = jax.random.split(jax.random.key(7), 5)
    _, states = jax.vmap(env.reset)(keys)
    batched = jax.jit(jax.vmap(lambda s: greedy_actions(p, s)))(states)
    single_call = jax.jit(lambda s: greedy_actions(p, s))
    for i in range(5):
        single = single_call(jax.tree.map(lambda x: x[i], states))
        np.testing.assert_allclose(np.asarray(batched[i]), np.asarray(single), atol=1e-6)
    assert np.all(np.abs(np.asarray(batched)) <= 1.0 + 1e-6)


def test_policy_registry():
    assert set(POLICIES) == {"noop", "random", "greedy"}
    env = make("street")
    obs, state = env.reset(jax.random.key(0))
    np.testing.assert_array_equal(np.asarray(policy_fn("noop")(jax.random.key(1), env, state, obs)), 0.0)
    random_actions = np.asarray(policy_fn("random")(jax.random.key(1), env, state, obs))
    assert random_actions.shape == (4, 2) and np.all(np.abs(random_actions) <= 1.0)
    np.testing.assert_array_equal(random_actions, np.asarray(policy_fn("random")(jax.random.key(1), env, state, obs)))
    with pytest.raises(ValueError, match="valid policies: noop, random, greedy"):
        policy_fn("teleport")


def test_evaluate_policy_matches_a_python_loop():
    env = make("pie_in_the_face")
    key = jax.random.key(11)
    stats = evaluate_policy(env, policy_fn("greedy"), key, 3)
    policy = policy_fn("greedy")
    step = jax.jit(env.step)
    act = jax.jit(lambda k, s, o: policy(k, env, s, o))
    for e, episode_key in enumerate(jax.random.split(key, 3)):
        key_reset, key_steps = jax.random.split(episode_key)
        obs, state = env.reset(key_reset)
        g = loc = res = unp = 0.0
        start = float(np.linalg.norm(np.asarray(state.vip_pos) - np.asarray(state.vip_goal)))
        for step_key in jax.random.split(key_steps, env.max_steps):
            key_act, key_env = jax.random.split(step_key)
            obs, state, reward, done, info = step(key_env, state, act(key_act, state, obs))
            g += float(reward.global_)
            loc += float(jnp.sum(reward.local))
            res += float(info["residual_threat"]) / env.max_steps
            unp += float(info["total_threat"]) / env.max_steps
        assert bool(done.truncated)
        np.testing.assert_allclose(float(stats.global_return[e]), g, atol=1e-4)
        np.testing.assert_allclose(float(stats.local_return[e]), loc, atol=1e-4)
        np.testing.assert_allclose(float(stats.residual_threat[e]), res, atol=1e-5)
        np.testing.assert_allclose(float(stats.unprotected_threat[e]), unp, atol=1e-5)
        end = float(np.linalg.norm(np.asarray(state.vip_pos) - np.asarray(state.vip_goal)))
        np.testing.assert_allclose(float(stats.vip_progress[e]), (start - end) / start, rtol=1e-5, atol=1e-6)
        assert 0.0 < float(stats.vip_progress[e]) < 1.0  # the VIP walks toward its goal, 1.8 away, for 25 steps
    with pytest.raises(ValueError, match="num_episodes"):
        evaluate_policy(env, policy, key, 0)
