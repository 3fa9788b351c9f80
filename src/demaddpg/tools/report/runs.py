"""Reading run directories and pooling them into experiments (`Group`): what every table, figure and
section of the report is computed from."""

from __future__ import annotations

import glob
import json
import os
import re
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from demaddpg.tools.report.config import ReportConfig
from demaddpg.training import rundir
from demaddpg.training.config import DEFAULT_EPISODE_STEPS, TrainConfig
from demaddpg.training.schedule import SCHEDULE_FIELDS, schedule_fields_read

SEED_FIELDS = ("seed", "seeds", "run_root", "progress", "preset")
"""Config fields that do not change the experiment: runs differing only in these are pooled."""
VARIANT_FIELDS = ("algo", "td3", "per", "uvfa")
"""Config fields named by the row label (`TrainConfig.algo_label`)."""
ENV_FIELDS = ("num_guards", "num_bystanders", "occlusion", "env_overrides")
"""Environment overrides: they change the task, so they name the column. `alpha` is not one: it weighs
only the entangled reward r = α r_g + (1 − α) r_l that MADDPG and DDPG learn, while every run is
evaluated on r_g and r_l apart, so runs at any α play the same task (and pair on the same episodes);
a set α names the row, as a training option does."""
OWN_ENV_FIELDS = ("env", "env_kwargs", "env_reward", "episode_steps", "team")
"""An own env's task: its name is the column's (`scenario_label`), and its kwargs, reward reading (off `infos`), team
(`--team`: whose reward r_g is) and episode length (off DEFAULT_EPISODE_STEPS) name the column too, so that runs on, say, simple_spread with continuous
and with discrete actions are two tasks, never paired on the noop returns they share."""
BUDGET_FIELDS = ("episodes", "learning_starts", "eval_every", "eval_episodes", "final_eval_episodes")
"""Config fields of the budget and the evaluation, not of the algorithm: a label names them only where they
tell two experiments of one cell apart."""
PROTOCOL_FIELDS = ("hidden", "gamma", "tau", "actor_lr", "critic_lr", "grad_clip", "buffer_size", "batch_size",
                   "num_envs") + SCHEDULE_FIELDS
"""Config fields of the optimisation protocol (networks, learning rates, batches, the update schedule): one that every
experiment of a report sets alike off its default is stated once above the tables (`shared_protocol`), not on each
label; algorithm options (`per`, `global_n_step`, `clip_local_targets`, ...) are named on every label that sets them."""
EVAL_FILE = re.compile(r"eval__(?P<scenario>.+)__(?P<episodes>\d+)(?P<baselines>__baselines)?\.json")


@dataclass
class Run:
    """One run directory."""

    path: str
    config: TrainConfig
    final: dict | None
    """final_eval.json; None while the run is unfinished."""
    per_scenario: dict[str, dict] = field(default_factory=dict)
    """scenario -> `policies.learned` of its eval__<scenario>__<episodes>*.json with the most episodes."""
    baselines: dict[str, dict] = field(default_factory=dict)
    """scenario -> `policies` (learned, noop, greedy, ...) of its eval__<scenario>__<episodes>__baselines.json
    with the most episodes: every policy played the same evaluation episodes."""

    @property
    def multi(self) -> bool:
        return not self.config.task.env and len(self.config.scenario_list) > 1


def find_run_dirs(root: str) -> list[str]:
    """Every directory under `root` (itself included) holding config.json and metrics.csv, sorted.

    Symbolic links to directories are followed, so a pool of links to runs kept elsewhere reports
    like a pool of copies; a directory reached twice (a link cycle, or two links to one run) counts once.
    """
    if not os.path.isdir(root):
        raise ValueError(f"{root!r} is not a directory: give the folder holding the run directories "
                         "(e.g. runs/, or a sweep's output)")
    found, seen = [], set()
    for path, dirnames, filenames in os.walk(root, followlinks=True):
        real = os.path.realpath(path)
        if real in seen:
            dirnames[:] = []
            continue
        seen.add(real)
        dirnames.sort()
        if rundir.CONFIG in filenames and "metrics.csv" in filenames:
            found.append(path)
            dirnames[:] = []  # a run directory holds no runs (only tensorboard/)
    return found


def scenario_evals(path: str, baselines_only: bool = False) -> dict[str, dict]:
    """scenario -> `policies` of the evaluation file with the most episodes (`baselines_only`: among
    the `__baselines` files, whose learned and scripted policies played the same episodes)."""
    best: dict[str, tuple[int, dict]] = {}
    for file in sorted(glob.glob(os.path.join(path, "eval__*.json"))):
        match = EVAL_FILE.fullmatch(os.path.basename(file))
        if not match or (baselines_only and not match["baselines"]):
            continue
        episodes = int(match["episodes"])
        if match["scenario"] not in best or episodes > best[match["scenario"]][0]:
            best[match["scenario"]] = (episodes, rundir.read_run_file(
                file, lambda data: json.loads(data)["policies"], "an evaluation of `demaddpg evaluate` (JSON)"))
    return {scenario: policies for scenario, (_, policies) in best.items()}


def learned_evals(path: str) -> dict[str, dict]:
    """scenario -> the learned policy's stats in the evaluation file with the most episodes."""
    return {scenario: policies["learned"] for scenario, policies in scenario_evals(path).items()}


def load_run(path: str) -> Run:
    """The run directory at `path` (ValueError if its config.json cannot be read)."""
    final = None
    if rundir.is_finished(path):
        final = rundir.read_run_file(os.path.join(path, rundir.FINAL_EVAL), json.loads,
                                     "the run's final evaluation (JSON)")
    config = rundir.read_config(path)
    if not config.task.env:
        from demaddpg.training.config import make_env

        try:
            make_env(config)  # the scenario's own rules (e.g. dt > 0), which `evaluate` applies too
        except ValueError as error:
            raise ValueError(f"invalid: its options break the scenario's rules ({error})") from None
    return Run(path, config, final, learned_evals(path), scenario_evals(path, baselines_only=True))


def comparable(config: TrainConfig) -> dict:
    """The config without the fields that do not change the experiment: SEED_FIELDS, the schedule's fields that
    its kind and algorithm do not read (`schedule_fields_read`), and for multi-scenario runs `scenario`, which
    `scenarios` overrides."""
    raw = config.options()
    read = schedule_fields_read(config)
    for name in SEED_FIELDS + tuple(f for f in SCHEDULE_FIELDS if f not in read):
        raw.pop(name)
    if config.task.scenarios:
        raw.pop("scenario")
    return raw


def env_options(config: TrainConfig) -> list[str]:
    """`name=value` of every environment override that is set, and of an own env's task options (OWN_ENV_FIELDS)."""
    options = [f"{name}={config.option(name)}" for name in ENV_FIELDS[:-1] if config.option(name) is not None]
    options += [f"{k}={v}" for k, v in sorted(config.task.env_overrides.items())]
    if config.task.env:
        options += [f"{k}={v}" for k, v in sorted(config.task.env_kwargs.items())]
        if config.task.env_reward != "infos":
            options.append(f"env_reward={config.task.env_reward}")
        if config.task.episode_steps not in (None, DEFAULT_EPISODE_STEPS):
            options.append(f"episode_steps={config.task.episode_steps}")
        if config.task.team:
            options.append(f"team={'+'.join(config.task.team)}")
    return options


def task_label(config: TrainConfig, scenario: str | None = None) -> str:
    """Column name: `scenario` (default: what the run trained on) with its environment options."""
    options = env_options(config)
    base = scenario if scenario is not None else config.scenario_label
    return f"{base} [{', '.join(options)}]" if options else base


@dataclass
class Group:
    """Runs of one experiment (configs equal up to SEED_FIELDS); their seeds are pooled."""

    runs: list[Run]
    named: tuple[tuple[str, str], ...] = ()
    """(option, shown value) of the options that tell this group apart from others sharing its cells."""
    shared: tuple[str, ...] = ()
    """Names of `named` protocol options that every group of the report sets alike (`shared_protocol`): stated once
    above the report's tables, left out of `label`."""

    @property
    def options(self) -> str:
        """`name=value, ...` of `named` ('' when none)."""
        return self.options_without()

    def options_without(self, *names: str) -> str:
        """`named` as `name=value, ...`, leaving out `names`."""
        return ", ".join(f"{name}={value}" for name, value in self.named if name not in names)

    @property
    def config(self) -> TrainConfig:
        return self.runs[0].config

    @property
    def multi(self) -> bool:
        return self.runs[0].multi

    @property
    def variant(self) -> str:
        return self.config.algo_label

    @property
    def label(self) -> str:
        """The row's name: the variant with `named`, less the report's shared protocol options."""
        options = self.options_without(*self.shared)
        return f"{self.variant} [{options}]" if options else self.variant

    @property
    def task(self) -> str:
        """The task trained on (a multi-scenario run: the scenarios joined with +)."""
        return task_label(self.config)

    @property
    def evaluated_scenarios(self) -> tuple[str, ...]:
        """The scenarios its baselines files are named by: each one trained on (a multi-scenario run), else its own."""
        return self.config.scenario_list if self.multi else (self.config.scenario_label,)

    def final_scores(self, metric: str) -> np.ndarray:
        """[S] per-seed final evaluation of `metric`, every run's seeds in turn (NaN for a missing value)."""
        return as_floats([v for run in self.runs for v in run.final[metric]["per_seed"]])

    def scenario_scores(self, metric: str, scenario: str) -> np.ndarray:
        """[S'] per-seed evaluation on `scenario` of the runs that have one (multi-scenario groups)."""
        return as_floats([v for run in self.runs if scenario in run.per_scenario
                        for v in run.per_scenario[scenario][metric]["per_seed"]])

    def train_minutes(self) -> np.ndarray:
        """[R] wall-clock training time of each run directory, minutes (all its seeds at once)."""
        return np.array([run.final["wall_time"] / 60.0 for run in self.runs])


def as_floats(values) -> np.ndarray:
    """float64 array of JSON values, None as NaN."""
    return np.array([np.nan if v is None else float(v) for v in values], dtype=np.float64)


def group_runs(runs: list[Run]) -> list[Group]:
    """Pool runs whose configs agree up to SEED_FIELDS, then name each group's distinguishing options."""
    by_key: dict[str, list[Run]] = {}
    for run in runs:
        by_key.setdefault(json.dumps(comparable(run.config), sort_keys=True, default=str), []).append(run)
    groups = [Group(members) for members in by_key.values()]
    for multi in (False, True):
        label_options([g for g in groups if g.multi == multi])
    shared = tuple(name for name, _ in shared_protocol(groups))
    for g in groups:
        g.shared = shared
    return groups


def shared_protocol(groups: list[Group]) -> list[tuple[str, str]]:
    """(option, shown value) of the PROTOCOL_FIELDS named alike on every group whose config reads the field (a
    schedule field is read by some algorithms only, `schedule_fields_read`); none for fewer than two groups, whose
    labels then say what was run on their own."""
    if len(groups) < 2:
        return []
    read = [(set(comparable(g.config)), dict(g.named)) for g in groups]
    shared = []
    for name in PROTOCOL_FIELDS:
        values = {named.get(name) for fields, named in read if name in fields}
        if len(values) == 1 and None not in values:
            shared.append((name, values.pop()))
    return sorted(shared)


def label_options(groups: list[Group]) -> None:
    """Set `options` of groups: the algorithm's options off TrainConfig's defaults, and the fields that tell
    apart groups that would share a row and a column otherwise.

    Every option outside the budget (BUDGET_FIELDS) and the task that some group sets off its default is named on
    each group that sets it, so a label says what was run (`protect`'s settings are named even where
    every run of the pool has them, and a plain label is the paper's configuration). Groups of one
    variant training on one task (single-scenario) or with one environment (multi-scenario) form a
    bucket; a budget field that varies inside some bucket is named too, where it is off its default.
    """
    default = TrainConfig().options()
    buckets: dict[tuple, list[dict]] = defaultdict(list)
    for g in groups:
        column = tuple(env_options(g.config)) if g.multi else g.task
        buckets[(g.variant, column)].append(_option_fields(g.config))
    fields = [_option_fields(g.config) for g in groups]
    varying = sorted({name for bucket in buckets.values() if len(bucket) > 1 for name in bucket[0]
                      if len({repr(d.get(name)) for d in bucket}) > 1}
                     | {name for d in fields for name in d
                        if name not in BUDGET_FIELDS + ("scenarios",) and d[name] != default[name]})
    for g in groups:
        values = _option_fields(g.config)
        g.named = tuple((name, _show(values[name])) for name in varying
                        if name in values and values[name] != default[name])


def _option_fields(config: TrainConfig) -> dict:
    raw = comparable(config)
    for name in VARIANT_FIELDS + ENV_FIELDS + OWN_ENV_FIELDS + ("scenario",):
        raw.pop(name, None)
    return raw


def _show(value) -> str:
    if isinstance(value, (list, tuple)):
        return "(" + ", ".join(map(str, value)) + ")"
    return str(value)


def evaluate_missing(runs: list[Run]) -> None:
    """Evaluate finished multi-scenario runs on their scenarios that have no evaluation file yet."""
    from demaddpg.training.evaluation import evaluate_run

    for run in runs:
        if run.multi and run.final is not None:
            for scenario in run.config.scenario_list:
                if scenario not in run.per_scenario:
                    print(f"evaluating {run.path} on {scenario} ({run.config.evaluation.final_eval_episodes} episodes)", flush=True)
                    evaluate_run(run.path, episodes=run.config.evaluation.final_eval_episodes, scenario=scenario)
            run.per_scenario = learned_evals(run.path)


def collect(config: ReportConfig) -> tuple[list[Group], list[str]]:
    """Groups of the finished runs under config.runs, and notes on what was left out (ValueError if nothing is left)."""
    paths = find_run_dirs(config.runs)
    if not paths:
        raise ValueError(f"no run directories under {config.runs!r} (a run directory holds config.json and "
                         "metrics.csv; `demaddpg train` and `demaddpg sweep` write them)")
    runs, notes = [], []
    for path in paths:
        try:
            runs.append(load_run(path))
        except ValueError as error:
            notes.append(f"skipped {path}: {error}")
    if config.evaluate_multi:
        evaluate_missing(runs)
    unfinished = [r.path for r in runs if r.final is None]
    if unfinished:
        notes.append("unfinished (no final_eval.json; finish with `demaddpg train --resume RUN`): " + ", ".join(unfinished))
    finished = [r for r in runs if r.final is not None]
    if not finished:
        raise ValueError(f"none of the {len(paths)} run directories under {config.runs!r} is finished "
                         f"(final_eval.json): {'; '.join(notes)}")
    return group_runs(finished), notes


__all__ = ["BUDGET_FIELDS", "ENV_FIELDS", "EVAL_FILE", "Group", "PROTOCOL_FIELDS", "Run", "SEED_FIELDS", "VARIANT_FIELDS", "as_floats", "collect",
           "comparable", "env_options", "evaluate_missing", "find_run_dirs", "group_runs", "label_options",
           "learned_evals", "load_run", "scenario_evals", "shared_protocol", "task_label"]
