"""Action repeat (`Env.action_repeat`, `--action-repeat`) and goal actions (`Env.action_space`,
`--action-space goal`): one decision step is k scenario steps with the same actions, checked
against k plain steps; the episode's end inside a decision step; the schedule in decisions; a goal
action steered to by hand-worked numbers; trained runs evaluated beside scripted policies that act
with forces every step."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from demaddpg.envs import make
from demaddpg.envs.rollout import episode
from demaddpg.training.config import train_config, resolve
from demaddpg.training.schedule import make_plan

pytestmark = pytest.mark.usefixtures("fast_compile")


def _plain_steps(env, key, state, actions, k):
    """k plain steps with the keys a k-step decision uses, stopping at the episode's end."""
    rewards, infos = [], []
    for inner_key in jax.random.split(key, k):
        obs, state, reward, done, info = env.step(inner_key, state, actions)
        rewards.append(reward)
        infos.append(info)
        if bool(done.episode_over):
            break
    return obs, state, rewards, infos, done


def test_one_decision_is_k_plain_steps_with_its_split_keys():
    plain = make("random_landmarks")
    repeated = dataclasses.replace(plain, action_repeat=5)
    _, state = plain.reset(jax.random.key(3))
    actions = jax.random.uniform(jax.random.key(4), (4, 2), minval=-1.0, maxval=1.0)
    key = jax.random.key(5)
    obs, next_state, reward, done, info = jax.jit(repeated.step)(key, state, actions)
    want_obs, want_state, rewards, infos, want_done = _plain_steps(plain, key, state, actions, 5)
    np.testing.assert_allclose(obs, want_obs, atol=1e-6)
    np.testing.assert_allclose(next_state.guard_pos, want_state.guard_pos, atol=1e-6)
    np.testing.assert_allclose(next_state.bystander_pos, want_state.bystander_pos, atol=1e-6)
    assert int(next_state.t) == 5 and not bool(done.episode_over) and not bool(want_done.episode_over)
    np.testing.assert_allclose(reward.global_, sum(float(r.global_) for r in rewards), rtol=1e-6)
    np.testing.assert_allclose(reward.local, np.sum([np.asarray(r.local) for r in rewards], axis=0))
    np.testing.assert_allclose(reward.total, np.sum([np.asarray(r.total) for r in rewards], axis=0), rtol=1e-6)
    for name in ("residual_threat", "total_threat", "guards_in_band"):
        np.testing.assert_allclose(info[name], np.mean([float(i[name]) for i in infos]), rtol=1e-6)
    assert int(info["scenario_id"]) == int(infos[-1]["scenario_id"])


def test_the_last_decision_of_an_episode_stops_at_its_truncation():
    # 25 steps in decisions of 4: six full ones, then one of a single step that truncates.
    plain = make("shopping_mall")
    repeated = dataclasses.replace(plain, action_repeat=4)
    assert repeated.max_steps == 7 and plain.max_steps == 25
    _, state = plain.reset(jax.random.key(0))
    actions = jnp.full((4, 2), 0.2)
    plain_state, total = state, 0.0
    key = jax.random.key(1)
    for t, step_key in enumerate(jax.random.split(key, 7)):
        _, state, reward, done, _ = repeated.step(step_key, state, actions)
        _, plain_state, rewards, _, plain_done = _plain_steps(plain, step_key, plain_state, actions, 4)
        assert len(rewards) == (1 if t == 6 else 4)
        np.testing.assert_allclose(reward.global_, sum(float(r.global_) for r in rewards), rtol=1e-5, atol=1e-7)
        assert bool(done.truncated) == (t == 6) == bool(plain_done.truncated)
        total += float(reward.global_)
    assert int(state.t) == 25
    np.testing.assert_allclose(state.guard_pos, plain_state.guard_pos, atol=1e-5)


def test_a_termination_inside_a_decision_ends_it_there():
    # The VIP starts 0.05 from its goal: the first step terminates; the other four change nothing.
    plain = make("shopping_mall", terminate_on_goal=True, vip_start=(0.0, 0.0), vip_goal=(0.0, 0.05))
    repeated = dataclasses.replace(plain, action_repeat=5)
    _, state = plain.reset(jax.random.key(0))
    actions = jnp.full((4, 2), 1.0)
    key = jax.random.key(2)
    _, one_state, one_reward, one_done, _ = plain.step(jax.random.split(key, 5)[0], state, actions)
    _, got_state, got_reward, got_done, _ = repeated.step(key, state, actions)
    assert bool(one_done.terminated) and bool(got_done.terminated)
    assert int(got_state.t) == 1
    np.testing.assert_allclose(got_state.guard_pos, one_state.guard_pos)
    np.testing.assert_allclose(got_reward.global_, one_reward.global_)
    np.testing.assert_allclose(got_reward.local, one_reward.local)


def test_an_episode_of_decisions_sums_the_held_plain_episode():
    # Pie-in-the-Face draws nothing after reset, so the held plain rollout is the same episode.
    plain = make("pie_in_the_face")
    repeated = dataclasses.replace(plain, action_repeat=5)

    def policy(key, env, state, obs):
        return jnp.tanh(3.0 * obs[:, 4:6])  # towards the VIP: depends on the state

    key = jax.random.key(7)
    _, rewards, _, _ = episode(repeated, policy, key)
    assert rewards.global_.shape == (5,)
    key_reset, _ = jax.random.split(key)
    obs, state = plain.reset(key_reset)
    total_global, total_local = 0.0, np.zeros(4)
    for t in range(25):
        if t % 5 == 0:
            actions = policy(None, plain, state, obs)
        obs, state, reward, _, _ = plain.step(jax.random.key(t), state, actions)
        total_global += float(reward.global_)
        total_local += np.asarray(reward.local)
    np.testing.assert_allclose(float(rewards.global_.sum()), total_global, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(rewards.local.sum(0)), total_local)


def test_bad_action_repeat_is_refused():
    with pytest.raises(ValueError, match="action_repeat must be an integer >= 1"):
        make("shopping_mall", action_repeat=0)
    with pytest.raises(ValueError, match="action_repeat must be >= 1"):
        resolve(train_config(action_repeat=0, episodes=100))
    with pytest.raises(ValueError, match="--action-repeat 5 applies to the built-in scenarios only"):
        resolve(train_config(env="test_own_env:line_env", action_repeat=5, episodes=100))


def test_the_schedule_counts_decisions_and_keeps_a_phase_per_episode():
    config = resolve(train_config(action_repeat=5, episodes=1000, learning_starts=2048))
    plan = make_plan(config, make("shopping_mall", action_repeat=5).max_steps)
    assert plan.max_steps == 5 and plan.segment_steps == 5  # train_every 25 env steps = 5 decisions
    assert (plan.critic_steps, plan.actor_steps) == (4 * 8, 2 * 8)
    assert plan.total_transitions == 1000 * 5 * 1  # episodes x decisions, E envs included in segments
    interval = resolve(train_config(action_repeat=3, schedule="interval", episodes=1000, learning_starts=2048))
    interval_plan = make_plan(interval, 9)
    # global every 4 env steps -> 2 decisions, local every 2 -> 1 decision: segments of 2 decisions.
    assert (interval_plan.segment_steps, interval_plan.critic_steps, interval_plan.actor_steps) == (2, 8, 16)


def test_a_goal_action_closes_half_the_gap_in_one_step():
    # A guard at rest, its goal 0.05 to its right: the controller asks for velocity 0.5/dt * 0.05 = 0.25,
    # i.e. action 0.25 / (sensitivity 5 * dt 0.1) = 0.5, and the guard moves 0.25 * dt = 0.025, half the gap.
    goal_env = make("pie_in_the_face", action_space="goal")
    _, state = goal_env.reset(jax.random.key(0))
    p = goal_env.params
    offsets = (state.guard_pos - state.vip_pos) / p.band_max
    goals = offsets + jnp.array([0.05 / p.band_max, 0.0])
    _, next_state, _, _, _ = goal_env.step(jax.random.key(1), state, goals)
    np.testing.assert_allclose(next_state.guard_pos - state.guard_pos, np.tile([0.025, 0.0], (4, 1)), atol=1e-6)
    np.testing.assert_allclose(next_state.guard_vel, np.tile([0.25, 0.0], (4, 1)), atol=1e-6)
    # The same step with that force action in the force space.
    force_env = make("pie_in_the_face")
    _, forced, _, _, _ = force_env.step(jax.random.key(1), state, jnp.tile(jnp.array([0.5, 0.0]), (4, 1)))
    np.testing.assert_allclose(next_state.guard_pos, forced.guard_pos, atol=1e-6)


def test_a_held_goal_is_reached_and_kept():
    goal_env = make("pie_in_the_face", action_space="goal")
    _, state = goal_env.reset(jax.random.key(0))
    goals = jnp.array([[0.75, 0.0], [0.0, 0.75], [-0.75, 0.0], [0.0, -0.75]])  # the band's middle, 0.3 out
    for t in range(20):
        _, state, reward, _, _ = goal_env.step(jax.random.key(t), state, goals)
    np.testing.assert_allclose(state.guard_pos - state.vip_pos, 0.3 * goals / 0.75, atol=0.01)
    np.testing.assert_array_equal(reward.local, np.zeros(4))


def test_goal_actions_and_the_greedy_guide_are_refused_together():
    with pytest.raises(ValueError, match="--guided-fraction needs --action-space force"):
        resolve(train_config(action_space="goal", guided_fraction=0.25, episodes=100))
    with pytest.raises(ValueError, match="unknown action_space 'torque'; valid: force, goal"):
        make("shopping_mall", action_space="torque")


@pytest.mark.slow  # trains and evaluates a run per option: minutes on 2 cores
@pytest.mark.parametrize("overrides", [{"action_repeat": 5}, {"action_space": "goal"}], ids=["repeat", "goal"])
def test_a_run_is_judged_against_scripted_policies_acting_with_forces_every_step(tmp_path, overrides):
    from demaddpg.training.evaluation import evaluate_run
    from demaddpg.training.loop import train_run

    config = train_config(preset="smoke", episodes=40, num_envs=4, batch_size=64, hidden=(16, 16), eval_every=40,
                         eval_episodes=4, final_eval_episodes=8, learning_starts=64, **overrides,
                         scenario="random_landmarks", progress=False, run_root=str(tmp_path))
    run = train_run(config)
    saved = json.load(open(os.path.join(run, "config.json")))
    assert all(saved["task"][k] == v for k, v in overrides.items())
    repeated = evaluate_run(run, episodes=16, baselines=True)
    # The same learner, evaluated as if its actions were forces of every step: only the learned row may change.
    plain_run = str(tmp_path / "plain")
    shutil.copytree(run, plain_run)
    with open(os.path.join(plain_run, "config.json"), "w") as f:
        json.dump(dict(saved, task=dict(saved["task"], action_repeat=1, action_space="force")), f)
    plain = evaluate_run(plain_run, episodes=16, baselines=True)
    for name in ("noop", "random", "greedy"):
        assert repeated["policies"][name] == plain["policies"][name]
    assert repeated["policies"]["learned"] != plain["policies"]["learned"]
