"""TrainConfig's option groups: flat names, the CLI's flags, config.json in both forms, and the groups' own checks."""

from __future__ import annotations

import json

import pytest
import tyro

from demaddpg.algos.common import AlgoSpec
from demaddpg.algos.options import AlgorithmOptions, DEMADDPGOptions
from demaddpg.tools.cli import TRAIN_OPTIONS, main
from demaddpg.training.config import GROUPS, OPTIONS, PRESETS, TrainConfig, group_options, resolve, train_config
from demaddpg.training.rundir import config_from_json, config_to_json

# One non-default value in every group, the renamed `kind` fields among them.
CHANGED = dict(seed=3, seeds=2, scenario="street", num_guards=3, algo="maddpg", td3=True, actor_lr=5e-4,
               hidden=(32, 16), buffer_size=5000, per_alpha=0.5, episodes=200, num_envs=2, schedule="interval",
               exploration="ou", ou_theta=0.3, eval_every=100, final_eval_episodes=10)


def test_every_option_has_one_flat_name_and_lives_in_one_group():
    # the 58 keys of a config.json written before the groups, global_heads, the own env's env_kwargs and
    # env_reward, the local constraint's four, checkpoint_every, an own env's team, and discrete_target
    assert len(OPTIONS) == 68 and OPTIONS["team"] == ("task", "team")
    assert OPTIONS["discrete_target"] == ("algorithm", "discrete_target")
    assert set(GROUPS) == {"run", "task", "algorithm", "de_maddpg", "replay", "schedule", "exploration", "evaluation"}
    assert OPTIONS["schedule"] == ("schedule", "kind") and OPTIONS["exploration"] == ("exploration", "kind")
    assert OPTIONS["actor_lr"] == ("algorithm", "actor_lr") and OPTIONS["global_n_step"] == ("de_maddpg", "global_n_step")
    assert set(group_options("de_maddpg")) == {"global_weight", "critic_balance", "clip_local_targets", "global_critic",
                                               "global_heads", "global_n_step", "local_constraint", "constraint_measure",
                                               "multiplier_lr", "multiplier_init"}


def test_flat_names_build_and_replace_the_grouped_config():
    config = train_config(**CHANGED)
    assert (config.run.seed, config.task.num_guards, config.algorithm.hidden, config.replay.per_alpha) == (3, 3, (32, 16), 0.5)
    assert (config.schedule.kind, config.exploration.kind, config.evaluation.eval_every) == ("interval", "ou", 100)
    assert config.options() == {**TrainConfig().options(), **CHANGED}
    assert config.replace(seed=4).run.seed == 4 and config.replace(seed=4).replace(seed=3) == config
    assert TrainConfig().algorithm == AlgorithmOptions() and TrainConfig().de_maddpg == DEMADDPGOptions()
    with pytest.raises(ValueError, match="unknown option 'actor_rate'; valid options: preset, seed"):
        TrainConfig().replace(actor_rate=1e-3)


def test_config_json_round_trips_grouped_and_older_flat_files_still_load():
    config = train_config(**CHANGED, env_overrides={"layout": "reference"})
    grouped = json.loads(config_to_json(config))
    assert set(grouped) == set(GROUPS) and grouped["schedule"]["kind"] == "interval"
    assert grouped["algorithm"]["actor_lr"] == 5e-4 and grouped["task"]["env_overrides"] == {"layout": "reference"}
    assert config_from_json(config_to_json(config)) == config
    # A run directory written before the groups: one flat object, `schedule` and `exploration` as strings.
    flat = {**config.options(), "hidden": [32, 16]}
    assert config_from_json(json.dumps(flat)) == config
    older = {"algo": "de_maddpg", "td3": True, "schedule": "interval", "exploration": "ou", "episodes": 400}
    loaded = config_from_json(json.dumps(older))
    assert (loaded.algorithm.td3, loaded.schedule.kind, loaded.exploration.kind, loaded.schedule.episodes) == \
        (True, "interval", "ou", 400)
    assert loaded.replay == TrainConfig().replay  # what the file does not name reads back as its default


@pytest.mark.parametrize("raw, message", [
    ({"run": {"seed": 1}, "retired": {}}, r"option groups this version does not know: \['retired'\]"),
    ({"run": {"seed": 1, "colour": "red"}}, r"group 'run' has options this version does not know: \['colour'\]"),
    ({"run": {"seed": 1}, "task": "street"}, r"option groups \['task'\] are not JSON objects"),
    ({"run": {"seed": 1}}, r"option groups \['task', .*\] are missing"),
    ({**{group: {} for group in GROUPS}, "run": {"seed": -1}}, r"seed must be in 0\.\.4294967295 .*, got -1"),
    ({"algo": "maddpg", "colour": "red"}, r"options this version does not know: \['colour'\]"),
])
def test_a_config_json_that_does_not_fit_the_groups_is_refused_naming_what(raw, message):
    with pytest.raises(ValueError, match=message):
        config_from_json(json.dumps(raw))


def test_the_cli_keeps_every_flat_flag_and_fills_the_groups():
    args = ["--algo", "de_maddpg", "--actor-lr", "0.002", "--global-critic", "los", "--schedule", "interval",
            "--exploration", "ou", "--seeds", "3", "--hidden", "16", "16", "--num-guards", "2", "--eval-every", "50"]
    config = tyro.cli(TRAIN_OPTIONS, args=args, default=PRESETS["default"])
    assert config == train_config(algo="de_maddpg", actor_lr=0.002, global_critic="los", schedule="interval",
                                  exploration="ou", seeds=3, hidden=(16, 16), num_guards=2, eval_every=50)
    smoke = tyro.cli(TRAIN_OPTIONS, args=["--seed", "7"], default=PRESETS["smoke"])
    assert smoke == PRESETS["smoke"].replace(seed=7)
    with pytest.raises(SystemExit):
        tyro.cli(TRAIN_OPTIONS, args=["--algorithm.actor-lr", "0.002"], default=PRESETS["default"])


@pytest.mark.parametrize("flags, shown", [
    (["--global-weight", "2"], "--global-weight 2.0 applies to de_maddpg only"),
    (["--clip-local-targets", "--global-n-step", "3"], "--clip-local-targets and --global-n-step 3 apply to de_maddpg only"),
])
def test_the_de_maddpg_group_cannot_be_set_for_another_algorithm(flags, shown, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["train", "--algo", "maddpg", *flags])
    assert shown in str(exit_.value)
    with pytest.raises(ValueError, match="to de_maddpg only"):
        resolve(train_config(algo="ddpg", critic_balance="grad-norm"))


def test_the_algorithm_spec_holds_the_config_groups_as_they_are():
    from demaddpg.training.schedule import algo_spec, make_plan

    config = resolve(train_config(algo="de_maddpg", td3=True, global_weight=2.0, gamma=0.9, episodes=400,
                                  learning_starts=2048))
    spec = algo_spec(config, make_plan(config, 25), 4, 30, 2, 4)
    assert spec.algorithm is config.algorithm and spec.de_maddpg is config.de_maddpg
    assert spec.twin and spec.batch_size == config.replay.batch_size and spec.local_target_range is None
    assert spec.replace(gamma=0.5, global_weight=1.0, critic_steps=3).algorithm.gamma == 0.5
    with pytest.raises(ValueError, match="AlgoSpec has no option 'gama'"):
        spec.replace(gama=0.5)
    assert isinstance(hash(spec), int)  # static for jit
    assert AlgoSpec(AlgorithmOptions(algo="matd3"), 2, 3, 2, 0, 1, 1).twin  # MATD3 is twin without --td3


def test_a_sweep_plan_reads_a_unit_no_trainer_accepts_unchecked():
    bad = json.dumps({"algo": "maddpg", "schedule": "hourly"})
    with pytest.raises(ValueError, match="schedule must be one of per-episode, interval, got 'hourly'"):
        config_from_json(bad)
    assert config_from_json(bad, check=False).schedule.kind == "hourly"  # `sweep --status` shows it as failed


def test_the_variant_label_names_the_variant_options_off_their_defaults():
    """What `evaluate` and `ablate` print above their tables: the algorithm's label, then DE-MADDPG's options
    and α where set off their defaults (the learning rates of a protocol are not the variant's)."""
    from demaddpg.training.evaluation import format_result

    assert train_config(algo="de_maddpg", td3=True, per=True, actor_lr=0.01).variant_label == "de_maddpg+td3+per"
    protect = train_config(algo="de_maddpg", td3=True, per=True, global_n_step=5, clip_local_targets=True)
    assert protect.variant_label == "de_maddpg+td3+per [clip_local_targets=True, global_n_step=5]"
    assert train_config(algo="maddpg", td3=False, per=False, alpha=0.9).variant_label == "maddpg [alpha=0.9]"
    stats = {"mean": -1.0, "ci95": 0.5, "per_seed": [-1.5, -0.5]}
    result = {"run_dir": "r", "algo": protect.algo_label, "variant": protect.variant_label, "trained_on": "street",
              "scenario": "street", "episodes": 4, "seeds": 2,
              "policies": {"learned": {"global_return": stats, "local_return": stats}}}
    assert format_result(result).splitlines()[0].startswith(protect.variant_label + " trained on street")
