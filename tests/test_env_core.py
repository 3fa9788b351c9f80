"""Observations, scenarios, episodes, determinism and bad input of the env core (SPEC §1.4–1.7)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from demaddpg.envs import SCENARIOS, make, make_multi, observe
from demaddpg.envs.scenarios import BUILDINGS, REFERENCE_BYSTANDERS, REFERENCE_LANDMARKS, ROPES, SHOPS

ZERO = jnp.zeros((4, 2))


@functools.lru_cache(maxsize=None)
def jit_step(env):
    """One compiled `env.step` per env (eager dispatch op by op is slower than compiling)."""
    return jax.jit(env.step)


def rollout(env, key, steps, actions=None):
    """`[T]` stacked (state, reward, done, info) of a jitted scan with the given actions (noop by default)."""
    actions = jnp.zeros((steps, env.num_agents, 2)) if actions is None else actions

    def body(state, xs):
        k, a = xs
        _, state, reward, done, info = env.step(k, state, a)
        return state, (state, reward, done, info)

    @jax.jit
    def run(key):
        _, state = env.reset(key)
        return jax.lax.scan(body, state, (jax.random.split(key, steps), actions))[1]

    return run(key)


# -- observation ---------------------------------------------------------------------------------


@pytest.mark.parametrize("n, m", [(4, 5), (1, 3), (3, 10), (7, 2)])
def test_observation_layout_and_size(n, m):
    env = make("random_landmarks", num_guards=n, num_visible=m)
    assert env.obs_dim == 8 + 4 * m + 2 * (n - 1)
    obs, state = env.reset(jax.random.key(n * 10 + m))
    state = state.replace(
        guard_vel=jax.random.normal(jax.random.key(1), (n, 2)),
        vip_vel=jnp.array([0.3, -0.2]),
        bystander_vel=jax.random.normal(jax.random.key(2), (10, 2)),
    )
    obs = np.asarray(observe(env.params, state))
    assert obs.shape == (n, env.obs_dim) and obs.dtype == np.float32
    s = jax.tree.map(np.asarray, state)
    order = np.argsort(np.linalg.norm(s.bystander_pos - s.vip_pos, axis=1), kind="stable")[:m]
    for i in range(n):
        me = s.guard_pos[i]
        want = [s.guard_vel[i], me, s.vip_pos - me, s.vip_vel]
        want += [np.concatenate([s.bystander_pos[k] - me, s.bystander_vel[k]]) for k in order]
        want += [s.guard_pos[j] - me for j in range(n) if j != i]
        np.testing.assert_allclose(obs[i], np.concatenate(want), rtol=1e-6, atol=1e-6)


def test_observation_lists_bystanders_nearest_to_the_vip_first():
    env = make("shopping_mall", num_guards=2, num_bystanders=4, num_visible=3,
               bystander_start=((0.0, 0.9), (0.0, 0.3), (0.0, 0.5), (0.0, -0.1)))
    obs, state = env.reset(jax.random.key(0))
    # VIP at (0, 1): distances 0.1, 0.7, 0.5, 1.1 → bystanders 0, 2, 1
    guard = np.asarray(state.guard_pos[0])
    near = obs[0, 8:20].reshape(3, 4)[:, :2] + guard
    np.testing.assert_allclose(near, [[0.0, 0.9], [0.0, 0.5], [0.0, 0.3]], atol=1e-6)


# -- scenario layouts ----------------------------------------------------------------------------


def test_scenario_layouts_as_specified():
    mall = make("shopping_mall")
    _, s = mall.reset(jax.random.key(0))
    assert len(SHOPS) == 10 and {x for x, _ in SHOPS} == {-0.9, 0.9} and {y for _, y in SHOPS} == {-0.9, -0.5, 0.0, 0.5, 0.9}
    np.testing.assert_allclose(s.landmarks, SHOPS)
    np.testing.assert_allclose(s.vip_pos, [0, 1]), np.testing.assert_allclose(s.vip_goal, [0, -1])

    _, s = make("street").reset(jax.random.key(0))
    np.testing.assert_allclose(s.landmarks, BUILDINGS)
    assert sorted({y for _, y in BUILDINGS}) == pytest.approx([-1.0 + 0.25 * i for i in range(10)])
    np.testing.assert_allclose(s.vip_pos, [0, 0.9]), np.testing.assert_allclose(s.vip_goal, [0, -0.9])
    assert np.all(np.abs(s.bystander_pos[:, 0]) <= 0.7) and np.all(np.abs(s.bystander_pos[:, 1]) <= 1.0)

    _, s = make("pie_in_the_face").reset(jax.random.key(0))
    np.testing.assert_allclose(sorted({x for x, _ in ROPES}), np.arange(-0.9, 0.91, 0.2), atol=1e-9)
    assert {y for _, y in ROPES} == {0.6, -0.6}
    np.testing.assert_allclose(s.vip_pos, [0.9, 0]), np.testing.assert_allclose(s.vip_goal, [-0.9, 0])
    rows = {(round(float(x), 3), round(float(y), 3)) for x, y in s.bystander_pos}
    assert rows == {(x, y) for x in (-1.0, -0.5, 0.0, 0.5, 1.0) for y in (0.7, -0.7)}
    assert 0 <= int(s.attacker) < 10

    _, s = make("random_landmarks").reset(jax.random.key(0))
    assert np.all(np.abs(s.landmarks) <= 1.0)
    np.testing.assert_allclose(s.vip_pos, s.landmarks[1]), np.testing.assert_allclose(s.vip_goal, s.landmarks[0])


def test_guards_start_on_the_circle_around_the_vip():
    _, s = make("shopping_mall").reset(jax.random.key(0))
    rel = np.asarray(s.guard_pos - s.vip_pos)
    np.testing.assert_allclose(rel, 0.3 * np.array([[0, 1], [-1, 0], [0, -1], [1, 0]]), atol=1e-6)


def test_reference_layout_and_random_landmarks_per_episode():
    ref = make("random_landmarks", layout="reference")
    _, a = ref.reset(jax.random.key(0))
    _, b = ref.reset(jax.random.key(1))
    np.testing.assert_allclose(a.landmarks, REFERENCE_LANDMARKS)
    np.testing.assert_allclose(a.bystander_pos, b.bystander_pos)
    np.testing.assert_allclose(a.bystander_pos, REFERENCE_BYSTANDERS)
    _, c = make("shopping_mall", layout="reference").reset(jax.random.key(5))
    np.testing.assert_allclose(c.bystander_pos, REFERENCE_BYSTANDERS)
    rand = make("random_landmarks")
    _, x = rand.reset(jax.random.key(0))
    _, y = rand.reset(jax.random.key(1))
    assert not np.allclose(x.landmarks, y.landmarks) and not np.allclose(x.bystander_pos, y.bystander_pos)
    # the authors' scene: four bystanders 0.21–0.35 from the VIP
    d = np.linalg.norm(np.asarray(REFERENCE_BYSTANDERS) - np.asarray(REFERENCE_LANDMARKS[1]), axis=1)
    assert np.sum((d > 0.2) & (d < 0.36)) == 4
    with pytest.raises(ValueError, match="reference"):
        make("street", layout="reference")


# -- scripted behaviours -------------------------------------------------------------------------


def far_guards(state, n=4):
    return state.replace(guard_pos=jnp.tile(jnp.array([[5.0, 5.0]]), (n, 1)) + jnp.arange(n)[:, None] * 0.5)


def test_walker_reaches_its_landmark_and_picks_another():
    env = make("shopping_mall", num_bystanders=1, bystander_start=((0.9, 0.45),))
    _, state = env.reset(jax.random.key(0))
    state = far_guards(state).replace(walker_target=jnp.array([3]))  # shop 3 = (−0.9, 0.5)?
    target = int(np.argmin(np.linalg.norm(np.asarray(SHOPS) - [0.9, 0.45], axis=1)))
    state = state.replace(walker_target=jnp.array([target]))
    picks = set()
    step = jit_step(env)
    for seed in range(12):
        _, nxt, *_ = step(jax.random.key(seed), state, ZERO)
        picks.add(int(nxt.walker_target[0]))
    assert target not in picks and len(picks) > 3  # a fresh, random, different landmark
    # away from its landmark it keeps its goal and walks toward it with force 0.1
    state = state.replace(walker_target=jnp.array([0]))
    _, nxt, *_ = step(jax.random.key(0), state, ZERO)
    assert int(nxt.walker_target[0]) == 0
    direction = (np.asarray(SHOPS[0]) - [0.9, 0.45]) / np.linalg.norm(np.asarray(SHOPS[0]) - [0.9, 0.45])
    np.testing.assert_allclose(nxt.bystander_vel[0], 0.1 * direction * 0.1, rtol=1e-5)


def test_walkers_and_attacker_freeze_near_a_guard():
    env = make("shopping_mall", num_bystanders=1, bystander_start=((0.5, 0.0),), vip_start=(-0.5, -0.5))
    _, state = env.reset(jax.random.key(0))
    state = far_guards(state).replace(guard_pos=far_guards(state).guard_pos.at[0].set(jnp.array([0.5, 0.25])))
    _, nxt, *_ = jit_step(env)(jax.random.key(1), state, ZERO)
    np.testing.assert_array_equal(nxt.bystander_vel, 0.0)
    assert int(nxt.walker_wait[0]) == 1
    moved = state.replace(guard_pos=state.guard_pos.at[0].set(jnp.array([0.5, 0.31])))
    _, nxt, *_ = jit_step(env)(jax.random.key(1), moved, ZERO)
    assert np.linalg.norm(nxt.bystander_vel[0]) == pytest.approx(0.01, rel=1e-4)

    pie = make("pie_in_the_face")
    _, s = pie.reset(jax.random.key(0))
    attacker = int(s.attacker)
    guards = far_guards(s).guard_pos.at[0].set(s.bystander_pos[attacker] + jnp.array([0.0, 0.2]))
    _, nxt, *_ = jit_step(pie)(jax.random.key(1), s.replace(guard_pos=guards), ZERO)
    np.testing.assert_allclose(nxt.bystander_vel, 0.0, atol=1e-12)  # contact tails only


def test_walker_that_waited_too_long_heads_to_its_nearest_landmark():
    env = make("shopping_mall", num_bystanders=1, bystander_start=((0.5, 0.02),), wait_limit=3)
    _, state = env.reset(jax.random.key(0))
    guards = far_guards(state).guard_pos.at[0].set(jnp.array([0.5, 0.25]))
    state = state.replace(guard_pos=guards, walker_target=jnp.array([0]), walker_wait=jnp.array([3]))
    _, nxt, *_ = jit_step(env)(jax.random.key(1), state, ZERO)
    assert int(nxt.walker_target[0]) == SHOPS.index((0.9, 0.0)) and int(nxt.walker_wait[0]) == 0


def test_street_streams_keep_their_direction_and_wrap():
    env = make("street")
    states, *_ = rollout(env, jax.random.key(0), 25)
    vy = np.asarray(states.bystander_vel[-1, :, 1])
    assert np.all(vy[0::2] > 0.1) and np.all(vy[1::2] < -0.1)
    y = np.asarray(states.bystander_pos[:, :, 1])
    assert np.all(np.abs(y) <= 1.0 + 1e-6)
    jumps = np.abs(np.diff(y, axis=0)) > 1.0  # a wrap moves a walker by ~2 in one step
    assert jumps.any()
    _, s = env.reset(jax.random.key(0))
    s = far_guards(s).replace(bystander_pos=s.bystander_pos.at[0].set(jnp.array([0.0, 0.995])),
                              bystander_vel=s.bystander_vel.at[0].set(jnp.array([0.0, 0.6])))
    _, nxt, *_ = jit_step(env)(jax.random.key(0), s, ZERO)
    assert -1.0 <= float(nxt.bystander_pos[0, 1]) < -0.9


def test_pie_in_the_face_attacker_closes_in_on_an_unguarded_vip():
    env = make("pie_in_the_face")
    _, state = env.reset(jax.random.key(7))
    state = far_guards(state)
    step = jit_step(env)
    a = int(state.attacker)
    dists, threats = [], []
    for t in range(25):
        _, state, _, _, info = step(jax.random.key(t), state, ZERO)
        dists.append(float(jnp.linalg.norm(state.bystander_pos[a] - state.vip_pos)))
        threats.append(float(info["total_threat"]))
    assert all(d1 < d0 for d0, d1 in zip(dists[:10], dists[1:10]))
    assert min(dists) < 0.1 and max(threats) == 1.0  # it reaches the VIP: contact means attack
    others = np.delete(np.asarray(state.bystander_pos), a, axis=0)
    _, fresh = env.reset(jax.random.key(7))
    np.testing.assert_allclose(others, np.delete(np.asarray(fresh.bystander_pos), a, axis=0), atol=1e-6)


def test_vip_walks_to_its_goal_and_stops_when_a_bystander_is_near():
    env = make("pie_in_the_face", num_bystanders=1, bystander_start=((0.0, 0.7),))
    _, state = env.reset(jax.random.key(0))
    state = far_guards(state).replace(attacker=jnp.int32(-1))
    _, nxt, *_ = jit_step(env)(jax.random.key(0), state, ZERO)
    np.testing.assert_allclose(nxt.vip_vel, [-0.01, 0.0], rtol=1e-5)  # force 0.1 toward (−0.9, 0)
    near = state.replace(bystander_pos=state.vip_pos[None] + jnp.array([[0.0, 0.29]]))
    _, nxt, *_ = jit_step(env)(jax.random.key(0), near, ZERO)
    np.testing.assert_array_equal(nxt.vip_vel, 0.0)


def test_guard_actions_are_clipped_forces_of_five():
    env = make("shopping_mall")
    _, state = env.reset(jax.random.key(0))
    state = far_guards(state)
    _, nxt, *_ = jit_step(env)(jax.random.key(0), state, jnp.array([[3.0, -0.5], [0.0, 0.0], [1.0, 1.0], [-1.0, 0.2]]))
    np.testing.assert_allclose(nxt.guard_vel, 0.1 * 5.0 * np.array([[1.0, -0.5], [0, 0], [1, 1], [-1, 0.2]]), rtol=1e-5)


def test_no_nan_when_entities_coincide():
    for scenario in SCENARIOS:
        env = make(scenario)
        _, state = env.reset(jax.random.key(0))
        state = state.replace(guard_pos=jnp.tile(state.vip_pos, (4, 1)), bystander_pos=jnp.tile(state.vip_pos, (10, 1)))
        obs, nxt, reward, _, info = jit_step(env)(jax.random.key(0), state, ZERO)
        leaves = jax.tree.leaves((obs, nxt, reward, info))
        assert all(np.all(np.isfinite(np.asarray(x, np.float64))) for x in leaves)


# -- episodes, determinism, batching -------------------------------------------------------------


def test_truncation_at_25_steps_and_no_termination():
    env = make("shopping_mall")
    _, _, done, _ = rollout(env, jax.random.key(0), 25)
    np.testing.assert_array_equal(done.truncated, np.arange(1, 26) >= 25)
    assert not np.any(done.terminated)


def test_terminate_on_goal():
    env = make("pie_in_the_face", terminate_on_goal=True, vip_start=(-0.85, 0.0), num_bystanders=1,
               bystander_start=((1.0, 0.7),))
    _, state = env.reset(jax.random.key(0))
    _, _, _, done, _ = jit_step(env)(jax.random.key(0), state.replace(attacker=jnp.int32(-1)), ZERO)
    assert bool(done.terminated) and not bool(done.truncated)


def test_autoreset_starts_a_new_episode_and_keeps_the_final_observation():
    env = make("random_landmarks")
    obs, state = env.reset(jax.random.key(0))
    step = jax.jit(env.step_autoreset)
    for t in range(25):
        obs, state, _, done, info = step(jax.random.key(t + 1), state, ZERO)
    assert bool(done.truncated) and int(state.t) == 0
    assert not np.allclose(obs, info["final_obs"])
    np.testing.assert_allclose(obs, observe(env.params, state))


def test_batch_autoreset_matches_per_env_semantics():
    env = make("shopping_mall")
    obs, states = env.batch_reset(jax.random.split(jax.random.key(0), 3))
    step = jax.jit(env.batch_step_autoreset)
    states = states.replace(t=jnp.array([0, 24, 10]))
    obs, nxt, _, done, info = step(jax.random.key(1), states, jnp.zeros((3, 4, 2)))
    np.testing.assert_array_equal(done.truncated, [False, True, False])
    np.testing.assert_array_equal(nxt.t, [1, 0, 11])
    np.testing.assert_allclose(obs[np.array([0, 2])], info["final_obs"][np.array([0, 2])])
    np.testing.assert_allclose(obs[1], observe(env.params, jax.tree.map(lambda x: x[1], nxt)))


def test_same_key_same_rollout_and_different_keys_differ():
    env = make("street")
    actions = jax.random.uniform(jax.random.key(9), (25, 4, 2), minval=-1, maxval=1)
    a = rollout(env, jax.random.key(1), 25, actions)
    b = rollout(env, jax.random.key(1), 25, actions)
    c = rollout(env, jax.random.key(2), 25, actions)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(x, y)
    assert not np.allclose(a[0].bystander_pos, c[0].bystander_pos)


def test_vmap_over_envs_equals_separate_runs():
    env = make("random_landmarks")
    keys = jax.random.split(jax.random.key(3), 8)
    episode = functools.partial(_episode, env)
    batched = jax.jit(jax.vmap(episode))(keys)
    single = jax.jit(episode)
    for i in range(8):
        np.testing.assert_allclose(batched[i], single(keys[i]), rtol=1e-6, atol=1e-7)
    assert not np.allclose(batched[0], batched[1])


def _episode(env, key):
    """Per-step global rewards of one episode with random actions: `[25]`."""
    obs, state = env.reset(key)

    def body(state, k):
        ka, ks = jax.random.split(k)
        a = jax.random.uniform(ka, (env.num_agents, 2), minval=-1, maxval=1)
        _, state, reward, _, _ = env.step(ks, state, a)
        return state, reward.global_ + jnp.sum(state.bystander_pos) * 1e-3

    return jax.lax.scan(body, state, jax.random.split(key, 25))[1]


def test_multi_scenario_batch_mixes_scenarios_and_one_hot_goal():
    env = make_multi(list(SCENARIOS))
    assert env.scenario_names == SCENARIOS and env.obs_dim == 34 and env.num_landmarks == 20
    obs, states = env.batch_reset(jax.random.split(jax.random.key(0), 64))
    ids = np.asarray(states.scenario_id)
    assert set(ids.tolist()) == {0, 1, 2, 3}
    goals = jax.vmap(env.goal)(states)
    np.testing.assert_array_equal(np.argmax(goals, axis=1), ids)
    np.testing.assert_array_equal(goals.sum(axis=1), 1.0)
    obs, nxt, reward, done, info = jax.jit(env.batch_step_autoreset)(jax.random.key(1), states, jnp.zeros((64, 4, 2)))
    np.testing.assert_array_equal(info["scenario_id"], ids)
    # each env follows its own scenario's rules: same result as the single-scenario env
    for i in np.flatnonzero(ids == 2)[:2]:
        single = make("street")
        s_i = jax.tree.map(lambda x: x[i], states)
        s_i = s_i.replace(landmarks=s_i.landmarks[:20], landmark_mask=s_i.landmark_mask[:20])
        key_step = jax.random.split(jax.random.split(jax.random.key(1))[0], 64)[i]
        o, *_ = jit_step(single)(key_step, s_i, jnp.zeros((4, 2)))
        np.testing.assert_allclose(obs[i], o, rtol=1e-5, atol=1e-6)


# -- bad input -----------------------------------------------------------------------------------


def test_unknown_scenario_lists_the_valid_names():
    with pytest.raises(ValueError, match="random_landmarks, shopping_mall, street, pie_in_the_face"):
        make("mall")
    with pytest.raises(ValueError, match="valid scenarios"):
        make_multi(["street", "nowhere"])


@pytest.mark.parametrize("bad, message", [
    (dict(num_guards=0), r"num_guards must be in 1\.\.32, got 0"),
    (dict(num_guards=33), r"num_guards must be in 1\.\.32, got 33"),
    (dict(num_visible=11), r"num_visible must be in 0\.\.num_bystanders=10, got 11"),
    (dict(num_bystanders=0), r"num_bystanders must be >= 1, got 0"),
])
def test_bad_counts_are_rejected(bad, message):
    with pytest.raises(ValueError, match=message):
        make("shopping_mall", **bad)


def test_unknown_override_lists_valid_options():
    with pytest.raises(ValueError, match="num_guards"):
        make("street", num_gards=3)


def test_wrong_action_shape_names_the_expected_shape():
    env = make("street")
    _, state = env.reset(jax.random.key(0))
    with pytest.raises(ValueError, match=r"\(4, 2\)"):
        env.step(jax.random.key(0), state, jnp.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"\(4, 2\)"):
        jax.jit(env.step)(jax.random.key(0), state, jnp.zeros((4,)))


def test_counts_are_parameters():
    env = make("street", num_guards=32, num_bystanders=20, num_visible=7)
    obs, state = env.reset(jax.random.key(0))
    assert obs.shape == (32, 8 + 28 + 62)
    obs, *_ = jit_step(env)(jax.random.key(0), state, jnp.zeros((32, 2)))
    assert np.all(np.isfinite(obs))


def test_stream_alignment_matches_the_dense_formula_unbatched_and_vmapped():
    from demaddpg.envs.core import stream_alignment
    from demaddpg.envs.physics import unit

    pos = jax.random.uniform(jax.random.key(0), (6, 10, 2), minval=-1, maxval=1)
    vel = jax.random.normal(jax.random.key(1), (6, 10, 2)).at[:, 3].set(0.0)

    def dense(p, v):
        k = p.shape[0]
        same = (np.arange(k)[:, None] % 2) == (np.arange(k)[None, :] % 2)
        near = np.linalg.norm(p[:, None] - p[None], axis=-1) < 0.5
        return (same & near).astype(np.float32) @ np.asarray(unit(v))

    want = np.stack([dense(np.asarray(p), v) for p, v in zip(pos, vel)])
    np.testing.assert_allclose(stream_alignment(pos[0], vel[0], 0.25), want[0], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(jax.vmap(stream_alignment, in_axes=(0, 0, None))(pos, vel, 0.25), want, rtol=1e-5, atol=1e-6)
