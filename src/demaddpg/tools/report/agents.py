"""The per-agent section: on an own env, each agent's return (`local_return__<agent>` of `demaddpg evaluate
--baselines`) against the baselines and between experiments, paired per seed. In a mixed game such as
simple_adversary the summed local return adds the two sides' opposed rewards, so each side is read here."""

from __future__ import annotations

from demaddpg.stats import ci_verdict
from demaddpg.tools.report.paired import (
    AGENT_PREFIX, BASELINES, against_baselines, agent_metrics, baseline_entry, present_baselines, stat_text,
)
from demaddpg.tools.report.runs import Group
from demaddpg.tools.report.tables import md_table


def agent_rows(groups: list[Group]) -> list[dict]:
    """Per experiment, evaluated task and agent, from the runs whose baselines files hold every agent's return:
    {"experiment", "task", "agent", "runs_without", "returns": {"learned": summary_stats, baseline: summary_stats,
    "learned - <baseline>": paired_stats}} (as `baseline_rows`' metric entries). Empty for the built-in scenes."""
    rows = []
    for g in groups:
        if g.multi:
            continue
        (scenario,) = g.evaluated_scenarios
        files = [run.baselines[scenario] for run in g.runs if scenario in run.baselines]
        files = [f for f in files if agent_metrics(f["learned"])]
        if not files:
            continue
        metrics = [m for m in agent_metrics(files[0]["learned"]) if all(m in f["learned"] for f in files)]
        names = [b for b in BASELINES if all(b in f and all(m in f[b] for m in metrics) for f in files)]
        for metric in metrics:
            rows.append({"experiment": g.label, "task": g.task, "agent": metric.removeprefix(AGENT_PREFIX),
                         "runs_without": len(g.runs) - len(files), "returns": baseline_entry(files, metric, names)})
    return rows


def agents_markdown(rows: list[dict], paired: list[dict]) -> list[str]:
    """The section: each agent against the baselines, then X − Y per agent (`paired_rows` entries with "agents")."""
    if not rows:
        return []
    lines = ["## Each agent's return (own envs; same evaluation episodes)", "",
             "Agent i's return Σ_t r_l,i from each run's baselines file (its own env reward; in a mixed game each "
             "side's, which the summed local return above adds together), paired per seed as above.", ""]
    present = present_baselines([row["returns"] for row in rows])
    header = ["experiment", "task", "agent", "seeds", "learned"] + present + [f"learned − {b}" for b in present]
    lines += md_table(header, [[row["experiment"], row["task"], row["agent"], *against_baselines(row["returns"], present)]
                               for row in rows]) + [""]
    between = [row for row in paired if "agents" in row]
    if between:
        lines += ["**X − Y per agent** (CI vs 0 in brackets)", ""]
        lines += md_table(["X", "Y", "task", "seeds", "agent", "X − Y"],
                          [[row["x"], row["y"], row["task"], str(len(row["seeds"])), agent,
                            f"{stat_text(stats)} ({ci_verdict(stats)})"]
                           for row in between for agent, stats in row["agents"].items()]) + [""]
    left_out = {(row["experiment"], row["task"]): row["runs_without"] for row in rows if row["runs_without"]}
    return lines + [f"Note: {experiment} on {task}: {n} run directories have no per-agent returns and are left out of "
                    "this section." for (experiment, task), n in left_out.items()] + [""] * bool(left_out)


__all__ = ["agent_rows", "agents_markdown"]
