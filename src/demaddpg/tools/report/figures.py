"""The report's figures: learning curves with 95% CI bands and the one-seed stability plot (PNG and SVG)."""

from __future__ import annotations

import csv
import io
import os
import re
from dataclasses import dataclass

import numpy as np

from demaddpg.stats import mean_and_band
from demaddpg.tools.report.config import METRICS, ReportConfig
from demaddpg.tools.report.runs import Group
from demaddpg.training import rundir

@dataclass
class Curves:
    episodes: np.ndarray
    """[P] training episodes at the evaluation points."""
    values: dict[str, np.ndarray]
    """metric -> [S, P], one row per seed (NaN where a seed has no value)."""


def read_curves(path: str, columns: tuple[str, ...]) -> Curves:
    """The metrics.csv of one run directory as [S, P] arrays of `columns`."""
    with open(os.path.join(path, "metrics.csv")) as f:
        rows = list(csv.DictReader(f))
    episodes = np.array(sorted({int(r["episode"]) for r in rows}), dtype=np.int64)
    seeds = sorted({int(r["seed"]) for r in rows})
    point = {e: i for i, e in enumerate(episodes)}
    values = {c: np.full((len(seeds), episodes.size), np.nan) for c in columns}
    for r in rows:
        for c in columns:
            values[c][seeds.index(int(r["seed"])), point[int(r["episode"])]] = float(r[c])
    return Curves(episodes, values)


def group_curves(group: Group, source: str = "eval") -> Curves:
    """Curves of a group: every run's seeds stacked, on the evaluation points all runs share.

    Returned under the names global_return / local_return, whichever `source` they come from
    (eval: the periodic evaluation; train: the training episodes' returns)."""
    prefix = "" if source == "eval" else "train_"
    per_run = [read_curves(run.path, tuple(prefix + m for m in METRICS)) for run in group.runs]
    common = per_run[0].episodes
    for c in per_run[1:]:
        common = np.intersect1d(common, c.episodes)
    values = {m: np.concatenate([c.values[prefix + m][:, np.isin(c.episodes, common)] for c in per_run]) for m in METRICS}
    return Curves(common, values)


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_")


def save_figure(fig, out_dir: str, stem: str) -> list[str]:
    """`stem`.png and `stem`.svg in `out_dir`, written atomically; returns the file names."""
    names = []
    for ext in ("png", "svg"):
        buf = io.BytesIO()
        fig.savefig(buf, format=ext, dpi=110)
        rundir.atomic_write(os.path.join(out_dir, f"{stem}.{ext}"), buf.getvalue())
        names.append(f"{stem}.{ext}")
    return names


def plot_curves(groups: list[Group], task: str, out_dir: str, source: str) -> list[str]:
    """curves__<task>: global and local return against episodes, one line per group, 95% CI band."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for g in groups:
        curves = group_curves(g, source)
        for ax, metric in zip(axes, METRICS):
            mean, half = mean_and_band(curves.values[metric])
            line, = ax.plot(curves.episodes, mean, marker="o" if curves.episodes.size <= 30 else None, ms=3,
                            label=f"{g.label} (n={curves.values[metric].shape[0]})")
            if half is not None:
                ax.fill_between(curves.episodes, mean - half, mean + half, color=line.get_color(), alpha=0.2)
    what = "periodic evaluation" if source == "eval" else "training episodes"
    for ax, metric in zip(axes, METRICS):
        ax.set_xlabel("training episode")
        ax.set_ylabel(f"{metric.replace('_', ' ')} ({what})")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"{task}: mean over seeds, band = 95% CI (Student t)", fontsize=10)
    fig.tight_layout()
    names = save_figure(fig, out_dir, f"curves__{slug(task)}")
    plt.close(fig)
    return names


def plot_stability(groups: list[Group], task: str, out_dir: str, source: str, seed: int) -> list[str]:
    """stability__<task>: one seed's global-return curve per group (the paper's stability figure)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    drawn = 0
    for g in groups:
        curves = group_curves(g, source)
        if seed < curves.values["global_return"].shape[0]:
            ax.plot(curves.episodes, curves.values["global_return"][seed], label=g.label,
                    marker="o" if curves.episodes.size <= 30 else None, ms=3)
            drawn += 1
    if not drawn:
        plt.close(fig)
        return []
    ax.set_xlabel("training episode")
    ax.set_ylabel("global return")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"{task}: seed #{seed} of each algorithm", fontsize=10)
    fig.tight_layout()
    names = save_figure(fig, out_dir, f"stability__{slug(task)}")
    plt.close(fig)
    return names


def write_figures(groups: list[Group], out: str, config: ReportConfig) -> dict[str, list[tuple[str, list[str]]]]:
    """Learning curves of every task trained on, and stability plots of the single-scenario ones:
    {"curves": [(task, [png, svg])], "stability": [...]}."""
    figures = {"curves": [], "stability": []}
    for task in dict.fromkeys(g.task for g in groups):
        members = [g for g in groups if g.task == task]
        figures["curves"].append((task, plot_curves(members, task, out, config.curves)))
        if not members[0].multi:
            names = plot_stability(members, task, out, config.curves, config.stability_seed)
            if names:
                figures["stability"].append((task, names))
    return figures


__all__ = ["Curves", "group_curves", "plot_curves", "plot_stability", "read_curves", "save_figure", "write_figures"]
