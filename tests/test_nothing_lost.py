"""Issue 34's data-loss cases: `export` never overwrites what is not its own earlier export, `train --resume`
never restarts a policy directory, and run files are as readable as the umask allows."""

import json
import os
import re
import stat

import pytest

from demaddpg.tools.cli import main
from demaddpg.training import rundir
from demaddpg.training.loop import train_run

from test_input_errors import TINY, assert_one_line_naming

pytestmark = pytest.mark.usefixtures("fast_compile")


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    return train_run(TINY.replace(run_root=str(root)))


def _snapshot(directory: str) -> dict[str, bytes]:
    return {name: open(os.path.join(directory, name), "rb").read() for name in sorted(os.listdir(directory))
            if os.path.isfile(os.path.join(directory, name))}


def test_export_onto_a_finished_run_is_refused_and_leaves_it_whole(finished_run, tmp_path):
    import shutil

    other = str(tmp_path / "other_run")
    shutil.copytree(finished_run, other)
    before = _snapshot(other)
    with pytest.raises(SystemExit) as error:
        main(["export", finished_run, other])
    assert_one_line_naming(error.value, other)
    assert "--force" in str(error.value) and "run directory" in str(error.value)
    assert _snapshot(other) == before
    main(["evaluate", other, "--episodes", "2"])  # still a whole run


def test_export_refuses_a_file_a_foreign_directory_and_the_run_itself(finished_run, tmp_path):
    a_file = tmp_path / "file"
    a_file.write_text("keep me")
    foreign = tmp_path / "notes"
    foreign.mkdir()
    (foreign / "todo.txt").write_text("keep me too")
    for out, words in ((str(a_file), "is a file"), (str(foreign), "not empty"), (finished_run, "run directory itself")):
        with pytest.raises(SystemExit, match=words):
            main(["export", finished_run, out])
    assert a_file.read_text() == "keep me" and (foreign / "todo.txt").read_text() == "keep me too"


def test_export_replaces_its_own_earlier_export_and_force_replaces_anything(finished_run, tmp_path):
    out = tmp_path / "policy"
    main(["export", finished_run, str(out), "--seed-indices", "1"])
    assert json.load(open(out / "policy.json"))["seed_indices"] == [1]
    main(["export", finished_run, str(out)])  # an earlier export of the same run: replaced whole
    assert json.load(open(out / "policy.json"))["seed_indices"] == [0, 1]
    assert "metrics.csv" in os.listdir(out)
    main(["export", finished_run, str(out), "--seed-indices", "0"])
    assert "metrics.csv" not in os.listdir(out)  # nothing of the earlier export is left behind

    foreign = tmp_path / "notes"
    foreign.mkdir()
    (foreign / "todo.txt").write_text("old")
    main(["export", finished_run, str(foreign), "--force"])
    assert "todo.txt" not in os.listdir(foreign) and "actors.msgpack" in os.listdir(foreign)
    assert not [n for n in os.listdir(tmp_path) if n.startswith(".")]  # no staging directory left


def test_resume_refuses_a_policy_directory_without_training_in_it(finished_run, tmp_path, capsys):
    for seeds in ("1", "0 1"):  # a partial export (no metrics) and a full one (metrics and final_eval copied)
        policy = tmp_path / f"policy{len(seeds)}"
        main(["export", finished_run, str(policy), "--seed-indices", *seeds.split()])
        before = _snapshot(str(policy))
        for extra in ([], ["--restart"]):
            with pytest.raises(SystemExit) as error:
                main(["train", "--resume", str(policy), *extra])
            assert_one_line_naming(error.value, str(policy))
            assert "policy directory" in str(error.value) and "demaddpg evaluate" in str(error.value)
        assert _snapshot(str(policy)) == before


def test_restart_of_a_finished_run_says_why_not(finished_run, tmp_path):
    import shutil

    run = str(tmp_path / "run")
    shutil.copytree(finished_run, run)
    before = _snapshot(run)
    with pytest.raises(SystemExit, match="finished .*--restart retrains interrupted runs only"):
        main(["train", "--resume", run, "--restart"])
    assert _snapshot(run) == before


def test_run_files_are_as_readable_as_the_umask_allows(tmp_path):
    old = os.umask(0o022)
    try:
        rundir.atomic_write(str(tmp_path / "a.json"), "{}")
        assert stat.S_IMODE(os.stat(tmp_path / "a.json").st_mode) == 0o644
        os.umask(0o077)
        rundir.atomic_write(str(tmp_path / "b.json"), "{}")
        assert stat.S_IMODE(os.stat(tmp_path / "b.json").st_mode) == 0o600
    finally:
        os.umask(old)


# ----------------------------------------------------------------------------------------------
# Every option's range: one line, no traceback, nothing half made (issue 34's cases, then the class)

@pytest.mark.parametrize("args, words", [
    (["--seed", str(2**64)], "seed must be in 0..4294967295"),
    (["--seed", str(2**32)], "larger seeds would replay smaller ones"),
    (["--algo", "de_maddpg", "--global-n-step", "1000"], "longer than an episode"),
    (["--preset", "protect", "--preset", "smoke"], "--preset given more than once"),
    (["--env-overrides", "num_guards", "4", "--num-guards", "3"], "disagree; give it once"),
    (["--episodes", "40", "--train-every", "100000", "--batch-size", "32", "--learning-starts", "32"],
     "less than half a training phase"),
    (["--final-eval-episodes", str(10**9)], "final_eval_episodes must be in 1..100000"),
])
def test_train_refuses_what_the_code_cannot_do_in_one_line(tmp_path, args, words):
    root = tmp_path / "runs"
    with pytest.raises(SystemExit) as error:
        main(["train", "--run-root", str(root), *args])
    assert words in str(error.value) and "\n" not in str(error.value)
    assert not root.exists()


@pytest.mark.parametrize("args, words", [
    (["--seed", "-1"], "--seed must be an integer in 0..4294967295"),
    (["--seed", str(2**32)], "--seed must be an integer in 0..4294967295"),
    (["--episodes", str(10**9)], "--episodes must be an integer in 1..100000"),
])
def test_evaluate_refuses_seeds_that_alias_and_counts_that_cannot_fit(finished_run, args, words):
    with pytest.raises(SystemExit, match=words):
        main(["evaluate", finished_run, *args])


def test_sweep_and_render_ranges(tmp_path, finished_run):
    for args, words in ((["--scenarios", "shopping_mall", "shopping_mall"], "more than once"),
                        (["--cpus-per-unit", "-1"], "finite number >= 0"), (["--gpus-per-unit", "-1"], "finite number >= 0"),
                        (["--first-seed", str(2**32)], "larger seeds would replay smaller ones"),
                        (["--out", finished_run], "is a run directory")):
        with pytest.raises(SystemExit, match=words):
            main(["sweep", "--preset", "smoke", "--out", str(tmp_path / "sweep"), *args])
    for args, words in ((["--fps", "0"], "fps must be an integer in 1..1000"), (["--size", "100000"], "size must be"),
                        (["--episodes", "100000"], "episodes must be an integer in 1..100")):
        with pytest.raises(SystemExit, match=words):
            main(["render", "--out", str(tmp_path / "a.gif"), *args])


def test_the_command_line_turns_os_errors_and_ctrl_c_into_one_line(tmp_path, monkeypatch, capsys):
    from demaddpg.training import loop

    with pytest.raises(SystemExit) as error:
        main(["train", "--run-root", "/proc/no_such_place", "--preset", "smoke"])
    assert str(error.value).startswith("error: ") and "/proc/no_such_place" in str(error.value)

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(loop, "_drive", full_disk)
    with pytest.raises(SystemExit, match="No space left on device"):
        main(["train", "--run-root", str(tmp_path / "full"), "--preset", "smoke"])
    assert not os.listdir(tmp_path / "full")  # no half-made run directory

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(loop, "_drive", interrupted)
    with pytest.raises(SystemExit) as error:
        main(["train", "--run-root", str(tmp_path / "ctrl_c"), "--preset", "smoke"])
    assert error.value.code == 130
    assert capsys.readouterr().err.strip().splitlines() == ["error: interrupted (nothing was checkpointed yet, so "
                                                             "nothing is left to resume)"]


@pytest.mark.parametrize("args, expected", [
    (["train", "--actor-lr", "x"], "error: Value error: Error parsing --actor-lr: could not convert string to float: 'x'"),
    (["train", "--algo", "foo"], "error: Invalid choice: invalid choice 'foo' for argument '--algo'. Expected one of "
                                 "('ddpg', 'maddpg', 'matd3', 'de_maddpg')."),
    (["sweep", "--status"], "error: Missing argument: Missing value for argument '--status'. Expected 1 values."),
    (["export", "a", "b", "c"], "error: Unrecognized options: c"),
    (["nope"], "error: Unrecognized options: nope; Available subcommands: train, evaluate, export,"),
])
def test_a_usage_error_is_one_line_with_exit_2_and_nothing_runs(args, expected, capsys, monkeypatch):
    from demaddpg.training import loop

    monkeypatch.setattr(loop, "train_run", lambda *a, **k: pytest.fail("a command ran after a usage error"))
    with pytest.raises(SystemExit) as error:
        main(args)
    assert error.value.code == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(expected), lines
    assert "--help`)" in lines[0] and "╭" not in lines[0] and not captured.out  # the box is gone, the hint kept


def test_help_and_a_commands_own_output_are_not_captured(capsys):
    with pytest.raises(SystemExit) as error:
        main(["train", "--help"])
    assert error.value.code == 0 and "--actor-lr" in capsys.readouterr().out
    main(["sweep", "--list"])
    assert "pareto" in capsys.readouterr().out


def test_a_run_being_trained_is_called_so_not_interrupted(finished_run, tmp_path):
    import shutil
    import subprocess
    import sys
    import textwrap

    run = str(tmp_path / "run")
    shutil.copytree(finished_run, run)
    os.remove(os.path.join(run, rundir.PARAMS))
    os.remove(os.path.join(run, rundir.ACTORS))
    os.remove(os.path.join(run, rundir.POLICY))
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import time
        from demaddpg.training import rundir
        with rundir.writer_lock({run!r}):
            print("holding", flush=True)
            time.sleep(60)
        """)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "holding"
        with pytest.raises(SystemExit) as error:
            main(["evaluate", run, "--episodes", "2"])
        assert f"being trained by pid {holder.pid}" in str(error.value) and "interrupted" not in str(error.value)
    finally:
        holder.kill()
        holder.wait()


# The class, not the case: random adversarial values drawn from each command's option table.
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

HUGE = [str(2**64), str(10**9), "1e999", "-1", "0", "nan", "x", ""]
TRAIN_TABLE = {
    "--seed": HUGE + ["3"], "--seeds": HUGE + ["2"], "--episodes": HUGE + ["64"], "--num-envs": HUGE + ["2"],
    "--batch-size": HUGE + ["16"], "--buffer-size": HUGE, "--gamma": HUGE + ["1.5", "0.9"], "--tau": HUGE + ["2"],
    "--actor-lr": HUGE, "--hidden": HUGE + ["8 8"], "--train-every": HUGE + ["100000"], "--global-n-step": HUGE + ["26"],
    "--eval-every": HUGE, "--eval-episodes": HUGE, "--final-eval-episodes": HUGE, "--learning-starts": HUGE,
    "--num-guards": HUGE + ["33", "2"], "--alpha": HUGE + ["2"], "--scenario": ["nowhere", "street"],
    "--algo": ["nope", "maddpg"], "--preset": ["nope", "protect"], "--env": ["nowhere", "no_such:make", "jaxmarl:Nope"],
    "--env-overrides": ["dt -1", "num_guards 99", "layout nowhere", "nope 3"],
}
PATHS = ["{tmp}/new", "{tmp}/a_file", "{run}", "/proc/no_such_place/x", "{tmp}/a_file/below"]


def _one_line_or_zero(args: list[str], capsys) -> bool:
    """Run the command line; True when it exited 0. A failure must be SystemExit with one `error:` line: its
    message, or on stderr for a usage error (exit 2: a value that does not parse as its option's type)."""
    try:
        main(args)
    except SystemExit as exit_:
        if exit_.code in (0, None):
            return True
        if exit_.code == 2:
            err = capsys.readouterr().err.strip().splitlines()
            assert len(err) == 1 and err[0].startswith("error: "), (args, err)
            return False
        message = str(exit_.code)
        assert message.startswith("error: ") or exit_.code == 130, (args, message)
        assert "Traceback" not in message and "Traceback" not in capsys.readouterr().err, args
        return False
    return True


def _fill(text: str, tmp, run) -> str:
    return text.format(tmp=tmp, run=run)


def _check_train(tmp_path_factory, monkeypatch, capsys, picks):
    from demaddpg.training import loop

    monkeypatch.setattr(loop, "_drive", lambda *a, **k: None)  # everything but the training itself
    root = tmp_path_factory.mktemp("root")
    args = ["train", "--preset", "smoke", "--run-root", str(root / "runs"), "--no-progress"]
    for flag, value in picks:
        args += [flag, *value.split()] if value else [flag]
    ok = _one_line_or_zero(args, capsys)
    made = os.listdir(root / "runs") if (root / "runs").is_dir() else []
    assert ok or not made, (args, made)  # a refused run leaves no directory behind


def _check_tools(finished_run, tmp_path_factory, capsys, command, value, path):
    tmp = tmp_path_factory.mktemp("tools")
    (tmp / "a_file").write_text("keep")
    path = _fill(path, tmp, finished_run)
    argv = {
        "evaluate": ["evaluate", finished_run, "--episodes", value, "--seed", value],
        "render": ["render", "--scenario", "shopping_mall", "--policy", "noop", "--episodes", value, "--fps", value,
                   "--size", value, "--out", path + ".gif"],
        "export": ["export", finished_run, path, "--seed-indices", value],
        "report": ["report", path, "--out", str(tmp / "report"), "--formats", "md"],
        "sweep": ["sweep", "--preset", "smoke", "--out", path, "--seeds", value, "--first-seed", value,
                  "--cpus-per-unit", value],
    }[command]
    before = _snapshot(finished_run)
    _one_line_or_zero(argv, capsys)
    after = _snapshot(finished_run)
    assert all(after.get(name) == data for name, data in before.items()), argv  # nothing of the run is changed
    assert all(name.startswith("eval__") for name in set(after) - set(before)), argv  # evaluate adds its file
    assert (tmp / "a_file").read_text() == "keep"


TRAIN_PICKS = st.lists(st.tuples(st.sampled_from(sorted(TRAIN_TABLE)), st.integers(0, 99)), min_size=1, max_size=3).map(
    lambda picks: [(flag, TRAIN_TABLE[flag][i % len(TRAIN_TABLE[flag])]) for flag, i in picks])
TOOL_CASES = st.tuples(st.sampled_from(["evaluate", "render", "export", "report", "sweep"]),
                       st.sampled_from(HUGE[:-1] + ["2"]), st.sampled_from(PATHS))
FAST = settings(max_examples=12, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
LONG = settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))


@FAST
@given(picks=TRAIN_PICKS)
def test_train_with_adversarial_options_exits_0_or_with_one_line(tmp_path_factory, monkeypatch, capsys, picks):
    _check_train(tmp_path_factory, monkeypatch, capsys, picks)


@FAST
@given(case=TOOL_CASES)
def test_the_other_commands_with_adversarial_values_exit_0_or_with_one_line(finished_run, tmp_path_factory, capsys, case):
    _check_tools(finished_run, tmp_path_factory, capsys, *case)


@pytest.mark.slow
@LONG
@given(picks=TRAIN_PICKS)
def test_train_with_many_adversarial_options(tmp_path_factory, monkeypatch, capsys, picks):
    _check_train(tmp_path_factory, monkeypatch, capsys, picks)


@pytest.mark.slow
@LONG
@given(case=TOOL_CASES)
def test_the_other_commands_with_many_adversarial_values(finished_run, tmp_path_factory, capsys, case):
    _check_tools(finished_run, tmp_path_factory, capsys, *case)


@pytest.mark.slow
def test_a_run_can_finish_with_fewer_final_evaluation_episodes_and_says_so(tmp_path, capsys):
    run = train_run(TINY.replace(run_root=str(tmp_path)), max_chunks=1)
    with pytest.raises(SystemExit, match="final_eval_episodes must be in 1..100000"):
        main(["train", "--resume", run, "--final-eval-episodes", str(10**9)])
    assert rundir.read_config(run).evaluation.final_eval_episodes == TINY.evaluation.final_eval_episodes
    main(["train", "--resume", run, "--final-eval-episodes", "2"])
    assert "now runs with final_eval_episodes 2 instead of" in capsys.readouterr().out
    assert rundir.read_config(run).evaluation.final_eval_episodes == 2
    assert json.load(open(os.path.join(run, rundir.FINAL_EVAL)))["episodes"] == 2


def test_a_config_json_missing_an_option_group_is_refused_naming_it(tmp_path):
    raw = json.loads(rundir.config_to_json(TINY))
    del raw["algorithm"]
    with pytest.raises(ValueError, match=r"its option groups \['algorithm'\] are missing"):
        rundir.config_from_dict(raw)


def test_report_leaves_out_a_run_outside_the_scenarios_rules_and_says_why(finished_run, tmp_path):
    import shutil

    from demaddpg.tools.report.config import ReportConfig
    from demaddpg.tools.report.runs import collect

    root = tmp_path / "runs"
    shutil.copytree(finished_run, root / "good")
    shutil.copytree(finished_run, root / "bad")
    raw = json.load(open(root / "bad" / rundir.CONFIG))
    raw["task"]["env_overrides"] = {"dt": "-1"}
    (root / "bad" / rundir.CONFIG).write_text(json.dumps(raw))
    groups, notes = collect(ReportConfig(runs=str(root), out=str(tmp_path / "out"), rliable=False))
    assert [os.path.basename(r.path) for g in groups for r in g.runs] == ["good"]
    assert any(n.startswith(f"skipped {root / 'bad'}: invalid") and "dt" in n for n in notes), notes


def test_the_python_api_names_the_argument_of_the_wrong_type(finished_run, tmp_path):
    from demaddpg.training import resume_run, train_config, train_run
    from demaddpg.training.evaluation import evaluate_run
    from demaddpg.training.policy import export_policy

    cases = [(lambda: train_run("runs"), "a TrainConfig is expected, got str"),
             (lambda: train_run(train_config(seeds="3")), "seeds must be an integer, got '3'"),
             (lambda: evaluate_run(123), "run_dir must be a path"),
             (lambda: evaluate_run(finished_run, episodes="5"), "--episodes must be an integer"),
             (lambda: resume_run(5), "run_dir must be a path"),
             (lambda: export_policy(finished_run, 3), "out_dir must be a path")]
    for call, words in cases:
        with pytest.raises(ValueError, match=re.escape(words)):
            call()
    assert not os.listdir(tmp_path)
