"""`demaddpg fidelity`: the paper's central result, checked: learned guards against noop and greedy.

A grid of ordinary run directories `OUT/<scene>/<option>/<algo>/` (restart-safe: finished cells
are skipped, interrupted ones resume from their checkpoints), each evaluated with
`evaluate --baselines` (noop and greedy on the very episodes the learned policy plays; every cell
of a scene shares its evaluation keys), and a report: `fidelity.md` with mean ± 95% CI over seeds
per scene, option and algorithm, and learning curves of the global and local return (PNG).

Scenes: Shopping Mall, Random Landmarks, and Random Landmarks' reference scene (the authors' actual
setting). Options are named algorithm settings (`OPTIONS`); the environment's rules never change.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
from dataclasses import dataclass

import numpy as np

from demaddpg.training import rundir
from demaddpg.training.config import TrainConfig

SCENES: dict[str, dict] = {
    "shopping_mall": {"scenario": "shopping_mall"},
    "random_landmarks": {"scenario": "random_landmarks"},
    "random_landmarks_reference": {"scenario": "random_landmarks", "env_overrides": {"layout": "reference"}},
}
ALGOS: dict[str, dict] = {
    "de_maddpg+td3+per": {"algo": "de_maddpg", "td3": True, "per": True},
    "maddpg": {"algo": "maddpg"},
    "ddpg": {"algo": "ddpg"},
}
OPTIONS: dict[str, dict] = {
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
DE_MADDPG_ONLY = ("global_weight", "critic_balance", "global_n_step", "clip_local_targets", "global_critic")


@dataclass(frozen=True)
class Fidelity:
    """A grid of scenes x options x algorithms, seeds vmapped in each cell."""

    out: str = "runs/fidelity"
    """Root of the grid's run directories."""
    report: str = "results"
    """Where fidelity.md and the learning-curve PNGs are written."""
    scenes: tuple[str, ...] = tuple(SCENES)
    """Scenes (shopping_mall, random_landmarks, random_landmarks_reference)."""
    options: tuple[str, ...] = ("paper",)
    """Named options (paper, interval, noise-0.3, global-weight-5)."""
    algos: tuple[str, ...] = tuple(ALGOS)
    """Algorithms (de_maddpg+td3+per, maddpg, ddpg)."""
    episodes: int = 3000
    """Training episodes per seed."""
    seeds: int = 2
    """Seeds per cell."""
    learning_starts: int = 10_000
    """Random transitions before learning (the paper-scale default of 51 200 is a sixth of a 3000-episode run)."""
    eval_every: int = 200
    """Episodes between the learning curve's evaluation points."""
    eval_episodes: int = 500
    """Episodes per seed of the final comparison with noop and greedy (the same keys for every cell of a scene)."""
    batch_size: int = 2048
    """Minibatch size (SPEC §2: 2048)."""
    hidden: tuple[int, ...] = (64, 64)
    """Hidden layers of every network (SPEC §2: 64, 64)."""
    train: bool = True
    """Train the missing cells (else only report what is there)."""


def cell_config(f: Fidelity, scene: str, option: str, algo: str) -> TrainConfig | None:
    """The TrainConfig of one cell, or None where the option does not apply to the algorithm."""
    for name, table in (("scene", SCENES), ("option", OPTIONS), ("algo", ALGOS)):
        key = {"scene": scene, "option": option, "algo": algo}[name]
        if key not in table:
            raise ValueError(f"unknown {name} {key!r}; valid: {', '.join(table)}")
    overrides = OPTIONS[option]
    if ALGOS[algo]["algo"] != "de_maddpg" and any(k in overrides for k in DE_MADDPG_ONLY):
        return None
    return TrainConfig(**SCENES[scene], **ALGOS[algo], **overrides, seeds=f.seeds, episodes=f.episodes,
                       batch_size=f.batch_size, hidden=tuple(f.hidden),
                       learning_starts=max(f.batch_size, f.learning_starts // overrides.get("action_repeat", 1)), eval_every=f.eval_every, eval_episodes=100,
                       final_eval_episodes=f.eval_episodes, progress=False)


def cells(f: Fidelity):
    for scene in f.scenes:
        for option in f.options:
            for algo in f.algos:
                config = cell_config(f, scene, option, algo)
                if config is not None:
                    yield scene, option, algo, config, os.path.join(f.out, scene, option, algo)


def run_grid(f: Fidelity) -> None:
    """Train every missing cell (resuming interrupted ones), then evaluate each beside the baselines."""
    from demaddpg.training.evaluation import evaluate_run
    from demaddpg.training.loop import train_in

    for scene, option, algo, config, path in cells(f):
        if f.train and not rundir.is_finished(path):
            print(f"training {scene} / {option} / {algo} -> {path}", flush=True)
            train_in(config, path)
        if rundir.is_finished(path) and not os.path.isfile(_eval_path(f, path)):
            evaluate_run(path, episodes=f.eval_episodes, baselines=True)


def _eval_path(f: Fidelity, path: str) -> str:
    scenario = rundir.read_config(path).scenario_label
    return os.path.join(path, f"eval__{scenario}__{f.eval_episodes}__baselines.json")


def _cell_text(stats: dict) -> str:
    ci = "" if stats["ci95"] is None else f" ± {stats['ci95']:.2f}"
    return f"{stats['mean']:.2f}{ci}"


def _curves(path: str) -> dict:
    with open(os.path.join(path, "metrics.csv")) as fh:
        rows = list(csv.DictReader(fh))
    episodes = sorted({int(r["episode"]) for r in rows})
    out = {"episode": np.array(episodes)}
    for metric in ("global_return", "local_return"):
        out[metric] = np.array([[float(r[metric]) for r in rows if int(r["episode"]) == e] for e in episodes])  # [T, S]
    return out


def command_of(f: Fidelity) -> str:
    """The command line that reproduces `f` (every field that differs from the defaults)."""
    default, parts = Fidelity(), ["demaddpg fidelity"]
    for field in dataclasses.fields(Fidelity):
        if field.name == "train":  # the grid is restart-safe: the same command finishes or redraws it
            continue
        value = getattr(f, field.name)
        if value != getattr(default, field.name):
            flag = "--" + field.name.replace("_", "-")
            if isinstance(value, bool):
                parts.append(flag if value else "--no-" + flag[2:])
            elif isinstance(value, tuple):
                parts.append(f"{flag} {' '.join(map(str, value))}")
            else:
                parts.append(f"{flag} {value}")
    return " ".join(parts)


def write_report(f: Fidelity) -> str:
    """fidelity.md and fidelity_<scene>.png from the grid's run directories; returns the Markdown."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(f.report, exist_ok=True)
    lines = ["# Fidelity: do learned guards protect the VIP?", "",
             f"Regenerate: `{command_of(f)}` (restart-safe). Every number is a per-episode return, mean ± 95% CI "
             f"(Student t) over {f.seeds} seeds, each seed's value the mean of {f.eval_episodes} evaluation episodes. "
             f"Budget: {f.episodes} training episodes per seed (the paper: 20 000), learning from "
             f"{f.learning_starts} random transitions on. noop and greedy play the very same episodes as the learned "
             "policies (same keys); *Δ noop* is learned − noop on those episodes (positive: the guards protect better than "
             "standing still). Learning curves: each point is the periodic evaluation (100 episodes per seed) whose keys change "
             "from point to point but are shared by every cell, so the curves of one scene move together with the "
             "difficulty of that point's episodes; the dashed and dotted lines are noop and greedy on the final "
             "evaluation's episodes.", ""]
    for scene in f.scenes:
        lines += [f"## {scene}", "", "| option | policy | global return | per seed | local return | Δ noop (global) | residual threat |",
                  "|---|---|---:|---:|---:|---:|---:|"]
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
        for option in f.options:
            baselines = None
            for algo in f.algos:
                config = cell_config(f, scene, option, algo)
                path = os.path.join(f.out, scene, option, algo)
                if config is None:
                    continue
                if not os.path.isfile(os.path.join(path, "metrics.csv")):
                    lines.append(f"| {option} | {algo} | (not run) | | | | |")
                    continue
                curves = _curves(path)
                for ax, metric in zip(axes, ("global_return", "local_return")):
                    line, = ax.plot(curves["episode"], curves[metric].mean(1), label=f"{algo} ({option})")
                    ax.fill_between(curves["episode"], curves[metric].min(1), curves[metric].max(1),
                                    color=line.get_color(), alpha=0.15)
                if not os.path.isfile(_eval_path(f, path)):
                    lines.append(f"| {option} | {algo} | (training) | | | | |")
                    continue
                with open(_eval_path(f, path)) as fh:
                    result = json.load(fh)
                learned = result["policies"]["learned"]
                per_seed = ", ".join(f"{v:.2f}" for v in learned["global_return"]["per_seed"])
                lines.append(f"| {option} | {algo} | {_cell_text(learned['global_return'])} | {per_seed} | "
                             f"{_cell_text(learned['local_return'])} | {_cell_text(result['paired']['noop']['global_return'])} | "
                             f"{learned['residual_threat']['mean']:.4f} |")
                baselines = result if baselines is None else baselines
            if baselines is None:
                continue
            # The scripted policies of this option's env (an env option such as body occlusion changes them too).
            noop_mean = baselines["policies"]["noop"]["global_return"]["mean"]
            for name in ("noop", "greedy"):
                stats = baselines["policies"][name]
                per_seed = ", ".join(f"{v:.2f}" for v in stats["global_return"]["per_seed"])
                lines.append(f"| {option} | *{name}* | {_cell_text(stats['global_return'])} | {per_seed} | "
                             f"{_cell_text(stats['local_return'])} | {stats['global_return']['mean'] - noop_mean:.2f} | "
                             f"{stats['residual_threat']['mean']:.4f} |")
                if option == f.options[0]:
                    for ax, metric in zip(axes, ("global_return", "local_return")):
                        ax.axhline(stats[metric]["mean"], ls="--" if name == "noop" else ":", color="k", lw=1,
                                   label=f"{name} ({option})")
        for ax, metric in zip(axes, ("global return", "local return")):
            ax.set_xlabel("episode")
            ax.set_ylabel(f"{metric} (eval, per episode)")
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        fig.suptitle(f"{scene}: mean over seeds, band = min..max")
        fig.tight_layout()
        png = os.path.join(f.report, f"fidelity_{scene}.png")
        fig.savefig(png, dpi=110)
        plt.close(fig)
        lines += ["", f"![{scene}](fidelity_{scene}.png)", ""]
    text = "\n".join(lines) + "\n"
    rundir.atomic_write(os.path.join(f.report, "fidelity.md"), text)
    return text


def fidelity(f: Fidelity) -> str:
    for name in f.scenes + f.options + f.algos:
        if name not in SCENES and name not in OPTIONS and name not in ALGOS:
            raise ValueError(f"unknown name {name!r}; scenes: {', '.join(SCENES)}; options: {', '.join(OPTIONS)}; "
                             f"algorithms: {', '.join(ALGOS)}")
    run_grid(f)
    return write_report(f)


__all__ = ["ALGOS", "Fidelity", "OPTIONS", "SCENES", "cell_config", "fidelity", "run_grid", "write_report"]
