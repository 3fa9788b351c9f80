"""Both returns at once (issue 33): per task, each learner family's experiments as points (local return,
global return) of their final evaluation, each family's front, noop and greedy, and whether one family's
front dominates the other's.

- The MADDPG family: MADDPG at every α it was trained with (`alpha.run_alpha`: one entangled critic of
  r = α r_g + (1 − α) r_l).
- The DE-MADDPG family: DE-MADDPG at every actor weight (`--global-weight`) and every local constraint
  (`--local-constraint`, where the weight adapts): a global and a local critic.

A point *dominates* another when it is above and to the right of it: higher on both returns, each difference's
95% CI above 0. The difference is paired per seed on the very same evaluation episodes where the two share them
(`paired.pair`, as everywhere in the report); otherwise it is the difference of the means with the half-width
√(h_x² + h_y²) of the two t half-widths (marked *unpaired*). A family's *front* is its points that no other of its
points dominates by the means. One family's front *dominates* the other's when one of its points dominates every
point of the other's front; it *reaches beyond* it when one of its points dominates at least one of them.

Beside each point stand its *late evaluations*: per seed, the mean of the periodic evaluations (metrics.csv) over
the last `LATE_FRACTION` of training, then mean ± 95% t half-width over seeds. One final evaluation can be a lucky
draw; twenty evaluations of the late policies are the check on it. Beside each point stands also its *VIP progress*:
the share of the VIP's way to its goal it covered in the final evaluation. No reward asks for it, but a point that
buys the team reward by pushing the VIP back from its goal (below 0) is not escorting it, and the table says so.
"""

from __future__ import annotations

import math

import numpy as np

from demaddpg.stats import summary_stats
from demaddpg.tools.report.alpha import run_alpha
from demaddpg.tools.report.figures import baseline_levels, group_curves, legend_below, save_task_figures
from demaddpg.tools.report.paired import pair
from demaddpg.tools.report.runs import Group, as_floats
from demaddpg.tools.report.tables import md_table

FAMILIES = {"maddpg": "MADDPG (one critic, α)", "de_maddpg": "DE-MADDPG (two critics)"}
"""Algorithm -> the family its experiments form."""
RETURNS = ("global_return", "local_return")
LATE_FRACTION = 0.4
"""The late evaluations are those after the first 1 − LATE_FRACTION of a run's last evaluated episode: the last 8 000
of the paper's 20 000 episodes, 20 evaluations per seed at eval_every 400."""
VIP_PROGRESS = "vip_progress"
"""The evaluation files' VIP progress: (d_0 − d_end) / d_0 of the VIP's distance to its goal, below 0 pushed back."""


def _setting(group: Group) -> str:
    """What places the experiment within its family: `α 0.25`, `weight 9`, `local ≥ -0.5` (`…, noise-free measure`
    where `--constraint-measure deterministic` moves the multiplier)."""
    if group.config.algorithm.algo == "maddpg":
        return f"α {run_alpha(group.config):g}"
    options = group.config.de_maddpg
    if options.local_constraint is not None:
        measure = ", noise-free measure" if options.constraint_measure == "deterministic" else ""
        return f"local ≥ {options.local_constraint:g}{measure}"
    return f"weight {options.global_weight:g}"


def late_evaluations(group: Group, fraction: float = LATE_FRACTION) -> dict | None:
    """{metric: summary_stats over seeds of each seed's mean periodic evaluation at episodes past (1 − fraction) of
    the last evaluated one}, with `evaluations`: how many points each seed's mean is of. None without any."""
    curves = group_curves(group, "eval")
    if curves.episodes.size == 0:
        return None
    late = curves.episodes > (1.0 - fraction) * curves.episodes[-1]
    result = {}
    for m in RETURNS:
        values = curves.values[m][:, late]
        seen = ~np.isnan(values).all(axis=1)
        if not seen.any():
            return None
        result[m] = summary_stats([float(v) for v in np.nanmean(values[seen], axis=1)])
    return {**result, "evaluations": int(late.sum())}


def vip_progress(group: Group) -> dict | None:
    """summary_stats over seeds of the learned policy's VIP progress in the group's baselines files (its final
    evaluation beside noop and greedy) that hold it: files written before the metric existed lack it, so it may be
    of fewer seeds than the point (`per_seed` says how many). None where no file holds it."""
    files = [run.baselines.get(scenario, {}) for run in group.runs for scenario in group.evaluated_scenarios]
    values = [v for f in files if VIP_PROGRESS in f.get("learned", {}) for v in f["learned"][VIP_PROGRESS]["per_seed"]]
    return summary_stats(as_floats(values)) if values else None


def _dominance(x: Group, y: Group) -> dict:
    """x − y on both returns: {metric: {mean, ci95}}, `paired`, and `verdict` (x dominates / is dominated / neither)."""
    paired = pair(x, y)
    if paired is not None:
        diffs = {m: paired["metrics"][m] for m in RETURNS}
    else:
        diffs = {}
        for m in RETURNS:
            a, b = summary_stats(x.final_scores(m)), summary_stats(y.final_scores(m))
            half = None if a["ci95"] is None or b["ci95"] is None else math.hypot(a["ci95"], b["ci95"])
            diffs[m] = {"mean": a["mean"] - b["mean"], "ci95": half}
    lows = [None if d["ci95"] is None else d["mean"] - d["ci95"] for d in diffs.values()]
    highs = [None if d["ci95"] is None else d["mean"] + d["ci95"] for d in diffs.values()]
    verdict = ("dominates" if all(v is not None and v > 0 for v in lows) else
               "is dominated" if all(v is not None and v < 0 for v in highs) else "neither")
    return {"metrics": {m: {"mean": d["mean"], "ci95": d["ci95"]} for m, d in diffs.items()},
            "paired": paired is not None, "seeds": len(paired["seeds"]) if paired else None, "verdict": verdict}


def front(points: list[dict]) -> list[str]:
    """Labels of the points that no other point beats on both mean returns (ties on both keep both)."""
    def beats(p, q):
        g, l = (p["metrics"][m]["mean"] for m in RETURNS)
        qg, ql = (q["metrics"][m]["mean"] for m in RETURNS)
        return g >= qg and l >= ql and (g > qg or l > ql)

    return [p["label"] for p in points if not any(beats(q, p) for q in points if q is not p)]


def _verdict(rows: dict, front_of_loser: list[str]) -> tuple[str, list]:
    """`dominates` / `reaches beyond` / `does not reach beyond` the front `front_of_loser`, from `rows` ({x: {y:
    `_dominance` of x over y}}), and the (x, [y, ...]) pairs behind it."""
    wins = {x: [y for y in front_of_loser if rows[x][y]["verdict"] == "dominates"] for x in rows}
    everywhere = [x for x, ys in wins.items() if ys and len(ys) == len(front_of_loser)]
    if everywhere:
        return "dominates", [(x, wins[x]) for x in everywhere]
    some = [(x, ys) for x, ys in wins.items() if ys]
    return ("reaches beyond" if some else "does not reach beyond"), some


def pareto_rows(groups: list[Group]) -> list[dict]:
    """Per single-scenario task with experiments of both families: {task, points: [{label, family, setting, seeds,
    metrics: {global_return, local_return: summary_stats}, late: `late_evaluations`, vip_progress: `vip_progress`,
    on_front}], fronts: {family: [label]}, versus: {maddpg label: {de_maddpg label: `_dominance`}}, verdicts:
    {"de_maddpg over maddpg": ..., "maddpg over de_maddpg": ...} ({verdict, by: [[x, [y, ...]]]}), baselines:
    `baseline_levels` of both returns and VIP progress}."""
    single = [g for g in groups if not g.multi and not g.config.task.env and g.config.algorithm.algo in FAMILIES]
    rows = []
    for task in dict.fromkeys(g.task for g in single):
        members = [g for g in single if g.task == task and (g.config.algorithm.algo != "maddpg"
                                                            or run_alpha(g.config) is not None)]
        by_family = {f: [g for g in members if g.config.algorithm.algo == f] for f in FAMILIES}
        if not all(by_family.values()):
            continue
        points, fronts = [], {}
        for family, family_groups in by_family.items():
            family_points = [{"label": g.label, "family": family, "setting": _setting(g), "seeds": len(g.final_scores(RETURNS[0])),
                              "metrics": {m: summary_stats(g.final_scores(m)) for m in RETURNS},
                              "late": late_evaluations(g), "vip_progress": vip_progress(g)} for g in family_groups]
            fronts[family] = front(family_points)
            points += [{**p, "on_front": p["label"] in fronts[family]} for p in family_points]
        versus = {x.label: {y.label: _dominance(x, y) for y in by_family["de_maddpg"]} for x in by_family["maddpg"]}
        flipped = {y.label: {x.label: _flip(versus[x.label][y.label]) for x in by_family["maddpg"]}
                   for y in by_family["de_maddpg"]}
        verdicts = {}
        for winner, loser, table in (("de_maddpg", "maddpg", flipped), ("maddpg", "de_maddpg", versus)):
            verdict, by = _verdict(table, fronts[loser])
            verdicts[f"{winner} over {loser}"] = {"verdict": verdict, "by": [[x, ys] for x, ys in by]}
        rows.append({"task": task, "points": points, "fronts": fronts, "versus": versus, "verdicts": verdicts,
                     "baselines": baseline_levels([g for g in groups if g.task == task and not g.multi],
                                                  RETURNS + (VIP_PROGRESS,))})
    return rows


def _flip(d: dict) -> dict:
    verdict = {"dominates": "is dominated", "is dominated": "dominates"}.get(d["verdict"], "neither")
    return {**d, "metrics": {m: {"mean": -v["mean"], "ci95": v["ci95"]} for m, v in d["metrics"].items()},
            "verdict": verdict}


def _stat(stats: dict) -> str:
    if stats["mean"] is None:
        return "n/a"
    return f"{stats['mean']:+.3f}" + ("" if stats["ci95"] is None else f" ± {stats['ci95']:.3f}")


def _progress(progress: dict | None, seeds: int) -> str:
    if progress is None:
        return "n/a"
    known = len(progress["per_seed"])
    return _stat(progress) + ("" if known == seeds else f" ({known} of {seeds} seeds)")


def _late(late: dict | None) -> str:
    if late is None:
        return "n/a"
    return f"{_stat(late['global_return'])} / {_stat(late['local_return'])} ({late['evaluations']} per seed)"


def pareto_markdown(rows: list[dict], figures: list[tuple[str, list[str]]]) -> list[str]:
    """The "Both returns at once" section (nothing when no task has both families)."""
    if not rows:
        return []
    lines = ["## Both returns at once: the fronts", "",
             "Each experiment is a point (local return, global return) of its final evaluation, mean ± 95% t "
             "half-width over seeds. A point dominates another when it is higher on both returns with each "
             "difference's 95% CI above 0: paired per seed on the same evaluation episodes where the two share "
             "them, else the difference of means with √(h_x² + h_y²) (*unpaired*). A family's front is its points "
             "that none of its others beats on both means; one front dominates the other when one of its points "
             "dominates every point of the other's front, and reaches beyond it when it dominates at least one. "
             f"*Late evaluations*: per seed, the mean of the periodic evaluations over the last {LATE_FRACTION:.0%} of "
             "training, then mean ± 95% t half-width over seeds (global / local): the check on a lucky final draw. "
             "*VIP progress*: the share of the VIP's way to its goal it covered in the final evaluation; no reward "
             "asks for it, and below 0 the guards pushed the VIP back from its goal.", ""]
    images = dict(figures)
    for row in rows:
        body = [[p["label"], FAMILIES[p["family"]], p["setting"], str(p["seeds"]), _stat(p["metrics"]["global_return"]),
                 _stat(p["metrics"]["local_return"]), "yes" if p["on_front"] else "", _late(p["late"]),
                 _progress(p["vip_progress"], p["seeds"])]
                for p in row["points"]]
        for policy, by_metric in row["baselines"].items():
            if all(m in by_metric for m in RETURNS):
                body.append([policy, "scripted", "", str(by_metric[RETURNS[0]][1])]
                            + [f"{by_metric[m][0]:+.3f}" for m in RETURNS] + ["", ""]
                            + [f"{by_metric[VIP_PROGRESS][0]:+.3f}" if VIP_PROGRESS in by_metric else "n/a"])
        lines += [f"**{row['task']}**", ""] + md_table(
            ["experiment", "family", "setting", "seeds", "global return", "local return", "on its front",
             "late evaluations", "VIP progress"], body) + [""]
        for key, v in row["verdicts"].items():
            winner, loser = (FAMILIES[f].split(" (")[0] for f in key.split(" over "))
            by = "; ".join(f"{x} above and right of {', '.join(ys)}" for x, ys in v["by"])
            lines.append(f"- {winner}'s front {v['verdict']} {loser}'s" + (f": {by}" if by else "") + ".")
        pairs = [[x, y, _stat(d["metrics"]["global_return"]), _stat(d["metrics"]["local_return"]),
                  f"paired, n={d['seeds']}" if d["paired"] else "unpaired", d["verdict"]]
                 for x, ys in row["versus"].items() for y, d in ys.items()]
        lines += ["", "MADDPG − DE-MADDPG, every pair:", ""] + md_table(
            ["MADDPG", "DE-MADDPG", "global return", "local return", "difference", "MADDPG point"], pairs) + [""]
        if row["task"] in images:
            names = images[row["task"]]
            lines += [f"![fronts on {row['task']}]({names[0]}) ([svg]({names[1]}))", ""]
    return lines


STYLE = {"maddpg": {"color": "#1f77b4", "marker": "o"}, "de_maddpg": {"color": "#d62728", "marker": "s"}}
BASELINE_STYLE = {"noop": {"color": "0.2", "marker": "x"}, "greedy": {"color": "0.45", "marker": "^"}}


def pareto_figure(row: dict):
    """Global against local return: every point with its 95% t intervals on both axes, each family's front
    joined (by local return), its settings written beside its points, noop and greedy."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5.5))
    for family, label in FAMILIES.items():
        points = [p for p in row["points"] if p["family"] == family]
        style = STYLE[family]
        for p in points:
            g, l = p["metrics"]["global_return"], p["metrics"]["local_return"]
            ax.errorbar(l["mean"], g["mean"], xerr=l["ci95"] or 0.0, yerr=g["ci95"] or 0.0, ls="none", capsize=3,
                        mfc=style["color"] if p["on_front"] else "white", mec=style["color"], ecolor=style["color"],
                        marker=style["marker"], ms=7, label="_point")
            label = p["setting"] + (", VIP pushed back" if _pushed_back(p) else "")
            ax.annotate(label, (l["mean"], g["mean"]), textcoords="offset points", xytext=(5, 5), fontsize=7,
                        color=style["color"])
        on_front = sorted((p for p in points if p["on_front"]), key=lambda p: p["metrics"]["local_return"]["mean"])
        ax.plot([p["metrics"]["local_return"]["mean"] for p in on_front],
                [p["metrics"]["global_return"]["mean"] for p in on_front], color=style["color"], lw=1.2,
                marker=style["marker"], ms=0, label=f"{label}: front (filled), other points (open)")
    (x_lo, x_hi), (y_lo, y_hi) = pareto_view(row)
    for policy, (x, y), n in _baseline_points(row):
        style = BASELINE_STYLE.get(policy, {"color": "0.5", "marker": "d"})
        edge = (min(max(x, x_lo), x_hi), min(max(y, y_lo), y_hi))
        if edge == (x, y):
            ax.plot(x, y, ls="none", ms=9, mew=2, label=f"{policy} (n={n})", **style)
        else:  # far off (random's local return): drawn at the view's edge, its value written beside it
            ax.plot(*edge, ls="none", ms=9, mew=2, label=f"{policy} (n={n}), outside the view", clip_on=False, **style)
            left, low = edge[0] < (x_lo + x_hi) / 2, edge[1] < (y_lo + y_hi) / 2  # write it toward the middle
            ax.annotate(f"{policy} ({x:.3g}, {y:.3g})", edge, textcoords="offset points",
                        xytext=(6 if left else -6, 6 if low else -10), ha="left" if left else "right",
                        fontsize=7, color=style["color"])
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(y_lo, y_hi)
    ax.set_xlabel("local return (final evaluation): the guards' own reward, summed over guards")
    ax.set_ylabel("global return (final evaluation): the team reward")
    ax.grid(alpha=0.3)
    fig.suptitle(f"{row['task']}: both returns at once\nbars: 95% t intervals over seeds; up and right is better on "
                 "both", fontsize=9)
    bottom = legend_below(fig, ax.get_legend_handles_labels()[0])
    fig.tight_layout(rect=(0, bottom, 1, 1))
    return fig


def _pushed_back(point: dict) -> bool:
    progress = point.get("vip_progress")
    return progress is not None and progress["mean"] is not None and progress["mean"] < 0


def _baseline_points(row: dict) -> list[tuple[str, tuple[float, float], int]]:
    """[(policy, (local, global) mean, seeds)] of every scripted baseline with both returns."""
    return [(policy, (by_metric["local_return"][0], by_metric["global_return"][0]), by_metric[RETURNS[0]][1])
            for policy, by_metric in row["baselines"].items() if all(m in by_metric for m in RETURNS)]


def pareto_view(row: dict, pad: float = 0.15) -> tuple[tuple[float, float], tuple[float, float]]:
    """The figure's (local, global) limits: every experiment's mean and noop's and greedy's, padded by `pad` of
    their span. Intervals run past the edge, and a baseline far outside (random's local return) is drawn at it,
    so that the points a front is made of stay apart."""
    xs = [p["metrics"]["local_return"]["mean"] for p in row["points"]]
    ys = [p["metrics"]["global_return"]["mean"] for p in row["points"]]
    for policy, (x, y), _ in _baseline_points(row):
        if policy in ("noop", "greedy"):
            xs.append(x)
            ys.append(y)

    def padded(values):
        lo, hi = min(values), max(values)
        margin = pad * (hi - lo) or max(abs(hi), 1.0) * pad
        return lo - margin, hi + margin

    return padded(xs), padded(ys)


def plot_pareto(rows: list[dict], out_dir: str) -> list[tuple[str, list[str]]]:
    """pareto__<task>.png/.svg of every row: [(task, [png, svg])]."""
    return save_task_figures(rows, out_dir, "pareto", pareto_figure)


__all__ = ["FAMILIES", "LATE_FRACTION", "VIP_PROGRESS", "front", "late_evaluations", "pareto_figure", "pareto_markdown", "pareto_rows", "pareto_view", "plot_pareto", "vip_progress"]
