"""Typed configuration of a training run (SPEC §2 defaults) and its named presets.

Every field of `TrainConfig` is a command-line option of `demaddpg train` (tyro reads the
docstrings for the help text). `resolve(config)` fills the fields whose default depends on the
scenario and validates everything before any compilation happens.
"""

from __future__ import annotations

import ast
import dataclasses
import typing
import warnings
from dataclasses import dataclass, field
from typing import Annotated, Literal

import tyro

from demaddpg.algos import ALGORITHMS
from demaddpg.algos.options import AlgorithmOptions, DEMADDPGOptions
from demaddpg.envs import SCENARIOS
from demaddpg.validation import (ANY, COUNT, EVAL_EPISODES, NON_NEGATIVE, POSITIVE, SEED, UNIT, Rule, at_least,
                                 check_fields, each, half_open, one_of)

ALGOS = tuple(ALGORITHMS)
"""The algorithm family of SPEC §2; `td3`, `per` and `uvfa` are flags on top of these."""

PIE_EPISODES = 10_000
"""Pie-in-the-Face is trained for half the episodes of the other scenarios (paper §V)."""


@dataclass(frozen=True)
class RunOptions:
    """Which run: its preset, seeds, and where it is written."""

    preset: str = "default"
    """Named preset the other options start from (default, paper, smoke, protect); options given on the command line override it."""
    seed: int = 0
    """Run seed: every random draw of the run derives from it."""
    seeds: int = 1
    """Number of independent seeds trained at once (vmapped in one process)."""
    run_root: str = "runs"
    """Directory under which the run directory is created."""
    progress: bool = True
    """Show a progress bar."""
    checkpoint_every: int = 1
    """Chunks between two checkpoints of the complete training state (1: after every chunk); the last chunk, and the last of a --max-chunks stop, are always checkpointed. An interrupted run resumes from its last checkpoint and repeats the chunks after it bit-exactly, so larger values trade at most checkpoint_every − 1 chunks of rework for less time writing a buffer that grows with the budget."""


@dataclass(frozen=True)
class TaskOptions:
    """What is learned: a built-in scenario (or a mix of them) with environment overrides, or an own env."""

    scenario: str = "shopping_mall"
    """Scenario trained on (random_landmarks, shopping_mall, street, pie_in_the_face)."""
    scenarios: str = ""
    """Comma-separated scenarios for multi-scenario training (one drawn per episode); overrides --scenario when set."""
    env: str = ""
    """Train on an own environment instead: `jaxmarl:NAME` (JaxMARL's registered env, e.g. MPE_simple_spread_v3), or `package.module:factory`, a function returning a fresh env: a JaxMARL-style MultiAgentEnv (trained inside the jitted collector) or a PettingZoo ParallelEnv (stepped from Python)."""
    env_kwargs: dict[str, str] = field(default_factory=dict)
    """Own env (--env): keyword arguments of its factory, as NAME VALUE pairs (values parsed as Python literals, else kept as strings), e.g. --env-kwargs action_type Continuous."""
    env_reward: Literal["infos", "spread"] = "infos"
    """Own JAX env (--env): how r_g and r_l,i are read: infos (r_g: info['global_reward'] where reported, else the agents' mean reward; r_l,i: agent i's reward) or spread (MPE simple_spread: r_g its coverage term, r_l,i agent i's collision term)."""
    episode_steps: int | None = None
    """Own env (--env): its episode length limit (steps); default 25."""
    team: tuple[str, ...] = ()
    """Own JAX env (--env), a mixed game: the agents (names, or name prefixes such as agent) whose mean reward is r_g, DE-MADDPG's team: its global critic learns their reward and only their actors ascend it, while the others (the opponents) ascend their local critic alone; default: every agent."""
    num_guards: int | None = None
    """Environment override: number of bodyguards N (scenario default when unset)."""
    num_bystanders: int | None = None
    """Environment override: number of bystanders (scenario default when unset)."""
    occlusion: Literal["center", "body"] | None = None
    """Environment override: line-of-sight rule (scenario default when unset)."""
    alpha: float | None = None
    """Environment override: weight of the global reward in the entangled reward of the baselines."""
    env_overrides: dict[str, str] = field(default_factory=dict)
    """Any other environment field, as NAME VALUE pairs (values parsed as Python literals)."""
    action_repeat: int = 1
    """Action repeat: every policy decision is held for this many environment steps; a stored transition sums the rewards over them, gamma, global_n_step and learning_starts count decisions, train_every / global_interval / local_interval stay environment steps (rounded up to whole decisions), and metrics.csv's env_steps counts decisions (stored transitions). The paper: 1; built-in scenarios only."""
    action_space: Literal["force", "goal"] = "force"
    """What the policy's action means: force (the paper, SPEC §1.2) or goal, a place to stand relative to the VIP (±band_max per axis) that the greedy blocker's fixed steering controller turns into each step's force; built-in scenarios only."""

    @property
    def scenario_list(self) -> tuple[str, ...]:
        """The scenarios trained on: `scenarios` split on commas, else `(scenario,)`."""
        if self.scenarios:
            return tuple(s.strip() for s in self.scenarios.split(",") if s.strip())
        return (self.scenario,)

    def make_kwargs(self) -> dict:
        """Keyword overrides for `demaddpg.envs.make`."""
        kwargs = {k: _literal(v) for k, v in self.env_overrides.items()}
        for name in ("num_guards", "num_bystanders", "occlusion", "alpha"):
            value = getattr(self, name)
            if value is not None:
                kwargs[name] = value
        if self.action_repeat != 1:
            kwargs["action_repeat"] = self.action_repeat
        if self.action_space != "force":
            kwargs["action_space"] = self.action_space
        return kwargs


@dataclass(frozen=True)
class ReplayOptions:
    """The replay buffer, its minibatches, and prioritised replay's exponents."""

    buffer_size: int = 1_000_000
    """Replay capacity per seed (allocated as min(buffer_size, total transitions))."""
    batch_size: int = 2048
    """Minibatch size of every update."""
    learning_starts: int | None = None
    """Transitions (per seed) collected with uniform random actions before learning; default batch_size * max_steps (a tenth of the run when that would cover it all)."""
    per_alpha: float = 0.6
    """PER: priority exponent alpha (P(j) ∝ p_j^alpha)."""
    per_beta_start: float = 0.4
    """PER: initial importance-sampling exponent beta."""
    per_beta_episodes: int = 10_000
    """PER: episodes over which beta is annealed linearly to 1."""
    per_eps: float = 1e-6
    """PER: added to |TD error| so no transition has zero priority."""


@dataclass(frozen=True)
class ScheduleOptions:
    """The budget and when the updates happen (SPEC §2's reading of the paper's table, `training.schedule`)."""

    episodes: int | None = None
    """Training episodes per seed; default 20000 (10000 for pie_in_the_face)."""
    num_envs: int = 8
    """Parallel environments E per seed; update counts per phase scale with E."""
    kind: Annotated[Literal["per-episode", "interval"], tyro.conf.arg(name="schedule")] = "per-episode"
    """Reading of the paper's "steps per train Q_g 4 / Q_l 2": per-episode = update counts per train_every steps (SPEC §2); interval = one update every global_interval / local_interval env steps (MADDPG code lineage)."""
    train_every: int = 25
    """per-episode schedule: environment steps (of every parallel env) between two training phases."""
    global_updates: int = 4
    """per-episode schedule, de_maddpg: global-critic steps per training phase (times E)."""
    local_updates: int = 2
    """per-episode schedule, de_maddpg: local-critic + actor steps per training phase (times E)."""
    baseline_updates: int = 2
    """per-episode schedule, single-critic baselines: actor steps per training phase (times E); critic steps are this times the policy delay."""
    global_interval: int = 4
    """interval schedule, de_maddpg: environment steps between two global-critic steps (per env)."""
    local_interval: int = 2
    """interval schedule: environment steps between two actor steps (de_maddpg: local critics + actors; baselines: actor, after policy_delay critic steps) (per env)."""


@dataclass(frozen=True)
class ExplorationOptions:
    """How the behaviour policy departs from the learned one while collecting."""

    kind: Annotated[Literal["gaussian", "ou"], tyro.conf.arg(name="exploration")] = "gaussian"
    """Exploration noise: gaussian (N(0, σ) every step, the MADDPG lineage) or ou (Ornstein-Uhlenbeck, temporally correlated, as in DDPG's paper; reset at each episode)."""
    exploration_noise: float = 0.1
    """Standard deviation σ of the exploration noise's steps (actions are then clipped to [-1, 1])."""
    ou_theta: float = 0.15
    """Ornstein-Uhlenbeck noise: mean reversion θ per step."""
    guided_fraction: float = 0.0
    """Fraction of exploration segments (per env) whose actions come from the scripted greedy blocker plus the exploration noise instead of the policy, so the replay holds blocking transitions; the policy is still learned off-policy from the replay alone and evaluated on its own (the paper: 0; built-in scenarios only)."""


@dataclass(frozen=True)
class EvaluationOptions:
    """The deterministic evaluations during and after training."""

    eval_every: int = 400
    """Episodes between two periodic deterministic evaluations (one chunk of training each; rounded to whole training phases)."""
    eval_episodes: int = 100
    """Episodes per seed of each periodic evaluation."""
    final_eval_episodes: int = 1000
    """Episodes per seed of the final evaluation written to final_eval.json."""


@dataclass(frozen=True)
class TrainConfig:
    """One training run: an algorithm on a scenario (or a mix of scenarios), seeds vmapped, in option groups.

    Every field of every group is a flag of `demaddpg train` without its group's prefix (`--actor-lr`, not
    `--algorithm.actor-lr`; tyro reads the docstrings for the help text). From Python, `train_config(**options)`
    and `config.replace(**options)` take the same flat names (`OPTIONS` maps each to its group)."""

    run: RunOptions = RunOptions()
    """Run: preset, seeds, run directory."""
    task: TaskOptions = TaskOptions()
    """Task: scenario(s) and environment overrides, or an own environment."""
    algorithm: AlgorithmOptions = AlgorithmOptions()
    """Algorithm: the learner, its networks and optimisers."""
    de_maddpg: DEMADDPGOptions = DEMADDPGOptions()
    """DE-MADDPG's two critics (de_maddpg only)."""
    replay: ReplayOptions = ReplayOptions()
    """Replay buffer and prioritised replay."""
    schedule: ScheduleOptions = ScheduleOptions()
    """Budget and update schedule."""
    exploration: ExplorationOptions = ExplorationOptions()
    """Exploration while collecting."""
    evaluation: EvaluationOptions = EvaluationOptions()
    """Periodic and final evaluation."""

    @property
    def scenario_list(self) -> tuple[str, ...]:
        return self.task.scenario_list

    @property
    def algo_label(self) -> str:
        """Name with flags, as in the paper's tables: e.g. `de_maddpg+td3+per`."""
        return self.algorithm.label

    @property
    def variant_label(self) -> str:
        """`algo_label` with the variant options set off their defaults (DE-MADDPG's, and α where given):
        `de_maddpg+td3+per [global_n_step=5]`, as a report names the experiment."""
        default = TrainConfig().options()
        names = ("alpha", "discrete_target") + (group_options("de_maddpg") if self.algorithm.algo == "de_maddpg" else ())
        off = [f"{name}={self.option(name)}" for name in names if self.option(name) != default[name]]
        return self.algo_label + (f" [{', '.join(off)}]" if off else "")

    @property
    def scenario_label(self) -> str:
        if self.task.env:
            return self.task.env.rsplit(":", 1)[-1]
        return "+".join(self.scenario_list)

    def make_kwargs(self) -> dict:
        """Keyword overrides for `demaddpg.envs.make`."""
        return self.task.make_kwargs()

    def factory_kwargs(self) -> dict:
        """Keyword arguments of an own env's factory (`--env-kwargs`, values parsed as Python literals)."""
        return {k: _literal(v) for k, v in self.task.env_kwargs.items()}

    def option(self, name: str):
        """The value of the option `name` (a flat name, `OPTIONS`)."""
        group, attribute = OPTIONS[name]
        return getattr(getattr(self, group), attribute)

    def options(self) -> dict[str, object]:
        """Every option by its flat name, in group order (what `config.json` held before the groups)."""
        return {name: self.option(name) for name in OPTIONS}

    def replace(self, **options) -> TrainConfig:
        """A copy with the options given by their flat names changed (ValueError naming an unknown one)."""
        changes: dict[str, dict] = {}
        for name, value in options.items():
            if name not in OPTIONS:
                raise ValueError(f"unknown option {name!r}; valid options: {', '.join(OPTIONS)}")
            group, attribute = OPTIONS[name]
            changes.setdefault(group, {})[attribute] = value
        return dataclasses.replace(self, **{group: dataclasses.replace(getattr(self, group), **fields)
                                            for group, fields in changes.items()})


GROUPS: dict[str, type] = typing.get_type_hints(TrainConfig)
"""TrainConfig's option groups: name -> dataclass."""
RENAMED = {("schedule", "kind"): "schedule", ("exploration", "kind"): "exploration"}
"""Fields whose option is named after their group (`--schedule interval` sets `config.schedule.kind`)."""
OPTIONS: dict[str, tuple[str, str]] = {
    RENAMED.get((group, f.name), f.name): (group, f.name) for group, cls in GROUPS.items() for f in dataclasses.fields(cls)
}
"""Every option's flat name (its flag without `--`, dashes as underscores) -> (group, field)."""


def group_options(group: str) -> tuple[str, ...]:
    """The flat names of the options of one group (`group_options("de_maddpg")`)."""
    return tuple(name for name, (g, _) in OPTIONS.items() if g == group)


def train_config(**options) -> TrainConfig:
    """The TrainConfig with the options given by their flat names (`train_config(algo="maddpg", seeds=4)`)."""
    return TrainConfig().replace(**options)


def _literal(text):
    if not isinstance(text, str):
        return text
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


PRESETS: dict[str, TrainConfig] = {
    "default": TrainConfig(),
    "paper": train_config(preset="paper", seeds=8, final_eval_episodes=1000),
    "smoke": train_config(
        preset="smoke", episodes=64, num_envs=4, batch_size=64, hidden=(32, 32), eval_every=32,
        eval_episodes=8, final_eval_episodes=16, learning_starts=256,
    ),
    "protect": train_config(preset="protect", algo="de_maddpg", td3=True, per=True, global_n_step=5,
                            clip_local_targets=True),
}
"""Named presets: `paper` is SPEC §2's protocol (8 seeds); `smoke` a seconds-long check; `protect`
DE-MADDPG (TD3+PER) with n-step (n = 5) global targets and clipped local targets, the one
configuration measured to beat noop with a 95% CI clear of it (reference scene, the paper's
20 000 episodes, 8 seeds: `results/clip_local_targets/`); on Shopping Mall it ends at noop and on
random layouts below it (`results/protect/`), so the defaults stay the paper's reading."""


def _scenario_names(value: str) -> bool:
    return all(name.strip() in SCENARIOS for name in value.split(",") if name.strip())


OPTION_RULES: dict[str, Rule] = {
    "algo": one_of(ALGOS, "algorithms"), "td3": ANY, "per": ANY, "uvfa": ANY, "scenario": one_of(SCENARIOS, "scenarios"),
    "env": ANY, "episode_steps": COUNT, "env_kwargs": ANY, "env_reward": ANY, "team": ANY,
    "scenarios": Rule(f"comma-separated names of the valid scenarios: {', '.join(SCENARIOS)}", _scenario_names),
    "preset": one_of(PRESETS, "presets"), "seed": SEED, "seeds": COUNT, "episodes": COUNT, "num_envs": COUNT,
    "buffer_size": COUNT, "batch_size": COUNT, "gamma": UNIT, "tau": half_open(0, 1), "actor_lr": POSITIVE,
    "critic_lr": POSITIVE, "grad_clip": POSITIVE, "hidden": each(COUNT), "exploration": ANY,
    "exploration_noise": NON_NEGATIVE, "guided_fraction": UNIT, "action_repeat": COUNT, "action_space": ANY,
    "ou_theta": UNIT, "target_noise": NON_NEGATIVE, "target_noise_clip": NON_NEGATIVE, "discrete_target": ANY, "schedule": ANY,
    "train_every": COUNT, "global_updates": COUNT, "local_updates": COUNT, "baseline_updates": COUNT,
    "global_interval": COUNT, "local_interval": COUNT, "global_weight": NON_NEGATIVE, "critic_balance": ANY,
    "clip_local_targets": ANY, "global_critic": ANY, "global_heads": ANY, "actor_features": ANY, "global_n_step": COUNT, "local_constraint": ANY, "constraint_measure": ANY, "multiplier_lr": POSITIVE, "multiplier_init": NON_NEGATIVE,
    "policy_delay": COUNT, "per_alpha": NON_NEGATIVE, "per_beta_start": UNIT, "per_beta_episodes": COUNT,
    "per_eps": POSITIVE, "learning_starts": COUNT, "eval_every": COUNT, "eval_episodes": EVAL_EPISODES,
    "final_eval_episodes": EVAL_EPISODES, "num_guards": at_least(1), "num_bystanders": COUNT, "occlusion": ANY,
    "alpha": UNIT, "env_overrides": ANY, "run_root": Rule("a non-empty path", lambda v: bool(v.strip())),
    "progress": ANY, "checkpoint_every": COUNT,
}
"""What each option allows beyond its type (a Literal's type is its choices), by flat name: learning rates, the
gradient clip and PER's epsilon > 0; noise scales, weights and exponents >= 0; probabilities, γ, θ and β in
[0, 1]; τ in (0, 1]; counts >= 1. The environment overrides are checked by `ScenarioParams.validate` (the
scenario's own rules, e.g. num_guards <= 32), `env` where it is imported (or, from Python, only labels the env
function given), the bounds of one option by another in `resolve`."""
RECORDABLE_OPTIONS = ("final_eval_episodes", "checkpoint_every")
"""Options that change nothing a run computes before its final evaluation: an unfinished run may take new values
(`train --resume`, recorded in its config.json)."""
OPTION_TYPES = {"env_overrides": dict[str, object], "env_kwargs": dict[str, object]}
"""Annotations the check reads instead of the field's: overrides given from Python may hold values of any type."""


def check_config(config: TrainConfig) -> None:
    """ValueError naming the first option of `config` whose type or value `OPTION_RULES` does not allow."""
    if not isinstance(config, TrainConfig):
        raise ValueError(f"a TrainConfig is expected, got {type(config).__name__}")
    for group, cls in GROUPS.items():
        options = getattr(config, group)
        if not isinstance(options, cls):
            raise ValueError(f"config.{group} must be a {cls.__name__}, got {type(options).__name__}")
        flat = {attribute: RENAMED.get((group, attribute), attribute) for attribute in
                (f.name for f in dataclasses.fields(cls))}
        check_fields(options, {attribute: OPTION_RULES[name] for attribute, name in flat.items()},
                     label=flat.__getitem__, hints={a: OPTION_TYPES[n] for a, n in flat.items() if n in OPTION_TYPES})


def make_env(config: TrainConfig, scenario: str | None = None):
    """The JAX environment of `config` (or of another `scenario` with the same overrides)."""
    from demaddpg.envs import make, make_multi

    if config.task.env and scenario is None:
        from demaddpg.training.host_env import own_jax_env

        env = own_jax_env(config)
        if env is None:
            raise ValueError(f"{config.task.env} is a PettingZoo env, stepped from Python: it has no JAX env")
        return env
    kwargs = config.make_kwargs()
    if scenario is not None:
        return make(scenario, **kwargs)
    names = config.scenario_list
    return make(names[0], **kwargs) if len(names) == 1 else make_multi(list(names), **kwargs)


BUILT_IN_ONLY = ("scenarios", "num_guards", "num_bystanders", "occlusion", "alpha", "env_overrides", "uvfa",
                 "action_repeat", "action_space", "guided_fraction", "global_critic", "actor_features",
                 "clip_local_targets", "global_n_step", "global_heads")
"""Options that only mean something for the built-in scenarios (their layout, rewards, threat, greedy blocker)."""
JAX_ENV_OPTIONS = ("global_n_step",)
"""Of those, the ones an own JAX env takes too (the jitted collector computes n-step targets from any rewards)."""
ALGORITHM_GROUPS = {"de_maddpg": ("de_maddpg",)}
"""Option groups of one algorithm's own -> the algorithms they apply to: set to anything but their defaults,
they need one of those algorithms."""


def _flags(config: TrainConfig, names: list[str]) -> str:
    """The options `names` as given, e.g. "--global-critic los and --clip-local-targets applies"."""
    def flag(name: str) -> str:
        value = config.option(name)
        return f"--{name.replace('_', '-')}" + ("" if isinstance(value, bool) else f" {value}")

    return " and ".join(flag(name) for name in names) + (" applies" if len(names) == 1 else " apply")


def changed_options(config: TrainConfig, names=None) -> list[str]:
    """The options (of `names`, default all) whose value differs from the default TrainConfig's."""
    default = TrainConfig()
    return [name for name in (OPTIONS if names is None else names) if config.option(name) != default.option(name)]


DEFAULT_EPISODE_STEPS = 25


def variant_config(variant: str, **options) -> TrainConfig:
    """The TrainConfig of a variant label `algo[+td3][+per][+uvfa]` (the inverse of `algo_label`),
    other options from `options` (ValueError for an unknown flag)."""
    algo, *flags = variant.split("+")
    unknown = set(flags) - {"td3", "per", "uvfa"}
    if unknown:
        raise ValueError(f"unknown flag(s) {sorted(unknown)} in variant {variant!r}; valid flags: td3, per, uvfa")
    return train_config(algo=algo, **{f: True for f in flags}, **options)


def resolve(config: TrainConfig) -> TrainConfig:
    """Fill the defaults that depend on the scenario and check every option (ValueError, before compiling)."""
    check_config(config)
    algo = config.algorithm.algo
    for group, algorithms in ALGORITHM_GROUPS.items():
        changed = changed_options(config, group_options(group))
        if changed and algo not in algorithms:
            raise ValueError(f"{_flags(config, changed)} to {' and '.join(algorithms)} only (its global and local "
                             f"critics); {algo} has a single critic per agent")
    if config.de_maddpg.local_constraint is not None and config.de_maddpg.global_weight != 1.0:
        raise ValueError("--local-constraint adapts the critics' weight itself; it replaces --global-weight: give one")
    if config.de_maddpg.local_constraint is None and config.de_maddpg.constraint_measure != "exploring":
        raise ValueError("--constraint-measure says which episodes measure --local-constraint's local return: give "
                         "--local-constraint FLOOR with it")
    if config.de_maddpg.constraint_measure == "deterministic" and config.schedule.num_envs < 2:
        raise ValueError("--constraint-measure deterministic acts env 0 without exploration noise and the others "
                         "with it: it needs --num-envs >= 2")
    task = config.task
    changed = [name for name in changed_options(config, BUILT_IN_ONLY) if name not in JAX_ENV_OPTIONS]
    if task.env and config.de_maddpg.global_n_step > 1 and task.env.split(":")[0] != "jaxmarl":
        from demaddpg.training.host_env import own_jax_env

        if own_jax_env(config.replace(episode_steps=task.episode_steps or DEFAULT_EPISODE_STEPS)) is None:
            raise ValueError("--global-n-step applies to the built-in scenarios and to own JAX envs (the jitted "
                             f"collector computes the n-step targets), not to the PettingZoo env {task.env}")
    if changed and task.env:
        raise ValueError(f"{_flags(config, changed)} to the built-in scenarios only (their observation layout, "
                         "rewards and scripted policies), not to an own environment (--env)")
    if config.de_maddpg.global_heads == "threat" and task.action_repeat != 1:
        raise ValueError("--global-heads threat needs --action-repeat 1 (the blocked threat is read from the "
                         "step's info, which action repeat averages)")
    if config.exploration.guided_fraction > 0.0 and task.action_space != "force":
        raise ValueError("--guided-fraction needs --action-space force (the greedy blocker's actions are forces)")
    if not task.env and (task.env_kwargs or task.env_reward != "infos" or task.team):
        raise ValueError("--env-kwargs, --env-reward and --team apply to an own environment (--env) only")
    if task.team and task.env_reward != "infos":
        raise ValueError(f"--team reads r_g as the team's mean reward (--env-reward infos); --env-reward "
                         f"{task.env_reward} reads r_g its own way")
    if task.env:
        steps = DEFAULT_EPISODE_STEPS if task.episode_steps is None else task.episode_steps
        return resolve_budget(config.replace(episode_steps=steps), steps)
    if task.episode_steps is not None:
        raise ValueError("--episode-steps applies to an own environment (--env) only; the scenarios last max_steps")
    if not config.scenario_list:
        raise ValueError(f"no scenario given; valid scenarios: {', '.join(SCENARIOS)}")
    for name in ("num_guards", "num_bystanders", "occlusion", "alpha"):
        value = config.option(name)
        if value is not None and name in task.env_overrides and _literal(task.env_overrides[name]) != value:
            raise ValueError(f"--{name.replace('_', '-')} {value} and --env-overrides {name} "
                             f"{task.env_overrides[name]} disagree; give it once")
    env = make_env(config)  # validates the environment overrides
    if config.de_maddpg.global_critic != "mlp" or config.algorithm.actor_features != "none":
        from demaddpg.envs import observation_layout

        observation_layout(env)  # one threat reach for every scenario
    if config.schedule.episodes is None and config.scenario_list == ("pie_in_the_face",):
        config = config.replace(episodes=PIE_EPISODES)
    return resolve_budget(config, env.max_steps)


def resolve_budget(config: TrainConfig, max_steps: int) -> TrainConfig:
    """Fill the budget defaults and check the options for episodes of `max_steps` steps (ValueError)."""
    if max_steps < 1:
        raise ValueError(f"episodes must last at least one step, got {max_steps}")
    if config.de_maddpg.global_n_step > max_steps:
        raise ValueError(f"--global-n-step {config.de_maddpg.global_n_step} is longer than an episode "
                         f"({max_steps} decisions); give at most {max_steps}")
    episodes = 20_000 if config.schedule.episodes is None else config.schedule.episodes
    batch_size = config.replay.batch_size
    learning_starts = config.replay.learning_starts
    if learning_starts is None:
        learning_starts = batch_size * max_steps
        if learning_starts >= episodes * max_steps:
            # A short run would spend its whole budget acting at random: act at random for a tenth of it.
            learning_starts = max(batch_size, episodes * max_steps // 10)
            warnings.warn(f"the default learning_starts (batch_size * max_steps = {batch_size * max_steps}) "
                          f"covers the whole run of {episodes * max_steps} transitions; shortened to "
                          f"{learning_starts} (a tenth of the run, at least one batch)", stacklevel=2)
    config = config.replace(episodes=episodes, learning_starts=learning_starts)
    check_config(config)
    capacity = min(config.replay.buffer_size, episodes * max_steps)
    if capacity < batch_size:
        raise ValueError(f"replay capacity min(buffer_size, episodes * max_steps) = {capacity} "
                         f"is smaller than batch_size {batch_size}")
    if learning_starts < batch_size:
        raise ValueError(f"learning_starts ({learning_starts}) must be >= batch_size ({batch_size})")
    return config
