"""`demaddpg.tools.research.diagnose`: every reported number checked against an independent computation
(hand-rolled episodes, direct `jax.grad`, hand loops over guard displacements)."""

from __future__ import annotations

import json
import os
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from demaddpg.algos import de_maddpg
from demaddpg.algos.common import central_inputs, policy_actions
from demaddpg.algos.networks import critic_apply
from demaddpg.envs import threat
from demaddpg.envs.heuristics import greedy_actions
from demaddpg.tools.research import diagnose as diagnose_mod
from demaddpg.tools.research.diagnose import (
    DIAGNOSIS, HORIZON, RADII, collect, diagnose_run, diagnosis_key, discounted_returns, episode_keys,
    format_diagnosis, summarise,
)
from demaddpg.training import TrainConfig, train_config, train_run
from demaddpg.training.config import make_env
from demaddpg.training.loop import load_run_learner

pytestmark = pytest.mark.usefixtures("fast_compile")

EPISODES = 4


@pytest.fixture(scope="module")
def diagnosed(tmp_path_factory, fast_compile):
    root = tmp_path_factory.mktemp("diag")
    # test_train's TINY config: its compiled programs come from the shared XLA cache.
    run_dir = train_run(train_config(
        algo="de_maddpg", td3=True, per=True, scenario="shopping_mall", seeds=2, episodes=8, num_envs=2, batch_size=32,
        hidden=(16,), eval_every=4, eval_episodes=4, final_eval_episodes=4, learning_starts=50, buffer_size=150,
        progress=False, run_root=str(root)))
    seen = []

    def spy(*args):  # keeps the per-step arrays diagnose_run summarised (one compilation, not two)
        seen.append(collect(*args))
        return seen[-1]

    diagnose_mod.collect = spy
    try:
        report = diagnose_run(run_dir, episodes=EPISODES)
    finally:
        diagnose_mod.collect = collect
    (arrays,) = seen
    trainer, learners = load_run_learner(run_dir)
    learner = jax.tree.map(lambda x: jnp.asarray(x[0]), learners)
    return dict(run_dir=run_dir, report=report, trainer=trainer, learner=learner, arrays=arrays,
                env=make_env(trainer.config))


def q_global(d, obs, actions, goal):
    spec, learner = d["trainer"].spec, d["learner"]
    first = jax.tree.map(lambda x: x[0], learner.global_critic)
    return critic_apply(spec.critic_model, first, central_inputs(spec, obs, actions, goal))


def q_local(d, i, obs_i, action_i, goal):
    spec, learner = d["trainer"].spec, d["learner"]
    critic = jax.tree.map(lambda x: x[i], learner.local_critics)
    x = jnp.concatenate([obs_i, action_i] + ([goal] if spec.algorithm.uvfa else []))
    return critic_apply(spec.critic_model, critic, x)


def state_at(d, e, t):
    return jax.tree.map(lambda x: jnp.asarray(x[e, t]), d["arrays"]["states"]), jnp.asarray(d["arrays"]["obs"][e, t])


def test_report_is_strict_json_written_to_run_dir(diagnosed):
    report = diagnosed["report"]
    text = open(os.path.join(diagnosed["run_dir"], DIAGNOSIS)).read()

    def reject(name):
        raise AssertionError(f"non-strict JSON constant {name}")

    assert json.loads(text, parse_constant=reject) == json.loads(json.dumps(report, allow_nan=False))
    assert report["episodes"] == EPISODES and report["states"] == EPISODES * diagnosed["env"].max_steps
    assert not [f for f in os.listdir(diagnosed["run_dir"]) if f.endswith(".tmp")]


def test_report_equals_summary_of_its_episodes(diagnosed):
    """The report is the summary of the per-step arrays (which the hand-rollout tests below
    replay from diagnosis_key(config, 0))."""
    d = diagnosed
    summary = summarise(d["arrays"], d["trainer"].spec, d["trainer"].config.algorithm.gamma, d["env"].max_steps)
    assert json.dumps(summary, sort_keys=True) == json.dumps({k: d["report"][k] for k in summary}, sort_keys=True)


def test_monte_carlo_returns_and_q_match_hand_rollouts(diagnosed):
    """Every episode replayed step by step from its keys: Σ_k γ^k r_g and Σ_k γ^k r_l over the
    85-step continuation, and Q_g,1 / Q_l,i at π(s), averaged over the first max_steps states."""
    d = diagnosed
    env, spec, learner, gamma = d["env"], d["trainer"].spec, d["learner"], d["trainer"].config.algorithm.gamma
    reset_keys, step_keys = episode_keys(diagnosis_key(d["trainer"].config, 0), EPISODES, HORIZON)
    step = jax.jit(lambda k, s, o: env.step(k, s, policy_actions(spec, learner.actors, o)))
    qs = jax.jit(lambda o, s: (q_global(d, o, policy_actions(spec, learner.actors, o), env.goal(s)),
                               jnp.stack([q_local(d, i, o[i], policy_actions(spec, learner.actors, o)[i], env.goal(s))
                                          for i in range(env.num_agents)])))
    T = env.max_steps
    g_glob, g_loc, q_glob, q_loc = [], [], [], []
    for e in range(EPISODES):
        obs, state = env.reset(reset_keys[e])
        rg, rl = [], []
        for t in range(HORIZON):
            if t < T:
                qg, ql = qs(obs, state)
                q_glob.append(float(qg)); q_loc.append(np.asarray(ql))
            obs, state, reward, done, _ = step(step_keys[e, t], state, obs)
            assert not bool(done.terminated)  # shopping_mall never terminates
            rg.append(float(reward.global_)); rl.append(np.asarray(reward.local))
        np.testing.assert_allclose(d["arrays"]["r_global"][e], rg, rtol=1e-6, atol=1e-7)
        for t in range(T):
            g_glob.append(sum(gamma**k * rg[t + k] for k in range(HORIZON - t)))
            g_loc.append(sum(gamma**k * rl[t + k] for k in range(HORIZON - t)))
    cal = d["report"]["calibration"]
    assert cal["global"]["mean_G"] == pytest.approx(np.mean(g_glob), rel=1e-4, abs=1e-5)
    assert cal["local"]["mean_G"] == pytest.approx(np.mean(g_loc), rel=1e-4, abs=1e-5)
    assert cal["global"]["mean_Q"] == pytest.approx(np.mean(q_glob), rel=1e-4, abs=1e-5)
    assert cal["local"]["mean_Q"] == pytest.approx(np.mean(q_loc), rel=1e-4, abs=1e-5)
    assert cal["global"]["bias"] == pytest.approx(np.mean(q_glob) - np.mean(g_glob), rel=1e-4, abs=1e-5)
    qg, gg = np.asarray(q_glob), np.asarray(g_glob)
    assert cal["global"]["pearson"] == pytest.approx(np.corrcoef(qg, gg)[0, 1], abs=1e-4)
    # the first state's return, as one hand sum over that rollout
    G = discounted_returns(d["arrays"]["r_global"], d["arrays"]["terminated"], gamma)
    assert G[0, 0] == pytest.approx(g_glob[0], rel=1e-5, abs=1e-6)
    # the local returns of a guard that is ever out of the band are not all zero: the check has teeth
    assert np.min(g_loc) < 0


def test_discounted_returns_stop_at_termination():
    r = np.array([[1.0, 2.0, 4.0, 8.0]])
    term = np.array([[False, True, False, False]])
    G = discounted_returns(r, term, 0.5)
    np.testing.assert_allclose(G, [[1 + 0.5 * 2, 2, 4 + 0.5 * 8, 8]])


def test_ranking_uses_the_true_next_threat_of_each_joint_action(diagnosed):
    d = diagnosed
    env, spec, learner = d["env"], d["trainer"].spec, d["learner"]
    _, step_keys = episode_keys(diagnosis_key(d["trainer"].config, 0), EPISODES, HORIZON)
    @jax.jit
    def by_hand(key, state, obs):
        a_learned = policy_actions(spec, learner.actors, obs)
        a_greedy = greedy_actions(env.params, state)
        joint = (a_learned, a_greedy, jnp.zeros_like(a_learned))
        t_next = jnp.stack([env.step(key, state, a)[4]["residual_threat"] for a in joint])
        return t_next, jnp.stack([q_global(d, obs, a, env.goal(state)) for a in joint]), a_greedy

    for e, t in ((0, 0), (1, 7), (3, 20)):
        state, obs = state_at(d, e, t)
        t_next, q, a_greedy = by_hand(step_keys[e, t], state, obs)
        np.testing.assert_allclose(d["arrays"]["T_next"][e, t], t_next, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(d["arrays"]["q"][e, t], q, rtol=1e-5, atol=1e-6)
        assert float(jnp.max(jnp.abs(a_greedy))) > 0  # greedy is not noop: the three columns differ
    rank = d["report"]["ranking"]
    T = env.max_steps
    q, tn = d["arrays"]["q"][:, :T].reshape(-1, 3), d["arrays"]["T_next"][:, :T].reshape(-1, 3)
    assert rank["greedy"]["mean_Qg"] == pytest.approx(q[:, 1].mean(), rel=1e-5)
    assert rank["noop"]["mean_next_T"] == pytest.approx(tn[:, 2].mean(), rel=1e-5, abs=1e-8)
    dq, dr = q[:, 1] - q[:, 2], tn[:, 2] - tn[:, 1]
    assert rank["greedy_minus_noop"]["pearson_dQ_dr"] == (
        pytest.approx(np.corrcoef(dq, dr)[0, 1], abs=1e-4) if dr.std() > 0 else None)


def test_gradient_norms_equal_direct_jax_grad(diagnosed):
    d = diagnosed
    spec, learner = d["trainer"].spec, d["learner"]
    for e, t, i in ((0, 5, 2), (2, 13, 0)):
        state, obs = state_at(d, e, t)
        goal = d["env"].goal(state)
        a = policy_actions(spec, learner.actors, obs)
        g_global = jax.grad(lambda ai: q_global(d, obs, a.at[i].set(ai), goal))(a[i])
        g_local = jax.grad(lambda ai: q_local(d, i, obs[i], ai, goal))(a[i])
        assert d["arrays"]["grad_team"][e, t, i] == pytest.approx(float(jnp.linalg.norm(g_global)), rel=1e-4)
        assert d["arrays"]["grad_agent"][e, t, i] == pytest.approx(float(jnp.linalg.norm(g_local)), rel=1e-4)
        cos = float(g_global @ g_local / (jnp.linalg.norm(g_global) * jnp.linalg.norm(g_local)))
        assert d["arrays"]["cos"][e, t, i] == pytest.approx(cos, abs=1e-4)
        assert float(jnp.linalg.norm(g_global)) > 0
    grads = d["report"]["gradients"]
    T = d["env"].max_steps
    assert grads["global_norm"]["50%"] == pytest.approx(float(np.median(d["arrays"]["grad_team"][:, :T])), rel=1e-5)
    ratio = d["arrays"]["grad_team"][:, :T] / d["arrays"]["grad_agent"][:, :T]
    assert grads["ratio_global_over_local"]["95%"] == pytest.approx(float(np.quantile(ratio, 0.95)), rel=1e-4)


def test_controllability_against_hand_loop_and_occlusion_bounds(diagnosed):
    d = diagnosed
    p, arrays = d["env"].params, d["arrays"]
    T = d["env"].max_steps
    # Body blocks a superset of center's threatening bystanders: the center rule's ellipse (foci V
    # and k, |gV| + |gk| <= |kV| / 0.99) lies within 0.0713 |kV| <= 0.0713 * radius of the segment,
    # inside the guard's disc. So T_body <= T_center <= T0 at every state. (Changeability is not
    # monotone in the rule, so it is not compared.)
    assert p.guard_size >= 0.0713 * p.threat_radius
    assert np.all(arrays["body_T"] <= arrays["center_T"] + 1e-6)
    assert np.all(arrays["center_T"] <= arrays["T0"] + 1e-6)
    report = d["report"]["controllability"]
    t0 = arrays["T0"][:, :T]
    assert report["frac_threat"] == pytest.approx(float((t0 > 0).mean()))
    assert 0 < report["frac_threat"] < 1
    # with no threat nothing can change T
    assert not np.any(arrays["body_0.15_change"][arrays["T0"] == 0])
    assert report["body"]["r=0.15"]["frac_changeable"] <= report["frac_threat"]
    # one threatened transition recomputed with plain Python loops over guards and directions
    e, t = np.argwhere(t0 > 0)[0]
    state = jax.tree.map(lambda x: jnp.asarray(x[e, t + 1]), arrays["states"])  # the state step t reached
    kw = dict(contact=p.vip_size + p.bystander_size, radius=p.threat_radius, guard_size=p.guard_size)
    for rule in threat.OCCLUSION_RULES:
        here = float(threat.residual_threat(state.vip_pos, state.guard_pos, state.bystander_pos, rule=rule, **kw))
        assert arrays[f"{rule}_T"][e, t] == pytest.approx(here, abs=1e-6)
        for r in RADII:
            ts = []
            for i in range(p.num_guards):
                for k in range(8):
                    shift = r * np.array([np.cos(k * np.pi / 4), np.sin(k * np.pi / 4)], np.float32)
                    guards = state.guard_pos.at[i].add(shift)
                    ts.append(float(threat.residual_threat(state.vip_pos, guards, state.bystander_pos, rule=rule, **kw)))
            ts = np.asarray(ts)
            assert bool(arrays[f"{rule}_{r}_change"][e, t]) == bool(np.any(np.abs(ts - here) > 1e-6))
            assert arrays[f"{rule}_{r}_best_drop"][e, t] == pytest.approx(here - ts.min(), abs=1e-6)


def test_format_diagnosis_tables(diagnosed):
    report = diagnosed["report"]
    text = format_diagnosis(report)
    for heading in ("### (a)", "### (b)", "### (c)", "### (d)"):
        assert heading in text
    assert f"| global | {report['calibration']['global']['pearson']:.4g} |" in text
    table_rows = [line for line in text.splitlines() if line.startswith("| center |") or line.startswith("| body |")]
    assert len(table_rows) == 2 * len(RADII)
    assert all(line.count("|") == 7 for line in table_rows)


def test_run_without_params_or_bad_seed_raises(diagnosed, tmp_path):
    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copy(os.path.join(diagnosed["run_dir"], "config.json"), bare / "config.json")
    with pytest.raises(ValueError, match="no final parameters"):
        diagnose_run(str(bare), episodes=2)
    assert not (bare / DIAGNOSIS).exists()
    with pytest.raises(ValueError, match="seed_index"):
        diagnose_run(diagnosed["run_dir"], episodes=2, seed_index=2)


@pytest.mark.slow  # trains a baseline run of its own
def test_baseline_agent_critics(tmp_path):
    """A centralised baseline (untrained maddpg): per-agent critics against the entangled return,
    ∇_{a_i} Q_i,1 by direct jax.grad, no global-critic sections."""
    from demaddpg.algos import baselines
    from demaddpg.training import make_trainer

    trainer = make_trainer(train_config(algo="maddpg", scenario="shopping_mall", hidden=(16,), batch_size=32,
                                       progress=False, run_root=str(tmp_path)))
    spec, env = trainer.spec, make_env(trainer.config)
    learner = baselines.init(spec, jax.random.key(3))
    key = jax.random.key(5)
    arrays = collect(trainer, learner, key, 2, env.max_steps)
    result = summarise(arrays, spec, trainer.config.algorithm.gamma, env.max_steps)
    assert result["ranking"] is None and set(result["calibration"]) == {"agent"}
    json.dumps(result, allow_nan=False)
    assert "Not applicable" in format_diagnosis(result)
    G = discounted_returns(arrays["r_total"], arrays["terminated"], trainer.config.algorithm.gamma)
    assert result["calibration"]["agent"]["mean_G"] == pytest.approx(float(G.mean()), rel=1e-5)
    assert np.all(arrays["r_total"] == env.alpha * arrays["r_global"][..., None] + (1 - env.alpha) * arrays["r_local"])
    e, t, i = 1, 4, 3
    state = jax.tree.map(lambda x: jnp.asarray(x[e, t]), arrays["states"])
    obs = jnp.asarray(arrays["obs"][e, t])
    a = policy_actions(spec, learner.actors, obs)
    critic = jax.tree.map(lambda x: x[i, 0], learner.critics)
    q_i = lambda ai: critic_apply(spec.critic_model, critic, central_inputs(spec, obs, a.at[i].set(ai), env.goal(state)))
    assert arrays["q_agent"][e, t, i] == pytest.approx(float(q_i(a[i])), rel=1e-5, abs=1e-6)
    assert arrays["grad_agent"][e, t, i] == pytest.approx(float(jnp.linalg.norm(jax.grad(q_i)(a[i]))), rel=1e-4)


@pytest.mark.slow  # issue 20's research tools: 10-18 s each cold; the fast suite keeps their unit tests
def test_the_blocked_head_is_ranked_against_the_true_blocked_threat():
    """`--global-heads threat`: diagnose also reads Q_g,1's head of T0 − T for the learned, greedy and noop
    joint actions, beside the true T0 − T one step after each (the same env key)."""
    from types import SimpleNamespace

    from demaddpg.training.loop import make_trainer

    config = train_config(algo="de_maddpg", scenario="shopping_mall", episodes=8, num_envs=2, batch_size=32,
                          hidden=(16,), learning_starts=50, buffer_size=150, global_heads="threat", progress=False)
    trainer = make_trainer(config)
    spec, env = trainer.spec, make_env(trainer.config)
    learner = de_maddpg.init(spec, jax.random.key(0))
    key = jax.random.key(5)
    arrays = jax.tree.map(np.asarray, collect(SimpleNamespace(spec=spec, config=trainer.config), learner, key, 2))
    _, step_keys = episode_keys(key, 2, HORIZON)
    for e, t in ((0, 0), (1, 9)):
        state = jax.tree.map(lambda x: jnp.asarray(x[e, t]), arrays["states"])
        obs = jnp.asarray(arrays["obs"][e, t])
        a = policy_actions(spec, learner.actors, obs)
        joint = (a, greedy_actions(env.params, state), jnp.zeros_like(a))
        infos = [env.step(step_keys[e, t], state, b)[4] for b in joint]
        np.testing.assert_allclose(arrays["blocked_next"][e, t],
                                   [i["total_threat"] - i["residual_threat"] for i in infos], rtol=1e-5, atol=1e-7)
        heads = [de_maddpg.state_critics(spec, learner, obs, b, env.goal(state)) for b in joint]
        np.testing.assert_allclose(arrays["q_blocked"][e, t], [h["global_blocked"] for h in heads], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(arrays["q"][e, t], [h["global"] for h in heads], rtol=1e-5, atol=1e-6)
    report = summarise(arrays, spec, trainer.config.algorithm.gamma, env.max_steps)
    T = env.max_steps
    qb = arrays["q_blocked"][:, :T].reshape(-1, 3)
    assert report["blocked_head"]["greedy"]["mean_Qb"] == pytest.approx(qb[:, 1].mean(), rel=1e-5)
    assert report["blocked_head"]["greedy_minus_noop"]["mean_dQ"] == pytest.approx((qb[:, 1] - qb[:, 2]).mean(), rel=1e-4)
    assert "head of the blocked threat" in format_diagnosis({**report, "episodes": 2})
