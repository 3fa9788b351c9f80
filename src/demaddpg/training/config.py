"""Typed configuration of a training run (SPEC §2 defaults) and its named presets.

Every field of `TrainConfig` is a command-line option of `demaddpg train` (tyro reads the
docstrings for the help text). `resolve(config)` fills the fields whose default depends on the
scenario and validates everything before any compilation happens.
"""

from __future__ import annotations

import ast
import warnings
import dataclasses
from dataclasses import dataclass, field
from typing import Literal

from demaddpg.algos import ALGORITHMS
from demaddpg.envs import SCENARIOS
from demaddpg.validation import (ANY, COUNT, NON_NEGATIVE, POSITIVE, UNIT, Rule, at_least, check_fields, each,
                                 half_open, one_of)

ALGOS = tuple(ALGORITHMS)
"""The algorithm family of SPEC §2; `td3`, `per` and `uvfa` are flags on top of these."""

PIE_EPISODES = 10_000
"""Pie-in-the-Face is trained for half the episodes of the other scenarios (paper §V)."""


@dataclass(frozen=True)
class TrainConfig:
    """One training run: an algorithm on a scenario (or a mix of scenarios), seeds vmapped."""

    algo: Literal["ddpg", "maddpg", "matd3", "de_maddpg"] = "de_maddpg"
    """Algorithm: ddpg (independent), maddpg (centralised critics), matd3 (maddpg + twin critics, smoothing, delayed actor), de_maddpg (global + local critics)."""
    td3: bool = False
    """TD3 variant: twin critics with the minimum target, target-policy smoothing (for de_maddpg: of the global critic)."""
    per: bool = False
    """Prioritised experience replay for the global critic (for single-critic baselines: for their critics)."""
    uvfa: bool = False
    """Every critic also reads the one-hot scenario goal vector (MAUPG = maddpg+uvfa, DE-MAUPG = de_maddpg+uvfa)."""
    scenario: str = "shopping_mall"
    """Scenario trained on (random_landmarks, shopping_mall, street, pie_in_the_face)."""
    env: str = ""
    """Train on an own PettingZoo ParallelEnv instead: `package.module:factory`, a function of no arguments returning a fresh env."""
    episode_steps: int | None = None
    """Own env (--env): its episode length limit (steps); default 25."""
    scenarios: str = ""
    """Comma-separated scenarios for multi-scenario training (one drawn per episode); overrides --scenario when set."""
    preset: str = "default"
    """Named preset the other options start from (default, paper, smoke, protect); options given on the command line override it."""
    seed: int = 0
    """Run seed: every random draw of the run derives from it."""
    seeds: int = 1
    """Number of independent seeds trained at once (vmapped in one process)."""
    episodes: int | None = None
    """Training episodes per seed; default 20000 (10000 for pie_in_the_face)."""
    num_envs: int = 8
    """Parallel environments E per seed; update counts per phase scale with E."""
    buffer_size: int = 1_000_000
    """Replay capacity per seed (allocated as min(buffer_size, total transitions))."""
    batch_size: int = 2048
    """Minibatch size of every update."""
    gamma: float = 0.95
    """Discount factor."""
    tau: float = 0.01
    """Polyak rate of the target networks: target <- tau * online + (1 - tau) * target."""
    actor_lr: float = 1e-3
    """Adam learning rate of the actors."""
    critic_lr: float = 1e-3
    """Adam learning rate of every critic."""
    grad_clip: float = 0.5
    """Gradient-norm clip, per network (each agent's actor and each critic separately)."""
    hidden: tuple[int, ...] = (64, 64)
    """Hidden layer widths of every actor and critic (ReLU)."""
    exploration: Literal["gaussian", "ou"] = "gaussian"
    """Exploration noise: gaussian (N(0, σ) every step, the MADDPG lineage) or ou (Ornstein-Uhlenbeck, temporally correlated, as in DDPG's paper; reset at each episode)."""
    exploration_noise: float = 0.1
    """Standard deviation σ of the exploration noise's steps (actions are then clipped to [-1, 1])."""
    guided_fraction: float = 0.0
    """Fraction of exploration segments (per env) whose actions come from the scripted greedy blocker plus the exploration noise instead of the policy, so the replay holds blocking transitions; the policy is still learned off-policy from the replay alone and evaluated on its own (the paper: 0; built-in scenarios only)."""
    action_repeat: int = 1
    """Action repeat: every policy decision is held for this many environment steps; a stored transition sums the rewards over them, gamma, global_n_step and learning_starts count decisions, train_every / global_interval / local_interval stay environment steps (rounded up to whole decisions), and metrics.csv's env_steps counts decisions (stored transitions). The paper: 1; built-in scenarios only."""
    action_space: Literal["force", "goal"] = "force"
    """What the policy's action means: force (the paper, SPEC §1.2) or goal, a place to stand relative to the VIP (±band_max per axis) that the greedy blocker's fixed steering controller turns into each step's force; built-in scenarios only."""
    ou_theta: float = 0.15
    """Ornstein-Uhlenbeck noise: mean reversion θ per step."""
    target_noise: float = 0.2
    """TD3 target-policy smoothing: standard deviation of the noise on target actions."""
    target_noise_clip: float = 0.5
    """TD3 target-policy smoothing: the noise is clipped to [-clip, clip]."""
    schedule: Literal["per-episode", "interval"] = "per-episode"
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
    global_weight: float = 1.0
    """de_maddpg: weight w of the global critic in the actor objective Q_l,i + w Q_g,1 (the paper: 1)."""
    critic_balance: Literal["none", "value-scale", "grad-norm"] = "none"
    """de_maddpg: scale of each critic in the actor objective: none (the paper: Q_g,1 + Q_l,i), value-scale (each divided by its minibatch spread), grad-norm (each divided by its mean action-gradient size)."""
    clip_local_targets: bool = False
    """de_maddpg: clip the local critics' TD targets to the returns their rewards allow, [−k/(1−γ), 0] for the built-in local reward ∈ {0, −1} per step summed over k = action_repeat steps (HER's target clipping; the paper: off; built-in scenarios only)."""
    global_critic: Literal["mlp", "entity", "los"] = "mlp"
    """de_maddpg: network of the global critic: mlp (the paper: an MLP on the concatenated observations and actions), entity (a relational network over guard-bystander pairs around the VIP, `networks.EntityCritic`) or los (a network over every guard's line-of-sight features to every visible bystander, pooled over guards and summed over bystanders, beside the paper's MLP, `networks.LineOfSightCritic`); entity and los: built-in scenarios only."""
    actor_features: Literal["none", "los"] = "none"
    """What every actor reads besides its observation: none (the paper) or los (its own line-of-sight features to each visible bystander, `envs.line_of_sight.PAIR_FEATURES`: offset from the bystander's line of sight to the VIP in half-widths of the center rule's ellipse, projection along it, ellipse coordinate, attack chance, distance, the move onto the line); built-in scenarios only."""
    global_n_step: int = 1
    """de_maddpg: n of the global critic's n-step TD target, summing r_g over up to n steps within the episode and the segment (the paper: 1; built-in scenarios only)."""
    policy_delay: int = 2
    """Critic steps per actor step of matd3 and of baselines with --td3 (TD3's delayed policy update)."""
    per_alpha: float = 0.6
    """PER: priority exponent alpha (P(j) ∝ p_j^alpha)."""
    per_beta_start: float = 0.4
    """PER: initial importance-sampling exponent beta."""
    per_beta_episodes: int = 10_000
    """PER: episodes over which beta is annealed linearly to 1."""
    per_eps: float = 1e-6
    """PER: added to |TD error| so no transition has zero priority."""
    learning_starts: int | None = None
    """Transitions (per seed) collected with uniform random actions before learning; default batch_size * max_steps (a tenth of the run when that would cover it all)."""
    eval_every: int = 400
    """Episodes between two periodic deterministic evaluations (one chunk of training each; rounded to whole training phases)."""
    eval_episodes: int = 100
    """Episodes per seed of each periodic evaluation."""
    final_eval_episodes: int = 1000
    """Episodes per seed of the final evaluation written to final_eval.json."""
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
    run_root: str = "runs"
    """Directory under which the run directory is created."""
    progress: bool = True
    """Show a progress bar."""

    @property
    def scenario_list(self) -> tuple[str, ...]:
        """The scenarios trained on: `scenarios` split on commas, else `(scenario,)`."""
        if self.scenarios:
            return tuple(s.strip() for s in self.scenarios.split(",") if s.strip())
        return (self.scenario,)

    @property
    def algo_label(self) -> str:
        """Name with flags, as in the paper's tables: e.g. `de_maddpg+td3+per`."""
        return "+".join([self.algo] + [f for f in ("uvfa", "td3", "per") if getattr(self, f)])

    @property
    def scenario_label(self) -> str:
        if self.env:
            return self.env.rsplit(":", 1)[-1]
        return "+".join(self.scenario_list)

    def env_kwargs(self) -> dict:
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


def _literal(text):
    if not isinstance(text, str):
        return text
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


PRESETS: dict[str, TrainConfig] = {
    "default": TrainConfig(),
    "paper": TrainConfig(preset="paper", seeds=8, final_eval_episodes=1000),
    "smoke": TrainConfig(
        preset="smoke", episodes=64, num_envs=4, batch_size=64, hidden=(32, 32), eval_every=32,
        eval_episodes=8, final_eval_episodes=16, learning_starts=256,
    ),
    "protect": TrainConfig(preset="protect", algo="de_maddpg", td3=True, per=True, global_n_step=5,
                           clip_local_targets=True),
}
"""Named presets: `paper` is SPEC §2's protocol (8 seeds); `smoke` a seconds-long check; `protect`
DE-MADDPG (TD3+PER) with n-step (n = 5) global targets and clipped local targets, the one
configuration measured to beat noop with a 95% CI clear of it (reference scene, the paper's
20 000 episodes, 8 seeds: `results/clip_local_targets/`); on Shopping Mall it ends at noop and on
random layouts below it (`results/protect/`), so the defaults stay the paper's reading."""


def _scenario_names(value: str) -> bool:
    return all(name.strip() in SCENARIOS for name in value.split(",") if name.strip())


FIELD_RULES: dict[str, Rule] = {
    "algo": one_of(ALGOS, "algorithms"), "td3": ANY, "per": ANY, "uvfa": ANY, "scenario": one_of(SCENARIOS, "scenarios"),
    "env": ANY, "episode_steps": COUNT,
    "scenarios": Rule(f"comma-separated names of the valid scenarios: {', '.join(SCENARIOS)}", _scenario_names),
    "preset": one_of(PRESETS, "presets"), "seed": NON_NEGATIVE, "seeds": COUNT, "episodes": COUNT, "num_envs": COUNT,
    "buffer_size": COUNT, "batch_size": COUNT, "gamma": UNIT, "tau": half_open(0, 1), "actor_lr": POSITIVE,
    "critic_lr": POSITIVE, "grad_clip": POSITIVE, "hidden": each(COUNT), "exploration": ANY,
    "exploration_noise": NON_NEGATIVE, "guided_fraction": UNIT, "action_repeat": COUNT, "action_space": ANY,
    "ou_theta": UNIT, "target_noise": NON_NEGATIVE, "target_noise_clip": NON_NEGATIVE, "schedule": ANY,
    "train_every": COUNT, "global_updates": COUNT, "local_updates": COUNT, "baseline_updates": COUNT,
    "global_interval": COUNT, "local_interval": COUNT, "global_weight": NON_NEGATIVE, "critic_balance": ANY,
    "clip_local_targets": ANY, "global_critic": ANY, "actor_features": ANY, "global_n_step": COUNT,
    "policy_delay": COUNT, "per_alpha": NON_NEGATIVE, "per_beta_start": UNIT, "per_beta_episodes": COUNT,
    "per_eps": POSITIVE, "learning_starts": COUNT, "eval_every": COUNT, "eval_episodes": COUNT,
    "final_eval_episodes": COUNT, "num_guards": at_least(1), "num_bystanders": COUNT, "occlusion": ANY,
    "alpha": UNIT, "env_overrides": ANY, "run_root": Rule("a non-empty path", lambda v: bool(v.strip())),
    "progress": ANY,
}
"""What each TrainConfig field allows beyond its type (a Literal's type is its choices): learning rates, the
gradient clip and PER's epsilon > 0; noise scales, weights and exponents >= 0; probabilities, γ, θ and β in
[0, 1]; τ in (0, 1]; counts >= 1. The environment overrides are checked by `ScenarioParams.validate` (the
scenario's own rules, e.g. num_guards <= 32), `env` where it is imported (or, from Python, only labels the env
function given), the bounds of one field by another in `resolve`."""
FIELD_TYPES = {"env_overrides": dict[str, object]}
"""Annotations the check reads instead of the field's: overrides given from Python may hold values of any type."""


def check_config(config: TrainConfig) -> None:
    """ValueError naming the first field of `config` whose type or value `FIELD_RULES` does not allow."""
    check_fields(config, FIELD_RULES, hints=FIELD_TYPES)


def make_env(config: TrainConfig, scenario: str | None = None):
    """The JAX environment of `config` (or of another `scenario` with the same overrides)."""
    from demaddpg.envs import make, make_multi

    kwargs = config.env_kwargs()
    if scenario is not None:
        return make(scenario, **kwargs)
    names = config.scenario_list
    return make(names[0], **kwargs) if len(names) == 1 else make_multi(list(names), **kwargs)


BUILT_IN_ONLY = ("scenarios", "num_guards", "num_bystanders", "occlusion", "alpha", "env_overrides", "uvfa",
                 "action_repeat", "action_space", "guided_fraction", "global_critic", "actor_features",
                 "clip_local_targets", "global_n_step")
"""TrainConfig fields that only mean something for the built-in scenarios (their layout, rewards, greedy blocker)."""
DE_MADDPG_ONLY = ("global_weight", "critic_balance", "global_n_step", "clip_local_targets", "global_critic")
"""TrainConfig fields of DE-MADDPG's two critics: set to anything but their default, they need --algo de_maddpg."""


def _flags(config: TrainConfig, names: list[str]) -> str:
    """The options `names` as given, e.g. "--global-critic los and --clip-local-targets applies"."""
    def flag(name: str) -> str:
        value = getattr(config, name)
        return f"--{name.replace('_', '-')}" + ("" if isinstance(value, bool) else f" {value}")

    return " and ".join(flag(name) for name in names) + (" applies" if len(names) == 1 else " apply")
DEFAULT_EPISODE_STEPS = 25


def variant_config(variant: str, **fields) -> TrainConfig:
    """The TrainConfig of a variant label `algo[+td3][+per][+uvfa]` (the inverse of `algo_label`),
    other fields from `fields` (ValueError for an unknown flag)."""
    algo, *flags = variant.split("+")
    unknown = set(flags) - {"td3", "per", "uvfa"}
    if unknown:
        raise ValueError(f"unknown flag(s) {sorted(unknown)} in variant {variant!r}; valid flags: td3, per, uvfa")
    return TrainConfig(algo=algo, **{f: True for f in flags}, **fields)


def resolve(config: TrainConfig) -> TrainConfig:
    """Fill the defaults that depend on the scenario and check every option (ValueError, before compiling)."""
    check_config(config)
    default = TrainConfig()
    changed = [name for name in DE_MADDPG_ONLY if getattr(config, name) != getattr(default, name)]
    if changed and config.algo != "de_maddpg":
        raise ValueError(f"{_flags(config, changed)} to de_maddpg only (its global and local critics); "
                         f"{config.algo} has a single critic per agent")
    changed = [name for name in BUILT_IN_ONLY if getattr(config, name) != getattr(default, name)]
    if changed and config.env:
        raise ValueError(f"{_flags(config, changed)} to the built-in scenarios only (their observation layout, "
                         "rewards and scripted policies), not to an own environment (--env)")
    if config.guided_fraction > 0.0 and config.action_space != "force":
        raise ValueError("--guided-fraction needs --action-space force (the greedy blocker's actions are forces)")
    if config.env:
        steps = DEFAULT_EPISODE_STEPS if config.episode_steps is None else config.episode_steps
        return resolve_budget(dataclasses.replace(config, episode_steps=steps), steps)
    if config.episode_steps is not None:
        raise ValueError("--episode-steps applies to an own environment (--env) only; the scenarios last max_steps")
    if not config.scenario_list:
        raise ValueError(f"no scenario given; valid scenarios: {', '.join(SCENARIOS)}")
    env = make_env(config)  # validates the environment overrides
    if config.global_critic != "mlp" or config.actor_features != "none":
        from demaddpg.envs import observation_layout

        observation_layout(env)  # one threat reach for every scenario
    if config.episodes is None and config.scenario_list == ("pie_in_the_face",):
        config = dataclasses.replace(config, episodes=PIE_EPISODES)
    return resolve_budget(config, env.max_steps)


def resolve_budget(config: TrainConfig, max_steps: int) -> TrainConfig:
    """Fill the budget defaults and check the options for episodes of `max_steps` steps (ValueError)."""
    if max_steps < 1:
        raise ValueError(f"episodes must last at least one step, got {max_steps}")
    episodes = 20_000 if config.episodes is None else config.episodes
    learning_starts = config.learning_starts
    if learning_starts is None:
        learning_starts = config.batch_size * max_steps
        if learning_starts >= episodes * max_steps:
            # A short run would spend its whole budget acting at random: act at random for a tenth of it.
            learning_starts = max(config.batch_size, episodes * max_steps // 10)
            warnings.warn(f"the default learning_starts (batch_size * max_steps = {config.batch_size * max_steps}) "
                          f"covers the whole run of {episodes * max_steps} transitions; shortened to "
                          f"{learning_starts} (a tenth of the run, at least one batch)", stacklevel=2)
    config = dataclasses.replace(config, episodes=episodes, learning_starts=learning_starts)

    def need(ok: bool, msg: str):
        if not ok:
            raise ValueError(msg)

    check_config(config)
    total = config.episodes * max_steps
    need(min(config.buffer_size, total) >= config.batch_size,
         f"replay capacity min(buffer_size, episodes * max_steps) = {min(config.buffer_size, total)} "
         f"is smaller than batch_size {config.batch_size}")
    need(config.learning_starts >= config.batch_size,
         f"learning_starts ({config.learning_starts}) must be >= batch_size ({config.batch_size})")
    return config
