"""The report itself: report.md, report.json and tables.tex from the groups, tables, figures and sections."""

from __future__ import annotations

import glob
import json
import os

from demaddpg.stats import rliable_modules
from demaddpg.tools.report.agents import agent_rows, agents_markdown
from demaddpg.tools.report.aggregates import rliable_markdown, rliable_section
from demaddpg.tools.report.alpha import alpha_markdown, alpha_rows, plot_alpha
from demaddpg.tools.report.claim import claim_markdown, claim_rows
from demaddpg.tools.report.config import ReportConfig, command_of, parse_formats, parse_pairs
from demaddpg.tools.report.figures import PER_SEED_MAX, write_figures
from demaddpg.tools.report import marl_eval
from demaddpg.tools.report.pareto import pareto_markdown, pareto_rows, plot_pareto
from demaddpg.tools.report.paired import baseline_rows, baselines_markdown, paired_markdown, paired_rows
from demaddpg.tools.report.runs import Group, collect, shared_protocol
from demaddpg.tools.report.tables import (
    Table, build_tables, md_table, paper_order, read_paper_tables, table_json, table_markdown, tables_tex,
)
from demaddpg.training import rundir

def report_markdown(config: ReportConfig, groups: list[Group], tables: list[Table], figures: dict,
                    baselines: list[dict], section: dict | None, notes: list[str], paired: list[dict],
                    alpha: list[dict] = (), claim: list[dict] = (), marl_blocks: tuple = ((), ()),
                    pareto: list[dict] = (), agents: list[dict] = ()) -> str:
    """report.md: the tables, the paper's claim (DE-MADDPG against MADDPG per task), the figures (linked), the α
    question and the two families' fronts (where there are), the paired comparisons with the scripted baselines and between experiments,
    each agent's (own envs), rliable's section, the runs read and the notes."""
    source = "periodic deterministic evaluation" if config.curves == "eval" else "training episodes"
    lines = [f"# Results: {config.runs}", "",
             f"Regenerate: `{command_of(config)}`. Read from {sum(len(g.runs) for g in groups)} finished run "
             f"directories in {len(groups)} experiments (runs that differ only in seed(s) pooled).", ""]
    shared = shared_protocol(groups)
    if shared:
        lines += ["Every experiment here sets, off the library's defaults, " + ", ".join(f"`{n}={v}`" for n, v in shared)
                  + " (each where its algorithm's schedule reads it): its protocol, left out of the experiments' labels below.", ""]
    lines += ["## Tables (the paper's layout, our numbers beside the paper's)", ""]
    for table in tables:
        lines += table_markdown(table, config.rows)
    lines += claim_markdown(claim)
    lines += ["## Learning curves", "",
              f"From metrics.csv ({source}). Thick: the mean over seeds; thin: each seed, for experiments of at most "
              f"{PER_SEED_MAX} seeds; band (more seeds): 95% bootstrap CI of the mean; grey: noop (dashed), greedy "
              "(dotted) and random actions (dash-dot) on the final evaluation's episodes, where the runs have a baselines file.", ""]
    lines += [f"![{task}]({names[0]}) ([svg]({names[1]}))" for task, names in figures["curves"]] + [""]
    lines += ["## Stability: one seed per algorithm", "",
              f"Seed #{config.stability_seed} of each algorithm's global-return curve (the paper's stability figure "
              "shows Shopping Mall).", ""]
    lines += [f"![{task}]({names[0]}) ([svg]({names[1]}))" for task, names in figures["stability"]] + [""]
    lines += alpha_markdown(alpha, figures.get("alpha", []))
    lines += pareto_markdown(pareto, figures.get("pareto", []))
    lines += baselines_markdown(baselines)
    lines += paired_markdown(paired)
    lines += agents_markdown(agents, paired)
    if section is not None:
        lines += rliable_markdown(section, tables, config.rows)
    lines += ["## marl-eval", "", f"[{marl_eval.FILE}]({marl_eval.FILE}): every experiment's evaluation curve and "
              "final evaluation per seed in the raw-data JSON of InstaDeep's marl-eval (`data_process_pipeline`); "
              f"multi-scenario experiments also per evaluated scenario, as Tables III–IV (`{marl_eval.MULTI_ENV_NAME}`).", ""]
    block_files, left_out = marl_blocks
    if block_files:
        lines += ["marl-eval itself loads only rectangular grids (the same tasks, seeds and evaluation steps for every "
                  "algorithm), so the grid is also written block by block, each file one that marl-eval's own checks, "
                  "processing and aggregation accept:", ""]
        lines += [f"- [{f}]({f}): {holds}" for f, holds in block_files] + [""]
    if left_out:
        lines += ["Left out of the blocks:", ""] + [f"- {item}" for item in left_out] + [""]
    lines += ["## Runs", ""] + md_table(
        ["experiment", "trained on", "seeds", "run directories"],
        [[g.label, g.task, str(sum(r.config.run.seeds for r in g.runs)),
          ", ".join(os.path.relpath(r.path, config.runs) for r in g.runs)] for g in groups]) + [""]
    return "\n".join(lines + [f"Note: {n}" for n in notes]) + "\n"


def write_report(config: ReportConfig) -> dict:
    """Write report.md, report.json, the figures (and tables.tex) into the output directory; returns report.json's content."""
    import matplotlib

    matplotlib.use("Agg")
    formats = parse_formats(config.format)
    pairs = parse_pairs(config.improvement)
    if config.rliable:
        try:
            rliable_modules()  # fail before any work when it is missing
        except ValueError as error:
            raise ValueError(f"{error} (or pass --no-rliable to leave that section out)") from error
    paper = read_paper_tables(config.paper_tables)
    groups, notes = collect(config)
    by_row, by_column = paper_order(paper, 2), paper_order(paper, 1)
    groups.sort(key=lambda g: (g.multi, by_column((g.task, g.config.scenario_list[0])), by_row((g.label, g.variant))))
    out = config.out if config.out is not None else os.path.join(config.runs, "report")
    os.makedirs(out, exist_ok=True)
    tables = build_tables(groups, paper)
    figures = write_figures(groups, out, config)
    alpha = alpha_rows(groups)
    figures["alpha"] = plot_alpha(alpha, out)
    pareto = pareto_rows(groups)
    figures["pareto"] = plot_pareto(pareto, out)
    rundir.atomic_write(os.path.join(out, marl_eval.FILE), marl_eval.marl_eval_text(groups))
    blocks, left_out = marl_eval.rectangular_blocks(marl_eval.marl_eval_data(groups))
    block_files = []
    for stale in glob.glob(os.path.join(out, marl_eval.BLOCK_FILE.format(k="*"))):
        os.remove(stale)
    for k, block in enumerate(blocks, 1):
        block_files.append((marl_eval.BLOCK_FILE.format(k=k), marl_eval.block_summary(block)))
        rundir.atomic_write(os.path.join(out, block_files[-1][0]), json.dumps(block, allow_nan=False) + "\n")
    section = None
    if config.rliable:
        section = {**rliable_section(tables, pairs, config.bootstrap_reps, config.bootstrap_seed),
                   "reps": config.bootstrap_reps, "seed": config.bootstrap_seed}
    baselines, paired, claim, agents = baseline_rows(groups), paired_rows(groups), claim_rows(groups, paper), agent_rows(groups)
    rundir.atomic_write(os.path.join(out, "report.md"), report_markdown(
        config, groups, tables, figures, baselines, section, notes, paired, alpha, claim, (block_files, left_out), pareto,
        agents))
    if "tex" in formats:
        rundir.atomic_write(os.path.join(out, "tables.tex"), tables_tex(config, tables))
    result = {"runs": config.runs, "out": out, "tables": [table_json(t) for t in tables],
              "figures": {k: [n for _, names in v for n in names] for k, v in figures.items()},
              "baselines": baselines, "paired": paired, "agents": agents, "claim": claim, "alpha": alpha, "pareto": pareto, "marl_eval": marl_eval.FILE,
              "marl_eval_blocks": [{"file": f, "holds": h} for f, h in block_files], "marl_eval_left_out": left_out,
              "rliable": section, "notes": notes, "shared_protocol": dict(shared_protocol(groups)),
              "groups": [{"label": g.label, "task": g.task, "runs": [r.path for r in g.runs]} for g in groups]}
    rundir.atomic_write(os.path.join(out, "report.json"), json.dumps(result, indent=2))
    return result


__all__ = ["report_markdown", "write_report"]
