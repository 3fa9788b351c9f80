"""The training driver with the JAX collector, the schedule, run directories, evaluation and the CLI."""

from __future__ import annotations

import csv
import json
import os

import jax
import numpy as np
import pytest

from demaddpg.tools.cli import main
from demaddpg.training import TrainConfig, train_config, make_trainer, resolve, resume_run, train, train_run
from demaddpg.training.evaluation import evaluate_run
from demaddpg.training.loop import load_checkpoint, load_run_learner
from demaddpg.training.rundir import config_from_json, config_to_json, is_finished, metric_rows, summary_stats
from demaddpg.training.rundir import read_config as rundir_config
from demaddpg.training.schedule import make_plan

TINY = train_config(
    algo="de_maddpg", td3=True, per=True, scenario="shopping_mall", seeds=2, episodes=8, num_envs=2, batch_size=32,
    hidden=(16,), eval_every=4, eval_episodes=4, final_eval_episodes=4, learning_starts=50, buffer_size=150,
    progress=False,
)
"""One config for every trained test (the replay of 150 slots wraps around): compiled once per session."""


pytestmark = pytest.mark.usefixtures("fast_compile")


@pytest.mark.parametrize("override, names", [
    ({"algo": "td4"}, "ddpg, maddpg, matd3, de_maddpg"),
    ({"scenario": "mall"}, "random_landmarks, shopping_mall, street, pie_in_the_face"),
    ({"scenarios": "street,moon"}, "random_landmarks, shopping_mall, street, pie_in_the_face"),
    ({"schedule": "hourly"}, "per-episode, interval"),
    ({"critic_balance": "popart"}, "none, value-scale, grad-norm"),
    ({"algo": "maddpg", "global_weight": 5.0}, "--global-weight 5.0 applies to de_maddpg only"),
    ({"algo": "maddpg", "global_weight": 5.0, "critic_balance": "grad-norm"},
     "--global-weight 5.0 and --critic-balance grad-norm apply to de_maddpg only"),
])
def test_unknown_names_are_rejected_with_the_valid_ones(override, names):
    with pytest.raises(ValueError, match=names):
        make_trainer(TINY.replace(**override))


def test_cli_rejects_unknown_scenario_before_compiling(capsys):
    with pytest.raises(SystemExit) as error:
        main(["train", "--scenario", "mall"])
    assert "valid scenarios: random_landmarks" in str(error.value)


def test_the_protect_preset_is_de_maddpg_with_n_step_and_clipped_local_targets():
    from demaddpg.tools.cli import _preset_from_args

    preset = _preset_from_args(["--preset", "protect"])
    assert (preset.algo_label, preset.de_maddpg.global_n_step, preset.de_maddpg.clip_local_targets) == ("de_maddpg+td3+per", 5, True)
    assert preset.replace(preset="default", algo="de_maddpg", td3=True, per=True, global_n_step=1,
                               clip_local_targets=False) == train_config(algo="de_maddpg", td3=True, per=True)
    with pytest.raises(SystemExit, match="clip-local-targets"):  # its options belong to de_maddpg's critics
        main(["train", "--preset", "protect", "--algo", "maddpg"])


def test_any_budget_is_cut_into_whole_training_phases():
    # E = 8, 25-step phases: a phase every 8 episodes. 1000 episodes = 125 phases; chunks of 400 episodes.
    plan = make_plan(resolve(train_config(episodes=1000)), 25)
    assert (plan.total_segments, plan.chunk_segments, plan.num_chunks) == (125, 50, 3)
    assert [plan.chunk_length(c) for c in range(3)] == [50, 50, 25] and plan.notes == ()
    # 1001 episodes round to 1000 (whole phases), --eval-every 100 to 96 episodes (12 phases); said, not raised.
    plan = make_plan(resolve(train_config(episodes=1001, eval_every=100)), 25)
    assert plan.total_segments == 125 and plan.chunk_segments == 12 and plan.num_chunks == 11
    assert plan.chunk_length(10) == 5
    assert "1000 episodes) instead of 25025 (1001 episodes)" in plan.notes[0]
    assert "evaluation every 96 episodes instead of 100" in plan.notes[1]


def test_schedules_give_the_documented_update_counts():
    per_episode = make_plan(resolve(train_config(num_envs=8)), 25)
    assert (per_episode.segment_steps, per_episode.critic_steps, per_episode.actor_steps) == (25, 32, 16)
    interval = make_plan(resolve(train_config(num_envs=8, schedule="interval")), 25)
    assert (interval.segment_steps, interval.critic_steps, interval.actor_steps) == (4, 8, 16)
    # Per 25-step episode and env: 25/4 = 6.25 global and 25/2 = 12.5 local + actor updates.
    per_episode_env = lambda p, n: n * 25 / (p.segment_steps * 8)
    assert per_episode_env(interval, interval.critic_steps) == 6.25
    assert per_episode_env(interval, interval.actor_steps) == 12.5
    matd3 = make_plan(resolve(train_config(algo="matd3", num_envs=8, schedule="interval")), 25)
    assert (matd3.segment_steps, matd3.critic_steps, matd3.actor_steps) == (2, 16, 8)
    ddpg = make_plan(resolve(train_config(algo="ddpg", num_envs=8)), 25)
    assert (ddpg.critic_steps, ddpg.actor_steps) == (16, 16)


def test_a_process_builds_one_trainer_per_experiment_and_each_keeps_its_own_config():
    from demaddpg.training import loop

    first = make_trainer(TINY.replace(run_root="a", seed=3, progress=True, checkpoint_every=2))
    again = make_trainer(TINY.replace(run_root="b", seed=5))
    # The same jitted pieces (traced and compiled once), each handed out with the config it was asked for.
    assert again.init is first.init and again.run_chunk is first.run_chunk and again.evaluate is first.evaluate
    assert (first.config.run.run_root, first.config.run.seed, first.config.run.checkpoint_every) == ("a", 3, 2)
    assert (again.config.run.run_root, again.config.run.seed, again.config.run.checkpoint_every) == ("b", 5, 1)
    # Anything the programs depend on is another experiment.
    for change in ({"seeds": 3}, {"hidden": (8,)}, {"episodes": 12}, {"env_overrides": {"layout": "reference"}}):
        other = make_trainer(TINY.replace(**change))
        assert other.init is not first.init and other.config == resolve(TINY.replace(**change))
    assert len(loop._kept_trainers) <= loop.KEPT_TRAINERS


def test_a_run_that_would_never_train_is_refused_and_a_short_default_warm_up_shortened():
    with pytest.raises(ValueError, match=r"never train: learning_starts \(25000\) >= all the transitions it collects "
                                         r"\(25000 = 1000 episodes x 25 steps\)"):
        make_trainer(train_config(episodes=1000, learning_starts=25000))
    with pytest.raises(SystemExit, match="would never train"):
        main(["train", "--episodes", "1000", "--learning-starts", "30000"])
    with pytest.warns(UserWarning, match="shortened to 2500"):
        assert resolve(train_config(episodes=1000)).replay.learning_starts == 2500


def test_resolve_fills_scenario_defaults():
    config = resolve(train_config(scenario="pie_in_the_face"))
    assert config.schedule.episodes == 10_000 and config.replay.learning_starts == 2048 * 25
    assert resolve(TrainConfig()).schedule.episodes == 20_000


@pytest.fixture(scope="module")
def tiny_trainer():
    return make_trainer(TINY)


def test_same_seed_same_metrics_and_seeds_differ(tiny_trainer):
    a = train(tiny_trainer, jax.random.key(5))
    b = train(tiny_trainer, jax.random.key(5))
    assert len(a.history) == 2
    for ha, hb in zip(a.history, b.history):
        assert ha.keys() == hb.keys()
        for k in ha:
            np.testing.assert_array_equal(ha[k], hb[k])
    for k in a.final_eval:
        np.testing.assert_array_equal(a.final_eval[k], b.final_eval[k])
    last = a.history[-1]
    assert np.all(np.isfinite(last["critic_loss"])) and np.all(np.isfinite(last["global_return"]))
    assert last["global_return"][0] != last["global_return"][1]
    actors = a.state.learner.actors["params"]["output"]["kernel"]
    assert not np.array_equal(actors[0], actors[1])
    # 8 episodes x 25 steps per seed went through the 150-slot buffer; training phases happened.
    assert np.all(np.asarray(a.state.buffer.size) == 150)
    assert np.isfinite(a.history[0]["actor_loss"]).all()
    # 8 episodes of 2 envs = 4 phases of 8 global and 4 local + actor steps (the first phase: 50 stored).
    count = lambda opt: np.asarray(opt[1][0].count)
    np.testing.assert_array_equal(count(a.state.learner.global_critic_opt), np.full((2, 2), 4 * 8))
    np.testing.assert_array_equal(count(a.state.learner.actor_opt), np.full((2, 4), 4 * 4))
    c = train(tiny_trainer, jax.random.key(6))
    assert not np.array_equal(c.final_eval["global_return"], a.final_eval["global_return"])


def test_run_directory_and_evaluate(tmp_path, capsys):
    config = TINY.replace(run_root=str(tmp_path))
    run_dir = train_run(config)
    assert os.path.basename(run_dir).startswith("shopping_mall__de_maddpg+td3+per__")
    files = set(os.listdir(run_dir))
    assert {"config.json", "metrics.csv", "params.msgpack", "final_eval.json", "checkpoint.msgpack", "tensorboard"} <= files
    assert os.listdir(os.path.join(run_dir, "tensorboard"))
    with open(os.path.join(run_dir, "config.json")) as f:
        saved = config_from_json(f.read())
    assert saved == resolve(config)
    with open(os.path.join(run_dir, "metrics.csv")) as f:
        rows = list(csv.DictReader(f))
    assert [(int(r["seed"]), int(r["episode"])) for r in rows] == [(0, 4), (1, 4), (0, 8), (1, 8)]
    assert all(int(r["env_steps"]) == 25 * int(r["episode"]) for r in rows)
    with open(os.path.join(run_dir, "final_eval.json")) as f:
        final = json.load(f)
    assert len(final["global_return"]["per_seed"]) == 2 and np.isfinite(final["global_return"]["ci95"])

    from scipy import stats

    result = evaluate_run(run_dir, episodes=4, scenario="street")
    assert result["scenario"] == "street" and result["trained_on"] == "shopping_mall"
    g = np.array(result["policies"]["learned"]["global_return"]["per_seed"])
    half = stats.t.ppf(0.975, 1) * g.std(ddof=1) / np.sqrt(2)
    np.testing.assert_allclose(result["policies"]["learned"]["global_return"]["ci95"], half, rtol=1e-6)
    np.testing.assert_allclose(result["policies"]["learned"]["global_return"]["mean"], g.mean(), rtol=1e-6)
    assert os.path.exists(os.path.join(run_dir, "eval__street__4.json"))
    with pytest.raises(ValueError, match="valid scenarios"):
        evaluate_run(run_dir, episodes=4, scenario="moon")

    capsys.readouterr()
    main(["evaluate", run_dir, "--episodes", "4", "--baselines", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert set(out["policies"]) == {"learned", "noop", "random", "greedy"}
    for name in ("noop", "random", "greedy"):
        for metric in ("global_return", "local_return", "residual_threat", "unprotected_threat", "vip_progress"):
            learned = np.array(out["policies"]["learned"][metric]["per_seed"])
            other = np.array(out["policies"][name][metric]["per_seed"])
            diff = learned - other  # same episodes: per-seed paired differences
            paired = out["paired"][name][metric]
            np.testing.assert_allclose(paired["mean"], diff.mean(), rtol=1e-5, atol=1e-7)
            np.testing.assert_allclose(paired["ci95"], stats.t.ppf(0.975, 1) * diff.std(ddof=1) / np.sqrt(2),
                                       rtol=1e-4, atol=1e-7)
    # The learned policy's numbers do not depend on whether the baselines are played beside it.
    alone = evaluate_run(run_dir, episodes=4)
    assert alone["policies"]["learned"] == out["policies"]["learned"]
    assert out["policies"]["noop"]["local_return"]["mean"] <= 0.0
    # T0 counts every bystander's chance and T only the unblocked ones; the global return is −Σ_t T.
    for summary in out["policies"].values():
        unprotected, residual = (np.array(summary[m]["per_seed"]) for m in ("unprotected_threat", "residual_threat"))
        assert np.all(unprotected >= residual - 1e-7)
        np.testing.assert_allclose(np.array(summary["global_return"]["per_seed"]), -25 * residual, rtol=1e-4)

    # Several runs of one experiment pool over all their seeds (here the same run twice: 4 seeds, each twice).
    capsys.readouterr()
    main(["evaluate", run_dir, run_dir, "--episodes", "4", "--baselines", "--json"])
    pooled = json.loads(capsys.readouterr().out)
    assert pooled["seeds"] == 4 and pooled["run_dir"] == [run_dir, run_dir]
    for metric in ("global_return", "local_return"):
        learned = np.array(out["policies"]["learned"][metric]["per_seed"] * 2)
        np.testing.assert_allclose(pooled["policies"]["learned"][metric]["ci95"],
                                   stats.t.ppf(0.975, 3) * learned.std(ddof=1) / 2, rtol=1e-5, atol=1e-7)
        diff = learned - np.array(out["policies"]["greedy"][metric]["per_seed"] * 2)
        np.testing.assert_allclose(pooled["paired"]["greedy"][metric]["mean"], diff.mean(), rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(pooled["paired"]["greedy"][metric]["ci95"],
                                   stats.t.ppf(0.975, 3) * diff.std(ddof=1) / 2, rtol=1e-4, atol=1e-7)
    other = tmp_path / "other"
    other.mkdir()
    (other / "config.json").write_text(config_to_json(resolve(config.replace(algo="maddpg", td3=False, per=False))))
    with pytest.raises(SystemExit, match="they are different experiments .they differ in algo, td3, per"):
        main(["evaluate", run_dir, str(other), "--episodes", "4"])

    from PIL import Image

    gif = tmp_path / "learned.gif"
    main(["render", "--run", run_dir, "--seed-index", "1", "--out", str(gif), "--size", "120"])
    with Image.open(gif) as frames:
        assert frames.size == (120, 120) and frames.n_frames == 26
    with pytest.raises(SystemExit, match=r"seed_index must be in \[0, 2\), got 2"):
        main(["render", "--run", run_dir, "--seed-index", "2", "--out", str(gif)])

    # Every finished run holds its actors alone beside its parameters.
    assert json.load(open(os.path.join(run_dir, "policy.json")))["seed_indices"] == [0, 1]

    # An exported policy directory (actors only) evaluates exactly as its run: same keys, same numbers;
    # another evaluation seed draws other episodes.
    from demaddpg.training.policy import export_policy, load_policy

    full = tmp_path / "exported"
    capsys.readouterr()
    main(["export", run_dir, str(full)])
    assert {"actors.msgpack", "config.json", "policy.json", "metrics.csv", "final_eval.json"} <= set(os.listdir(full))
    assert not {"params.msgpack", "checkpoint.msgpack"} & set(os.listdir(full))
    again = evaluate_run(str(full), episodes=4, baselines=True)
    for name in ("learned", "noop", "greedy"):
        assert again["policies"][name] == out["policies"][name]
    other = evaluate_run(str(full), episodes=4, seed=1, baselines=True)
    assert other["policies"]["noop"]["global_return"]["per_seed"] != out["policies"]["noop"]["global_return"]["per_seed"]
    assert os.path.isfile(full / "eval__shopping_mall__4__seed1__baselines.json")
    main(["render", "--run", str(full), "--seed-index", "1", "--out", str(tmp_path / "exported.gif"), "--size", "64"])

    # A policy of one seed plays as that seed did inside its run, on that seed's own keys.
    policy_dir = tmp_path / "learned"
    export_policy(run_dir, str(policy_dir), seed_indices=(1,))
    assert sorted(os.listdir(policy_dir)) == ["actors.msgpack", "config.json", "policy.json"]
    from demaddpg.training.policy import load_run_actors

    one, whole = load_run_actors(str(policy_dir)), load_run_actors(run_dir)
    assert one.seed_indices == (1,)
    np.testing.assert_array_equal(jax.random.key_data(one.seed_keys), jax.random.key_data(whole.seed_keys[1:]))
    for a, b in zip(jax.tree.leaves(one.seed(1)), jax.tree.leaves(whole.seed(1))):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(SystemExit, match=r"one of the seeds held \(1\), got 0"):
        main(["render", "--run", str(policy_dir), "--seed-index", "0", "--out", str(gif)])
    with pytest.raises(ValueError, match=r"seed_index must be in \[0, 2\), got 5"):
        export_policy(run_dir, str(tmp_path / "bad"), seed_indices=(5,))
    with pytest.raises(ValueError, match="neither params.msgpack .* nor actors.msgpack"):
        evaluate_run(str(_config_only(tmp_path, run_dir)), episodes=4)

    from demaddpg.tools.demo import committed_policy

    rows = committed_policy(policy_dir, tmp_path, episodes=4, seed=0, gifs=False)
    assert [r["policy"] for r in rows] == ["learned", "noop", "greedy"]
    from demaddpg.envs.rollout import evaluate_policy
    from demaddpg.training.collectors import learned_policy

    env, policy, _ = load_policy(str(policy_dir))
    _, learner = load_run_learner(run_dir)
    trainer = make_trainer(TINY)
    in_run = learned_policy(trainer.spec, jax.tree.map(lambda x: x[1], learner.actors))
    key = jax.random.fold_in(jax.random.key(0), 1000)
    np.testing.assert_allclose(rows[0]["global_return"][0], float(evaluate_policy(env, in_run, key, 4).global_return.mean()),
                               rtol=1e-5)


def _config_only(tmp_path, run_dir):
    """A directory with a run's config.json and no parameters of any kind."""
    bare = tmp_path / "bare"
    bare.mkdir()
    (bare / "config.json").write_text(open(os.path.join(run_dir, "config.json")).read())
    return bare


RESUME = TINY.replace(episodes=12)
"""Three chunks; the replay (150 < 300 transitions) wraps around, so its ring and sum-tree are exercised."""


def _plain(tree):
    """Numpy leaves, PRNG keys as their raw data (keys cannot be compared directly)."""
    return jax.tree.map(lambda x: np.asarray(jax.random.key_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)
                                             else x), tree)


def _csv_rows(run_dir):
    with open(os.path.join(run_dir, "metrics.csv")) as f:
        return [{k: v for k, v in row.items() if k != "wall_time"} for row in csv.DictReader(f)]


def test_interrupted_run_resumes_to_the_uninterrupted_result(tmp_path, capsys):
    config = RESUME.replace(run_root=str(tmp_path))
    run_dir = train_run(config, max_chunks=1)
    assert not is_finished(run_dir) and "params.msgpack" not in os.listdir(run_dir)
    assert [int(r["episode"]) for r in _csv_rows(run_dir)] == [4, 4]
    # The second chunk's metrics.csv rows are lost, as if killed right after the checkpoint.
    resume_run(run_dir, max_chunks=1)
    with open(os.path.join(run_dir, "metrics.csv")) as f:
        lines = f.readlines()
    with open(os.path.join(run_dir, "metrics.csv"), "w") as f:
        f.writelines(lines[:3])

    with pytest.raises(SystemExit, match="--algo: the run has 'de_maddpg', the command line asks for 'ddpg'"):
        main(["train", "--resume", run_dir, "--algo", "ddpg"])
    with pytest.raises(SystemExit, match="--scenario: the run has 'shopping_mall'"):
        main(["train", "--resume", run_dir, "--scenario", "street"])
    main(["train", "--resume", run_dir, "--algo", "de_maddpg", "--td3", "--no-progress"])
    assert is_finished(run_dir)
    capsys.readouterr()
    main(["train", "--resume", run_dir])
    assert "already finished" in capsys.readouterr().out

    trainer = make_trainer(config)
    whole = train(trainer, jax.random.key(config.run.seed))
    saved, rows, _ = load_checkpoint(run_dir, trainer)
    assert saved.chunks_done == 3 and int(saved.state.segment) == int(whole.state.segment) == 300 // 50
    # Every array of the final training state (learner, optimisers, targets, replay incl. sum-tree,
    # env states, observations, keys, running returns) is bit-for-bit the uninterrupted one.
    jax.tree.map(np.testing.assert_array_equal, _plain(saved.state), _plain(whole.state))
    _, learner = load_run_learner(run_dir)
    jax.tree.map(np.testing.assert_array_equal, _plain(learner), _plain(whole.state.learner))
    assert int(np.asarray(saved.state.buffer.size)[0]) == 150
    expected = [row for h in whole.history for row in metric_rows(h, config.run.seeds, 0.0)]
    for row in expected:
        row.pop("wall_time")
    got = _csv_rows(run_dir)
    assert [(int(r["seed"]), int(r["episode"])) for r in got] == [(0, 4), (1, 4), (0, 8), (1, 8), (0, 12), (1, 12)]
    assert got == [{k: str(v) for k, v in row.items()} for row in expected]
    with open(os.path.join(run_dir, "final_eval.json")) as f:
        final = json.load(f)
    for name, values in whole.final_eval.items():
        assert final[name]["per_seed"] == values.astype(np.float64).tolist()


def test_summary_stats_of_one_seed_has_no_ci_and_is_strict_json():
    one = summary_stats([-1.5])
    assert one == {"mean": -1.5, "ci95": None, "per_seed": [-1.5]}
    json.dumps(one, allow_nan=False)
    two = summary_stats([1.0, 3.0])  # t_{0.975, 1} · s / √2 with s = √2
    assert two["ci95"] == pytest.approx(12.706204736, rel=1e-6)


def test_ou_exploration_noise_follows_its_recursion_and_gaussian_is_fresh_each_step():
    from demaddpg.algos.common import policy_actions
    from demaddpg.training.collectors import explore

    config = resolve(TINY.replace(exploration="ou", exploration_noise=0.2, ou_theta=0.15))
    trainer = make_trainer(config)
    actors = jax.jit(trainer.init)(jax.random.key(0)).learner.actors
    actors = jax.tree.map(lambda x: x[0], actors)
    obs = jax.random.normal(jax.random.key(1), (2, 4, 34))  # [E, N, O]
    policy = np.asarray(policy_actions(trainer.spec, actors, obs))
    key, noise, expected = jax.random.key(2), np.zeros((2, 4, 2)), np.zeros((2, 4, 2))
    for _ in range(3):
        draws = jax.random.split(key, 3)
        expected = 0.85 * expected + 0.2 * np.asarray(jax.random.normal(draws[2], (2, 4, 2)))
        actions, key, noise = explore(trainer.spec, config, actors, obs, key, False, noise)
        np.testing.assert_allclose(noise, expected, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(actions, np.clip(policy + expected, -1, 1), rtol=1e-5, atol=1e-6)
    gaussian = config.replace(exploration="gaussian")
    _, _, fresh = explore(trainer.spec, gaussian, actors, obs, key, False, noise)
    np.testing.assert_allclose(fresh, 0.2 * np.asarray(jax.random.normal(jax.random.split(key, 3)[2], (2, 4, 2))),
                               rtol=1e-5, atol=1e-6)
    uniform, _, _ = explore(trainer.spec, config, actors, obs, key, True, noise)
    assert np.all(np.abs(uniform) <= 1) and not np.allclose(uniform, np.clip(policy + noise, -1, 1))


@pytest.mark.slow
def test_checkpoint_every_k_chunks_records_nothing_the_checkpoint_lacks_and_resumes_exactly(tmp_path, capsys,
                                                                                         monkeypatch):
    from demaddpg.training import loop

    config = RESUME.replace(run_root=str(tmp_path), checkpoint_every=2)  # 3 chunks: checkpoints after 2 and 3
    calls = []

    def interrupt_at(n):
        def metric_rows_then_interrupt(*args):
            calls.append(1)
            if len(calls) == n:
                raise KeyboardInterrupt
            return metric_rows(*args)
        return metric_rows_then_interrupt

    # Interrupted in chunk 2: chunk 1 recorded nothing (no checkpoint, no metrics.csv), so no directory is left.
    monkeypatch.setattr(loop.rundir, "metric_rows", interrupt_at(2))
    with pytest.raises(KeyboardInterrupt):
        train_run(config)
    assert os.listdir(tmp_path) == []
    # Interrupted in chunk 3: the checkpoint and metrics.csv are chunk 2's.
    calls.clear()
    monkeypatch.setattr(loop.rundir, "metric_rows", interrupt_at(3))
    with pytest.raises(KeyboardInterrupt):
        train_run(config)
    (run_dir,) = [os.path.join(tmp_path, name) for name in os.listdir(tmp_path)]
    trainer = make_trainer(config)
    assert load_checkpoint(run_dir, trainer)[0].chunks_done == 2
    assert [int(r["episode"]) for r in _csv_rows(run_dir)] == [4, 4, 8, 8]
    monkeypatch.setattr(loop.rundir, "metric_rows", metric_rows)

    capsys.readouterr()
    main(["train", "--resume", run_dir, "--checkpoint-every", "1", "--no-progress"])
    assert "checkpoint_every 1 instead of 2" in capsys.readouterr().out
    assert rundir_config(run_dir).run.checkpoint_every == 1 and is_finished(run_dir)
    whole = train(trainer, jax.random.key(config.run.seed))
    assert [(int(r["seed"]), int(r["episode"])) for r in _csv_rows(run_dir)] == [(0, 4), (1, 4), (0, 8), (1, 8), (0, 12), (1, 12)]
    with open(os.path.join(run_dir, "final_eval.json")) as f:
        final = json.load(f)
    for name, values in whole.final_eval.items():
        assert final[name]["per_seed"] == values.astype(np.float64).tolist()
