"""Training on an own PettingZoo ParallelEnv through the host loop (SPEC §2 "Own environments")."""

from __future__ import annotations

import json
import os

import jax
import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo import ParallelEnv

from demaddpg.tools.cli import main
from demaddpg.training import train_config, make_trainer, resume_run, train, train_run
from demaddpg.training.host_env import EnvInterface
from demaddpg.training.loop import load_checkpoint

STEPS = 10
BOUND = 0.25
"""Action bounds [-0.25, 0.25]: the policy's [-1, 1] is scaled onto them."""


pytestmark = pytest.mark.usefixtures("fast_compile")


class LineEnv(ParallelEnv):
    """Two agents on a line: local reward 1 − |x_i − g_i| for being near their own targets, global
    reward min(|x_0 − x_1|, 0.5) for being apart; terminated when one leaves [−1, 1], truncated
    after 10 steps. Every step is logged as the learner should store it."""

    metadata = {"name": "line_v0"}

    def __init__(self, report_global: bool = True):
        self.possible_agents = ["left", "right"]
        self.agents = []
        self.report_global = report_global
        self.log: list[dict] = []

    def observation_space(self, agent):
        return spaces.Box(-np.inf, np.inf, (3,), np.float32)

    def action_space(self, agent):
        return spaces.Box(-BOUND, BOUND, (1,), np.float32)

    def _obs(self):
        return {a: np.array([self.x[i], self.goal[i] - self.x[i], self.x[1 - i] - self.x[i]], np.float32)
                for i, a in enumerate(self.possible_agents)}

    def reset(self, seed=None, options=None):
        rng = np.random.default_rng(seed)
        self.x, self.goal, self.t = rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.6, 0.6, 2), 0
        self.agents = list(self.possible_agents)
        return self._obs(), {a: {} for a in self.agents}

    def step(self, actions):
        before = self._obs()
        move = np.array([actions[a][0] for a in self.possible_agents], np.float64)
        self.x = self.x + move
        self.t += 1
        local = 1.0 - np.abs(self.x - self.goal)
        global_ = min(abs(self.x[0] - self.x[1]), 0.5)
        terminated = bool(np.any(np.abs(self.x) > 1.0))
        truncated = self.t >= STEPS and not terminated
        obs = self._obs()
        self.log.append({"obs": np.stack(list(before.values())), "actions": move / BOUND, "local": local,
                         "global": global_ if self.report_global else local.mean(), "next_obs": np.stack(list(obs.values())),
                         "terminated": terminated, "truncated": truncated})
        infos = {a: ({"global_reward": global_} if self.report_global else {}) for a in self.agents}
        rewards = {a: float(local[i]) for i, a in enumerate(self.possible_agents)}
        done = dict.fromkeys(self.agents, terminated), dict.fromkeys(self.agents, truncated)
        if terminated or truncated:
            self.agents = []
        return obs, rewards, *done, infos


def line_env() -> LineEnv:
    """The factory `demaddpg train --env test_own_env:line_env` imports."""
    return LineEnv()


CONFIG = train_config(algo="de_maddpg", env="line_v0", episode_steps=STEPS, seeds=1, episodes=160, num_envs=2,
                     train_every=10, batch_size=64, hidden=(32, 32), global_updates=8, local_updates=8,
                     learning_starts=200, eval_every=80, eval_episodes=4, final_eval_episodes=64,
                     exploration_noise=0.3, progress=False)


def maker(report_global: bool = True):
    made = []

    def env_fn():
        made.append(LineEnv(report_global))
        return made[-1]

    return env_fn, made


def stored(buffer, count):
    return jax.tree.map(lambda x: np.asarray(x)[0, :count], buffer.data)


def expected(made, segments, num_envs):
    """The host loop's transitions in buffer order: segment, then step, then env."""
    order = [made[e].log[g * CONFIG.schedule.train_every + t] for g in range(segments) for t in range(CONFIG.schedule.train_every)
             for e in range(num_envs)]
    return {k: np.array([row[k] for row in order]) for k in order[0]}


def random_local_return(key, episodes=256):
    env = LineEnv()
    rng = np.random.default_rng(int(jax.random.randint(key, (), 0, 2**31 - 1)))
    total = 0.0
    for _ in range(episodes):
        env.reset(seed=int(rng.integers(2**31)))
        while env.agents:
            _, rewards, _, _, _ = env.step({a: rng.uniform(-BOUND, BOUND, 1) for a in env.agents})
            total += sum(rewards.values())
    return total / episodes


def test_trains_stores_what_it_saw_writes_the_run_and_beats_random(tmp_path):
    env_fn, made = maker()
    run_dir = train_run(CONFIG.replace(run_root=str(tmp_path)), env_fn=env_fn)
    assert len(made) == CONFIG.run.seeds * CONFIG.schedule.num_envs + 1  # the training envs and one evaluation env
    progress, _, _ = load_checkpoint(run_dir, make_trainer(CONFIG, env_fn))
    made = made[:CONFIG.run.seeds * CONFIG.schedule.num_envs]
    total = CONFIG.schedule.episodes * STEPS
    assert int(progress.state.buffer.size[0]) == total == sum(len(env.log) for env in made)
    want = expected(made, total // (CONFIG.schedule.num_envs * CONFIG.schedule.train_every), CONFIG.schedule.num_envs)
    got = stored(progress.state.buffer, total)
    np.testing.assert_allclose(got.obs, want["obs"], rtol=1e-6)
    np.testing.assert_allclose(got.actions[..., 0], want["actions"], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(got.next_obs, want["next_obs"], rtol=1e-6)
    np.testing.assert_allclose(got.reward_local, want["local"], rtol=1e-6)
    np.testing.assert_allclose(got.reward_total, want["local"], rtol=1e-6)
    np.testing.assert_allclose(got.reward_global, want["global"], rtol=1e-6)
    np.testing.assert_array_equal(got.terminated, want["terminated"].astype(np.float32))
    # Both kinds of ending happened; only terminations are stored as terminal.
    assert want["terminated"].sum() > 0 and want["truncated"].sum() > 0
    assert not np.any(got.terminated[want["truncated"]])
    # After an ending the next stored obs is the fresh episode's, not the final one.
    ends = np.flatnonzero(want["terminated"] | want["truncated"])
    assert ends.size and not np.allclose(got.obs[ends[0] + CONFIG.schedule.num_envs], got.next_obs[ends[0]])

    assert os.path.basename(run_dir).startswith("line_v0__de_maddpg__")
    assert {"config.json", "metrics.csv", "params.msgpack", "final_eval.json", "tensorboard"} <= set(os.listdir(run_dir))
    with open(os.path.join(run_dir, "config.json")) as f:
        saved = json.load(f)
    assert saved["task"]["env"] == "line_v0" and saved["task"]["episode_steps"] == STEPS
    with open(os.path.join(run_dir, "metrics.csv")) as f:
        assert len(f.readlines()) == 1 + CONFIG.schedule.episodes // CONFIG.evaluation.eval_every
    assert np.all(np.isfinite(progress.history[-1]["critic_loss"]))
    with open(os.path.join(run_dir, "final_eval.json")) as f:
        learned = json.load(f)["local_return"]["mean"]
    baseline = random_local_return(jax.random.key(1))
    # Random agents drift off their targets (≈ 11 of the best 20); trained ones walk to them (≈ 17.5).
    assert learned > baseline + 4.0, (learned, baseline)


SMALL = CONFIG.replace(episodes=6, eval_every=2, final_eval_episodes=1, eval_episodes=1, batch_size=16,
                            hidden=(8,), global_updates=2, local_updates=1, learning_starts=32)


def test_global_reward_falls_back_to_the_mean_of_the_agents_rewards():
    env_fn, made = maker(report_global=False)
    result = train(make_trainer(SMALL.replace(episodes=4), env_fn), jax.random.key(3))
    got = stored(result.state.buffer, 40)
    want = expected(made, 2, 2)
    np.testing.assert_allclose(got.reward_global, want["local"].mean(-1), rtol=1e-6)


def _plain(tree):
    return jax.tree.map(lambda x: np.asarray(jax.random.key_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)
                                             else x), tree)


@pytest.mark.slow  # trains an own-env run twice (test_train covers resuming the JAX loop)
def test_own_env_run_resumes_exactly_and_trains_from_the_command_line(tmp_path, capsys):
    config = SMALL.replace(env="test_own_env:line_env", run_root=str(tmp_path))
    run_dir = train_run(config, max_chunks=1)
    assert "params.msgpack" not in os.listdir(run_dir)
    main(["train", "--resume", run_dir, "--no-progress"])
    assert "final_eval.json" in os.listdir(run_dir)
    trainer = make_trainer(config)
    resumed, _, _ = load_checkpoint(run_dir, trainer)
    whole = train(trainer, jax.random.key(config.run.seed))
    # Episodes restart at every chunk from seeds of the run key: the resumed run is the uninterrupted one.
    jax.tree.map(np.testing.assert_array_equal, _plain(resumed.state), _plain(whole.state))

    capsys.readouterr()
    main(["train", "--env", "test_own_env:line_env", "--episode-steps", "10", "--algo", "maddpg", "--episodes", "4",
          "--eval-every", "2", "--num-envs", "2", "--train-every", "10", "--batch-size", "16", "--hidden", "8",
          "--learning-starts", "20", "--eval-episodes", "1", "--final-eval-episodes", "2", "--no-progress",
          "--run-root", str(tmp_path)])
    cli_dir = capsys.readouterr().out.strip().splitlines()[-1]
    assert os.path.basename(cli_dir).startswith("line_env__maddpg__")
    main(["evaluate", cli_dir, "--episodes", "3", "--json"])
    result = json.loads(capsys.readouterr().out)
    assert result["episodes"] == 3 and set(result["policies"]) == {"learned"}
    # LineEnv reports no residual threat: strict JSON says so with null, not NaN.
    assert result["policies"]["learned"]["residual_threat"]["mean"] is None
    with open(os.path.join(cli_dir, "final_eval.json")) as f:
        json.loads(f.read(), parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    with pytest.raises(SystemExit, match="--env must be package.module:factory"):
        main(["train", "--env", "nowhere", "--episodes", "4", "--batch-size", "16", "--learning-starts", "20"])
    with pytest.raises(SystemExit, match="cannot import 'no_such_module'"):
        main(["train", "--env", "no_such_module:make", "--episodes", "4", "--batch-size", "16", "--learning-starts", "20"])


class BinaryEnv(LineEnv):
    def action_space(self, agent):
        return spaces.MultiBinary(3)


class ChoiceEnv(LineEnv):
    """LineEnv whose agents choose among 3 pushes (−BOUND, 0, +BOUND) instead of a continuous one."""

    def action_space(self, agent):
        return spaces.Discrete(3)

    def step(self, actions):
        return super().step({a: np.array([(int(c) - 1) * BOUND], np.float32) for a, c in actions.items()})


def test_bad_environments_are_rejected_clearly():
    with pytest.raises(ValueError, match="action space of left is MultiBinary; Box and Discrete action spaces"):
        EnvInterface.of(BinaryEnv())
    with pytest.raises(ValueError, match="--uvfa applies to the built-in scenarios only"):
        make_trainer(CONFIG.replace(uvfa=True), LineEnv)
    with pytest.raises(ValueError, match=r"--team applies to own JAX envs; a PettingZoo env names its team's reward"):
        make_trainer(CONFIG.replace(team=("left",)), LineEnv)


def test_escort_parallel_env_runs_through_the_host_loop():
    from demaddpg.envs.pettingzoo_env import parallel_env

    config = train_config(algo="maddpg", env="escort", episode_steps=25, seeds=1, episodes=2, num_envs=1,
                         train_every=25, batch_size=16, hidden=(8,), learning_starts=25, eval_every=2, eval_episodes=1,
                         final_eval_episodes=1, progress=False)
    result = train(make_trainer(config, lambda: parallel_env("shopping_mall")), jax.random.key(0))
    assert int(result.state.buffer.size[0]) == 50
    data = stored(result.state.buffer, 50)
    # Episodes of the escort env end by truncation only; its infos carry the global reward r_g = −T <= 0.
    assert not data.terminated.any() and np.all(data.reward_global <= 0)
    assert np.isfinite(result.history[-1]["critic_loss"]).all() and np.isfinite(result.final_eval["residual_threat"]).all()


@pytest.mark.slow
def test_discrete_agents_train_through_the_host_loop_and_store_one_hot_actions():
    interface = EnvInterface.of(ChoiceEnv())
    assert interface.action_sizes == (3, 3) and interface.discrete == (True, True)
    assert interface.env_actions(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], np.float32)) == {
        a: c for a, c in zip(interface.agents, (1, 2))}
    result = train(make_trainer(CONFIG.replace(env="choice_env", episodes=40), ChoiceEnv), jax.random.key(0))
    actions = np.asarray(stored(result.state.buffer, int(result.state.buffer.size[0])).actions)
    assert set(np.unique(actions)) == {0.0, 1.0}
    np.testing.assert_array_equal(actions.sum(-1), 1.0)
    assert np.isfinite(result.history[-1]["critic_loss"]).all()


def test_evaluate_baselines_on_a_pettingzoo_env_plays_random_and_noop_on_the_learned_policys_episodes(tmp_path):
    """`evaluate --baselines` on the host path (issue 31 item 5): noop's returns are worked out by hand from the
    episodes' reset seeds (standing still, each agent scores 1 − |x_i − g_i| every step of the 10); random
    plays the same episodes and scores otherwise; learned − baseline is paired per episode (one seed)."""
    from demaddpg.training import streams
    from demaddpg.training.evaluation import evaluate_run
    from demaddpg.training.host_env import reset_seed
    from demaddpg.training.policy import load_run_actors

    run_dir = train_run(SMALL.replace(env="test_own_env:line_env", run_root=str(tmp_path)))
    alone = evaluate_run(run_dir, episodes=5)
    result = evaluate_run(run_dir, episodes=5, baselines=True)
    assert set(result["policies"]) == {"learned", "random", "noop"} and result["agents"] == ["left", "right"]
    assert result["policies"]["learned"] == alone["policies"]["learned"]
    (key,) = streams.streams(load_run_actors(run_dir).seed_keys, streams.TEST, 0)
    per_agent = []
    for k in jax.random.split(key, 5):
        rng = np.random.default_rng(reset_seed(k))
        x, goal = rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.6, 0.6, 2)
        per_agent.append(STEPS * (1.0 - np.abs(x - goal)))
    per_agent = np.array(per_agent)  # [E, 2]
    noop = result["policies"]["noop"]
    np.testing.assert_allclose(noop["local_return__left"]["mean"], per_agent[:, 0].mean(), rtol=1e-5)
    np.testing.assert_allclose(noop["local_return__right"]["mean"], per_agent[:, 1].mean(), rtol=1e-5)
    np.testing.assert_allclose(noop["local_return"]["mean"], per_agent.sum(1).mean(), rtol=1e-5)
    assert abs(result["policies"]["random"]["local_return"]["mean"] - noop["local_return"]["mean"]) > 1e-3
    for name in ("random", "noop"):
        gap = result["policies"]["learned"]["local_return"]["mean"] - result["policies"][name]["local_return"]["mean"]
        np.testing.assert_allclose(result["paired"][name]["local_return"]["mean"], gap, rtol=1e-4, atol=1e-6)
        assert result["paired"][name]["ci_over"] == "episodes"
    assert os.path.exists(os.path.join(run_dir, "eval__line_env__5__baselines.json"))


def test_the_host_yardsticks_act_zero_on_the_env_and_uniformly_over_choices():
    """noop's policy action reaches a Box env as 0 (policy actions are mapped onto the bounds) and a discrete
    env as choice 0; random's actions (the function both paths share) are uniform: 4 000 choices over 3, each
    share within 3 standard errors of 1/3, and Box actions spread over [-1, 1] with mean 0 and variance 1/3."""
    from demaddpg.envs.jax_env import random_policy_action
    from demaddpg.training.host_env import host_policies

    box, choice = EnvInterface.of(LineEnv()), EnvInterface.of(ChoiceEnv())
    box_policies, choice_policies = host_policies(box), host_policies(choice)
    assert box.env_actions(box_policies["noop"](jax.random.key(0), None)) == {"left": pytest.approx([0.0]),
                                                                              "right": pytest.approx([0.0])}
    assert choice.env_actions(choice_policies["noop"](jax.random.key(0), None)) == {"left": 0, "right": 0}
    key = jax.random.key(1)
    assert choice.env_actions(choice_policies["random"](key, None)) == choice.env_actions(
        np.asarray(random_policy_action(key, choice.action_sizes, choice.discrete, choice.action_dim)))
    keys = jax.random.split(jax.random.key(2), 2000)
    one_hots = np.asarray(jax.vmap(lambda k: random_policy_action(k, (3, 3), (True, True), 3))(keys))
    np.testing.assert_array_equal(one_hots.sum(-1), 1.0)
    counts = one_hots.reshape(-1, 3).mean(0)
    assert np.all(np.abs(counts - 1 / 3) < 3 * np.sqrt(2 / 9 / 4000))
    moves = np.asarray(jax.vmap(lambda k: random_policy_action(k, (1, 1), (False, False), 1))(keys)).ravel()
    assert np.all(np.abs(moves) <= 1.0) and abs(moves.mean()) < 3 * np.sqrt(1 / 3 / moves.size)
    assert abs(moves.var() - 1 / 3) < 0.03
