"""The α question: MADDPG trained with the entangled reward r = α r_g + (1 − α) r_l at several α
(`TrainConfig.alpha`, the sweep preset `alpha`), beside DE-MADDPG, which learns r_g and r_l with
separate critics and has no α. From the final evaluation the report's Tables I–II use, and, where
runs played the same evaluation episodes, their per-seed differences (`paired.pair`).

A task's section exists when its MADDPG runs (single-scenario, built-in scenario) cover at least two
distinct α: a run's α is config.task.alpha, or its scenario's default (`demaddpg.envs.DEFAULTS`) when
unset. α does not change the task (every run is evaluated on r_g and r_l apart), so a set α names
the experiment (`maddpg [alpha=0.25]`) in a task's column, like a training option.
"""

from __future__ import annotations

import numpy as np

from demaddpg.envs import DEFAULTS
from demaddpg.stats import bootstrap_band, ci_verdict, summary_stats
from demaddpg.tools.report.config import METRICS
from demaddpg.tools.report.figures import (BAND_REPS, BAND_SEED, PER_SEED_MAX, baseline_levels, draw_references,
                                          legend_below, save_task_figures)
from demaddpg.tools.report.paired import pair, stat_text
from demaddpg.tools.report.runs import Group
from demaddpg.tools.report.tables import md_table
from demaddpg.training.config import TrainConfig

ENTANGLED = ("maddpg",)
"""Algorithms trained on the entangled reward, whose α is swept."""
DISENTANGLED = ("de_maddpg",)
"""Algorithms with separate global and local critics: no α, drawn as horizontal bands."""


def run_alpha(config: TrainConfig) -> float | None:
    """The α a run trained with: config.task.alpha, else its scenario's default (None for an own environment)."""
    if config.task.alpha is not None:
        return float(config.task.alpha)
    if config.task.env or config.task.scenario not in DEFAULTS:
        return None
    return float(DEFAULTS[config.task.scenario].alpha)


def series_label(group: Group) -> str:
    """The experiment's label without its α: the runs one line of the α figure joins."""
    options = group.options_without("alpha", *group.shared)
    return f"{group.variant} [{options}]" if options else group.variant


def _stats(group: Group) -> dict:
    return {m: summary_stats(group.final_scores(m)) for m in METRICS}


def alpha_rows(groups: list[Group]) -> list[dict]:
    """Per task whose MADDPG groups cover ≥ 2 distinct α: {task, default_alpha, maddpg: [{label (the
    series), experiment, alpha, runs, metrics: {metric: summary_stats}, vs_default: `pair` against the
    series' default-α experiment (None for that one, or without shared episodes), vs_de_maddpg:
    {DE-MADDPG experiment: `pair` or None}}] (by series, then α), de_maddpg: [{label, runs, metrics,
    global_weight}],
    baselines: `baseline_levels` of the task's runs (the scripted policies' level on their episodes)}.
    Numbers are the final evaluation's per-seed values; pairs and baselines are from the baselines files."""
    single = [g for g in groups if not g.multi and not g.config.task.env]
    rows = []
    for task in dict.fromkeys(g.task for g in single):
        entangled = sorted((g for g in single if g.config.algorithm.algo in ENTANGLED and g.task == task
                            and run_alpha(g.config) is not None), key=lambda g: (series_label(g), run_alpha(g.config)))
        if len({run_alpha(g.config) for g in entangled}) < 2:
            continue
        default_alpha = float(DEFAULTS[entangled[0].config.task.scenario].alpha)
        disentangled = [g for g in single if g.config.algorithm.algo in DISENTANGLED and g.task == task]
        defaults = {series_label(g): g for g in entangled if run_alpha(g.config) == default_alpha}
        maddpg = []
        for g in entangled:
            default = defaults.get(series_label(g))
            maddpg.append({"label": series_label(g), "experiment": g.label, "alpha": run_alpha(g.config),
                           "runs": len(g.runs), "metrics": _stats(g),
                           "vs_default": pair(g, default) if default is not None and default is not g else None,
                           "vs_de_maddpg": {d.label: pair(g, d) for d in disentangled}})
        de = [{"label": g.label, "runs": len(g.runs), "metrics": _stats(g),
               "global_weight": float(g.config.de_maddpg.global_weight)} for g in disentangled]
        rows.append({"task": task, "default_alpha": default_alpha, "maddpg": maddpg, "de_maddpg": de,
                     "baselines": baseline_levels([g for g in single if g.task == task])})
    return rows


def _paired_text(paired: dict | None, metric: str) -> str:
    if paired is None:
        return ""
    stats = paired["metrics"][metric]
    return f"{stat_text(stats)} ({ci_verdict(stats)}, n={len(paired['seeds'])})"


def _weights_text(de: dict) -> str:
    """`no α`, or for an actor objective w Q_g + Q_l with w ≠ 1 the α whose r = α r_g + (1 − α) r_l weighs the
    returns alike (α / (1 − α) = w): `no α; weights 9 : 1, as α 0.9`."""
    w = de.get("global_weight", 1.0)
    return "no α" if w == 1.0 else f"no α; weights {w:g} : 1, as α {w / (1.0 + w):.3g}"


def _baselines_text(levels: dict) -> str:
    """`Scripted baselines ...: noop global return -1.16, local return -0.00 (n=4); greedy ...`."""
    parts = [f"{policy} " + ", ".join(f"{m.replace('_', ' ')} {mean:.2f}" for m, (mean, _) in by_metric.items())
             + f" (n={max(n for _, n in by_metric.values())})" for policy, by_metric in levels.items()]
    return "Scripted baselines, mean over the seeds' final-evaluation episodes: " + "; ".join(parts) + "."


def alpha_markdown(rows: list[dict], figures: list[tuple[str, list[str]]]) -> list[str]:
    """The "The α question" section (nothing when no task has MADDPG runs at two α)."""
    if not rows:
        return []
    lines = ["## The α question", "",
             "MADDPG learns one critic of the entangled reward r = α r_g + (1 − α) r_l; DE-MADDPG learns r_g and r_l "
             "with separate critics and has no α. Final evaluation (as in Tables I–II), mean ± 95% t half-width over "
             "seeds; the figure shows MADDPG's seeds as dots and every DE-MADDPG experiment as a horizontal line at its "
             f"mean, with its seeds as thin lines, and, for more than {PER_SEED_MAX} seeds, the 95% bootstrap CI of the "
             "mean (bars, bands), which stays inside the returns' range. *− default α* and the second table are "
             "paired per seed on the very same evaluation episodes (the baselines files, as in \"Between "
             "experiments\"): mean ± 95% t half-width of the difference, where that interval lies against 0, and "
             "the number of seeds paired.", ""]
    images = dict(figures)
    for row in rows:
        body = [[p["label"], f"{p['alpha']:g}" + (" (default)" if p["alpha"] == row["default_alpha"] else ""),
                 str(len(p["metrics"][METRICS[0]]["per_seed"]))] + [stat_text(p["metrics"][m]) for m in METRICS]
                + [_paired_text(p["vs_default"], m) for m in METRICS] for p in row["maddpg"]]
        body += [[d["label"], _weights_text(d), str(len(d["metrics"][METRICS[0]]["per_seed"]))]
                 + [stat_text(d["metrics"][m]) for m in METRICS] + [""] * len(METRICS) for d in row["de_maddpg"]]
        metric_names = [m.replace("_", " ") for m in METRICS]
        lines += [f"**{row['task']}**", ""] + md_table(
            ["experiment", "α", "seeds"] + metric_names + [f"− default α, {m}" for m in metric_names], body) + [""]
        if row.get("baselines"):
            lines += [_baselines_text(row["baselines"]), ""]
        if row["de_maddpg"]:
            versus = [[p["label"], f"{p['alpha']:g}"] + [_paired_text(p["vs_de_maddpg"][d["label"]], METRICS[0])
                                                         for d in row["de_maddpg"]] for p in row["maddpg"]]
            lines += [f"MADDPG − DE-MADDPG, {metric_names[0]}, on the same episodes:", ""] + md_table(
                ["MADDPG", "α"] + [f"− {d['label']}" for d in row["de_maddpg"]], versus) + [""]
        if row["task"] in images:
            names = images[row["task"]]
            lines += [f"![α on {row['task']}]({names[0]}) ([svg]({names[1]}))", ""]
    return lines


def _bootstrap_interval(per_seed: list) -> tuple[float, float] | None:
    """95% bootstrap interval of the mean of more than PER_SEED_MAX seeds (inside their range), else None."""
    values = np.array([v for v in per_seed if v is not None], np.float64)
    if values.size <= PER_SEED_MAX:
        return None
    low, high = bootstrap_band(values[:, None], BAND_REPS, BAND_SEED)
    return float(low[0]), float(high[0])


def alpha_figure(row: dict):
    """Two panels (global, local return) against α: MADDPG's mean and seeds, DE-MADDPG as horizontal levels,
    the scripted baselines (noop, greedy) as grey reference lines where the runs have baselines files.

    As in the learning curves, an interval is drawn only where it says something and stays inside what the
    returns allow: each seed is shown (dots for MADDPG, thin lines for DE-MADDPG), and with more than
    PER_SEED_MAX seeds the 95% bootstrap interval of the mean (an error bar, a band). The tables keep the
    Student-t intervals."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 5.0))
    labels = list(dict.fromkeys(p["label"] for p in row["maddpg"]))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, metric in zip(axes, METRICS):
        for i, label in enumerate(labels):
            points = [p for p in row["maddpg"] if p["label"] == label]
            alphas = np.array([p["alpha"] for p in points])
            means = np.array([np.nan if p["metrics"][metric]["mean"] is None else p["metrics"][metric]["mean"] for p in points])
            intervals = [_bootstrap_interval(p["metrics"][metric]["per_seed"]) for p in points]
            below = [0.0 if b is None else m - b[0] for m, b in zip(means, intervals)]
            above = [0.0 if b is None else b[1] - m for m, b in zip(means, intervals)]
            colour = colours[i % len(colours)]
            ax.errorbar(alphas, means, yerr=[below, above], color=colour, marker="o", capsize=4,
                        label=f"{label} (mean; bars: 95% bootstrap CI, > {PER_SEED_MAX} seeds)")
            for p in points:
                seeds = [v for v in p["metrics"][metric]["per_seed"] if v is not None]
                ax.plot([p["alpha"] + 0.015] * len(seeds), seeds, "o", ms=3, alpha=0.5, color=colour,
                        label=f"_{label} seeds")  # beside the mean's marker, not hidden behind it
        for j, d in enumerate(row["de_maddpg"]):
            stats = d["metrics"][metric]
            if stats["mean"] is None:
                continue
            colour = colours[(len(labels) + j) % len(colours)]
            seeds = [v for v in stats["per_seed"] if v is not None]
            ax.axhline(stats["mean"], color=colour, lw=1.5, label=f"{d['label']} ({_weights_text(d)}, n={len(seeds)})")
            interval = _bootstrap_interval(stats["per_seed"])
            if interval is not None:
                ax.axhspan(*interval, color=colour, alpha=0.15, lw=0)
            elif len(seeds) > 1:
                for v in seeds:
                    ax.axhline(v, color=colour, lw=0.6, alpha=0.5, ls="-", label=f"_{d['label']} seed")
        draw_references(ax, row.get("baselines", {}), metric)
        ax.axvline(row["default_alpha"], color="0.5", lw=0.8, ls=":", label="_default α")
        ax.set_xlabel("α (weight of the global reward in MADDPG's reward)")
        ax.set_ylabel(f"{metric.replace('_', ' ')} (final evaluation)")
        ax.set_xlim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{row['task']}: the α question\ndots and thin lines: seeds; with more than {PER_SEED_MAX} seeds, "
                 f"the 95% bootstrap CI of the mean; grey: scripted baselines; dotted: the scenario's default α = "
                 f"{row['default_alpha']:g}",
                 fontsize=9)
    handles = axes[0].get_legend_handles_labels()[0]
    bottom = legend_below(fig, handles)
    fig.tight_layout(rect=(0, bottom, 1, 1))
    return fig


def plot_alpha(rows: list[dict], out_dir: str) -> list[tuple[str, list[str]]]:
    """alpha__<task>.png/.svg of every row: [(task, [png, svg])]."""
    return save_task_figures(rows, out_dir, "alpha", alpha_figure)


__all__ = ["DISENTANGLED", "ENTANGLED", "alpha_figure", "alpha_markdown", "alpha_rows", "plot_alpha", "run_alpha",
           "series_label"]
