"""The report's figures: learning curves (each seed's line for groups of a few seeds, a bootstrap band
of the mean for more, the scripted baselines as reference lines) and the one-seed stability plot (PNG and SVG)."""

from __future__ import annotations

import io
import os
import re
from dataclasses import dataclass

import numpy as np

from demaddpg.stats import bootstrap_band
from demaddpg.tools.report.config import METRICS, ReportConfig
from demaddpg.tools.report.paired import BASELINES, SAME_RETURN_RTOL
from demaddpg.tools.report.runs import Group
from demaddpg.training import rundir

PER_SEED_MAX = 3
"""Groups with at most this many seeds show every seed's curve (thin lines) instead of a band: a 95%
interval of two or three seeds says little (Student's t with 1 degree of freedom is 12.7 standard errors)."""
BAND_REPS, BAND_SEED = 2000, 0
"""Bootstrap replications and seed of the learning-curve bands (the same figure every time)."""
REFERENCE_STYLE = {"noop": {"color": "0.25", "linestyle": "--"}, "greedy": {"color": "0.25", "linestyle": ":"},
                   "random": {"color": "0.55", "linestyle": "-."}}
"""How each baseline's reference line is drawn."""

@dataclass
class Curves:
    episodes: np.ndarray
    """[P] training episodes at the evaluation points."""
    values: dict[str, np.ndarray]
    """metric -> [S, P], one row per seed (NaN where a seed has no value)."""


def read_curves(path: str, columns: tuple[str, ...]) -> Curves:
    """The metrics.csv of one run directory as [S, P] arrays of `columns`."""
    rows = rundir.read_metrics(path)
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
    """`stem`.png and `stem`.svg in `out_dir`, written atomically; returns the file names. The SVG carries no date
    and its element ids are hashed from `stem`, so that a regenerated report rewrites only the figures that changed."""
    import matplotlib

    names = []
    for ext in ("png", "svg"):
        buf = io.BytesIO()
        with matplotlib.rc_context({"svg.hashsalt": stem}):
            fig.savefig(buf, format=ext, dpi=110, metadata={"Date": None} if ext == "svg" else None)
        rundir.atomic_write(os.path.join(out_dir, f"{stem}.{ext}"), buf.getvalue())
        names.append(f"{stem}.{ext}")
    return names


def save_task_figures(rows: list[dict], out_dir: str, prefix: str, draw) -> list[tuple[str, list[str]]]:
    """`<prefix>__<task>.png/.svg` of `draw(row)` for every row (a dict with "task"): [(task, [png, svg])]."""
    import matplotlib.pyplot as plt

    written = []
    for row in rows:
        fig = draw(row)
        written.append((row["task"], save_figure(fig, out_dir, f"{prefix}__{slug(row['task'])}")))
        plt.close(fig)
    return written


def short_number(x: float, _position=None) -> str:
    """Tick label of an episode count: 5000 -> 5k, 12500 -> 12.5k, 2000000 -> 2M, 400 -> 400."""
    if x == 0:
        return "0"
    for scale, suffix in ((1e6, "M"), (1e3, "k")):
        if abs(x) >= scale:
            return f"{x / scale:g}{suffix}"
    return f"{x:g}"


def episode_axis(ax) -> None:
    """x axis of training episodes: at most ~6 round ticks, labelled 5k, 10k, ..."""
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(nbins=5, steps=[1, 2, 2.5, 5, 10], integer=True))
    ax.xaxis.set_major_formatter(FuncFormatter(short_number))
    ax.set_xlabel("training episode")


def baseline_levels(groups: list[Group], metrics: tuple[str, ...] = METRICS) -> dict[str, dict[str, tuple[float, int]]]:
    """policy -> metric -> (mean, seeds) of each scripted baseline in the groups' baselines files
    (`eval__<scenario>__<episodes>__baselines.json`; the same seed of the same episodes evaluated by
    several runs, of any seed count (`paired.seed_values`), counts once). A multi-scenario group's level
    is, per seed, the mean over the scenarios it trained on, which is what its curve's evaluation
    episodes, each drawing a scenario uniformly, expect; it needs a file on every one of them. Empty
    when no group has such files; a metric that some file lacks (`vip_progress` in files older than it) counts
    only the files that have it."""
    levels: dict[str, dict[str, tuple[float, int]]] = {}
    for policy in BASELINES:
        for metric in metrics:
            seen: dict[tuple[int, int], list[tuple]] = {}  # seed key -> the distinct per-scenario values seen
            for g in groups:
                for run in g.runs:
                    files = [run.baselines.get(scenario, {}) for scenario in g.evaluated_scenarios]
                    if not all(metric in f.get(policy, {}) for f in files):
                        continue
                    per_scenario = [f[policy][metric]["per_seed"] for f in files]
                    for i, values in enumerate(zip(*per_scenario)):
                        if None in values:
                            continue
                        known = seen.setdefault((run.config.run.seed, i), [])
                        if not any(len(v) == len(values) and np.allclose(v, values, rtol=SAME_RETURN_RTOL, atol=0.0)
                                   for v in known):
                            known.append(values)
            means = [float(np.mean(v)) for known in seen.values() for v in known]
            if means:
                levels.setdefault(policy, {})[metric] = (float(np.mean(means)), len(means))
    return levels


def draw_references(ax, levels: dict, metric: str) -> list:
    """Horizontal lines of the baselines' `metric`, labelled `noop (-1.88, n=2)`; returns them."""
    lines = []
    for policy, by_metric in levels.items():
        if metric in by_metric:
            mean, n = by_metric[metric]
            lines.append(ax.axhline(mean, lw=1.2, label=f"{policy} ({mean:.2f}, n={n})", **REFERENCE_STYLE.get(policy, {})))
    return lines


def draw_group(ax, episodes: np.ndarray, values: np.ndarray, label: str, marker: str | None):
    """Mean over seeds (thick), and each seed (thin) for up to PER_SEED_MAX seeds, else a 95% bootstrap band."""
    n = values.shape[0]
    with np.errstate(all="ignore"):
        mean = np.nanmean(values, axis=0) if n > 1 else values[0]
    line, = ax.plot(episodes, mean, lw=1.8, marker=marker, ms=3, label=f"{label} (n={n})")
    if 1 < n <= PER_SEED_MAX:
        for k, row in enumerate(values):
            ax.plot(episodes, row, color=line.get_color(), lw=0.7, alpha=0.45, label=f"_{label} seed {k}")
    elif n > PER_SEED_MAX:
        low, high = bootstrap_band(values, BAND_REPS, BAND_SEED)
        ax.fill_between(episodes, low, high, color=line.get_color(), alpha=0.2, lw=0)
    return line


LEGEND_CHAR_IN = 0.055
"""Width of one character of the 7-point legend text, in inches (with some slack), to fit its columns."""
LEGEND_ROW_IN = 0.17
"""Height of one legend row, in inches."""


def legend_below(fig, handles: list) -> float:
    """The groups' legend under the panels, in as many columns (up to 3) as its longest label leaves room
    for in the figure's width; the figure grows by the legend's rows, so the panels keep their size.
    Returns the figure fraction the legend takes."""
    if not handles:
        return 0.0
    widest = max(len(h.get_label()) for h in handles) * LEGEND_CHAR_IN + 0.6  # + the handle's line
    columns = max(1, min(3, -(-len(handles) // 3), int(fig.get_figwidth() // widest)))
    rows = -(-len(handles) // columns)
    legend_in = LEGEND_ROW_IN * rows + 0.1
    fig.set_figheight(fig.get_figheight() + legend_in)
    fig.legend(handles=handles, loc="lower center", ncol=columns, fontsize=7, frameon=False)
    return legend_in / fig.get_figheight()


def curves_figure(groups: list[Group], task: str, source: str):
    """The learning-curve figure of one task (its matplotlib Figure; `plot_curves` saves it)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.4))
    seeds, handles = [], []
    for g in groups:
        curves = group_curves(g, source)
        marker = "o" if curves.episodes.size <= 30 else None
        handles += [draw_group(ax, curves.episodes, curves.values[metric], g.label, marker)
                    for ax, metric in zip(axes, METRICS)][:1]
        seeds.append(curves.values[METRICS[0]].shape[0])
    levels = baseline_levels(groups)
    what = "periodic evaluation" if source == "eval" else "training episodes"
    for ax, metric in zip(axes, METRICS):
        references = draw_references(ax, levels, metric)
        episode_axis(ax)
        ax.set_ylabel(f"{metric.replace('_', ' ')} ({what})")
        ax.grid(alpha=0.3)
        if references:
            ax.legend(handles=references, fontsize=7, loc="lower right")
    bottom = legend_below(fig, handles)
    parts = ["thick: mean over seeds"]
    if any(1 < n <= PER_SEED_MAX for n in seeds):
        parts.append(f"thin: each seed (groups of ≤{PER_SEED_MAX} seeds)")
    if any(n > PER_SEED_MAX for n in seeds):
        parts.append("band: 95% bootstrap CI of the mean")
    if levels:
        parts.append("grey: baselines (final-evaluation episodes"
                     + ("; their mean over the scenarios)" if any(g.multi for g in groups) else ")"))
    fig.suptitle(f"{task}\n" + "; ".join(parts), fontsize=9)
    fig.tight_layout(rect=(0, bottom, 1, 0.98))
    return fig


def plot_curves(groups: list[Group], task: str, out_dir: str, source: str) -> list[str]:
    """curves__<task>: global and local return against episodes, one colour per group (see `curves_figure`)."""
    import matplotlib.pyplot as plt

    fig = curves_figure(groups, task, source)
    names = save_figure(fig, out_dir, f"curves__{slug(task)}")
    plt.close(fig)
    return names


def stability_figure(groups: list[Group], task: str, source: str, seed: int):
    """One seed's global-return curve per group, the scripted baselines beside them (None when no group has that seed)."""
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
        return None
    draw_references(ax, baseline_levels(groups), "global_return")
    episode_axis(ax)
    ax.set_ylabel("global return")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"{task}: seed #{seed} of each algorithm", fontsize=10)
    fig.tight_layout()
    return fig


def plot_stability(groups: list[Group], task: str, out_dir: str, source: str, seed: int) -> list[str]:
    """stability__<task>: one seed's global-return curve per group (the paper's stability figure)."""
    import matplotlib.pyplot as plt

    fig = stability_figure(groups, task, source, seed)
    if fig is None:
        return []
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


__all__ = ["BAND_REPS", "BAND_SEED", "Curves", "PER_SEED_MAX", "baseline_levels", "curves_figure", "episode_axis",
           "group_curves", "plot_curves", "plot_stability", "read_curves", "save_figure", "short_number",
           "stability_figure", "write_figures"]
