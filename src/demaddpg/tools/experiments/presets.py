"""Every experiment grid of `demaddpg sweep` (SPEC §3): the paper's experiments, the scenes at the
paper's budget, the fidelity grid (scenes × named options × algorithms, judged against the
scripted baselines) and seconds-long smoke grids.

A preset is a typed Python object (`SweepPreset`): which algorithm variants, which scenarios (or
named scenes: a scenario with environment options), how many seeds and episodes, and the
`TrainConfig` every cell starts from. Single-scenario presets make one cell per scenario ×
variant; multi-scenario presets make one cell per variant trained on all their scenarios at once
(one drawn per episode) and evaluated on each of them. A preset that evaluates against the
baselines has every finished cell evaluated with `evaluate --baselines` (noop, random and greedy
on the very episodes the learned policy plays), which `demaddpg sweep --summary` tabulates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from demaddpg.envs import SCENARIOS
from demaddpg.training.config import group_options
from demaddpg.training.config import PRESETS as TRAIN_PRESETS
from demaddpg.training.config import TrainConfig, train_config


@dataclass(frozen=True)
class Variant:
    """One column of the paper's tables: an algorithm with its flags (or any other TrainConfig fields)."""

    name: str
    """Directory name and table column, e.g. `de_maddpg+td3+per`."""
    overrides: tuple[tuple[str, object], ...]
    """(TrainConfig field, value) pairs this variant sets on top of the preset's base config."""


@dataclass(frozen=True)
class Scene:
    """A column that is not a plain scenario: a scenario with environment options, under its own name."""

    name: str
    """Directory name and column, e.g. `random_landmarks_reference`."""
    overrides: tuple[tuple[str, object], ...]
    """(TrainConfig field, value) pairs of the scene: its `scenario` and environment options (`env_overrides`, ...)."""


def algorithm(algo: str, td3: bool = False, per: bool = False, uvfa: bool = False) -> Variant:
    """The variant of `algo` with the given flags, named as in the paper's tables (`TrainConfig.algo_label`)."""
    label = train_config(algo=algo, td3=td3, per=per, uvfa=uvfa).algo_label
    return Variant(label, (("algo", algo), ("td3", td3), ("per", per), ("uvfa", uvfa)))


@dataclass(frozen=True)
class SweepPreset:
    """A grid of training runs: variants × scenarios (or variants on a scenario mix) × seeds."""

    name: str
    """Name given to `demaddpg sweep --preset`."""
    description: str
    """One line for `demaddpg sweep --list`: what the grid reproduces."""
    variants: tuple[Variant, ...]
    """The algorithm variants (table columns): the grid a bare `--preset` runs."""
    scenarios: tuple[str, ...]
    """Scenarios or the names of `scenes`: one cell each, or with `multi_scenario` the mix every cell trains on and
    is evaluated on."""
    multi_scenario: bool = False
    """Train each variant on all `scenarios` at once (TrainConfig.scenarios) and evaluate it on each one."""
    seeds: int = 8
    """Seeds per cell."""
    episodes: int | None = None
    """Training episodes per seed; None: TrainConfig's defaults (20 000, 10 000 on pie_in_the_face alone)."""
    base: TrainConfig = field(default_factory=TrainConfig)
    """Every other option of every cell."""
    scenes: tuple[Scene, ...] = ()
    """Named scenes that `scenarios` (or `--scenarios`) may name beside the plain scenarios (single-scenario presets)."""
    evaluate_baselines: bool = False
    """Evaluate every finished cell on its scenario with the scripted baselines on the same episodes
    (`evaluate --baselines`, final_eval_episodes episodes)."""
    by_name: tuple[Variant, ...] = ()
    """Further variants that run only where `--variants` names them (measured variants kept for reruns, but not
    what the grid is for)."""

    def all_variants(self) -> tuple[Variant, ...]:
        """`variants`, then `by_name`: every variant `--variants` may name."""
        return self.variants + self.by_name

    def cell_scenarios(self, scenarios: tuple[str, ...] = ()) -> list[str]:
        """The cells' scenario labels: each scenario, or the one `a+b+...` mix (`scenarios` overrides the preset's)."""
        names = tuple(scenarios) or self.scenarios
        return ["+".join(names)] if self.multi_scenario else list(names)

    def cell_config(self, scenario: str, variant: Variant) -> TrainConfig:
        """The TrainConfig of the cell `scenario` (a label of `cell_scenarios`) × `variant`, before seeds."""
        scene = dict(self.scene(scenario).overrides)
        where = {"scenario": scenario.split("+")[0], "scenarios": scenario.replace("+", ",")} if self.multi_scenario \
            else scene if "env" in scene else {"scenario": scenario, "scenarios": "", **scene}  # an own env's scene
        config = self.base.replace(**where, **dict(variant.overrides), progress=False)
        return config if self.episodes is None else config.replace(episodes=self.episodes)

    def scene(self, name: str) -> Scene:
        """The scene called `name`: one of `scenes`, else the plain scenario of that name."""
        return next((s for s in self.scenes if s.name == name), Scene(name, ()))


PAPER_BASE = TRAIN_PRESETS["paper"].replace(progress=False)
"""SPEC §2's protocol (train's `paper` preset): 1 000 final-evaluation episodes per seed."""

SMOKE_BASE = train_config(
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
    (name, TRAIN_PRESETS["protect"].option(name))
    for name in ("algo", "td3", "per", "uvfa", "global_n_step", "clip_local_targets")))
"""train's `protect` preset as a variant: DE-MADDPG (TD3+PER), n-step (n = 5) global targets, clipped local targets."""

FIDELITY_SCENES = (
    Scene("random_landmarks_reference", (("scenario", "random_landmarks"), ("env_overrides", {"layout": "reference"}))),
)
"""Random Landmarks' reference scene: the authors' actual setting (its fixed layout)."""
FIDELITY_SCENARIOS = ("shopping_mall", "random_landmarks", "random_landmarks_reference")
"""The fidelity grid's columns: Shopping Mall, Random Landmarks, and Random Landmarks' reference scene."""
FIDELITY_ALGOS = {variant.name: variant for variant in (
    algorithm("de_maddpg", td3=True, per=True), algorithm("maddpg"), algorithm("ddpg"))}
"""The fidelity grid's algorithms: DE-MADDPG (TD3+PER), MADDPG and DDPG."""
FIDELITY_OPTIONS: dict[str, dict] = {
    "paper": {},
    "interval": {"schedule": "interval"},
    "noise-0.3": {"exploration_noise": 0.3},
    "ou-noise": {"exploration": "ou", "exploration_noise": 0.2},
    "body-occlusion": {"occlusion": "body"},
    "global-weight-5": {"global_weight": 5.0},
    "value-scale": {"critic_balance": "value-scale"},
    "grad-norm": {"critic_balance": "grad-norm"},
    "n-step-3": {"global_n_step": 3},
    "n-step-5": {"global_n_step": 5},
    "n-step-10": {"global_n_step": 10},
    "guided-0.25": {"guided_fraction": 0.25},
    "repeat-5": {"action_repeat": 5},
    "repeat-5-gamma-0.77": {"action_repeat": 5, "gamma": 0.774},
    "repeat-3": {"action_repeat": 3},
    "goal-actions": {"action_space": "goal"},
    "goal-actions-n-step-5": {"action_space": "goal", "global_n_step": 5},
    "clip-local-targets": {"clip_local_targets": True},
    "n-step-5-clip-local-targets": {"global_n_step": 5, "clip_local_targets": True},
    "entity-critic": {"global_critic": "entity"},
}
"""Named options tried against the paper's reading (`paper`); the critic-balance ones apply to de_maddpg only.
`body-occlusion` is the documented env option (a guard's disc, not its centre, blocks a line of sight): it changes
the task, so its rows are the body rule's task, with noop and greedy evaluated under the same rule. The `repeat-k`
options hold each decision for k steps (`--action-repeat`); their random warm-up covers the same episodes as the
others' (learning_starts / k transitions, at least a minibatch), and gamma 0.774 ≈ 0.95⁵ keeps the paper's horizon in time.
`goal-actions` makes an action a place to stand relative to the VIP, steered to by a fixed controller (`--action-space goal`)."""
FIDELITY_BASE = train_config(
    episodes=3000, batch_size=2048, hidden=(64, 64), learning_starts=10_000, eval_every=200, eval_episodes=100,
    final_eval_episodes=500, progress=False,
)
"""Every fidelity cell: 3 000 episodes, learning from 10 000 random transitions on (the paper-scale default of
51 200 is a sixth of such a run), a learning-curve point every 200 episodes (100 evaluation episodes), and
500 final evaluation episodes per seed, the same keys for every cell of a scene."""


def fidelity_variant(option: str, algo: str) -> Variant | None:
    """The variant `<option>/<algo>` of the fidelity grid, or None where the option does not apply to the algorithm."""
    overrides = FIDELITY_OPTIONS[option]  # the grid has no cell of DE-MADDPG's critic options with another algorithm
    variant = FIDELITY_ALGOS[algo]
    if dict(variant.overrides)["algo"] != "de_maddpg" and any(name in overrides for name in group_options("de_maddpg")):
        return None
    warm_up = max(FIDELITY_BASE.replay.batch_size, FIDELITY_BASE.replay.learning_starts // overrides.get("action_repeat", 1))
    return Variant(f"{option}/{algo}", variant.overrides + tuple(overrides.items()) + (("learning_starts", warm_up),))


def fidelity_preset(name: str, description: str, options: tuple[str, ...]) -> SweepPreset:
    """The fidelity grid of `options` × FIDELITY_ALGOS (where they apply) on FIDELITY_SCENARIOS, 2 seeds per cell."""
    variants = tuple(v for option in options for algo in FIDELITY_ALGOS if (v := fidelity_variant(option, algo)))
    return SweepPreset(name, description, variants, FIDELITY_SCENARIOS, seeds=2, base=FIDELITY_BASE,
                       scenes=FIDELITY_SCENES, evaluate_baselines=True)


ALPHAS = (0.25, 0.5, 0.9)
"""The entangled reward's weights α of the α question, beside each scenario's default (SPEC §1.4)."""
ALPHA_VARIANTS = (algorithm("maddpg"),) + tuple(
    Variant(f"maddpg+alpha{alpha}", (("algo", "maddpg"), ("alpha", alpha))) for alpha in ALPHAS)
"""MADDPG with the scenario's default α, then with each of ALPHAS."""
PROTECT_WEIGHT9 = Variant("protect+weight9", PROTECT.overrides + (("global_weight", 9.0),))
"""protect whose actors weigh the global critic 9 to the local critics' 1 (`--global-weight 9`): DE-MADDPG's
counterpart of MADDPG's α 0.9 (r = 0.9 r_g + 0.1 r_l weighs them 9 : 1; eq. 2's equal weights are α 0.5's)."""
REFERENCE_SCENE = FIDELITY_SCENES[0]
PROTECT_WEIGHT3 = Variant("protect+weight3", PROTECT.overrides + (("global_weight", 3.0),))
"""protect weighing its critics 3 : 1 (`--global-weight 3`), α 0.75's weighting."""
PARETO_VARIANTS = ALPHA_VARIANTS + (PROTECT, PROTECT_WEIGHT3, PROTECT_WEIGHT9)
"""Issue 33's two fronts: the MADDPG family over α (default, 0.25, 0.5, 0.9) and the DE-MADDPG family (protect's
options) over `--global-weight` 1, 3, 9."""
LOCAL_FLOORS = {"shopping_mall": -3.9, "random_landmarks": -6.0, "street": -14.0, "random_landmarks_reference": -24.0}
"""Each scene's floor of the constrained runs: noop's local return there (1 000 evaluation episodes per seed in the
committed cells' `eval__*__baselines.json`: −3.89 to −4.05 on Shopping Mall, −5.92 to −6.31 on random layouts,
−13.4 to −14.5 on Street, −24.0 on the reference scene), so that holding it is doing no worse than standing still."""
PROTECT_CONSTRAINED = Variant("protect+local_floor", PROTECT.overrides)
"""protect whose critics' weight is a Lagrange multiplier holding the local return at the scene's floor
(`--local-constraint`, the floor set by the scene: LOCAL_FLOORS)."""
PROTECT_CONSTRAINED_DETERMINISTIC = Variant("protect+local_floor+deterministic",
                                            PROTECT.overrides + (("constraint_measure", "deterministic"),))
"""protect+local_floor whose multiplier follows the local return of env 0's episodes, acted by the deterministic
policy (`--constraint-measure deterministic`): the floor held by the policy that is evaluated, not by the exploring one."""
CONSTRAINED_SCENES = tuple(
    Scene(name, (REFERENCE_SCENE.overrides if name == REFERENCE_SCENE.name else ()) + (("local_constraint", floor),))
    for name, floor in LOCAL_FLOORS.items())
"""The four scenes of the constrained runs, each carrying its floor."""
PROTECT_UVFA = Variant("protect+uvfa", PROTECT.overrides[:3] + (("uvfa", True),) + PROTECT.overrides[4:])
"""DE-MAUPG (TD3+PER) with protect's n-step (n = 5) global targets and clipped local targets."""

PROTECT_LOS = Variant("protect+los", PROTECT.overrides + (("global_critic", "los"), ("actor_features", "los")))
"""protect with the line-of-sight global critic and line-of-sight actor features (issue 20)."""
PROTECT_HEADS = Variant("protect+heads", PROTECT.overrides + (("global_heads", "threat"),))
"""protect whose global critic learns the unprotected and the blocked threat as two heads (`--global-heads threat`)."""
PROTECT_LOS_HEADS = Variant("protect+los+heads", PROTECT_LOS.overrides + (("global_heads", "threat"),))
"""protect+los with the two threat heads."""
BLOCKING_BASE = FIDELITY_BASE.replace(episodes=2000)
"""The blocking grid's cells: the fidelity cell at the 2 000 episodes of `results/grid_2000/` (the line-of-sight
critic costs about ten times the MLP's update, so the paper's 20 000 episodes are a GPU's budget: `--episodes`)."""

def mpe_scene(name: str, env: str, reward: str = "infos", team: tuple[str, ...] = (), **env_kwargs: str) -> Scene:
    """A JaxMARL MPE task as a named scene (`--env jaxmarl:<env> --env-kwargs ... --env-reward <reward> [--team ...]`)."""
    team_option = (("team", team),) if team else ()
    return Scene(name, (("env", f"jaxmarl:{env}"), ("env_kwargs", dict(env_kwargs)), ("env_reward", reward)) + team_option)


MPE_SCENES = (
    mpe_scene("spread", "MPE_simple_spread_v3", "spread", action_type="Continuous"),
    mpe_scene("spread_discrete", "MPE_simple_spread_v3", "spread"),
    mpe_scene("speaker_listener", "MPE_simple_speaker_listener_v4"),
    mpe_scene("adversary", "MPE_simple_adversary_v3", team=("agent",), action_type="Continuous"),
)
"""Issue 31's MPE tasks on JaxMARL: simple_spread (continuous and discrete actions, read as dual-reward: r_g its
coverage term, r_l,i each agent's collision term), simple_speaker_listener (discrete, unlike agents) and
simple_adversary (continuous, a mixed game: `--team agent`, so r_g is the good agents' reward, DE-MADDPG's global
critic serves them alone and its adversary ascends its local critic, a self-interested learner as in the
single-critic learners; without a team the global critic would train the adversary on a mean that rewards the good
agents)."""
MPE_BASE = train_config(
    episodes=60_000, batch_size=1024, actor_lr=0.01, critic_lr=0.01, gamma=0.95, hidden=(64, 64), tau=0.01,
    num_envs=8, train_every=100, baseline_updates=1, global_updates=2, local_updates=1, learning_starts=1024 * 25,
    eval_every=2000, eval_episodes=100, final_eval_episodes=1000, progress=False,
)
"""openai/maddpg's protocol: 25-step episodes, 60 000 episodes, batch 1 024, lr 0.01, γ 0.95, two 64-unit layers,
τ 0.01, gradient-norm clip 0.5, learning from 1 024 · 25 transitions on, one update every 100 transitions (here 8
parallel envs and 8 updates every 100 steps of each; TD3's critics 2 steps per actor step, DE-MADDPG 2 global-critic
steps per local-critic + actor step)."""
MPE_VARIANTS = (algorithm("ddpg"), algorithm("maddpg"), algorithm("matd3"), algorithm("de_maddpg", td3=True, per=True),
                Variant("de_maddpg+td3+per+n5", algorithm("de_maddpg", td3=True, per=True).overrides
                        + (("global_n_step", 5),)))
"""DDPG, MADDPG, MATD3 and DE-MADDPG (TD3+PER), the latter also with protect's n-step (n = 5) global targets
(protect's local-target clipping assumes local rewards in {0, −1}, which MPE's are not)."""


PRESETS: dict[str, SweepPreset] = {
    preset.name: preset for preset in (
        SweepPreset("paper-single", "the paper's Tables I-II: each variant trained on each scenario, 8 seeds, "
                    "20 000 episodes (10 000 on pie_in_the_face)", PAPER_SINGLE_VARIANTS, SCENARIOS, base=PAPER_BASE),
        SweepPreset("paper-multi", "the paper's Tables III-IV: each variant trained on all four scenarios at once "
                    "(UVFA critics), 8 seeds, 20 000 episodes, evaluated on each scenario", PAPER_MULTI_VARIANTS,
                    SCENARIOS, multi_scenario=True, base=PAPER_BASE),
        SweepPreset("scenes-protect-maddpg", "the protect preset and MADDPG on Pie-in-the-Face and Street, 4 seeds, "
                    "the paper's budget (Tables I-II's empty columns, issue 19), each cell beside the scripted baselines",
                    (PROTECT, algorithm("maddpg")), ("pie_in_the_face", "street"), seeds=4, base=PAPER_BASE,
                    evaluate_baselines=True),
        SweepPreset("scenes-paper", "the paper's DE-MADDPG (TD3+PER) and DDPG on Pie-in-the-Face and Street, 2 seeds, "
                    "the paper's budget, each cell beside the scripted baselines", (algorithm("de_maddpg", td3=True, per=True),
                                                                      algorithm("ddpg")),
                    ("pie_in_the_face", "street"), seeds=2, base=PAPER_BASE, evaluate_baselines=True),
        SweepPreset("alpha", "the alpha question: MADDPG with the entangled reward's alpha in {default, 0.25, 0.5, "
                    "0.9} on the reference scene and Shopping Mall, 2 seeds, 20 000 episodes, each cell beside the "
                    "scripted baselines (DE-MADDPG, which has no alpha, is the horizontal band); protect+weight9 is DE-MADDPG "
                    "weighing its critics 9 : 1 as alpha 0.9 does", ALPHA_VARIANTS + (PROTECT_WEIGHT9,),
                    ("random_landmarks_reference", "shopping_mall"), seeds=2, base=PAPER_BASE,
                    scenes=(REFERENCE_SCENE,), evaluate_baselines=True),
        SweepPreset("pareto", "both returns at once: the MADDPG family over alpha (default, 0.25, 0.5, 0.9) and the "
                    "DE-MADDPG family (protect) over --global-weight 1, 3, 9 on Shopping Mall, random layouts, Street "
                    "and the reference scene, 2 seeds, the paper's budget, each cell beside the scripted baselines",
                    PARETO_VARIANTS, ("shopping_mall", "random_landmarks", "street", "random_landmarks_reference"),
                    seeds=2, base=PAPER_BASE, scenes=(REFERENCE_SCENE,), evaluate_baselines=True),
        SweepPreset("constrained", "DE-MADDPG with the band as a constraint: protect whose actors maximise the "
                    "global critic subject to the local return staying at or above noop's on each scene "
                    "(--local-constraint, the critics' weight a Lagrange multiplier adapted online) on Shopping Mall, "
                    "random layouts, Street and the reference scene, 4 seeds, the paper's budget, each cell beside the "
                    "scripted baselines; protect+local_floor+deterministic measures the local return on env 0's "
                    "noise-free episodes (measured worse on Shopping Mall: run only by name)", (PROTECT_CONSTRAINED,),
                    tuple(LOCAL_FLOORS), seeds=4, base=PAPER_BASE, scenes=CONSTRAINED_SCENES, evaluate_baselines=True,
                    by_name=(PROTECT_CONSTRAINED_DETERMINISTIC,)),
        SweepPreset("mpe", "the learners on the field's tasks: DDPG, MADDPG, MATD3 and DE-MADDPG (TD3+PER, also with "
                    "n-step global targets) on JaxMARL's MPE simple_spread (continuous, discrete), speaker_listener "
                    "(discrete) and adversary (continuous), 5 seeds, openai/maddpg's protocol (60 000 episodes), each "
                    "cell beside random and noop on the same episodes", MPE_VARIANTS,
                    tuple(scene.name for scene in MPE_SCENES), seeds=5, base=MPE_BASE, scenes=MPE_SCENES,
                    evaluate_baselines=True),
        SweepPreset("multi-protect", "Tables III-IV at the paper's budget: DE-MAUPG (TD3+PER) with protect's options "
                    "and MAUPG trained on all four scenarios at once, 2 seeds, 20 000 episodes, evaluated on each "
                    "scenario beside the scripted baselines", (PROTECT_UVFA, algorithm("de_maddpg", td3=True, per=True,
                                                                                  uvfa=True), algorithm("maddpg", uvfa=True)),
                    SCENARIOS, multi_scenario=True, seeds=2, base=PAPER_BASE, evaluate_baselines=True),
        SweepPreset("blocking", "issue 20: protect with the line-of-sight critic and actor features, with the two "
                    "threat heads, and both, beside protect's MLP on Shopping Mall and random layouts, 4 seeds, 2 000 "
                    "episodes (the paper's 20 000 with --episodes), each cell beside the scripted baselines",
                    (PROTECT_LOS, PROTECT, PROTECT_HEADS, PROTECT_LOS_HEADS),
                    ("shopping_mall", "random_landmarks"), seeds=4, base=BLOCKING_BASE, evaluate_baselines=True),
        fidelity_preset("fidelity", "do learned guards protect? DE-MADDPG (TD3+PER), MADDPG and DDPG on Shopping Mall, "
                        "Random Landmarks and its reference scene, 2 seeds, 3 000 episodes, each cell evaluated beside "
                        "noop, random and greedy on the same episodes", ("paper",)),
        fidelity_preset("fidelity-options", "the fidelity grid with every named option (variants <option>/<algo>, "
                        "where the option applies; narrow it with --variants)", tuple(FIDELITY_OPTIONS)),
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


__all__ = ["ALPHAS", "ALPHA_VARIANTS", "BLOCKING_BASE", "CONSTRAINED_SCENES", "LOCAL_FLOORS", "PROTECT_CONSTRAINED", "PROTECT_LOS", "MPE_BASE", "MPE_SCENES", "MPE_VARIANTS", "PARETO_VARIANTS", "PROTECT_UVFA", "PROTECT_WEIGHT3", "FIDELITY_ALGOS", "FIDELITY_OPTIONS", "FIDELITY_SCENARIOS", "PRESETS", "PROTECT", "Scene", "SweepPreset",
           "Variant", "algorithm", "fidelity_preset", "fidelity_variant"]
