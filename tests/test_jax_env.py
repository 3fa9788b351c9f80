"""JAX-native own envs (issue 31): JaxMARL's MPE inside the jitted collector, the dual-reward reading of
simple_spread, unlike agents, and train / resume / evaluate / export on them."""

import json
import os

import imageio.v2 as imageio
import jax
import jax.numpy as jnp
import numpy as np
import pytest

jaxmarl = pytest.importorskip("jaxmarl")

from demaddpg.envs.jax_env import JaxEnv, jaxmarl_factory, simple_spread_terms  # noqa: E402
from demaddpg.tools.cli import main  # noqa: E402
from demaddpg.tools.research.ablate import ablate_run  # noqa: E402
from demaddpg.training import make_trainer, resume_run, train, train_config, train_run  # noqa: E402
from demaddpg.training.evaluation import evaluate_run  # noqa: E402
from demaddpg.training.loop import load_checkpoint  # noqa: E402
from demaddpg.training.rundir import is_finished  # noqa: E402

pytestmark = pytest.mark.usefixtures("fast_compile")


@pytest.mark.parametrize("local_ratio", [0.0, 0.25, 0.5, 0.8, 1.0])
def test_the_two_terms_of_simple_spread_make_jaxmarls_reward(local_ratio):
    env = jaxmarl.make("MPE_simple_spread_v3", local_ratio=local_ratio)
    _, state = env.reset(jax.random.PRNGKey(0))
    # agents 0 and 1 overlap (radius 0.15 each), agent 2 far away; landmarks at known places
    pos = state.p_pos.at[:3].set(jnp.array([[0.0, 0.0], [0.1, 0.0], [0.9, 0.9]]))
    pos = pos.at[3:].set(jnp.array([[0.0, 0.3], [0.5, 0.5], [-1.0, 0.0]]))
    state = state.replace(p_pos=pos)
    coverage, collisions = simple_spread_terms(env, state, None)
    np.testing.assert_array_equal(collisions, [-1.0, -1.0, 0.0])
    # hand-worked: landmark 0's nearest agent is 0 (0.3), landmark 1's is 2 (|(0.4, 0.4)|), landmark 2's is 0 (1.0)
    np.testing.assert_allclose(coverage, -(0.3 + np.hypot(0.4, 0.4) + 1.0), rtol=1e-6)
    reward = env.rewards(state)
    for i, agent in enumerate(env.agents):
        np.testing.assert_allclose(reward[agent], local_ratio * collisions[i] + (1 - local_ratio) * coverage, rtol=1e-6)


def test_unlike_agents_are_read_off_their_spaces():
    speaker_listener = JaxEnv(jaxmarl.make("MPE_simple_speaker_listener_v4"), "sl", 25)
    assert speaker_listener.obs_sizes == (3, 11) and speaker_listener.action_sizes == (3, 5)
    assert speaker_listener.discrete == (True, True)
    obs, state = speaker_listener.reset(jax.random.PRNGKey(0))
    assert obs.shape == (2, 11) and np.all(np.asarray(obs[0, 3:]) == 0)
    adversary = JaxEnv(jaxmarl.make("MPE_simple_adversary_v3", action_type="Continuous"), "adv", 25)
    assert adversary.obs_sizes == (8, 10, 10) and adversary.action_sizes == (5, 5, 5) and not any(adversary.discrete)
    actions = jnp.stack([jnp.full((5,), -1.0), jnp.zeros(5), jnp.ones(5)])
    mapped = adversary.env_actions(actions)  # [-1, 1] onto the Box [0, 1]
    np.testing.assert_allclose(mapped["adversary_0"], 0.0)
    np.testing.assert_allclose(mapped["agent_0"], 0.5)
    np.testing.assert_allclose(mapped["agent_1"], 1.0)
    with pytest.raises(ValueError, match="not simple_spread"):
        JaxEnv(jaxmarl.make("MPE_simple_adversary_v3"), "adv", 25, "spread")


def test_an_env_that_reports_available_actions_gets_its_mask_in_the_observation_and_a_note():
    """SMAX overrides `get_avail_actions` and Hanabi has `get_legal_moves`; MPE inherits MultiAgentEnv's, which only
    raises: only the first two get the mask appended to each observation, and the note, which `train` prints."""
    from demaddpg.envs.jax_env import action_mask_method
    from demaddpg.training.collectors import jax_trainer

    assert action_mask_method(jaxmarl.make("SMAX")) == "get_avail_actions"
    assert action_mask_method(jaxmarl.make("hanabi")) == "get_legal_moves"
    spread = jaxmarl.make("MPE_simple_spread_v3")
    assert action_mask_method(spread) is None and JaxEnv(spread, "spread", 25).notes == ()
    smax = JaxEnv(jaxmarl.make("SMAX"), "jaxmarl:SMAX", 25)
    (note,) = smax.notes
    assert note.startswith("jaxmarl:SMAX reports available actions (get_avail_actions): each agent's observation ends")
    obs, state = smax.reset(jax.random.PRNGKey(0))
    assert obs.shape == (smax.num_agents, max(smax.obs_sizes) + smax.action_dim)
    reported = smax.env.get_avail_actions(state.inner)
    for i, agent in enumerate(smax.agents):
        np.testing.assert_array_equal(obs[i, -smax.action_dim:], np.asarray(reported[agent], np.float32))
    config = train_config(env="jaxmarl:SMAX", algo="maddpg", seeds=1, episodes=40, batch_size=64, learning_starts=300,
                          eval_every=20, progress=False)
    trainer = jax_trainer(config, smax)
    assert note in trainer.plan.notes and trainer.spec.available_in_obs


class _Choices:
    n = 4


class _Features:
    low, high, shape = -np.inf, np.inf, (2,)


class GatedChoices:
    """Two agents of 4 choices; at step t choice k is open to agent i iff k + t + i is even. Taking open choice k
    pays k / 3, a closed one −1, so a policy that ignored the mask would lose, and uniform play among the open
    choices earns 1/3 on even steps and 2/3 on odd ones for agent 0 (the reverse for agent 1): 1/2 a step."""

    agents = ["a", "b"]

    def observation_space(self, agent):
        return _Features()

    def action_space(self, agent):
        return _Choices()

    def _obs(self, t):
        return {a: jnp.array([t % 2, i], jnp.float32) for i, a in enumerate(self.agents)}

    def _open(self, t):
        return {a: ((jnp.arange(4) + t + i) % 2 == 0) for i, a in enumerate(self.agents)}

    def reset(self, key):
        t = jnp.zeros((), jnp.int32)
        return self._obs(t), t

    def get_avail_actions(self, t):
        return {a: m.astype(jnp.int32) for a, m in self._open(t).items()}

    def step_env(self, key, t, actions):
        open_ = self._open(t)
        rewards = {a: jnp.where(open_[a][actions[a]], actions[a] / 3.0, -1.0) for a in self.agents}
        dones = {a: jnp.bool_(False) for a in self.agents} | {"__all__": jnp.bool_(False)}
        return self._obs(t + 1), t + 1, rewards, dones, {}


def test_learners_act_train_and_are_judged_among_the_available_actions_only():
    from demaddpg.training.collectors import jax_trainer
    from demaddpg.training.evaluation import learned_episodes, scripted_episodes
    from demaddpg.envs.jax_env import own_env_policies

    env = JaxEnv(GatedChoices(), "gated", 6)
    assert env.obs_dim == 2 + 4 and env.available_in_obs
    obs, state = env.reset(jax.random.PRNGKey(0))
    np.testing.assert_array_equal(obs[:, 2:], [[1, 0, 1, 0], [0, 1, 0, 1]])
    obs, state, *_ = env.step(jax.random.PRNGKey(1), state, jax.nn.one_hot(jnp.array([0, 1]), 4))
    np.testing.assert_array_equal(obs[:, 2:], [[0, 1, 0, 1], [1, 0, 1, 0]])

    config = train_config(env="gated", episode_steps=6, algo="matd3", seeds=2, episodes=64, num_envs=2, batch_size=32,
                          hidden=(16,), learning_starts=120, eval_every=32, eval_episodes=4, final_eval_episodes=4,
                          progress=False)
    trainer = jax_trainer(config, env)
    result = train(trainer, jax.random.key(0))
    size = int(result.state.buffer.size[0])
    data = jax.tree.map(lambda x: np.asarray(x)[:, :size], result.state.buffer.data)
    assert size > 2 * 120  # random actions before learning starts, then the policy's: none ever closed
    assert np.all(data.actions * (1.0 - data.obs[..., -4:]) == 0) and np.all(data.reward_local >= 0)
    keys = jax.random.split(jax.random.PRNGKey(7), 2)
    learned = learned_episodes(trainer.spec, env, result.state.learner.actors, keys, 50)
    assert np.all(np.asarray(learned.agent_returns) >= 0)
    random_ = scripted_episodes(env, own_env_policies(env)["random"], keys, 2000)
    # uniform among the open choices: 1/2 a step, 3 per 6-step episode and agent (the closed ones would cost −1)
    np.testing.assert_allclose(np.asarray(random_.agent_returns).mean((0, 1)), [3.0, 3.0], atol=0.06)


def test_each_agents_return_is_evaluated_apart_and_the_sides_of_a_mixed_game_sum_to_the_local_return():
    """simple_adversary under noop: nobody moves, so each agent's return is 25 times its reward at the reset state,
    JaxMARL's own `rewards()`; the agents' returns sum to the local return, and the paired per-agent difference is
    the difference of the per-seed means."""
    from demaddpg.envs.jax_env import own_env_policies
    from demaddpg.training.evaluation import paired_differences, policy_summary, scripted_episodes, with_agent_returns

    env = JaxEnv(jaxmarl.make("MPE_simple_adversary_v3", action_type="Continuous"), "adv", 25)
    keys = jax.random.split(jax.random.PRNGKey(3), 2)  # two seeds' test keys
    policies = own_env_policies(env)
    noop = with_agent_returns(scripted_episodes(env, policies["noop"], keys, 4), env.agents)
    rand = with_agent_returns(scripted_episodes(env, policies["random"], keys, 4), env.agents)
    names = [f"local_return__{a}" for a in ("adversary_0", "agent_0", "agent_1")]
    assert all(noop[n].shape == (2, 4) for n in names)
    for s in range(2):
        for e, episode_key in enumerate(jax.random.split(keys[s], 4)):
            _, state = env.reset(jax.random.split(episode_key)[0])  # `rollout.episode`'s reset key
            reward = env.env.rewards(state.inner)
            for name, agent in zip(names, env.agents):
                assert noop[name][s, e] == pytest.approx(25 * float(reward[agent]), rel=1e-5, abs=1e-5)
    for stats in (noop, rand):
        np.testing.assert_allclose(sum(stats[n] for n in names), stats["local_return"], rtol=1e-5, atol=1e-5)
    assert not np.allclose(rand[names[0]], noop[names[0]])
    paired = paired_differences(rand, noop, names)
    summary = policy_summary(rand, names)
    for name in names:
        assert paired[name]["mean"] == pytest.approx(float((rand[name] - noop[name]).mean()), rel=1e-6)
        assert summary[name]["per_seed"] == pytest.approx(list(rand[name].mean(axis=1)), rel=1e-6)


def test_a_team_names_whose_mean_reward_is_r_g_in_a_mixed_game():
    """simple_adversary with `--team agent`: r_g is the good agents' mean reward (JaxMARL's own rewards), r_l,i
    every agent's own; without a team r_g mixes the adversary in; a team naming no agent, a team beside the
    spread reading, on a built-in scene or on a PettingZoo env is refused."""
    from demaddpg.training.config import resolve

    env = jaxmarl.make("MPE_simple_adversary_v3", action_type="Continuous")
    team = JaxEnv(env, "adv", 25, "infos", ("agent",))
    everyone = JaxEnv(env, "adv", 25)
    assert team.team_mask == (False, True, True) and everyone.team_mask == (True, True, True)
    _, state = team.reset(jax.random.PRNGKey(1))
    actions = jnp.full((3, 5), 0.3)
    _, next_state, reward, _, _ = team.step(jax.random.PRNGKey(2), state, actions)
    _, _, reward_all, _, _ = everyone.step(jax.random.PRNGKey(2), state, actions)
    own = env.rewards(next_state.inner)
    np.testing.assert_allclose(reward.global_, (own["agent_0"] + own["agent_1"]) / 2, rtol=1e-6)
    np.testing.assert_allclose(reward_all.global_, (own["adversary_0"] + own["agent_0"] + own["agent_1"]) / 3, rtol=1e-6)
    np.testing.assert_allclose(reward.local, [own[a] for a in env.agents], rtol=1e-6)
    assert JaxEnv(env, "adv", 25, "infos", ("adversary_0", "agent_1")).team_mask == (True, False, True)
    with pytest.raises(ValueError, match="--team 'good' names no agent .*the agents: adversary_0, agent_0, agent_1"):
        JaxEnv(env, "adv", 25, "infos", ("good",))
    for options, match in ((dict(env="jaxmarl:MPE_simple_spread_v3", env_reward="spread"), "--env-reward spread"),
                           (dict(scenario="shopping_mall"), "own environment")):
        with pytest.raises(ValueError, match=match):
            resolve(train_config(team=("agent",), **options))


@pytest.mark.slow
def test_a_team_changes_no_single_critic_learner_and_every_de_maddpg_update():
    """MADDPG trains each agent on its own reward, so `--team` changes nothing it learns: the same actors bit for bit,
    only the global return it is evaluated on (now the team's); DE-MADDPG's global critic and actors do change."""
    config = train_config(env="jaxmarl:MPE_simple_adversary_v3", env_kwargs={"action_type": "Continuous"},
                          algo="maddpg", seeds=1, episodes=48, num_envs=2, batch_size=32, learning_starts=200,
                          hidden=(16,), eval_every=24, eval_episodes=2, progress=False)
    results = {}
    for algo in ("maddpg", "de_maddpg"):
        for team in ((), ("agent",)):
            c = config.replace(algo=algo, team=team)
            results[algo, team] = train(make_trainer(c), jax.random.key(0))
    same = lambda a, b: all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))
    plain, teamed = results["maddpg", ()], results["maddpg", ("agent",)]
    assert same(plain.state.learner.actors, teamed.state.learner.actors)
    de_plain, de_team = results["de_maddpg", ()], results["de_maddpg", ("agent",)]
    assert not same(de_plain.state.learner.actors, de_team.state.learner.actors)


def test_episodes_are_truncated_at_the_episode_length_and_autoreset():
    env = JaxEnv(jaxmarl.make("MPE_simple_spread_v3", action_type="Continuous"), "spread", 5)
    obs, state = env.reset(jax.random.PRNGKey(0))
    actions = jnp.zeros((3, 5))
    for t in range(5):
        obs, state, reward, done, info = env.step_autoreset(jax.random.PRNGKey(t + 1), state, actions)
        assert bool(done.truncated) == (t == 4) and not bool(done.terminated)
    assert int(state.t) == 0  # a fresh episode
    assert not np.array_equal(np.asarray(info["final_obs"]), np.asarray(obs))


TINY_MPE = train_config(
    env="jaxmarl:MPE_simple_speaker_listener_v4", algo="matd3", seeds=2, episodes=8, num_envs=2, batch_size=32,
    hidden=(16,), eval_every=4, eval_episodes=4, final_eval_episodes=4, learning_starts=50, buffer_size=200,
    progress=False,
)
"""Discrete, unequal agents (3 vs 11 observations, 3 vs 5 choices): two chunks of 4 episodes."""


def _plain(tree):
    return jax.tree.map(lambda x: np.asarray(jax.random.key_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)
                                             else x), tree)


@pytest.mark.slow
def test_a_jaxmarl_run_trains_resumes_bit_exactly_evaluates_and_exports(tmp_path, capsys):
    config = TINY_MPE.replace(run_root=str(tmp_path))
    run_dir = train_run(config, max_chunks=1)
    assert not is_finished(run_dir)
    resume_run(run_dir)
    assert is_finished(run_dir)
    trainer = make_trainer(config)
    whole = train(trainer, jax.random.key(config.run.seed))
    saved, _, _ = load_checkpoint(run_dir, trainer)
    jax.tree.map(np.testing.assert_array_equal, _plain(saved.state), _plain(whole.state))

    final = json.load(open(os.path.join(run_dir, "final_eval.json")))
    assert final["scenario"] == "MPE_simple_speaker_listener_v4" and len(final["global_return"]["per_seed"]) == 2
    out = evaluate_run(run_dir, episodes=6, baselines=True)
    assert set(out["policies"]) == {"learned", "random", "noop"} and out["agents"] == ["speaker_0", "listener_0"]
    for policy in out["policies"].values():  # the agents' own returns sum to the local return, seed by seed
        np.testing.assert_allclose(np.add(policy["local_return__speaker_0"]["per_seed"], policy["local_return__listener_0"]["per_seed"]),
                                   policy["local_return"]["per_seed"], rtol=1e-5)
    again = evaluate_run(run_dir, episodes=6, baselines=True)
    assert again["policies"] == out["policies"]  # same keys, same episodes
    other = evaluate_run(run_dir, episodes=6, seed=1)
    assert other["policies"]["learned"]["global_return"] != out["policies"]["learned"]["global_return"]
    paired = out["paired"]["random"]["global_return"]
    learned, random_ = (np.array(out["policies"][p]["global_return"]["per_seed"]) for p in ("learned", "random"))
    np.testing.assert_allclose(paired["mean"], (learned - random_).mean(), rtol=1e-5, atol=1e-6)

    exported = tmp_path / "policy"
    main(["export", run_dir, str(exported)])
    from_export = evaluate_run(str(exported), episodes=6, baselines=True)
    assert from_export["policies"] == out["policies"]
    ablation = ablate_run(run_dir, agents=(1,), features=(8, 11), episodes=6)  # the listener's message
    assert ablation["policies"]["learned"]["global_return"] == out["policies"]["learned"]["global_return"]
    assert set(ablation["worth"]) == {"zero", "donor"} and os.path.exists(
        os.path.join(run_dir, "ablation__agent1__8-11__6.json"))
    for agents, features, match in (((2,), (0, 1), r"--agent must be distinct agents in \[0, 2\) \(speaker_0, listener_0\), got 2"),
                                   ((0, 0), (0, 1), "distinct agents"),
                                   ((0,), (2, 4), "STOP <= 3 \\(speaker_0 observes 3 features\\)"),
                                   ((0, 1), (2, 4), "STOP <= 3 \\(speaker_0, listener_0 observe 3 features at least\\)")):
        with pytest.raises(ValueError, match=match):
            ablate_run(run_dir, agents=agents, features=features, episodes=6)
    capsys.readouterr()
    main(["render", "--run", run_dir, "--out", str(tmp_path / "a.gif"), "--episodes", "2", "--size", "64"])
    assert "52 frames of 64x64 px (MPE_simple_speaker_listener_v4" in capsys.readouterr().out  # MPEVisualizer draws it
    assert len(imageio.mimread(tmp_path / "a.gif")) > 1


class _Undrawable:
    """simple_spread behind a class of another module, without JaxMARL's drawing protocol."""

    def __init__(self):
        self._env = jaxmarl.make("MPE_simple_spread_v3", action_type="Continuous")
        self.agents = self._env.agents

    def __getattr__(self, name):
        if name in ("init_render", "update_render"):
            raise AttributeError(name)
        return getattr(self._env, name)


def test_an_own_mpe_env_is_drawn_by_its_own_visualizer_and_others_are_refused(tmp_path, monkeypatch):
    import demaddpg.envs.render as render_module

    from demaddpg.envs.jax_env import own_env_policies
    from demaddpg.envs.own_render import cannot_draw, own_env_frames
    from demaddpg.envs.render import episode_states, render

    env = JaxEnv(jaxmarl.make("MPE_simple_spread_v3", action_type="Continuous"), "MPE_simple_spread_v3", 25)
    assert cannot_draw(env) is None
    random_policy = own_env_policies(env)["random"]
    states = episode_states(env, random_policy, jax.random.split(jax.random.key(0), 2)[0])
    frames = own_env_frames(env, states, 48)
    assert len(frames) == 26 and all(f.shape == (48, 48, 3) and f.dtype == np.uint8 for f in frames)
    assert not np.array_equal(frames[0], frames[-1])  # the agents moved
    np.testing.assert_array_equal(own_env_frames(env, states[:2], 48), frames[:2])  # same states, same pictures
    written = []
    monkeypatch.setattr(render_module, "write_animation", lambda frames, out, fps: written.append((frames, out, fps)))
    render(policy="random", episodes=2, out=tmp_path / "spread.gif", size=48, fps=5, env=env,
           policy_function=random_policy)
    (frames_2, _, fps), = written
    assert len(frames_2) == 2 * 26 and fps == 5  # (a GIF merges frames that look alike, so they are counted here)
    np.testing.assert_array_equal(frames_2[:26], frames)  # episode 0 of seed 0 is split(key(0), 2)[0]'s episode

    hidden = JaxEnv(_Undrawable(), "hidden", 25)
    assert "does not draw itself" in cannot_draw(hidden)
    with pytest.raises(ValueError, match="does not draw itself"):
        own_env_frames(hidden, states, 48)
