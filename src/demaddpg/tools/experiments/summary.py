"""`demaddpg sweep --summary DIR`: fidelity.md of a grid whose cells were evaluated against the scripted
baselines (the `fidelity` presets): do learned guards protect the VIP?

Per scene (a cell's scenario label) one table: every variant's learned guards, mean ± 95% CI
(Student t, `demaddpg.stats`) over the cell's seeds of the global and local return, the per-seed
values, learned − noop on the very same episodes and the residual threat; after each option's
cells, noop and greedy on that option's episodes (an environment option such as body occlusion
changes them too). A variant named `<option>/<algo>` is the row (option, algo). Beside each table,
fidelity_<scene>.png: the periodic evaluation's global and local return against episodes, mean
over seeds with a min..max band, noop and greedy of the first option as horizontal lines.

A cell is one unit with its seeds vmapped, or one unit per seed (the workers layout): its seeds
are pooled either way.
"""

from __future__ import annotations

import json
import os

import numpy as np

from demaddpg.stats import summary_stats
from demaddpg.tools.experiments.plan import load_units
from demaddpg.tools.experiments.units import Unit, eval_path
from demaddpg.training import rundir

SUMMARY = "fidelity.md"
CURVE_METRICS = ("global_return", "local_return")
SCRIPTED = ("noop", "greedy")
"""The scripted policies each option's rows show beside the learned ones."""


def cell_text(stats: dict) -> str:
    """`mean ± ci95` (two decimals) of a `summary_stats` dict."""
    ci = "" if stats["ci95"] is None else f" ± {stats['ci95']:.2f}"
    return f"{stats['mean']:.2f}{ci}"


def read_curves(units: list[Unit]) -> dict:
    """The cell's periodic evaluation from its runs' metrics.csv: `episode` [T] (the points every run has)
    and, per metric, [T, S] over all its seeds."""
    per_run = []
    for unit in units:
        rows = rundir.read_metrics(unit.run_dir)
        episodes = sorted({int(r["episode"]) for r in rows})
        run = {"episode": np.array(episodes)}
        for metric in CURVE_METRICS:
            run[metric] = np.array([[float(r[metric]) for r in rows if int(r["episode"]) == e] for e in episodes])
        per_run.append(run)
    common = per_run[0]["episode"]
    for run in per_run[1:]:
        common = np.intersect1d(common, run["episode"])
    out = {"episode": common}
    for metric in CURVE_METRICS:
        out[metric] = np.concatenate([run[metric][np.isin(run["episode"], common)] for run in per_run], axis=1)
    return out


def pooled(files: list[dict], policy: str, metric: str) -> dict:
    """`summary_stats` of `policy`'s per-seed `metric` over the cell's evaluation files."""
    return summary_stats([v for f in files for v in f["policies"][policy][metric]["per_seed"]])


def pooled_paired(files: list[dict], baseline: str, metric: str) -> dict:
    """learned − `baseline` on the same episodes: the evaluation's own paired entry for a cell of one unit;
    for one unit per seed, `summary_stats` over the seeds' paired means."""
    if len(files) == 1:
        return files[0]["paired"][baseline][metric]
    return summary_stats([f["paired"][baseline][metric]["mean"] for f in files])


def cells_by_scene(units: list[Unit]) -> dict[str, dict[str, list[Unit]]]:
    """{scene: {variant: its units}} in the plan's order."""
    cells: dict[str, dict[str, list[Unit]]] = {}
    for unit in units:
        cells.setdefault(unit.scenario, {}).setdefault(unit.variant, []).append(unit)
    return cells


def write_summary(sweep_dir: str, out_dir: str) -> str:
    """fidelity.md and fidelity_<scene>.png in `out_dir` from the sweep in `sweep_dir`; returns the Markdown
    (ValueError if its preset does not evaluate against the baselines)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plan, units = load_units(sweep_dir)
    if not any(u.eval_baselines for u in units):
        raise ValueError(f"the sweep in {sweep_dir} (preset {plan['preset']!r}) is not evaluated against the "
                         "baselines; --summary needs a preset that is (e.g. fidelity, fidelity-options)")
    cells = cells_by_scene(units)
    first = next(iter(next(iter(cells.values())).values()))
    config = first[0].config
    budget = config.schedule.episodes if config.schedule.episodes is not None else "20 000 (10 000 on pie_in_the_face)"
    seeds = sum(u.config.run.seeds for u in first)
    os.makedirs(out_dir, exist_ok=True)
    summary_command = f"demaddpg sweep --summary {sweep_dir}" + (
        "" if os.path.abspath(out_dir) == os.path.abspath(sweep_dir) else f" --summary-out {out_dir}")
    lines = ["# Fidelity: do learned guards protect the VIP?", "",
             f"Regenerate: `{plan['command']}` (restart-safe), then `{summary_command}`. Every number is a per-episode "
             f"return, mean ± 95% CI (Student t) over {seeds} seeds, each seed's value the mean of "
             f"{first[0].eval_episodes} evaluation episodes. Budget: {budget} training episodes per seed "
             f"(the paper: 20 000), learning from {max(u.config.replay.learning_starts for u in units)} random transitions "
             "on. noop and greedy play the very same episodes as the learned policies (same keys); *Δ noop* is "
             "learned − noop on those episodes (positive: the guards protect better than standing still). Learning "
             f"curves: each point is the periodic evaluation ({config.evaluation.eval_episodes} episodes per seed) whose keys "
             "change from point to point but are shared by every cell, so the curves of one scene move together "
             "with the difficulty of that point's episodes; the dashed and dotted lines are noop and greedy on the "
             "final evaluation's episodes.", ""]
    for scene, variants in cells.items():
        lines += [f"## {scene}", "", "| option | policy | global return | per seed | local return | Δ noop (global) | "
                  "residual threat |", "|---|---|---:|---:|---:|---:|---:|"]
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
        options = list(dict.fromkeys(variant.rpartition("/")[0] for variant in variants))
        for option in options:
            baselines = None
            for variant, cell in variants.items():
                if variant.rpartition("/")[0] != option:
                    continue
                algo = variant.rpartition("/")[2]
                trained = [u for u in cell if os.path.isfile(os.path.join(u.run_dir, "metrics.csv"))]
                if not trained:
                    lines.append(f"| {option} | {algo} | (not run) | | | | |")
                    continue
                curves = read_curves(trained)
                for ax, metric in zip(axes, CURVE_METRICS):
                    line, = ax.plot(curves["episode"], curves[metric].mean(1), label=f"{algo} ({option})")
                    ax.fill_between(curves["episode"], curves[metric].min(1), curves[metric].max(1),
                                    color=line.get_color(), alpha=0.15)
                paths = [eval_path(u, u.eval_scenarios[0]) for u in cell]
                if not all(os.path.isfile(path) for path in paths):
                    lines.append(f"| {option} | {algo} | (training) | | | | |")
                    continue
                files = [rundir.read_run_file(path, json.loads, "an evaluation of `demaddpg evaluate` (JSON)")
                         for path in paths]
                learned = {m: pooled(files, "learned", m) for m in CURVE_METRICS + ("residual_threat",)}
                per_seed = ", ".join(f"{v:.2f}" for v in learned["global_return"]["per_seed"])
                lines.append(f"| {option} | {algo} | {cell_text(learned['global_return'])} | {per_seed} | "
                             f"{cell_text(learned['local_return'])} | "
                             f"{cell_text(pooled_paired(files, 'noop', 'global_return'))} | "
                             f"{learned['residual_threat']['mean']:.4f} |")
                baselines = files if baselines is None else baselines
            if baselines is None:
                continue
            # The scripted policies of this option's env (an env option such as body occlusion changes them too).
            noop_mean = pooled(baselines, "noop", "global_return")["mean"]
            for name in SCRIPTED:
                stats = {m: pooled(baselines, name, m) for m in CURVE_METRICS + ("residual_threat",)}
                per_seed = ", ".join(f"{v:.2f}" for v in stats["global_return"]["per_seed"])
                lines.append(f"| {option} | *{name}* | {cell_text(stats['global_return'])} | {per_seed} | "
                             f"{cell_text(stats['local_return'])} | {stats['global_return']['mean'] - noop_mean:.2f} | "
                             f"{stats['residual_threat']['mean']:.4f} |")
                if option == options[0]:
                    for ax, metric in zip(axes, CURVE_METRICS):
                        ax.axhline(stats[metric]["mean"], ls="--" if name == "noop" else ":", color="k", lw=1,
                                   label=f"{name} ({option})")
        for ax, metric in zip(axes, ("global return", "local return")):
            ax.set_xlabel("episode")
            ax.set_ylabel(f"{metric} (eval, per episode)")
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        fig.suptitle(f"{scene}: mean over seeds, band = min..max")
        fig.tight_layout()
        fig.savefig(os.path.join(out_dir, f"fidelity_{scene}.png"), dpi=110)
        plt.close(fig)
        lines += ["", f"![{scene}](fidelity_{scene}.png)", ""]
    text = "\n".join(lines) + "\n"
    rundir.atomic_write(os.path.join(out_dir, SUMMARY), text)
    return text


__all__ = ["SUMMARY", "write_summary"]
