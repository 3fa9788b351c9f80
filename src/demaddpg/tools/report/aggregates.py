"""rliable's aggregates of Tables I–IV: the IQM of every cell and the probability of improvement of
one variant over another per scenario, each with a 95% stratified-bootstrap CI (`demaddpg.stats`)."""

from __future__ import annotations

import numpy as np

from demaddpg.stats import improvement_interval, iqm_interval
from demaddpg.tools.report.tables import Table, layout, md_table


def rliable_section(tables: list[Table], pairs: list[tuple[str, str]], reps: int, seed: int) -> dict:
    """IQM per cell of Tables I–IV and P(X > Y) per scenario, as {"iqm": [...], "improvement": [...]}.

    A pair (X, Y) of variants compares every row of X (any options: the paper's settings and each
    variation of them) with Y's row of the same options, or Y's plain row where Y has none with them."""
    iqm, improvement = [], []
    for table in tables[:4]:
        for (row, column), cell in table.cells.items():
            scores = cell.values[np.isfinite(cell.values)]
            if scores.size:
                value, low, high = iqm_interval(scores, reps, seed)
                iqm.append({"table": table.key, "row": row, "column": column, "n": int(scores.size),
                            "iqm": value, "low": low, "high": high})
        for x_variant, y_variant in pairs:
            for row_x, (variant, options) in table.parts.items():
                row_y = next((r for r, p in table.parts.items() if p == (y_variant, options)),
                             next((r for r, p in table.parts.items() if p == (y_variant, "")), None))
                if variant != x_variant or row_y is None:
                    continue
                for column in table.columns:
                    if (row_x, column) not in table.cells or (row_y, column) not in table.cells:
                        continue
                    x, y = table.cells[(row_x, column)].values, table.cells[(row_y, column)].values
                    x, y = x[np.isfinite(x)], y[np.isfinite(y)]
                    if x.size and y.size:
                        value, low, high = improvement_interval(x, y, reps, seed)
                        improvement.append({"table": table.key, "x": row_x, "y": row_y, "column": column,
                                            "n_x": int(x.size), "n_y": int(y.size), "probability": value,
                                            "low": low, "high": high})
    return {"iqm": iqm, "improvement": improvement}


def rliable_markdown(section: dict, tables: list[Table], rows: str) -> list[str]:
    lines = ["## Beyond the paper: IQM and probability of improvement (rliable)", "",
             "IQM: interquartile mean over seeds of the final evaluation's per-seed returns, with a 95% stratified-"
             f"bootstrap CI ({section['reps']} replications, seed {section['seed']}). With few seeds the IQM is close "
             "to the mean and the interval is coarse.", ""]
    for table in tables[:4]:
        entries = {(e["row"], e["column"]): e for e in section["iqm"] if e["table"] == table.key}
        if not entries:
            continue
        names, columns, _ = layout(table, rows)
        get = (lambda r, c: entries.get((c, r))) if rows == "scenarios" else (lambda r, c: entries.get((r, c)))
        body = [[name] + [_interval_text(get(name, c), "iqm") for c in columns] for name in names]
        lines += [f"### IQM of Table {table.key} ({table.metric})", ""]
        lines += md_table(["scenario" if rows == "scenarios" else "algorithm"] + columns, body) + [""]
    if section["improvement"]:
        lines += ["### Probability of improvement", "",
                  "P(X > Y): the chance that a seed of X ends with a higher return than a seed of Y "
                  "(Mann–Whitney U / (n_x n_y)), with a 95% bootstrap CI; 0.5 = no difference.", ""]
        body = [[f"Table {e['table']}", e["x"], e["y"], e["column"], f"{e['n_x']} / {e['n_y']}",
                 _interval_text(e, "probability")] for e in section["improvement"]]
        lines += md_table(["table", "X", "Y", "scenario", "seeds X / Y", "P(X > Y)"], body) + [""]
    return lines


def _interval_text(entry: dict | None, key: str) -> str:
    if entry is None:
        return ""
    return f"{entry[key]:.3f} [{entry['low']:.3f}, {entry['high']:.3f}]"


__all__ = ["rliable_markdown", "rliable_section"]
