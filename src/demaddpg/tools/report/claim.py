"""The paper's headline claim, scene by scene: DE-MADDPG (TD3+PER) better than MADDPG by 55 %, 73 %, 61 % and
100 % on Shopping Mall, Random Landmarks, Street and Pie-in-the-Face (its §V, from Table I). Each DE-MADDPG
experiment here is set against plain MADDPG on the same task, paired per seed on the same evaluation episodes,
and the paper's own measure, (DE − MADDPG) / |DE| of the global return, is computed on those seeds' means."""

from __future__ import annotations

import numpy as np

from demaddpg.stats import ci_verdict, paired_stats
from demaddpg.tools.report.paired import shared_seeds, stat_text
from demaddpg.tools.report.runs import Group, task_label
from demaddpg.tools.report.tables import md_table

PAPER_DE = {False: ("I", "de_maddpg+td3+per"), True: ("III", "de_maddpg+uvfa+td3+per")}
"""multi -> (the paper's table, its DE-MADDPG row)."""
PAPER_MADDPG = {False: "maddpg", True: "maddpg+uvfa"}
"""multi -> the variant that is the paper's MADDPG (MAUPG) and ours, without options."""


def margin(de: float, maddpg: float) -> float | None:
    """The paper's measure of how much better DE-MADDPG is: (DE − MADDPG) / |DE| (None when DE is 0)."""
    return (de - maddpg) / abs(de) if de != 0 else None


def claim_rows(groups: list[Group], paper: dict) -> list[dict]:
    """Per task and DE-MADDPG experiment: DE − MADDPG per seed on the episodes both played (multi-scenario
    runs: on each scenario evaluated), both means on those seeds, the paper's measure on them, and the
    paper's values and measure where the task is a scenario of the paper's (not a layout override)."""
    rows = []
    for x in groups:
        if not x.variant.startswith("de_maddpg"):
            continue
        table, paper_de = PAPER_DE[x.multi]
        references = [y for y in groups if y.multi == x.multi and y.task == x.task
                      and y.variant == PAPER_MADDPG[x.multi] and not y.options]
        for y in references:
            for scenario in x.evaluated_scenarios:
                seeds, xs, ys = shared_seeds(x, y, scenario)
                if not seeds:
                    continue
                de = np.array([xs[s]["global_return"] for s in seeds], np.float64)
                maddpg = np.array([ys[s]["global_return"] for s in seeds], np.float64)
                task = task_label(x.config, scenario) if x.multi else x.task
                theirs_de = paper.get((table, scenario, paper_de))
                theirs_maddpg = paper.get((table, scenario, PAPER_MADDPG[x.multi]))
                paper_values = None
                if task == scenario and theirs_de and theirs_maddpg:
                    paper_values = {"de_maddpg": theirs_de[0], "maddpg": theirs_maddpg[0],
                                    "margin": margin(theirs_de[0], theirs_maddpg[0])}
                rows.append({"task": task, "x": x.label, "y": y.label, "seeds": [list(s) for s in seeds],
                             "de_maddpg": float(de.mean()), "maddpg": float(maddpg.mean()),
                             "difference": paired_stats(de, maddpg), "higher_in": int((de > maddpg).sum()),
                             "margin": margin(float(de.mean()), float(maddpg.mean())), "paper": paper_values})
    return rows


def percent(value: float | None) -> str:
    return "" if value is None else f"{100 * value:+.0f} %"


def claim_markdown(rows) -> list[str]:
    lines = ["## The paper's claim: DE-MADDPG against MADDPG, scene by scene", "",
             "The paper reports DE-MADDPG (TD3+PER) 55 %, 73 %, 61 % and 100 % better than MADDPG on Shopping Mall, "
             "Random Landmarks, Street and Pie-in-the-Face; its measure is (DE − MADDPG) / |DE| of Table I's global "
             "returns (its Pie-in-the-Face values, −0.07 and −0.12, give 71 %). Here every DE-MADDPG experiment is set "
             "against plain MADDPG (MAUPG for multi-scenario runs) on the same task, paired per seed on the very same "
             "evaluation episodes; both means and the measure are over those seeds. A positive measure is DE-MADDPG "
             "ahead; the paired CI says whether the seeds can tell. Where DE-MADDPG's return is near 0 (Pie-in-the-Face) "
             "the measure is large for a small difference: read the paired difference first.", ""]
    if not rows:
        return lines + ["No DE-MADDPG experiment shares evaluation episodes with a plain MADDPG one.", ""]
    header = ["task", "DE-MADDPG experiment", "seeds", "DE-MADDPG", "MADDPG", "DE − MADDPG, paired",
              "DE higher in", "the paper's measure, ours", "the paper's DE / MADDPG", "the paper's measure"]
    body = []
    for row in rows:
        paper = row["paper"]
        body.append([row["task"], row["x"], str(len(row["seeds"])), f"{row['de_maddpg']:.2f}", f"{row['maddpg']:.2f}",
                     f"{stat_text(row['difference'])} ({ci_verdict(row['difference'])})",
                     f"{row['higher_in']} of {len(row['seeds'])}", percent(row["margin"]),
                     f"{paper['de_maddpg']:.2f} / {paper['maddpg']:.2f}" if paper else "",
                     percent(paper["margin"]) if paper else ""])
    return lines + md_table(header, body) + [""]


__all__ = ["claim_markdown", "claim_rows", "margin"]
