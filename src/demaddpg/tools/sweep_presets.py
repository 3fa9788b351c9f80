"""The named grids of `demaddpg sweep` (SPEC §3): the paper's experiments and a seconds-long smoke grid.

A preset is a typed Python object (`SweepPreset`): which algorithm variants, which scenarios,
how many seeds and episodes, and the `TrainConfig` every cell starts from. Single-scenario presets
make one cell per scenario × variant; multi-scenario presets make one cell per variant trained on
all their scenarios at once (one drawn per episode) and evaluated on each of them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from demaddpg.envs import SCENARIOS
from demaddpg.training.config import PRESETS as TRAIN_PRESETS
from demaddpg.training.config import TrainConfig


@dataclass(frozen=True)
class Variant:
    """One column of the paper's tables: an algorithm with its flags (or any other TrainConfig fields)."""

    name: str
    """Directory name and table column, e.g. `de_maddpg+td3+per`."""
    overrides: tuple[tuple[str, object], ...]
    """(TrainConfig field, value) pairs this variant sets on top of the preset's base config."""


def algorithm(algo: str, td3: bool = False, per: bool = False, uvfa: bool = False) -> Variant:
    """The variant of `algo` with the given flags, named as in the paper's tables (`TrainConfig.algo_label`)."""
    label = TrainConfig(algo=algo, td3=td3, per=per, uvfa=uvfa).algo_label
    return Variant(label, (("algo", algo), ("td3", td3), ("per", per), ("uvfa", uvfa)))


@dataclass(frozen=True)
class SweepPreset:
    """A grid of training runs: variants × scenarios (or variants on a scenario mix) × seeds."""

    name: str
    """Name given to `demaddpg sweep --preset`."""
    description: str
    """One line for `demaddpg sweep --list`: what the grid reproduces."""
    variants: tuple[Variant, ...]
    """The algorithm variants (table columns)."""
    scenarios: tuple[str, ...]
    """Scenarios: one cell each, or with `multi_scenario` the mix every cell trains on and is evaluated on."""
    multi_scenario: bool = False
    """Train each variant on all `scenarios` at once (TrainConfig.scenarios) and evaluate it on each one."""
    seeds: int = 8
    """Seeds per cell."""
    episodes: int | None = None
    """Training episodes per seed; None: TrainConfig's defaults (20 000, 10 000 on pie_in_the_face alone)."""
    base: TrainConfig = field(default_factory=TrainConfig)
    """Every other option of every cell."""

    def cell_scenarios(self, scenarios: tuple[str, ...] = ()) -> list[str]:
        """The cells' scenario labels: each scenario, or the one `a+b+...` mix (`scenarios` overrides the preset's)."""
        names = tuple(scenarios) or self.scenarios
        return ["+".join(names)] if self.multi_scenario else list(names)

    def cell_config(self, scenario: str, variant: Variant) -> TrainConfig:
        """The TrainConfig of the cell `scenario` (a label of `cell_scenarios`) × `variant`, before seeds."""
        where = {"scenario": scenario.split("+")[0], "scenarios": scenario.replace("+", ",")} if self.multi_scenario \
            else {"scenario": scenario, "scenarios": ""}
        config = dataclasses.replace(self.base, **where, **dict(variant.overrides), progress=False)
        return config if self.episodes is None else dataclasses.replace(config, episodes=self.episodes)


PAPER_BASE = dataclasses.replace(TRAIN_PRESETS["paper"], progress=False)
"""SPEC §2's protocol (train's `paper` preset): 1 000 final-evaluation episodes per seed."""

SMOKE_BASE = TrainConfig(
    episodes=8, num_envs=2, batch_size=32, hidden=(16,), eval_every=4, eval_episodes=4, final_eval_episodes=4,
    learning_starts=50, buffer_size=150, progress=False,
)
"""Seconds per cell: two chunks of 4 episodes (so a unit can be interrupted and resumed), tiny networks."""

PAPER_SINGLE_VARIANTS = (
    algorithm("de_maddpg", td3=True, per=True), algorithm("de_maddpg", td3=True), algorithm("de_maddpg", per=True),
    algorithm("de_maddpg"), algorithm("maddpg"), algorithm("ddpg"),
)
"""Tables I-II's columns: DE-MADDPG (TD3+PER), (TD3), (PER), plain, MADDPG, DDPG."""
PAPER_MULTI_VARIANTS = (
    algorithm("de_maddpg", td3=True, per=True, uvfa=True), algorithm("de_maddpg", td3=True, uvfa=True),
    algorithm("de_maddpg", per=True, uvfa=True), algorithm("de_maddpg", uvfa=True), algorithm("maddpg", uvfa=True),
    algorithm("ddpg", uvfa=True),
)
"""Tables III-IV's columns: DE-MAUPG (TD3+PER), (TD3), (PER), plain, MAUPG (maddpg+uvfa), UVFA (ddpg+uvfa)."""

PROTECT = Variant("protect", tuple(
    (name, getattr(TRAIN_PRESETS["protect"], name))
    for name in ("algo", "td3", "per", "uvfa", "global_n_step", "clip_local_targets")))
"""train's `protect` preset as a variant: DE-MADDPG (TD3+PER), n-step (n = 5) global targets, clipped local targets."""

PRESETS: dict[str, SweepPreset] = {
    preset.name: preset for preset in (
        SweepPreset("paper-single", "the paper's Tables I-II: each variant trained on each scenario, 8 seeds, "
                    "20 000 episodes (10 000 on pie_in_the_face)", PAPER_SINGLE_VARIANTS, SCENARIOS, base=PAPER_BASE),
        SweepPreset("paper-multi", "the paper's Tables III-IV: each variant trained on all four scenarios at once "
                    "(UVFA critics), 8 seeds, 20 000 episodes, evaluated on each scenario", PAPER_MULTI_VARIANTS,
                    SCENARIOS, multi_scenario=True, base=PAPER_BASE),
        SweepPreset("scenes-protect-maddpg", "the protect preset and MADDPG on Pie-in-the-Face and Street, 4 seeds, "
                    "the paper's budget (Tables I-II's empty columns, issue 19)", (PROTECT, algorithm("maddpg")),
                    ("pie_in_the_face", "street"), seeds=4, base=PAPER_BASE),
        SweepPreset("scenes-paper", "the paper's DE-MADDPG (TD3+PER) and DDPG on Pie-in-the-Face and Street, 2 seeds, "
                    "the paper's budget", (algorithm("de_maddpg", td3=True, per=True), algorithm("ddpg")),
                    ("pie_in_the_face", "street"), seeds=2, base=PAPER_BASE),
        SweepPreset("smoke", "seconds: DE-MADDPG (TD3+PER) and MADDPG on shopping_mall, 2 seeds, 8 episodes, "
                    "tiny networks", (algorithm("de_maddpg", td3=True, per=True), algorithm("maddpg")),
                    ("shopping_mall",), seeds=2, base=SMOKE_BASE),
        SweepPreset("smoke-multi", "seconds: DE-MAUPG and MAUPG trained on shopping_mall + street at once, "
                    "evaluated on each, 2 seeds, 8 episodes, tiny networks",
                    (algorithm("de_maddpg", uvfa=True), algorithm("maddpg", uvfa=True)), ("shopping_mall", "street"),
                    multi_scenario=True, seeds=2, base=SMOKE_BASE),
    )
}
"""The presets `demaddpg sweep --preset` knows (`--list` shows them)."""


__all__ = ["PROTECT", "PRESETS", "SweepPreset", "Variant", "algorithm"]
