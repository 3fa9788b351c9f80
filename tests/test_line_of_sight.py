"""Line-of-sight features (`envs.line_of_sight`, issue 20): hand-worked geometry of the `center` rule's
ellipse, agreement with `threat.blocked_by`, the features read from the observation; the networks that
read them (`--global-critic los`, `--actor-features los`), the options' refusals, and a run that trains
with both; and algos/ importing nothing of envs/."""

from __future__ import annotations

import ast
import dataclasses
import glob
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from demaddpg.algos import de_maddpg
from demaddpg.algos.common import AlgoSpec, policy_actions
from demaddpg.algos.networks import FeatureMLP, LineOfSightCritic
from demaddpg.algos.options import AlgorithmOptions, DEMADDPGOptions
from demaddpg.envs import PAIR_FEATURES, ObservationLayout, make, observation_layout, observe, threat
from demaddpg.envs.core import Env
from demaddpg.envs.line_of_sight import ELLIPSE_CLIP, center_semi_axes, pair_features
from demaddpg.training.config import train_config, resolve
from demaddpg.training.loop import make_trainer
from demaddpg.training.schedule import algo_spec, make_plan

from critic_checks import assert_each_actor_value_swaps_in_its_own_action_alone

pytestmark = pytest.mark.usefixtures("fast_compile")

F = {name: i for i, name in enumerate(PAIR_FEATURES)}
VIP = np.array([0.1, -0.2], np.float32)
BYSTANDER = np.array([0.4, 0.2], np.float32)  # 0.5 from the VIP


def frame():
    """(d, unit along V→k, unit normal to its left, midpoint, a, b) of the hand-worked scene."""
    u = BYSTANDER - VIP
    d = float(np.linalg.norm(u))
    along = u / d
    normal = np.array([-along[1], along[0]], np.float32)
    a, b = (float(x) for x in center_semi_axes(jnp.float32(d)))
    return d, along, normal, (VIP + BYSTANDER) / 2, a, b


def features_of(guard):
    return np.asarray(pair_features(jnp.asarray(guard - VIP), jnp.asarray((BYSTANDER - VIP)[None])))[0]


def blocks(guard, rule="center"):
    return bool(threat.blocked_by(jnp.asarray(VIP), jnp.asarray(guard[None]), jnp.asarray(BYSTANDER[None]),
                                  rule=rule)[0])


def test_the_ellipse_is_the_isclose_test_of_the_center_rule():
    d, *_ , a, b = frame()
    # isclose(d, r, rtol=0.01, atol=1e-8) with r >= d: r <= (d + 1e-8) / 0.99 = 2a.
    assert a == pytest.approx((d + 1e-8) / (2 * 0.99), rel=1e-6)
    assert b == pytest.approx(d / 2 * np.sqrt(1 / 0.99**2 - 1), rel=1e-5)
    assert b / d == pytest.approx(0.07124, abs=1e-5)


def test_a_guard_on_the_segment_midpoint_and_at_its_ends():
    d, along, normal, mid, a, b = frame()
    f = features_of(mid)
    assert f.shape == (len(PAIR_FEATURES),)
    assert f[F["offset"]] == pytest.approx(0.0, abs=1e-6) and f[F["projection"]] == pytest.approx(0.5, abs=1e-6)
    assert f[F["ellipse"]] == pytest.approx(0.0, abs=1e-6) and f[F["distance"]] == pytest.approx(d, rel=1e-6)
    assert f[F["chance"]] == pytest.approx(0.01 ** (d / 0.4) if d <= 0.4 else 0.0)
    np.testing.assert_allclose(f[[F["to_line_x"], F["to_line_y"]]], 0.0, atol=1e-6)
    assert blocks(mid)
    assert features_of(VIP + 1e-4 * along)[F["projection"]] == pytest.approx(0.0, abs=1e-3)
    near_k = features_of(BYSTANDER - 1e-4 * along)
    assert near_k[F["projection"]] == pytest.approx(1.0, abs=1e-3)
    assert near_k[F["ellipse"]] == pytest.approx((0.99 * d / (d + 1e-8)) ** 2, abs=1e-3)  # the foci are inside


def test_the_offset_is_signed_in_half_widths_and_the_move_onto_the_line_is_its_perpendicular():
    d, along, normal, mid, a, b = frame()
    left, right = features_of(mid + 0.5 * b * normal), features_of(mid - 0.5 * b * normal)
    assert left[F["offset"]] == pytest.approx(0.5, rel=1e-4) and right[F["offset"]] == pytest.approx(-0.5, rel=1e-4)
    np.testing.assert_allclose(left[[F["to_line_x"], F["to_line_y"]]], -0.5 * b * normal, atol=1e-6)
    g = mid + 0.3 * d * along + 0.01 * normal
    f = features_of(g)
    assert f[F["projection"]] == pytest.approx(0.8, abs=1e-5)
    np.testing.assert_allclose(g + f[[F["to_line_x"], F["to_line_y"]]], VIP + 0.8 * (BYSTANDER - VIP), atol=1e-6)


@pytest.mark.parametrize("theta", [np.pi / 2, -np.pi / 2, 0.7, 2.5, -2.0])
def test_on_the_ellipse_the_coordinate_is_one_and_blocked_by_agrees_on_either_side(theta):
    d, along, normal, mid, a, b = frame()
    on = lambda scale: mid + scale * (a * np.cos(theta) * along + b * np.sin(theta) * normal)
    assert features_of(on(1.0))[F["ellipse"]] == pytest.approx(1.0, abs=1e-4)
    if abs(np.sin(theta)) == 1.0:  # offset exactly b
        assert abs(features_of(on(1.0))[F["offset"]]) == pytest.approx(1.0, abs=1e-5)
    for scale, inside in ((0.995, True), (1.005, False)):
        assert (features_of(on(scale))[F["ellipse"]] < 1.0) == inside
        assert blocks(on(scale)) == inside


def test_the_ellipse_coordinate_agrees_with_blocked_by_on_random_states():
    keys = jax.random.split(jax.random.key(0), 5)
    s = 4000
    vip = jax.random.uniform(keys[0], (s, 2), minval=-1, maxval=1)
    polar = jax.random.uniform(keys[1], (s, 2), minval=jnp.array([0.05, -jnp.pi]), maxval=jnp.array([0.5, jnp.pi]))
    by = vip + polar[:, :1] * jnp.stack([jnp.cos(polar[:, 1]), jnp.sin(polar[:, 1])], -1)  # 0.05 to 0.5 away
    # Half the guards anywhere within ±0.5 of the VIP, half near the line of sight (most blocked ones are there).
    t = jax.random.uniform(keys[2], (s,), minval=-0.2, maxval=1.2)
    side = jax.random.uniform(keys[3], (s,), minval=-0.2, maxval=0.2) * safe(by - vip)
    u = (by - vip) / safe(by - vip)[:, None]
    near = vip + t[:, None] * (by - vip) + side[:, None] * jnp.stack([-u[:, 1], u[:, 0]], -1)
    anywhere = vip + jax.random.uniform(keys[4], (s, 2), minval=-0.5, maxval=0.5)
    guard = jnp.where((jnp.arange(s) % 2 == 0)[:, None], near, anywhere)
    e = np.asarray(jax.vmap(lambda g, k: pair_features(g, k[None])[0, F["ellipse"]])(guard - vip, by - vip))
    blocked = np.asarray(jax.vmap(lambda v, g, k: threat.blocked_by(v, g[None], k[None])[0])(vip, guard, by))
    clear = np.abs(e - 1.0) > 1e-3
    assert clear.mean() > 0.98 and blocked.sum() > 300
    np.testing.assert_array_equal((e < 1.0)[clear], blocked[clear])
    assert np.all(e <= ELLIPSE_CLIP)


def safe(v):
    return jnp.maximum(jnp.linalg.norm(v, axis=-1), 1e-6)


def states(seed: int = 0, steps: int = 3):
    env = make("shopping_mall")
    _, state = env.reset(jax.random.key(seed))
    for k in jax.random.split(jax.random.key(seed + 1), steps):
        _, state, *_ = env.step(k, state, jax.random.uniform(k, (4, 2), minval=-1, maxval=1))
    return env, state


def test_the_features_of_an_observation_are_those_of_its_state():
    env, state = states()
    p, layout = env.params, observation_layout(env)
    assert layout == ObservationLayout(4, 5, contact=0.1, radius=0.4) and hash(layout) == hash(ObservationLayout(4, 5))
    obs = jax.jit(observe, static_argnums=0)(p, state)  # jitted: eager dispatch compiles every op alone
    got = np.asarray(jax.jit(layout.pair_features)(obs))
    assert got.shape == (p.num_guards, p.num_visible, len(PAIR_FEATURES))
    nearest = np.argsort(np.linalg.norm(np.asarray(state.bystander_pos - state.vip_pos), axis=-1))[:p.num_visible]
    k = jnp.asarray(np.asarray(state.bystander_pos - state.vip_pos)[nearest])
    expected = np.asarray(jax.jit(jax.vmap(pair_features, in_axes=(0, None)))(state.guard_pos - state.vip_pos, k))
    np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(got[..., F["chance"]], np.broadcast_to(threat.attack_chance(
        jnp.linalg.norm(k, axis=-1), contact=p.vip_size + p.bystander_size, radius=p.threat_radius), (4, 5)),
        rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(layout.bystander_features(obs), got[0, :, [F["chance"], F["distance"]]].T,
                               rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(layout.own_features(obs[2]), got[2].reshape(-1), rtol=1e-6)
    batch = jnp.stack([obs, obs])
    assert layout.pair_features(batch).shape == (2, 4, 5, len(PAIR_FEATURES))
    assert layout.own_features(batch).shape == (2, 4, 5 * len(PAIR_FEATURES)) == (2, 4, layout.own_features_dim)


def test_the_features_follow_the_guards_and_ignore_the_other_guards_order():
    env, state = states(4)
    layout = observation_layout(env)
    order = np.array([2, 0, 3, 1])
    relabelled = dataclasses.replace(state, guard_pos=state.guard_pos[order], guard_vel=state.guard_vel[order])
    base, moved = layout.pair_features(observe(env.params, state)), layout.pair_features(observe(env.params, relabelled))
    np.testing.assert_allclose(moved, base[order], rtol=1e-5, atol=1e-6)
    obs = np.array(observe(env.params, state))
    obs[:, -6:] = obs[:, -6:][:, [2, 3, 0, 1, 4, 5]]  # the other guards listed in another order
    np.testing.assert_array_equal(layout.pair_features(jnp.asarray(obs)), base)


def test_a_multi_scenario_env_needs_one_threat_reach():
    p = make("shopping_mall").params
    with pytest.raises(ValueError, match="one threat reach"):
        observation_layout(Env((p, dataclasses.replace(p, name="wide", threat_radius=0.5))))
    with pytest.raises(ValueError, match=r"obs_dim 8 \+ 4\*5 \+ 2\*\(4-1\) = 34, got 33"):
        ObservationLayout(4, 5).check(33, "LineOfSightCritic")


def test_algos_import_nothing_of_envs():
    root = os.path.join(os.path.dirname(__file__), os.pardir, "src", "demaddpg", "algos")
    for path in sorted(glob.glob(os.path.join(root, "*.py"))):
        for node in ast.walk(ast.parse(open(path).read())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [f"{node.module}." + a.name for a in node.names] if isinstance(node, ast.ImportFrom) and node.module
                else [])
            assert not [n for n in names if n.startswith("demaddpg.envs") or n == "demaddpg.envs"], path


# -- the networks -------------------------------------------------------------------------------------

def test_the_los_critic_and_the_feature_actor_read_the_layout():
    env, state = states(2)
    layout, o = observation_layout(env), env.obs_dim
    obs = observe(env.params, state)
    critic = LineOfSightCritic(num_agents=4, obs_dim=o, action_dim=2, hidden=(16, 16), layout=layout)
    x = jnp.concatenate([obs.reshape(-1), jnp.zeros(8), jnp.ones(4)])  # with a goal
    params = jax.jit(critic.init)(jax.random.key(0), x)  # jitted: eager flax dispatches every op
    assert {"pair_0", "pair_1", "bystander_0", "joint_0", "head_0", "output"} <= set(params["params"])
    assert params["params"]["pair_0"]["kernel"].shape == (len(PAIR_FEATURES) + 2, 16)
    assert jax.jit(critic.apply)(params, jnp.stack([x, x, x])).shape == (3, 1)
    probe = LineOfSightCritic(num_agents=4, obs_dim=o, action_dim=0, hidden=(8,), layout=layout)
    assert jax.jit(probe.apply)(jax.jit(probe.init)(jax.random.key(1), obs.reshape(1, -1)), obs.reshape(1, -1)).shape == (1, 1)
    with pytest.raises(ValueError, match="LineOfSightCritic needs the built-in observation layout"):
        LineOfSightCritic(num_agents=4, obs_dim=o - 1, action_dim=2, hidden=(8,), layout=layout).init(
            jax.random.key(0), jnp.zeros(4 * (o + 1)))
    actor = FeatureMLP(hidden=(16,), out=2, layout=layout)
    actor_params = jax.jit(actor.init)(jax.random.key(0), jnp.zeros(o))
    assert actor_params["params"]["hidden_0"]["kernel"].shape == (o + 5 * len(PAIR_FEATURES), 16)
    assert jax.jit(actor.apply)(actor_params, obs).shape == (4, 2)
    assert np.all(np.isfinite(jax.jit(actor.apply)(actor_params, jnp.zeros(o))))


def test_a_spec_without_a_layout_says_what_is_missing():
    spec = AlgoSpec(AlgorithmOptions(hidden=(8,), actor_features="los"), num_agents=4, obs_dim=34, action_dim=2,
                    goal_dim=4, critic_steps=1, actor_steps=1, de_maddpg=DEMADDPGOptions(global_critic="los"))
    with pytest.raises(ValueError, match="global_critic='los' reads the observation's layout"):
        spec.global_critic_model
    with pytest.raises(ValueError, match="actor_features='los' reads the observation's layout"):
        spec.actor_model


def los_spec(**fields):
    config = resolve(train_config(algo="de_maddpg", td3=True, scenario="random_landmarks", global_critic="los",
                                 actor_features="los", hidden=(16, 16), episodes=200, learning_starts=2048, **fields))
    env = make("random_landmarks")
    return algo_spec(config, make_plan(config, env.max_steps), env.num_agents, env.obs_dim, env.action_dim,
                     env.goal_dim), env


@pytest.mark.slow  # a jacobian through the line-of-sight critic: minutes to compile on 2 cores
def test_the_actors_values_of_the_los_critic_swap_in_each_agents_own_action_alone():
    spec, env = los_spec()
    assert spec.layout == observation_layout(env) and spec.num_visible == 5
    assert isinstance(spec.global_critic_model, LineOfSightCritic) and isinstance(spec.actor_model, FeatureMLP)
    learner = de_maddpg.init(spec, jax.random.key(0))
    obs = jax.vmap(lambda s: observe(env.params, s))(jax.vmap(env.reset)(jax.random.split(jax.random.key(1), 5))[1])
    assert policy_actions(spec, learner.actors, obs).shape == (5, 4, 2)
    assert_each_actor_value_swaps_in_its_own_action_alone(spec, env, batch_size=5)


BASE = train_config(algo="de_maddpg", td3=True, per=True, episodes=8, num_envs=2, batch_size=32, hidden=(16,),
                   buffer_size=150, eval_every=4, eval_episodes=2, final_eval_episodes=2, learning_starts=50,
                   progress=False)


@pytest.mark.parametrize("bad, why", [
    (dict(algo="maddpg", global_critic="los"), "global-critic los applies to de_maddpg only .*maddpg has a single "
                                               "critic per agent"),
    (dict(global_critic="los", env="somewhere.envs:make_env"), "global-critic los applies to the built-in "
                                                               "scenarios only .*observation layout.*own environment"),
    (dict(actor_features="los", env="somewhere.envs:make_env"), "actor-features los applies to the built-in "
                                                                "scenarios only .*own environment"),
    (dict(actor_features="pixels"), "actor_features must be one of none, los, got 'pixels'"),
    (dict(global_critic="attention"), "global_critic must be one of mlp, entity, los, got 'attention'"),
])
def test_options_that_do_not_apply_are_refused(bad, why):
    with pytest.raises(ValueError, match=why):
        resolve(BASE.replace(**bad))


def test_the_feature_actor_applies_to_the_baselines_too():
    config = resolve(BASE.replace(algo="maddpg", td3=False, per=False, actor_features="los"))
    env = make(config.task.scenario)
    spec = algo_spec(config, make_plan(config, env.max_steps), 4, env.obs_dim, 2, env.goal_dim)
    assert isinstance(spec.actor_model, FeatureMLP) and spec.de_maddpg.global_critic == "mlp"


@pytest.fixture
def optimised():
    previous = jax.config.read("jax_disable_most_optimizations")
    jax.config.update("jax_disable_most_optimizations", False)
    yield
    jax.config.update("jax_disable_most_optimizations", previous)


@pytest.mark.slow  # trains with both options, optimised: minutes on 2 cores
def test_a_run_trains_with_the_los_critic_and_the_los_actor_features(optimised):
    trainer = make_trainer(BASE.replace(global_critic="los", actor_features="los"))
    state = trainer.init(jax.random.key(0))
    before = jax.tree.map(np.array, (state.learner.global_critic, state.learner.actors))  # run_chunk donates
    assert "pair_0" in before[0]["params"]
    assert before[1]["params"]["hidden_0"]["kernel"].shape[-2] == trainer.spec.obs_dim + 5 * len(PAIR_FEATURES)
    for chunk in range(2):
        state, metrics = trainer.run_chunk(state, chunk)
    assert np.all(np.isfinite(np.asarray(metrics["critic_loss"])))
    assert np.all(np.isfinite(np.asarray(metrics["actor_loss"])))
    after = (state.learner.global_critic, state.learner.actors)
    moved = jax.tree.map(lambda a, b: float(jnp.abs(a - b).max()), before, after)
    assert min(max(jax.tree.leaves(moved[0])), max(jax.tree.leaves(moved[1]))) > 0
