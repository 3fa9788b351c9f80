"""How a run's budget is cut into segments and chunks, and the training schedule (SPEC §2).

A *segment* is `segment_steps` steps of each of the E parallel envs of a seed followed by one
*training phase* (`critic_steps` critic and `actor_steps` actor updates); a *chunk* is the
segments between two evaluations. Budgets are rounded to whole segments, and the last chunk may
be shorter; `Plan.notes` says what was rounded.

The two readings of the paper's "Steps per train Q_g: 4, Q_l: 2":
- `per-episode` (SPEC §2): a phase every `train_every` = 25 steps with `global_updates` = 4 global
  and `local_updates` = 2 local + actor steps, times E;
- `interval` (the MADDPG code lineage): a global step every `global_interval` = 4 env steps and a
  local + actor step every `local_interval` = 2, i.e. segments of lcm(4, 2) = 4 steps with E global
  and 2E local + actor steps (≈ 6 and 12 per 25-step episode).
Single-critic baselines make `baseline_updates` actor steps per phase (per-episode) or one every
`local_interval` steps (interval), each after `policy_delay` critic steps with TD3 (else 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax.numpy as jnp

from demaddpg.algos.common import AlgoSpec
from demaddpg.training.config import TrainConfig, make_env


@dataclass(frozen=True)
class Plan:
    """Segments, chunks and update counts of one run (per seed)."""

    num_envs: int
    max_steps: int
    """Steps per episode."""
    segment_steps: int
    """Steps of every parallel env between two training phases."""
    critic_steps: int
    """Critic updates per phase (de_maddpg: global critic), all E envs included."""
    actor_steps: int
    """Actor updates per phase (de_maddpg: with the local critics), all E envs included."""
    total_segments: int
    chunk_segments: int
    """Segments per chunk (the last chunk may have fewer)."""
    learning_starts: int
    """Transitions stored with uniform random actions before the first training phase."""
    notes: tuple[str, ...] = ()
    """What was rounded, in words."""

    @property
    def segment_transitions(self) -> int:
        return self.num_envs * self.segment_steps

    @property
    def total_transitions(self) -> int:
        return self.total_segments * self.segment_transitions

    @property
    def num_chunks(self) -> int:
        return -(-self.total_segments // self.chunk_segments)

    def chunk_length(self, chunk: int) -> int:
        """Segments in chunk `chunk` (0-based)."""
        return min(self.chunk_segments, self.total_segments - chunk * self.chunk_segments)

    def segments_before(self, chunk: int) -> int:
        return chunk * self.chunk_segments

    def episodes_done(self, segments: int) -> int:
        """Whole episodes' worth of transitions stored after `segments` segments."""
        return segments * self.segment_transitions // self.max_steps

    def acting_randomly(self, segment):
        """Segment `segment` (0-based) still acts uniformly at random: fewer than learning_starts stored before it."""
        return segment * self.segment_transitions < self.learning_starts

    def trains_after(self, segment):
        """The phase after segment `segment` runs: at least learning_starts transitions are stored."""
        return (segment + 1) * self.segment_transitions >= self.learning_starts


SCHEDULE_FIELDS = ("train_every", "global_updates", "local_updates", "baseline_updates", "global_interval", "local_interval")
"""The schedule's fields; `update_counts` reads some of them, by the schedule's kind and the algorithm (`schedule_fields_read`)."""


def schedule_fields_read(config: TrainConfig) -> tuple[str, ...]:
    """The SCHEDULE_FIELDS that `update_counts` reads for this config: runs differing only in the others train alike."""
    de = config.algorithm.algo == "de_maddpg"
    if config.schedule.kind == "interval":
        return ("global_interval", "local_interval") if de else ("local_interval",)
    return ("train_every", "global_updates", "local_updates") if de else ("train_every", "baseline_updates")


def update_counts(config: TrainConfig) -> tuple[int, int, int]:
    """(segment_steps, critic_steps, actor_steps) of the config's schedule, E envs included;
    segment_steps counts decisions, the config's intervals environment steps (so with action
    repeat k a phase still follows every train_every environment steps, rounded up to whole decisions)."""
    schedule, algo = config.schedule, config.algorithm.algo
    e = schedule.num_envs
    delay = config.algorithm.policy_delay if config.algorithm.twin else 1
    decisions = lambda env_steps: -(-env_steps // config.task.action_repeat)
    if schedule.kind == "interval":
        if algo == "de_maddpg":
            global_every, local_every = decisions(schedule.global_interval), decisions(schedule.local_interval)
            steps = math.lcm(global_every, local_every)
            return steps, e * steps // global_every, e * steps // local_every
        return decisions(schedule.local_interval), delay * e, e
    if algo == "de_maddpg":
        return decisions(schedule.train_every), e * schedule.global_updates, e * schedule.local_updates
    return decisions(schedule.train_every), e * schedule.baseline_updates * delay, e * schedule.baseline_updates


def make_plan(config: TrainConfig, max_steps: int) -> Plan:
    """The plan of a resolved config for episodes of `max_steps` steps (ValueError if it would never train)."""
    segment_steps, critic_steps, actor_steps = update_counts(config)
    per_segment = config.schedule.num_envs * segment_steps
    notes = []
    wanted = config.schedule.episodes * max_steps
    total_segments = max(1, round(wanted / per_segment))
    if abs(total_segments * per_segment - wanted) > per_segment // 2 or (total_segments == 1 and wanted < per_segment // 2):
        raise ValueError(f"the budget of {config.schedule.episodes} episodes ({wanted} transitions) is less than half "
                         f"a training phase of {per_segment} transitions (train_every x num_envs); raise --episodes "
                         "or lower --train-every / --num-envs")
    if total_segments * per_segment != wanted:
        notes.append(f"budget rounded to whole training phases: {total_segments * per_segment} transitions "
                     f"({total_segments * per_segment / max_steps:g} episodes) instead of {wanted} "
                     f"({config.schedule.episodes} episodes); a phase follows every {per_segment} transitions")
    chunk_wanted = config.evaluation.eval_every * max_steps
    chunk_segments = min(total_segments, max(1, round(chunk_wanted / per_segment)))
    if chunk_segments * per_segment != chunk_wanted:
        notes.append(f"evaluation every {chunk_segments * per_segment / max_steps:g} episodes instead of "
                     f"{config.evaluation.eval_every} (whole training phases)")
    plan = Plan(num_envs=config.schedule.num_envs, max_steps=max_steps, segment_steps=segment_steps,
                critic_steps=critic_steps, actor_steps=actor_steps, total_segments=total_segments, chunk_segments=chunk_segments,
                learning_starts=config.replay.learning_starts, notes=tuple(notes))
    if plan.learning_starts >= plan.total_transitions:
        raise ValueError(f"this run would never train: learning_starts ({plan.learning_starts}) >= all the "
                         f"transitions it collects ({plan.total_transitions} = {config.schedule.episodes} episodes x "
                         f"{max_steps} steps); raise --episodes or lower --learning-starts")
    return plan


def per_beta(config: TrainConfig, plan: Plan, segment):
    """PER's importance exponent after segment `segment`: annealed linearly from per_beta_start to 1
    over per_beta_episodes episodes of stored transitions."""
    episodes = (segment + 1) * plan.segment_transitions / plan.max_steps
    replay = config.replay
    return replay.per_beta_start + (1.0 - replay.per_beta_start) * jnp.minimum(1.0, episodes / replay.per_beta_episodes)


def needs_layout(config: TrainConfig) -> bool:
    """Whether the config's networks read the built-in observation layout (entity or los critic, los actor features)."""
    return config.de_maddpg.global_critic != "mlp" or config.algorithm.actor_features != "none"


def algo_spec(config: TrainConfig, plan: Plan, num_agents: int, obs_dim: int, action_dim: int, goal_dim: int,
              layout=None, actions: tuple[tuple[int, ...], tuple[bool, ...]] = ((), ()),
              team: tuple[bool, ...] = (), available_in_obs: bool = False) -> AlgoSpec:
    """The static variant of a resolved config. The networks that read the observation's layout are
    handed `layout` (default: `envs.observation_layout` of the config's environment, built here); `actions`
    is (each agent's action size, which agents are discrete) where agents differ (AlgoSpec.action_sizes);
    `team` which agents DE-MADDPG's global critic serves (AlgoSpec.global_team; () or all True: every agent);
    `available_in_obs` whether observations end with an availability mask (AlgoSpec.available_in_obs)."""
    if layout is None and needs_layout(config):  # resolve refuses these options for an own env
        from demaddpg.envs import observation_layout

        layout = observation_layout(make_env(config))
    if layout is not None:
        layout.check(obs_dim, f"--global-critic {config.de_maddpg.global_critic} / "
                              f"--actor-features {config.algorithm.actor_features}")
    clip = config.de_maddpg.clip_local_targets
    return AlgoSpec(
        algorithm=config.algorithm, de_maddpg=config.de_maddpg, num_agents=num_agents, obs_dim=obs_dim,
        action_dim=action_dim, goal_dim=goal_dim, critic_steps=plan.critic_steps, actor_steps=plan.actor_steps,
        batch_size=config.replay.batch_size, layout=layout, num_visible=layout.num_visible if layout is not None else 0,
        local_target_range=(-config.task.action_repeat / (1.0 - config.algorithm.gamma), 0.0) if clip else None,
        action_sizes=tuple(actions[0]), discrete=tuple(actions[1]),
        global_team=() if all(team) else tuple(bool(t) for t in team), available_in_obs=available_in_obs,
    )
