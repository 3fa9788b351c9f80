"""The paired sections: learned policies against the baselines (noop, greedy, random) on the same evaluation episodes,
and two experiments against each other where they played the same episodes (differences per seed)."""

from __future__ import annotations

import math

from demaddpg.stats import ci_verdict, paired_stats, summary_stats
from demaddpg.tools.report.config import METRICS
from demaddpg.tools.report.runs import Group, as_floats, task_label
from demaddpg.tools.report.tables import decimals, md_table, value_text
from demaddpg.training.evaluation import AGENT_METRIC

AGENT_PREFIX = AGENT_METRIC.format(agent="")
"""An own env's per-agent metrics are `local_return__<agent>`: this prefix, then the agent's name."""

BASELINES = ("noop", "greedy", "random")
"""Reference policies a learned one is judged against, where the evaluation files hold them: the built-in scenes'
scripted noop and greedy, an own env's noop (where it has a zero action) and uniformly random actions."""


def baseline_rows(groups: list[Group]) -> list[dict]:
    """Per experiment and evaluated scenario: the learned policy and each scripted baseline on the
    same evaluation episodes (`demaddpg evaluate RUN --baselines`), and the paired per-seed
    differences learned − baseline (mean and 95% t half-width over seeds). Runs without a baselines
    file are left out of their row (`runs_without` counts them)."""
    rows = []
    for g in groups:
        for scenario in g.evaluated_scenarios:
            files = [run.baselines[scenario] for run in g.runs if scenario in run.baselines]
            if not files:
                continue
            names = [b for b in BASELINES if all(b in f for f in files)]
            row = {"experiment": g.label, "task": task_label(g.config, scenario) if g.multi else g.task,
                   "runs_without": len(g.runs) - len(files), "metrics": {}}
            for metric in METRICS:
                row["metrics"][metric] = baseline_entry(files, metric, names)
            threat = _threat_stats(files, ("learned",) + tuple(names))
            if threat is not None:
                row["threat"] = threat
            rows.append(row)
    return rows


def baseline_entry(files: list[dict], metric: str, names: list[str]) -> dict:
    """{"learned": summary_stats, baseline: summary_stats, "learned - <baseline>": paired_stats} of `metric` over
    every seed of the baselines files `files`, for each baseline in `names`."""
    learned = as_floats([v for f in files for v in f["learned"][metric]["per_seed"]])
    entry = {"learned": summary_stats(learned)}
    for b in names:
        baseline = as_floats([v for f in files for v in f[b][metric]["per_seed"]])
        entry[b] = summary_stats(baseline)
        entry[f"learned - {b}"] = paired_stats(learned, baseline)
    return entry


THREATS = ("residual_threat", "unprotected_threat")
"""Per-step threats of an evaluation file's policies: T (what r_g = −T counts) and T0 (nothing blocked)."""


def _threat_stats(files: list[dict], policies: tuple[str, ...]) -> dict | None:
    """{policy: {"blocked": T0 − T, "unprotected": T0} as `summary_stats` over seeds, "learned - noop T0": paired}
    where every file holds both threats of every policy (None otherwise): how much of the threat each policy
    blocks by line of sight, and how far it keeps the walkers off (a T0 below noop's)."""
    if not all(t in f[p] for f in files for p in policies for t in THREATS):
        return None
    seeds = {p: {t: as_floats([v for f in files for v in f[p][t]["per_seed"]]) for t in THREATS} for p in policies}
    out = {p: {"blocked": summary_stats(v["unprotected_threat"] - v["residual_threat"]),
               "unprotected": summary_stats(v["unprotected_threat"])} for p, v in seeds.items()}
    if "noop" in seeds:
        out["learned - noop T0"] = paired_stats(seeds["learned"]["unprotected_threat"], seeds["noop"]["unprotected_threat"])
    if all("vip_progress" in f[p] for f in files for p in policies):  # evaluation files written since it exists
        for p in policies:
            out[p]["vip_progress"] = summary_stats(as_floats([v for f in files for v in f[p]["vip_progress"]["per_seed"]]))
    return out


def baselines_markdown(rows: list[dict]) -> list[str]:
    lines = ["## Against the scripted baselines (same evaluation episodes)", "",
             "From each run's `eval__<scenario>__<episodes>__baselines.json` (`demaddpg evaluate RUN --baselines`): "
             "the learned policy and the baselines (noop and greedy on the built-in scenes, noop and random actions "
             "on an own env) played the very same episodes, so learned − baseline is paired "
             "per seed; ± is the 95% t half-width over seeds, and *CI vs 0* says where that interval of the "
             "paired difference lies.", ""]
    if not rows:
        return lines + ["No run directory has a baselines evaluation file.", ""]
    present = present_baselines([row["metrics"][METRICS[0]] for row in rows])
    for metric in METRICS:
        header = ["experiment", "task", "seeds", "learned"] + present + [f"learned − {b}" for b in present]
        body = [[row["experiment"], row["task"], *against_baselines(row["metrics"][metric], present)] for row in rows]
        lines += [f"**{metric.replace('_', ' ')}** (CI vs 0 in brackets)", ""] + md_table(header, body) + [""]
    threat_rows = [row for row in rows if "threat" in row]
    if threat_rows:
        lines += ["**threat per step**: T0 − T is what the policy blocks by line of sight (residual T against the "
                  "unprotected T0 of the same states), T0 itself is lower where the guards keep the walkers away; "
                  "learned − noop T0 is paired per seed (below 0: walkers kept further off than when nobody moves); "
                  "VIP progress, where the files have it, is the share of its way to its goal the VIP covered (no "
                  "reward asks for it: near 0 or below, the guards held it back)", ""]
        policies = ("learned",) + BASELINES
        progress = any("vip_progress" in row["threat"]["learned"] for row in threat_rows)
        header = (["experiment", "task", "seeds"] + [f"{p} T0 − T" for p in policies] + [f"{p} T0" for p in policies]
                  + ["learned − noop T0"] + ([f"{p} VIP progress" for p in policies] if progress else []))
        body = []
        for row in threat_rows:
            t = row["threat"]
            cells = [row["experiment"], row["task"], str(len(t["learned"]["blocked"]["per_seed"]))]
            cells += [stat_text(t[p]["blocked"]) if p in t else "" for p in policies]
            cells += [stat_text(t[p]["unprotected"]) if p in t else "" for p in policies]
            paired = t.get("learned - noop T0")
            cells.append(f"{stat_text(paired)} ({ci_verdict(paired)})" if paired else "")
            if progress:
                cells += [stat_text(t[p]["vip_progress"]) if "vip_progress" in t.get(p, {}) else "" for p in policies]
            body.append(cells)
        lines += md_table(header, body) + [""]
    lines += [f"Note: {row['experiment']} on {row['task']}: {row['runs_without']} run directories have no baselines "
              "file and are left out of this section." for row in rows if row["runs_without"]]
    return lines + [""]


def present_baselines(entries: list[dict]) -> list[str]:
    """The BASELINES any of `entries` (`baseline_rows`' per-metric dicts) holds: a table's columns."""
    return [b for b in BASELINES if any(b in entry for entry in entries)]


def against_baselines(entry: dict, present: list[str]) -> list[str]:
    """Table cells of one `baseline_rows` metric entry: seeds, learned, each baseline, learned − each baseline (CI vs 0)."""
    cells = [str(len(entry["learned"]["per_seed"])), stat_text(entry["learned"])]
    cells += [stat_text(entry[b]) if b in entry else "" for b in present]
    return cells + [f"{stat_text(entry[f'learned - {b}'])} ({ci_verdict(entry[f'learned - {b}'])})"
                    if b in entry else "" for b in present]


def seed_values(group: Group, scenario: str) -> dict[tuple[int, int], dict[str, float]]:
    """(run seed, index) -> {metric: learned value (an own env's per-agent returns too), "noop"/"greedy"/"random":
    that baseline's global return} from the group's baselines files. Seed `index` of a run's key is `split(key(seed), seeds)[index]`, which
    JAX's partitionable Threefry (the default) draws independently of `seeds`: seed 1 of a 2-seed run
    and of a 4-seed run play the same episodes, and `pair` checks that they did."""
    values = {}
    for run in group.runs:
        policies = run.baselines.get(scenario)
        if policies is None or "noop" not in policies:
            continue
        for i, noop in enumerate(policies["noop"]["global_return"]["per_seed"]):
            values[(run.config.run.seed, i)] = {
                **{b: policies[b]["global_return"]["per_seed"][i] for b in BASELINES if b in policies},
                **{m: policies["learned"][m]["per_seed"][i] for m in METRICS + agent_metrics(policies["learned"])}}
    return values


SAME_RETURN_RTOL = 1e-6
"""Two float32 returns of the same episodes agree to this relative tolerance (another jitted program may round the
last bit apart)."""


def same_episodes(x: dict[str, float], y: dict[str, float]) -> bool:
    """Whether two seeds' baselines scored alike: a scripted policy's return depends on the episodes alone."""
    shared = [b for b in BASELINES if b in x and b in y]
    return all(math.isclose(x[b], y[b], rel_tol=SAME_RETURN_RTOL) for b in shared)


def shared_seeds(x: Group, y: Group, scenario: str | None = None) -> tuple[list[tuple[int, int]], dict, dict]:
    """(the seed keys on which x and y played the same evaluation episodes of `scenario` (default: the one
    each trained on), in order; x's and y's `seed_values`). The same episodes: the same seed key and the same
    noop return on them (noop's return depends on the episodes alone, so a different episode count or
    evaluation seed shows there; greedy's too, where both have it)."""
    xs = seed_values(x, scenario or x.config.scenario_label)
    ys = seed_values(y, scenario or y.config.scenario_label)
    return sorted(s for s in xs.keys() & ys.keys() if same_episodes(xs[s], ys[s])), xs, ys


def pair(x: Group, y: Group, scenario: str | None = None) -> dict | None:
    """x − y per seed where both played the same evaluation episodes of `scenario` (`shared_seeds`):
    {"seeds": [[seed, index]], "metrics": {metric: paired_stats}}, and "agents": {agent: paired_stats of its
    return} where both evaluated each agent's return on all those seeds (own envs), or None when they share no episodes."""
    seeds, xs, ys = shared_seeds(x, y, scenario)
    if not seeds:
        return None

    def difference(metric: str) -> dict:
        return paired_stats(as_floats([xs[s][metric] for s in seeds]), as_floats([ys[s][metric] for s in seeds]))

    out = {"seeds": [list(s) for s in seeds], "metrics": {m: difference(m) for m in METRICS}}
    agents = [m for m in agent_metrics(xs[seeds[0]]) if all(m in xs[s] and m in ys[s] for s in seeds)]
    if agents:
        out["agents"] = {m.removeprefix(AGENT_PREFIX): difference(m) for m in agents}
    return out


def paired_rows(groups: list[Group]) -> list[dict]:
    """Every two experiments on one task that share evaluation episodes (`pair`): X − Y per seed, mean
    and 95% t half-width, for each metric; X is the one listed first in the tables. Two multi-scenario
    experiments trained on the same scenarios are paired on each scenario they were evaluated on
    (Tables III-IV's columns)."""
    rows = []
    for multi in (False, True):
        same_kind = [g for g in groups if g.multi == multi]
        for i, x in enumerate(same_kind):
            for y in same_kind[i + 1:]:
                if x.task != y.task:
                    continue
                for scenario in x.config.scenario_list if multi else (None,):
                    paired = pair(x, y, scenario)
                    if paired is not None:
                        task = task_label(x.config, scenario) if multi else x.task
                        rows.append({"x": x.label, "y": y.label, "task": task, **paired})
    return rows


def paired_markdown(rows: list[dict]) -> list[str]:
    lines = ["## Between experiments (same evaluation episodes)", "",
             "Two experiments on one task, paired per seed where both played the very same evaluation episodes "
             "(the same seed key, `--seed` of the run and the index in it, and noop's and greedy's returns on them equal): "
             "X − Y per seed, ± the 95% t half-width over those seeds, and where that interval lies against 0.", ""]
    if not rows:
        return lines + ["No two experiments share evaluation episodes (`demaddpg evaluate RUN --baselines` on the same seeds).", ""]
    header = ["X", "Y", "task", "seeds"] + [f"X − Y, {m.replace('_', ' ')}" for m in METRICS]
    body = [[row["x"], row["y"], row["task"], str(len(row["seeds"]))]
            + [f"{stat_text(row['metrics'][m])} ({ci_verdict(row['metrics'][m])})" for m in METRICS] for row in rows]
    return lines + md_table(header, body) + [""]


def agent_metrics(values: dict) -> tuple[str, ...]:
    """The per-agent metrics (`AGENT_METRIC`) among a policy's metric names, in their order (the env's agents')."""
    return tuple(m for m in values if m.startswith(AGENT_PREFIX))


def stat_text(stats: dict) -> str:
    """`mean ± ci95` of a `summary_stats` dict, to the interval's first significant digit."""
    if stats["mean"] is None:
        return "n/a"
    return value_text(stats["mean"], stats["ci95"], decimals(stats["ci95"]))


__all__ = ["AGENT_PREFIX", "BASELINES", "SAME_RETURN_RTOL", "against_baselines", "agent_metrics", "baseline_entry", "baseline_rows", "baselines_markdown", "pair",
           "paired_markdown", "paired_rows", "present_baselines", "same_episodes", "seed_values", "shared_seeds", "stat_text"]
