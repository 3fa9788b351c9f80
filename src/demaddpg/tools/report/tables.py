"""The paper's Tables I–V of the experiments: cells (mean and spread beside the paper's value), the
best of each column, and their Markdown, LaTeX (booktabs) and JSON forms."""

from __future__ import annotations

import csv
import io
import math
import os
import re
from dataclasses import dataclass, field
from importlib import resources
from typing import Callable

import numpy as np

from demaddpg.stats import summary_stats
from demaddpg.tools.report.config import ReportConfig, command_of
from demaddpg.tools.report.runs import Group, task_label

@dataclass
class Cell:
    """One table cell: our values, their mean and spread, the paper's value beside it."""

    values: np.ndarray
    """[n] per-seed values (Table V: per run directory)."""
    mean: float | None
    spread: float | None
    """95% Student-t half-width over seeds (Tables I–IV) or standard deviation over runs (Table V); None for n < 2."""
    paper: tuple[float, float] | None = None
    """The paper's (mean, spread) for this variant and scenario."""
    best: bool = False
    """Best mean of its column (highest return, lowest training time)."""


@dataclass
class Table:
    key: str
    """Paper table number: I .. V."""
    title: str
    metric: str
    """Metric name in the paper's tables.csv."""
    spread_kind: str
    """ci95 (over seeds) or sd (over run directories)."""
    higher_is_better: bool
    rows: list[str] = field(default_factory=list)
    columns: list[str] = field(default_factory=list)
    cells: dict[tuple[str, str], Cell] = field(default_factory=dict)
    """(row, column) -> Cell."""
    parts: dict[str, tuple[str, str]] = field(default_factory=dict)
    """row -> (variant, options)."""
    notes: list[str] = field(default_factory=list)


TABLES = (
    ("I", "Global return, one scenario per run", "global_return", "ci95", True),
    ("II", "Local return, one scenario per run", "local_return", "ci95", True),
    ("III", "Global return, multi-scenario training, evaluated per scenario", "global_return_multi", "ci95", True),
    ("IV", "Local return, multi-scenario training, evaluated per scenario", "local_return_multi", "ci95", True),
    ("V", "Training time (minutes per run directory)", "train_minutes", "sd", False),
)


def read_paper_tables(path: str | None) -> dict[tuple[str, str, str], tuple[float, float]]:
    """(table, scenario, algorithm) -> (mean, spread) from the paper's tables CSV."""
    if path is None:
        text = resources.files("demaddpg.tools.report").joinpath("data", "paper_tables.csv").read_text()
    else:
        if not os.path.isfile(path):
            raise ValueError(f"--paper-tables {path!r} does not exist")
        with open(path) as f:
            text = f.read()
    rows = list(csv.DictReader(io.StringIO(text)))
    needed = {"table", "scenario", "algorithm", "mean", "spread"}
    if not rows or not needed <= set(rows[0]):
        raise ValueError(f"the paper tables CSV needs the columns {sorted(needed)}")
    return {(r["table"], r["scenario"], r["algorithm"]): (float(r["mean"]), float(r["spread"])) for r in rows}


def paper_order(paper: dict, index: int):
    """Sort key: the paper's order of scenarios (index 1) or algorithms (index 2), others after, by name."""
    known = list(dict.fromkeys(k[index] for k in paper))

    def key(name_and_base: tuple[str, str]):
        name, base = name_and_base
        return (known.index(base) if base in known else len(known), base, name)

    return key


def make_cell(values: np.ndarray, spread_kind: str) -> Cell:
    """Mean and spread of `values` ([n]): 95% t half-width (`demaddpg.stats.summary_stats`) or sd (ddof 1)."""
    stats = summary_stats(values)
    if spread_kind == "sd":
        spread = float(np.std(values, ddof=1)) if values.size >= 2 and stats["mean"] is not None else None
    else:
        spread = stats["ci95"]
    return Cell(values=values, mean=stats["mean"], spread=spread)


def build_tables(groups: list[Group], paper: dict) -> list[Table]:
    """Tables I–V of the groups (empty tables get a note saying why)."""
    tables = {key: Table(key, title, metric, kind, higher) for key, title, metric, kind, higher in TABLES}

    def put(table: Table, group: Group, column: str, scenario: str, values: np.ndarray) -> None:
        if values.size == 0:
            return
        cell = make_cell(values, table.spread_kind)
        if not group.options and column == scenario:
            cell.paper = paper.get((table.key, scenario, group.variant))
        table.cells[(group.label, column)] = cell
        table.parts[group.label] = (group.variant, group.options)

    missing = []
    for g in groups:
        if g.multi:
            for scenario in g.config.scenario_list:
                column = task_label(g.config, scenario)
                put(tables["III"], g, column, scenario, g.scenario_scores("global_return", scenario))
                put(tables["IV"], g, column, scenario, g.scenario_scores("local_return", scenario))
                missing += [f"{run.path} has no evaluation on {scenario}" for run in g.runs
                            if scenario not in run.per_scenario]
        else:
            put(tables["I"], g, g.task, g.config.scenario_label, g.final_scores("global_return"))
            put(tables["II"], g, g.task, g.config.scenario_label, g.final_scores("local_return"))
        put(tables["V"], g, g.task, g.config.scenario_label, g.train_minutes())
    row_key, column_key = paper_order(paper, 2), paper_order(paper, 1)
    for table in tables.values():
        table.rows = sorted({r for r, _ in table.cells}, key=lambda r: row_key((r, table.parts[r][0])))
        table.columns = sorted({c for _, c in table.cells}, key=lambda c: column_key((c, c.split(" [")[0])))
        mark_best(table)
    if missing:
        note = ("multi-scenario runs are evaluated per scenario by `demaddpg evaluate RUN --scenario S` "
                "(or `demaddpg report --evaluate-multi`); missing: " + "; ".join(missing))
        tables["III"].notes.append(note)
        tables["IV"].notes.append(note)
    if not any(g.multi for g in groups):
        for key in ("III", "IV"):
            tables[key].notes.append("no multi-scenario runs (config.scenarios) were found")
    if not any(not g.multi for g in groups):
        for key in ("I", "II"):
            tables[key].notes.append("no single-scenario runs were found")
    return list(tables.values())


def mark_best(table: Table) -> None:
    """Bold the best mean of each column (every cell equal to it, when tied)."""
    pick = max if table.higher_is_better else min
    for column in table.columns:
        cells = [table.cells[(r, column)] for r in table.rows if (r, column) in table.cells]
        means = [c.mean for c in cells if c.mean is not None]
        if means:
            best = pick(means)
            for c in cells:
                c.best = c.mean is not None and c.mean == best


def decimals(spread: float | None) -> int:
    """Decimals that show a spread's first significant digit, at least 2 (the paper's -0.07 ± 0.002)."""
    if spread is None or not math.isfinite(spread) or spread <= 0:
        return 2
    return min(4, max(2, -math.floor(math.log10(spread))))


def value_text(mean: float, spread: float | None, digits: int) -> str:
    return f"{mean:.{digits}f}" + ("" if spread is None else f" ± {spread:.{digits}f}")


def md_cell(cell: Cell | None, show_n: bool) -> str:
    """`**mean ± spread** (paper mean ± spread)`: bold when best; n when the table's cells differ in it."""
    if cell is None:
        return ""
    if cell.mean is None:
        ours = "n/a"
    else:
        ours = value_text(cell.mean, cell.spread, decimals(cell.spread))
        ours = f"**{ours}**" if cell.best else ours
    if show_n:
        ours += f" <sub>n={cell.values.size}</sub>"
    if cell.paper is not None:
        ours += f" ({value_text(cell.paper[0], cell.paper[1], decimals(cell.paper[1]))})"
    return ours


def layout(table: Table, rows: str) -> tuple[list[str], list[str], Callable[[str, str], Cell | None]]:
    """(row names, column names, cell(row, column)) in the asked orientation."""
    if rows == "scenarios":
        return table.columns, table.rows, lambda r, c: table.cells.get((c, r))
    return table.rows, table.columns, lambda r, c: table.cells.get((r, c))


def md_table(header: list[str], body: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|"]
    return lines + ["| " + " | ".join(row) + " |" for row in body]


def table_caption(table: Table) -> str:
    if table.spread_kind == "sd":
        spread = ("± standard deviation over run directories (each trains all its seeds at once, vmapped: "
                  "the paper trained one seed per run)")
    else:
        spread = "± 95% confidence interval over seeds (Student t); each seed's value is its mean over the final evaluation's episodes"
    best = "lowest" if not table.higher_is_better else "best"
    return f"{spread}. The {best} mean of each scenario is in bold; in brackets: the paper's value."


def table_markdown(table: Table, rows: str) -> list[str]:
    lines = [f"### Table {table.key}: {table.title}", ""]
    if not table.cells:
        return lines + [f"*(empty: {'; '.join(table.notes) or 'no finished runs for it'})*", ""]
    names, columns, get = layout(table, rows)
    show_n = len({c.values.size for c in table.cells.values()}) > 1
    corner = "scenario" if rows == "scenarios" else "algorithm"
    body = [[name] + [md_cell(get(name, c), show_n) for c in columns] for name in names]
    lines += [table_caption(table), ""] + md_table([corner] + columns, body)
    if not show_n:
        n = next(iter(table.cells.values())).values.size
        lines += ["", f"n = {n} {'run directories' if table.spread_kind == 'sd' else 'seeds'} per cell."]
    return lines + [f"\nNote: {note}" for note in table.notes] + [""]


def tex_escape(text: str) -> str:
    return re.sub(r"([_&%#$])", r"\\\1", text).replace("±", "$\\pm$")


def tex_cell(cell: Cell | None) -> str:
    if cell is None:
        return ""
    if cell.mean is None:
        return "n/a"
    digits = decimals(cell.spread)
    ours = f"${cell.mean:.{digits}f}" + ("" if cell.spread is None else f" \\pm {cell.spread:.{digits}f}") + "$"
    ours = f"{{\\boldmath {ours}}}" if cell.best else ours  # \textbf does not reach into math mode
    if cell.paper is not None:
        pd = decimals(cell.paper[1])
        ours += f" {{\\scriptsize (${cell.paper[0]:.{pd}f} \\pm {cell.paper[1]:.{pd}f}$)}}"
    return ours


def table_tex(table: Table, rows: str) -> str:
    """A booktabs table (needs \\usepackage{booktabs})."""
    names, columns, get = layout(table, rows)
    corner = "Scenario" if rows == "scenarios" else "Algorithm"
    lines = ["\\begin{table}[htb]", "\\centering",
             f"\\caption{{Table {table.key}: {tex_escape(table.title)}. {tex_escape(table_caption(table))}}}",
             f"\\begin{{tabular}}{{l{'c' * len(columns)}}}", "\\toprule",
             " & ".join([corner] + [tex_escape(c) for c in columns]) + " \\\\", "\\midrule"]
    lines += [" & ".join([tex_escape(name)] + [tex_cell(get(name, c)) for c in columns]) + " \\\\" for name in names]
    return "\n".join(lines + ["\\bottomrule", "\\end{tabular}", "\\end{table}", ""])


def tables_tex(config: ReportConfig, tables: list[Table]) -> str:
    header = ["% demaddpg report: needs \\usepackage{booktabs}", f"% {command_of(config)}", ""]
    return "\n".join(header + [table_tex(t, config.rows) for t in tables if t.cells])


def table_json(table: Table) -> dict:
    cells = [{"row": r, "column": c, "n": int(cell.values.size), "values": [_json_float(v) for v in cell.values],
              "mean": cell.mean, "spread": cell.spread, "best": cell.best,
              "paper": None if cell.paper is None else {"mean": cell.paper[0], "spread": cell.paper[1]}}
             for (r, c), cell in table.cells.items()]
    return {"key": table.key, "title": table.title, "metric": table.metric, "spread_kind": table.spread_kind,
            "rows": table.rows, "columns": table.columns, "cells": cells, "notes": table.notes}


def _json_float(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


__all__ = ["Cell", "TABLES", "Table", "build_tables", "decimals", "layout", "make_cell", "mark_best", "md_table",
           "paper_order", "read_paper_tables", "table_json", "table_markdown", "table_tex", "tables_tex", "value_text"]
