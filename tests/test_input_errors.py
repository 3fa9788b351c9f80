"""Nothing silently accepted, nothing lost (issue 21): every option and environment field checked with a
one-line error naming it, one writer per run directory, resume that never silently starts over, errors
that name the file, own-env factories checked, and a CLI that is quiet when its reader leaves."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
import threading
import typing

import pytest

from demaddpg.envs import make
from demaddpg.envs.scenarios import ScenarioParams
from demaddpg.tools.cli import main
from demaddpg.training import resolve, train_config, train_run
from demaddpg.training import rundir
from demaddpg.training.config import GROUPS, OPTIONS, PRESETS
from demaddpg.training.host_env import load_factory

pytestmark = pytest.mark.usefixtures("fast_compile")

TINY = train_config(
    algo="de_maddpg", td3=True, per=True, scenario="shopping_mall", seeds=2, episodes=8, num_envs=2, batch_size=32,
    hidden=(16,), eval_every=4, eval_episodes=4, final_eval_episodes=4, learning_starts=50, buffer_size=150,
    progress=False,
)
"""The config of test_train.py (compiled once per session): two chunks of 4 episodes."""

# ----------------------------------------------------------------------------------------------
# Every field: a wrong type, and where the field has a range, a value outside it

NO_RANGE_TRAIN = {"td3", "per", "uvfa", "exploration", "action_space", "schedule", "critic_balance",
                  "clip_local_targets", "global_critic", "global_heads", "actor_features", "occlusion", "progress", "env",
                  "env_overrides", "env_kwargs", "env_reward", "team", "local_constraint", "constraint_measure",
                  "discrete_target"}
"""Fields whose type is all there is to check (flags, choices, the own-env path checked where imported)."""
OUT_OF_RANGE_TRAIN = {
    "algo": "td4", "scenario": "mall", "scenarios": "street,moon", "preset": "fast", "episode_steps": 0,
    "seed": -1, "seeds": 0, "checkpoint_every": 0, "episodes": 0, "num_envs": 0, "buffer_size": 0, "batch_size": 0, "gamma": 1.5,
    "tau": 0.0, "actor_lr": -1.0, "critic_lr": 0.0, "grad_clip": 0.0, "hidden": (64, 0),
    "exploration_noise": -1.0, "guided_fraction": 1.5, "action_repeat": 0, "ou_theta": -0.1,
    "target_noise": -0.2, "target_noise_clip": -0.5, "train_every": 0, "global_updates": 0, "local_updates": 0,
    "baseline_updates": 0, "global_interval": 0, "local_interval": 0, "global_weight": -1.0, "global_n_step": 0,
    "policy_delay": 0, "per_alpha": -0.6, "per_beta_start": 1.4, "per_beta_episodes": 0, "per_eps": 0.0,
    "learning_starts": 0, "eval_every": 0, "eval_episodes": 0, "final_eval_episodes": 0, "num_guards": 0,
    "num_bystanders": 0, "alpha": 1.5, "run_root": " ", "multiplier_lr": 0.0, "multiplier_init": -1.0,
}
"""A value each field's meaning rules out (hand-chosen, not read from the code's rules)."""

NO_RANGE_SCENE = {"landmarks_collide", "terminate_on_goal", "layout", "occlusion", "name"}
OUT_OF_RANGE_SCENE = {
    "behaviour": "swarm", "alpha": -0.1, "landmarks": ((0.0, float("nan")), (0.5, 0.5)), "num_landmarks": -1,
    "vip_start": (float("inf"), 0.0), "vip_goal": (0.0, float("nan")),
    "bystander_start": tuple((float("nan"), 0.0) for _ in range(10)), "num_guards": 33, "num_bystanders": 0,
    "num_visible": -1, "max_steps": 0, "guard_size": 0.0, "vip_size": -0.05, "bystander_size": 0.0,
    "landmark_size": -1.0, "guard_sensitivity": -5.0, "guard_start_radius": -0.3, "vip_force": -0.1,
    "vip_max_speed": 0.0, "vip_stop_radius": -0.3, "bystander_max_speed": 0.0, "walker_force": -0.1,
    "arrive_radius": -0.1, "walker_freeze_radius": -0.3, "wait_limit": -1, "street_force": -1.0,
    "street_neighbour_radius": -0.5, "street_noise": 4.0, "street_freeze_radius": -0.1, "attacker_force": -2.0,
    "threat_radius": 0.0, "band_min": -0.2, "band_max": -0.4, "damping": 1.5, "dt": -0.1, "contact_force": -100.0,
    "contact_margin": 0.0,
}


def wrong_type(hint):
    """A value that is not of the annotated type."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, type(int | None)):
        return wrong_type(next(a for a in args if a is not type(None)))
    if origin is typing.Literal or hint is str:
        return 3
    if hint is bool:
        return "yes"
    if hint is int:
        return 2.5
    if hint is float:
        return "notanumber"
    if origin is tuple:
        return "big"
    if origin is dict:
        return ["not", "a", "mapping"]
    raise AssertionError(f"no wrong value for {hint}")


def assert_one_line_naming(error: BaseException, name: str):
    text = str(error)
    assert "\n" not in text, text
    assert name in text, text


def test_every_field_is_covered_by_these_tables():
    assert set(OUT_OF_RANGE_TRAIN) | NO_RANGE_TRAIN == set(OPTIONS)
    scene_fields = {f.name for f in dataclasses.fields(ScenarioParams)}
    assert set(OUT_OF_RANGE_SCENE) | NO_RANGE_SCENE == scene_fields


TRAIN_HINTS = {name: typing.get_type_hints(GROUPS[group])[field] for name, (group, field) in OPTIONS.items()}
SCENE_HINTS = typing.get_type_hints(ScenarioParams)


@pytest.mark.parametrize("name", sorted(TRAIN_HINTS))
def test_a_wrongly_typed_option_is_refused_naming_it(name):
    with pytest.raises(ValueError) as error:
        resolve(TINY.replace(**{name: wrong_type(TRAIN_HINTS[name])}))
    assert_one_line_naming(error.value, name)


@pytest.mark.parametrize("name", sorted(OUT_OF_RANGE_TRAIN))
def test_an_option_out_of_its_range_is_refused_naming_it_and_the_value(name):
    value = OUT_OF_RANGE_TRAIN[name]
    with pytest.raises(ValueError) as error:
        resolve(TINY.replace(**{name: value}))
    assert_one_line_naming(error.value, name)
    assert repr(value) in str(error.value) or str(value) in str(error.value)


@pytest.mark.parametrize("name", sorted(set(SCENE_HINTS) - {"name"}))
def test_a_wrongly_typed_environment_field_is_refused_naming_it(name):
    with pytest.raises(ValueError) as error:
        make("shopping_mall", **{name: wrong_type(SCENE_HINTS[name])})
    assert_one_line_naming(error.value, name)


@pytest.mark.parametrize("name", sorted(OUT_OF_RANGE_SCENE))
def test_an_environment_field_out_of_its_range_is_refused_naming_it(name):
    with pytest.raises(ValueError) as error:
        make("shopping_mall", **{name: OUT_OF_RANGE_SCENE[name]})
    assert_one_line_naming(error.value, name)


@pytest.mark.parametrize("name, text", [("dt", "-0.1"), ("num_guards", "2.5"), ("guard_size", "big"),
                                        ("alpha", "notanumber"), ("landmarks", "[[0, 1], [2]]")])
def test_env_overrides_from_the_command_line_are_checked_before_a_directory_is_made(tmp_path, name, text):
    root = tmp_path / "runs"
    with pytest.raises(SystemExit) as error:
        main(["train", "--episodes", "8", "--run-root", str(root), "--env-overrides", name, text])
    assert_one_line_naming(error.value, name)
    assert text.split(",")[0].strip("[]") in str(error.value)
    assert not root.exists()


@pytest.mark.parametrize("args, name", [(["--actor-lr", "-1"], "actor_lr"),
                                        (["--exploration-noise", "-1"], "exploration_noise"),
                                        (["--alpha", "1.5"], "alpha")])
def test_a_refused_run_leaves_no_directory_behind(tmp_path, args, name):
    with pytest.raises(SystemExit) as error:
        main(["train", "--episodes", "8", "--run-root", str(tmp_path / "runs"), *args])
    assert str(error.value).startswith(f"error: {name} must be")
    assert not (tmp_path / "runs").exists()


def test_the_fields_together_are_checked_too():
    with pytest.raises(ValueError, match=r"band_min \(0.5\) must be <= band_max \(0.4\)"):
        make("shopping_mall", band_min=0.5)
    with pytest.raises(ValueError, match=r"num_visible must be in 0..num_bystanders=3, got 5"):
        make("shopping_mall", num_bystanders=3, num_visible=5)


def test_a_run_root_below_a_file_is_refused_naming_the_file(tmp_path):
    blocker = tmp_path / "notes.txt"
    blocker.write_text("a file")
    with pytest.raises(SystemExit) as error:
        main(["train", "--preset", "smoke", "--run-root", str(blocker / "runs")])
    assert f"{blocker} is a file, not a directory" in str(error.value)


# ----------------------------------------------------------------------------------------------
# One writer per run directory

HOLD = textwrap.dedent("""
    import sys, time
    from demaddpg.training import rundir
    with rundir.writer_lock(sys.argv[1]):
        print("held", flush=True)
        time.sleep(60)
""")


def test_a_second_writer_is_refused_naming_the_holder_and_a_dead_writers_lock_is_taken_over(tmp_path, capsys):
    run_dir = str(tmp_path)
    holder = subprocess.Popen([sys.executable, "-c", HOLD, run_dir], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(rundir.RunBusy, match=rf"being written by another process \(pid {holder.pid} on "):
            with rundir.writer_lock(run_dir):
                pass
    finally:
        holder.kill()  # SIGKILL: its writer.json stays behind, its OS lock does not
        holder.wait()
    assert json.loads((tmp_path / rundir.WRITER).read_text())["pid"] == holder.pid
    with rundir.writer_lock(run_dir):
        assert json.loads((tmp_path / rundir.WRITER).read_text())["pid"] == os.getpid()
    assert f"took over {run_dir} from pid {holder.pid}" in capsys.readouterr().out
    assert not (tmp_path / rundir.WRITER).exists()


def test_concurrent_atomic_writes_never_share_a_temporary_file(tmp_path):
    path, errors = str(tmp_path / "checkpoint.msgpack"), []

    def write(tag: bytes):
        try:
            for _ in range(50):
                rundir.atomic_write(path, tag * 100_000)
        except Exception as error:  # noqa: BLE001 (the test reports any failure of a writer)
            errors.append(error)

    threads = [threading.Thread(target=write, args=(tag,)) for tag in (b"a", b"b")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert open(path, "rb").read() in (b"a" * 100_000, b"b" * 100_000)
    assert os.listdir(tmp_path) == ["checkpoint.msgpack"]


# ----------------------------------------------------------------------------------------------
# Resume never silently starts over; every file error names the file


@pytest.fixture(scope="module")
def one_chunk_run(tmp_path_factory):
    """A run interrupted after its first chunk (a checkpoint, metrics of episode 4), copied per test."""
    root = tmp_path_factory.mktemp("runs")
    return train_run(TINY.replace(run_root=str(root)), max_chunks=1)


@pytest.fixture
def interrupted(one_chunk_run, tmp_path):
    import shutil

    copy = str(tmp_path / "run")
    shutil.copytree(one_chunk_run, copy)
    return copy


def test_resume_without_a_checkpoint_is_refused_and_restart_sets_the_old_files_aside(interrupted, capsys):
    os.remove(os.path.join(interrupted, rundir.CHECKPOINT))
    with pytest.raises(SystemExit) as error:
        main(["train", "--resume", interrupted])
    message = str(error.value)
    assert f"{interrupted} has training results (metrics.csv) but no checkpoint.msgpack" in message
    assert f"demaddpg train --resume {interrupted} --restart" in message
    assert rundir.read_metrics(interrupted)[-1]["episode"] == "4"  # nothing was lost or overwritten

    main(["train", "--resume", interrupted, "--restart", "--max-chunks", "1"])
    out = capsys.readouterr().out
    aside = os.path.join(interrupted, rundir.SET_ASIDE)
    (stamp,) = os.listdir(aside)
    assert f"its earlier files are in {os.path.join(aside, stamp)}" in out
    assert sorted(os.listdir(os.path.join(aside, stamp))) == ["metrics.csv", "tensorboard"]
    assert [r["episode"] for r in rundir.read_metrics(interrupted)] == ["4", "4"]  # trained again from episode 0
    assert os.path.isfile(os.path.join(interrupted, rundir.CHECKPOINT))


def test_a_truncated_checkpoint_is_refused_naming_it(interrupted):
    path = os.path.join(interrupted, rundir.CHECKPOINT)
    data = open(path, "rb").read()
    open(path, "wb").write(data[: len(data) // 2])
    with pytest.raises(SystemExit) as error:
        main(["train", "--resume", interrupted])
    assert_one_line_naming(error.value, path)
    assert "does not hold the training state of this run" in str(error.value)
    assert "--restart" in str(error.value)


@pytest.mark.parametrize("garbage", [b'{"algo": "de_maddpg", "seed', "\u00f0\u009f".encode("latin-1"), b"[1, 2]",
                                     b'{"actor_lr": -1}'])
def test_a_garbled_config_is_refused_naming_it(interrupted, garbage):
    path = os.path.join(interrupted, rundir.CONFIG)
    open(path, "wb").write(garbage)
    for command in (["train", "--resume", interrupted], ["evaluate", interrupted, "--episodes", "2"]):
        with pytest.raises(SystemExit) as error:
            main(command)
        assert_one_line_naming(error.value, path)


def test_truncated_parameters_are_refused_naming_the_file(interrupted, tmp_path):
    import shutil

    params = os.path.join(interrupted, rundir.PARAMS)
    open(params, "wb").write(open(os.path.join(interrupted, rundir.CHECKPOINT), "rb").read()[:100])
    with pytest.raises(SystemExit) as error:
        main(["evaluate", interrupted, "--episodes", "2"])
    assert_one_line_naming(error.value, params)
    assert "does not hold the final learners of every seed" in str(error.value)

    policy = str(tmp_path / "policy")
    os.makedirs(policy)
    shutil.copyfile(os.path.join(interrupted, rundir.CONFIG), os.path.join(policy, rundir.CONFIG))
    open(os.path.join(policy, rundir.POLICY), "w").write(json.dumps({"seed_indices": [0, 1]}))
    with pytest.raises(SystemExit) as error:  # an exported policy is never advised to resume
        main(["evaluate", policy, "--episodes", "2"])
    assert "actors.msgpack is missing" in str(error.value) and "--resume" not in str(error.value)
    open(os.path.join(policy, rundir.ACTORS), "wb").write(b"\x81\xa1")
    with pytest.raises(SystemExit) as error:
        main(["evaluate", policy, "--episodes", "2"])
    assert_one_line_naming(error.value, os.path.join(policy, rundir.ACTORS))


# ----------------------------------------------------------------------------------------------
# Own-env factories


def returns_dict():
    return {"possible_agents": ["a"]}


def returns_none():
    return None


def raises():
    raise RuntimeError("no licence for the simulator")


@pytest.mark.parametrize("factory, what", [
    ("returns_dict", "returned dict {'possible_agents': ['a']}, not a pettingzoo.ParallelEnv"),
    ("returns_none", "returned NoneType None, not a pettingzoo.ParallelEnv"),
    ("raises", "raised RuntimeError: no licence for the simulator"),
])
def test_a_factory_that_does_not_make_a_parallel_env_gets_one_clear_error(tmp_path, factory, what):
    with pytest.raises(SystemExit) as error:
        main(["train", "--env", f"test_input_errors:{factory}", "--preset", "smoke", "--run-root", str(tmp_path)])
    assert_one_line_naming(error.value, f"the env factory test_input_errors:{factory} {what}")
    assert os.listdir(tmp_path) == []


def test_the_current_directory_is_importable_for_env(tmp_path, monkeypatch):
    (tmp_path / "myenvs_here.py").write_text("def make():\n    return 'an env'\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    assert load_factory("myenvs_here:make")() == "an env"
    with pytest.raises(ValueError, match=rf"cannot import 'nowhere_module'.*current directory {tmp_path}"):
        load_factory("nowhere_module:make")


# ----------------------------------------------------------------------------------------------
# The CLI's help


def test_help_lists_every_preset_and_is_quiet_when_its_reader_leaves(capsys, monkeypatch):
    result = subprocess.run(f"{sys.executable} -m demaddpg.tools.cli train --help | head -n 1", shell=True,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and result.stdout.strip() and result.stderr == ""
    monkeypatch.setenv("COLUMNS", "400")
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    listed = next(line for line in capsys.readouterr().out.splitlines() if "Named preset" in line)
    for name in PRESETS:
        assert name in listed

def test_resume_and_sweep_units_take_the_writer_lock(interrupted):
    from demaddpg.training.loop import train_in

    holder = subprocess.Popen([sys.executable, "-c", HOLD, interrupted], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(SystemExit, match=rf"{interrupted} is being written by another process \(pid {holder.pid}"):
            main(["train", "--resume", interrupted])
        with pytest.raises(rundir.RunBusy):
            train_in(rundir.read_config(interrupted), interrupted)  # what a sweep unit runs
    finally:
        holder.kill()
        holder.wait()
    assert rundir.read_metrics(interrupted)[-1]["episode"] == "4"
