"""`demaddpg report DIR`: the paper's Tables I–V and figures, and rliable's aggregates, from run
directories alone.

What a run directory (any folder under DIR holding config.json and metrics.csv) gives:
- `config.json`: the resolved `TrainConfig` (algorithm, flags, scenario(s), options);
- `final_eval.json` (finished runs only): per-seed final evaluation, `{metric: {mean, ci95,
  per_seed}}` for global_return, local_return, residual_threat, and `wall_time` (s) of the run;
- `eval__<scenario>__<episodes>[__baselines].json` (from `demaddpg evaluate RUN --scenario S`): a
  multi-scenario run's evaluation on one scenario. Its final evaluation mixes the scenarios (one
  drawn per episode), so Tables III/IV need these files (`--evaluate-multi` writes the missing ones);
- `metrics.csv`: one row per seed and evaluation point (episode, env_steps, wall_time, the periodic
  evaluation's global_return and local_return, training returns, losses): the learning curves.

Runs whose configs agree except for seed, seeds, run_root, progress and preset are one experiment
(a *group*) and their seeds are concatenated. Rows are algorithm variants (`de_maddpg+td3+per`, ...,
plus, in brackets, any other option that tells apart groups that would otherwise share a cell);
columns are tasks: the scenario, plus in brackets any environment option that is set (num_guards,
occlusion, env_overrides, ...). The paper's value is shown only where row and column are plain.

Where runs were evaluated with `--baselines`, report.md adds the paired comparison with noop and
greedy on the same episodes (learned − baseline per seed, its 95% CI and where that lies against 0),
and between any two experiments on one task that played the same episodes (X − Y per seed).

Outputs in OUT: report.md (everything, images linked), report.json (every number), tables.tex
(`--format tex`), curves__<task>.png/.svg and stability__<task>.png/.svg.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import glob
import io
import json
import math
import os
import re
from collections import defaultdict
from dataclasses import dataclass, field
from importlib import resources
from typing import Annotated, Callable, Literal

import numpy as np
import tyro

from demaddpg.training import rundir
from demaddpg.training.config import TrainConfig

METRICS = ("global_return", "local_return")
FORMATS = ("md", "tex")
SEED_FIELDS = ("seed", "seeds", "run_root", "progress", "preset")
"""Config fields that do not change the experiment: runs differing only in these are pooled."""
VARIANT_FIELDS = ("algo", "td3", "per", "uvfa")
"""Config fields named by the row label (`TrainConfig.algo_label`)."""
ENV_FIELDS = ("num_guards", "num_bystanders", "occlusion", "alpha", "env_overrides")
"""Environment overrides: they change the task, so they name the column."""
EVAL_FILE = re.compile(r"eval__(?P<scenario>.+)__(?P<episodes>\d+)(?P<baselines>__baselines)?\.json")
DEFAULT_IMPROVEMENT = "de_maddpg+td3+per:maddpg,de_maddpg+uvfa+td3+per:maddpg+uvfa"


@dataclass(frozen=True)
class ReportConfig:
    """Tables, learning curves and rliable aggregates of the run directories under RUNS."""

    runs: Annotated[tyro.conf.Positional[str], tyro.conf.arg(metavar="RUNS")]
    """Directory searched recursively for run directories (config.json + metrics.csv)."""
    out: str | None = None
    """Output directory; default RUNS/report."""
    format: str = "md"
    """Comma-separated formats: md (report.md and report.json, always written) and tex (tables.tex too)."""
    paper_tables: str | None = None
    """CSV of the paper's Tables I–V (table, metric, scenario, algorithm, mean, spread, spread_kind); default: the copy shipped with demaddpg."""
    rows: Literal["algorithms", "scenarios"] = "algorithms"
    """What a table row is: an algorithm variant (columns: scenarios) or a scenario (the paper's printed layout)."""
    curves: Literal["eval", "train"] = "eval"
    """Learning curves of the periodic deterministic evaluation (eval) or of the training episodes' returns (train)."""
    stability_seed: int = 0
    """Seed (0-based, in the order runs are found) whose curve the single-seed stability plot shows per algorithm."""
    rliable: bool = True
    """Add IQM with stratified-bootstrap CIs and probabilities of improvement (needs demaddpg[report])."""
    bootstrap_reps: int = 2000
    """Bootstrap replications of each rliable interval."""
    bootstrap_seed: int = 0
    """Seed of every bootstrap, set afresh for each interval: the same numbers every time."""
    improvement: str = DEFAULT_IMPROVEMENT
    """Comma-separated X:Y pairs of variants: probability that X's return beats Y's, per scenario."""
    evaluate_multi: bool = False
    """Evaluate finished multi-scenario runs on each of their scenarios where no eval__<scenario>__*.json exists yet (final_eval_episodes episodes; written into the run directory)."""


# ---------------------------------------------------------------------------------------------
# Reading run directories


@dataclass
class Run:
    """One run directory."""

    path: str
    config: TrainConfig
    final: dict | None
    """final_eval.json; None while the run is unfinished."""
    per_scenario: dict[str, dict] = field(default_factory=dict)
    """scenario -> `policies.learned` of its eval__<scenario>__<episodes>*.json with the most episodes."""
    baselines: dict[str, dict] = field(default_factory=dict)
    """scenario -> `policies` (learned, noop, greedy, ...) of its eval__<scenario>__<episodes>__baselines.json
    with the most episodes: every policy played the same evaluation episodes."""

    @property
    def multi(self) -> bool:
        return not self.config.env and len(self.config.scenario_list) > 1


def find_run_dirs(root: str) -> list[str]:
    """Every directory under `root` (itself included) holding config.json and metrics.csv, sorted.

    Symbolic links to directories are followed, so a pool of links to runs kept elsewhere reports
    like a pool of copies; a directory reached twice (a link cycle, or two links to one run) counts once.
    """
    if not os.path.isdir(root):
        raise ValueError(f"{root!r} is not a directory: give the folder holding the run directories "
                         "(e.g. runs/, or a sweep's output)")
    found, seen = [], set()
    for path, dirnames, filenames in os.walk(root, followlinks=True):
        real = os.path.realpath(path)
        if real in seen:
            dirnames[:] = []
            continue
        seen.add(real)
        dirnames.sort()
        if rundir.CONFIG in filenames and "metrics.csv" in filenames:
            found.append(path)
            dirnames[:] = []  # a run directory holds no runs (only tensorboard/)
    return found


def scenario_evals(path: str, baselines_only: bool = False) -> dict[str, dict]:
    """scenario -> `policies` of the evaluation file with the most episodes (`baselines_only`: among
    the `__baselines` files, whose learned and scripted policies played the same episodes)."""
    best: dict[str, tuple[int, dict]] = {}
    for file in sorted(glob.glob(os.path.join(path, "eval__*.json"))):
        match = EVAL_FILE.fullmatch(os.path.basename(file))
        if not match or (baselines_only and not match["baselines"]):
            continue
        episodes = int(match["episodes"])
        if match["scenario"] not in best or episodes > best[match["scenario"]][0]:
            with open(file) as f:
                best[match["scenario"]] = (episodes, json.load(f)["policies"])
    return {scenario: policies for scenario, (_, policies) in best.items()}


def learned_evals(path: str) -> dict[str, dict]:
    """scenario -> the learned policy's stats in the evaluation file with the most episodes."""
    return {scenario: policies["learned"] for scenario, policies in scenario_evals(path).items()}


def load_run(path: str) -> Run:
    """The run directory at `path` (ValueError if its config.json cannot be read)."""
    final = None
    if rundir.is_finished(path):
        with open(os.path.join(path, rundir.FINAL_EVAL)) as f:
            final = json.load(f)
    return Run(path, rundir.read_config(path), final, learned_evals(path), scenario_evals(path, baselines_only=True))


# ---------------------------------------------------------------------------------------------
# Groups, rows and columns


def comparable(config: TrainConfig) -> dict:
    """The config without the fields that do not change the experiment (and, for multi-scenario
    runs, without `scenario`, which `scenarios` overrides)."""
    raw = dataclasses.asdict(config)
    for name in SEED_FIELDS:
        raw.pop(name)
    if config.scenarios:
        raw.pop("scenario")
    return raw


def env_options(config: TrainConfig) -> list[str]:
    """`name=value` of every environment override that is set."""
    options = [f"{name}={getattr(config, name)}" for name in ENV_FIELDS[:-1] if getattr(config, name) is not None]
    return options + [f"{k}={v}" for k, v in sorted(config.env_overrides.items())]


def task_label(config: TrainConfig, scenario: str | None = None) -> str:
    """Column name: `scenario` (default: what the run trained on) with its environment options."""
    options = env_options(config)
    base = scenario if scenario is not None else config.scenario_label
    return f"{base} [{', '.join(options)}]" if options else base


@dataclass
class Group:
    """Runs of one experiment (configs equal up to SEED_FIELDS); their seeds are pooled."""

    runs: list[Run]
    options: str = ""
    """Options that tell this group apart from others sharing its cells ('' when none)."""

    @property
    def config(self) -> TrainConfig:
        return self.runs[0].config

    @property
    def multi(self) -> bool:
        return self.runs[0].multi

    @property
    def variant(self) -> str:
        return self.config.algo_label

    @property
    def label(self) -> str:
        return f"{self.variant} [{self.options}]" if self.options else self.variant

    @property
    def task(self) -> str:
        """The task trained on (a multi-scenario run: the scenarios joined with +)."""
        return task_label(self.config)

    def final_scores(self, metric: str) -> np.ndarray:
        """[S] per-seed final evaluation of `metric`, every run's seeds in turn (NaN for a missing value)."""
        return _floats([v for run in self.runs for v in run.final[metric]["per_seed"]])

    def scenario_scores(self, metric: str, scenario: str) -> np.ndarray:
        """[S'] per-seed evaluation on `scenario` of the runs that have one (multi-scenario groups)."""
        return _floats([v for run in self.runs if scenario in run.per_scenario
                        for v in run.per_scenario[scenario][metric]["per_seed"]])

    def train_minutes(self) -> np.ndarray:
        """[R] wall-clock training time of each run directory, minutes (all its seeds at once)."""
        return np.array([run.final["wall_time"] / 60.0 for run in self.runs])


def _floats(values) -> np.ndarray:
    return np.array([np.nan if v is None else float(v) for v in values], dtype=np.float64)


def group_runs(runs: list[Run]) -> list[Group]:
    """Pool runs whose configs agree up to SEED_FIELDS, then name each group's distinguishing options."""
    by_key: dict[str, list[Run]] = {}
    for run in runs:
        by_key.setdefault(json.dumps(comparable(run.config), sort_keys=True, default=str), []).append(run)
    groups = [Group(members) for members in by_key.values()]
    for multi in (False, True):
        label_options([g for g in groups if g.multi == multi])
    return groups


def label_options(groups: list[Group]) -> None:
    """Set `options` of groups that would share a row and a column otherwise.

    Groups of one variant training on one task (single-scenario) or with one environment
    (multi-scenario) form a bucket; every field that varies inside some bucket is named, on each
    group whose value differs from TrainConfig's default (so the plain runs keep the plain label).
    """
    buckets: dict[tuple, list[dict]] = defaultdict(list)
    for g in groups:
        column = tuple(env_options(g.config)) if g.multi else g.task
        buckets[(g.variant, column)].append(_option_fields(g.config))
    varying = sorted({name for bucket in buckets.values() if len(bucket) > 1 for name in bucket[0]
                      if len({repr(d[name]) for d in bucket}) > 1})
    default = dataclasses.asdict(TrainConfig())
    for g in groups:
        values = _option_fields(g.config)
        g.options = ", ".join(f"{name}={_show(values[name])}" for name in varying if values[name] != default[name])


def _option_fields(config: TrainConfig) -> dict:
    raw = comparable(config)
    for name in VARIANT_FIELDS + ENV_FIELDS + ("scenario",):
        raw.pop(name, None)
    return raw


def _show(value) -> str:
    if isinstance(value, (list, tuple)):
        return "(" + ", ".join(map(str, value)) + ")"
    return str(value)


# ---------------------------------------------------------------------------------------------
# Tables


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
        text = resources.files("demaddpg.tools").joinpath("data", "paper_tables.csv").read_text()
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


def _order(paper: dict, index: int):
    """Sort key: the paper's order of scenarios (index 1) or algorithms (index 2), others after, by name."""
    known = list(dict.fromkeys(k[index] for k in paper))

    def key(name_and_base: tuple[str, str]):
        name, base = name_and_base
        return (known.index(base) if base in known else len(known), base, name)

    return key


def make_cell(values: np.ndarray, spread_kind: str) -> Cell:
    """Mean and spread of `values` ([n]): 95% t half-width (rundir.summary_stats) or sd (ddof 1)."""
    stats = rundir.summary_stats(values)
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
    row_key, column_key = _order(paper, 2), _order(paper, 1)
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


# ---------------------------------------------------------------------------------------------
# Learning curves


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


def mean_and_band(values: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """[S, P] -> mean [P] and 95% Student-t half-width [P] over seeds (None with one seed)."""
    from scipy import stats

    mean = np.nanmean(values, axis=0)
    n = np.sum(np.isfinite(values), axis=0)
    if values.shape[0] < 2:
        return mean, None
    with np.errstate(invalid="ignore", divide="ignore"):
        half = stats.t.ppf(0.975, n - 1) * np.nanstd(values, axis=0, ddof=1) / np.sqrt(n)
    return mean, np.where(n >= 2, half, np.nan)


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


# ---------------------------------------------------------------------------------------------
# rliable


def rliable_modules():
    """(rliable.library, rliable.metrics), or a ValueError saying how to install them."""
    try:
        from rliable import library, metrics
    except ImportError as error:
        raise ValueError("the IQM and probability-of-improvement section needs rliable: "
                         "pip install 'demaddpg[report]' (or pass --no-rliable to leave it out)") from error
    return library, metrics


@contextlib.contextmanager
def seeded_numpy_global(seed: int):
    """NumPy's global RNG seeded with `seed` inside, restored after.

    rliable's stratified bootstraps draw their resampling indices with `np.random.choice` whatever
    `random_state` they are given (rliable 1.2), so only the global seed makes an interval reproducible.
    """
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(saved)


def iqm_interval(scores: np.ndarray, reps: int, seed: int) -> tuple[float, float, float]:
    """Interquartile mean of `scores` ([n] seeds, one task) and its 95% stratified-bootstrap CI -> (iqm, low, high)."""
    library, metrics = rliable_modules()
    with seeded_numpy_global(seed):
        point, interval = library.get_interval_estimates(
            {"x": scores[:, None]}, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=reps)
    return float(point["x"][0]), float(interval["x"][0, 0]), float(interval["x"][1, 0])


def improvement_interval(x: np.ndarray, y: np.ndarray, reps: int, seed: int) -> tuple[float, float, float]:
    """P(X > Y) of per-seed scores x [n] and y [m] on one task (Mann–Whitney), with its 95% bootstrap CI."""
    library, metrics = rliable_modules()
    with seeded_numpy_global(seed):
        point, interval = library.get_interval_estimates(
            {"x,y": (x[:, None], y[:, None])}, lambda a, b: np.array([metrics.probability_of_improvement(a, b)]),
            reps=reps)
    return float(point["x,y"][0]), float(interval["x,y"][0, 0]), float(interval["x,y"][1, 0])


def parse_pairs(text: str) -> list[tuple[str, str]]:
    pairs = []
    for item in (p.strip() for p in text.split(",") if p.strip()):
        if item.count(":") != 1:
            raise ValueError(f"--improvement wants X:Y pairs of variants (e.g. {DEFAULT_IMPROVEMENT}), got {item!r}")
        x, y = item.split(":")
        pairs.append((x.strip(), y.strip()))
    return pairs


def rliable_section(tables: list[Table], pairs: list[tuple[str, str]], reps: int, seed: int) -> dict:
    """IQM per cell of Tables I–IV and P(X > Y) per scenario, as {"iqm": [...], "improvement": [...]}."""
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
                row_y = next((r for r, p in table.parts.items() if p == (y_variant, options)), None)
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


# ---------------------------------------------------------------------------------------------
# The report


def parse_formats(text: str) -> tuple[str, ...]:
    formats = tuple(f.strip() for f in text.split(",") if f.strip())
    unknown = [f for f in formats if f not in FORMATS]
    if unknown or not formats:
        raise ValueError(f"unknown --format {unknown or text!r}; valid formats: {', '.join(FORMATS)} (comma-separated)")
    return formats


def evaluate_missing(runs: list[Run]) -> None:
    """Evaluate finished multi-scenario runs on their scenarios that have no evaluation file yet."""
    from demaddpg.training.evaluation import evaluate_run

    for run in runs:
        if run.multi and run.final is not None:
            for scenario in run.config.scenario_list:
                if scenario not in run.per_scenario:
                    print(f"evaluating {run.path} on {scenario} ({run.config.final_eval_episodes} episodes)", flush=True)
                    evaluate_run(run.path, episodes=run.config.final_eval_episodes, scenario=scenario)
            run.per_scenario = learned_evals(run.path)


def collect(config: ReportConfig) -> tuple[list[Group], list[str]]:
    """Groups of the finished runs under config.runs, and notes on what was left out (ValueError if nothing is left)."""
    paths = find_run_dirs(config.runs)
    if not paths:
        raise ValueError(f"no run directories under {config.runs!r} (a run directory holds config.json and "
                         "metrics.csv; `demaddpg train` and `demaddpg sweep` write them)")
    runs, notes = [], []
    for path in paths:
        try:
            runs.append(load_run(path))
        except ValueError as error:
            notes.append(f"skipped {path}: {error}")
    if config.evaluate_multi:
        evaluate_missing(runs)
    unfinished = [r.path for r in runs if r.final is None]
    if unfinished:
        notes.append("unfinished (no final_eval.json; finish with `demaddpg train --resume RUN`): " + ", ".join(unfinished))
    finished = [r for r in runs if r.final is not None]
    if not finished:
        raise ValueError(f"none of the {len(paths)} run directories under {config.runs!r} is finished "
                         f"(final_eval.json): {'; '.join(notes)}")
    return group_runs(finished), notes


def command_of(config: ReportConfig) -> str:
    """The command line that regenerates this report."""
    parts, default = ["demaddpg report", config.runs], ReportConfig(runs=config.runs)
    for f in dataclasses.fields(ReportConfig):
        value = getattr(config, f.name)
        if f.name != "runs" and value != getattr(default, f.name):
            flag = "--" + f.name.replace("_", "-")
            parts.append(flag if value is True else f"--no-{flag[2:]}" if value is False else f"{flag} {value}")
    return " ".join(parts)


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


# ---------------------------------------------------------------------------------------------
# Against the scripted baselines

BASELINES = ("noop", "greedy")
"""Scripted policies a learned one is judged against, when the evaluation files hold them."""


def baseline_rows(groups: list[Group]) -> list[dict]:
    """Per experiment and evaluated scenario: the learned policy and each scripted baseline on the
    same evaluation episodes (`demaddpg evaluate RUN --baselines`), and the paired per-seed
    differences learned − baseline (mean and 95% t half-width over seeds). Runs without a baselines
    file are left out of their row (`runs_without` counts them)."""
    rows = []
    for g in groups:
        scenarios = g.config.scenario_list if g.multi else (g.config.scenario_label,)
        for scenario in scenarios:
            files = [run.baselines[scenario] for run in g.runs if scenario in run.baselines]
            if not files:
                continue
            names = [b for b in BASELINES if all(b in f for f in files)]
            row = {"experiment": g.label, "task": task_label(g.config, scenario) if g.multi else g.task,
                   "runs_without": len(g.runs) - len(files), "metrics": {}}
            for metric in METRICS:
                learned = _floats([v for f in files for v in f["learned"][metric]["per_seed"]])
                entry = {"learned": rundir.summary_stats(learned)}
                for b in names:
                    baseline = _floats([v for f in files for v in f[b][metric]["per_seed"]])
                    entry[b] = rundir.summary_stats(baseline)
                    entry[f"learned - {b}"] = rundir.summary_stats(learned - baseline)
                row["metrics"][metric] = entry
            rows.append(row)
    return rows


def verdict(difference: dict) -> str:
    """Where a paired difference's 95% CI lies: above 0, below 0, or across it."""
    mean, half = difference["mean"], difference["ci95"]
    if mean is None or half is None:
        return "n/a (one seed)"
    return "above" if mean - half > 0 else "below" if mean + half < 0 else "overlaps 0"


def baselines_markdown(rows: list[dict]) -> list[str]:
    lines = ["## Against the scripted baselines (same evaluation episodes)", "",
             "From each run's `eval__<scenario>__<episodes>__baselines.json` (`demaddpg evaluate RUN --baselines`): "
             "the learned guards, noop and greedy played the very same episodes, so learned − baseline is paired "
             "per seed; ± is the 95% t half-width over seeds, and *CI vs 0* says where that interval of the "
             "paired difference lies.", ""]
    if not rows:
        return lines + ["No run directory has a baselines evaluation file.", ""]
    for metric in METRICS:
        header = ["experiment", "task", "seeds", "learned"] + list(BASELINES) + [f"learned − {b}" for b in BASELINES]
        body = []
        for row in rows:
            entry = row["metrics"][metric]
            cells = [row["experiment"], row["task"], str(len(entry["learned"]["per_seed"])), _stat_text(entry["learned"])]
            cells += [_stat_text(entry[b]) if b in entry else "" for b in BASELINES]
            cells += [f"{_stat_text(entry[f'learned - {b}'])} ({verdict(entry[f'learned - {b}'])})"
                      if b in entry else "" for b in BASELINES]
            body.append(cells)
        lines += [f"**{metric.replace('_', ' ')}** (CI vs 0 in brackets)", ""] + md_table(header, body) + [""]
    lines += [f"Note: {row['experiment']} on {row['task']}: {row['runs_without']} run directories have no baselines "
              "file and are left out of this section." for row in rows if row["runs_without"]]
    return lines + [""]


def _per_seed(group: Group, scenario: str) -> dict[tuple[int, int, int], dict[str, float]]:
    """(run seed, seeds, index) -> {metric: learned value, "noop": noop's global return} from the
    group's baselines files. A seed is named by all three because its key is `split(key(seed), seeds)[index]`."""
    values = {}
    for run in group.runs:
        policies = run.baselines.get(scenario)
        if policies is None or "noop" not in policies:
            continue
        for i, noop in enumerate(policies["noop"]["global_return"]["per_seed"]):
            values[(run.config.seed, run.config.seeds, i)] = {
                "noop": noop, **{m: policies["learned"][m]["per_seed"][i] for m in METRICS}}
    return values


def paired_rows(groups: list[Group]) -> list[dict]:
    """Every two experiments on one task, paired per seed where both played the same evaluation
    episodes: the same seed key and the same noop return on them (noop's return depends on the
    episodes alone, so a different episode count or evaluation seed shows there). X − Y per seed,
    mean and 95% t half-width, for each metric; X is the one listed first in the tables."""
    single = [g for g in groups if not g.multi]
    values = [_per_seed(g, g.config.scenario_label) for g in single]
    rows = []
    for i, (x, xs) in enumerate(zip(single, values)):
        for y, ys in zip(single[i + 1:], values[i + 1:]):
            if x.task != y.task:
                continue
            seeds = sorted(s for s in xs.keys() & ys.keys() if math.isclose(xs[s]["noop"], ys[s]["noop"], rel_tol=1e-6))
            if not seeds:
                continue
            rows.append({"x": x.label, "y": y.label, "task": x.task, "seeds": [list(s) for s in seeds],
                         "metrics": {m: rundir.summary_stats(_floats([xs[s][m] - ys[s][m] for s in seeds]))
                                     for m in METRICS}})
    return rows


def paired_markdown(rows: list[dict]) -> list[str]:
    lines = ["## Between experiments (same evaluation episodes)", "",
             "Two experiments on one task, paired per seed where both played the very same evaluation episodes "
             "(the same seed key, `--seed` and `--seeds` of the run and the index in it, and noop's return on them equal): "
             "X − Y per seed, ± the 95% t half-width over those seeds, and where that interval lies against 0.", ""]
    if not rows:
        return lines + ["No two experiments share evaluation episodes (`demaddpg evaluate RUN --baselines` on the same seeds).", ""]
    header = ["X", "Y", "task", "seeds"] + [f"X − Y, {m.replace('_', ' ')}" for m in METRICS]
    body = [[row["x"], row["y"], row["task"], str(len(row["seeds"]))]
            + [f"{_stat_text(row['metrics'][m])} ({verdict(row['metrics'][m])})" for m in METRICS] for row in rows]
    return lines + md_table(header, body) + [""]


def _stat_text(stats: dict) -> str:
    if stats["mean"] is None:
        return "n/a"
    return value_text(stats["mean"], stats["ci95"], decimals(stats["ci95"]))


def report_markdown(config: ReportConfig, groups: list[Group], tables: list[Table], figures: dict,
                    baselines: list[dict], section: dict | None, notes: list[str], paired: list[dict]) -> str:
    """report.md: the tables, the figures (linked), the paired comparisons with the scripted baselines
    and between experiments, rliable's section, the runs read and the notes."""
    source = "periodic deterministic evaluation" if config.curves == "eval" else "training episodes"
    lines = [f"# Results: {config.runs}", "",
             f"Regenerate: `{command_of(config)}`. Read from {sum(len(g.runs) for g in groups)} finished run "
             f"directories in {len(groups)} experiments (runs that differ only in seed(s) pooled).", "",
             "## Tables (the paper's layout, our numbers beside the paper's)", ""]
    for table in tables:
        lines += table_markdown(table, config.rows)
    lines += ["## Learning curves", "", f"From metrics.csv ({source}); band = 95% CI over seeds.", ""]
    lines += [f"![{task}]({names[0]}) ([svg]({names[1]}))" for task, names in figures["curves"]] + [""]
    lines += ["## Stability: one seed per algorithm", "",
              f"Seed #{config.stability_seed} of each algorithm's global-return curve (the paper's stability figure "
              "shows Shopping Mall).", ""]
    lines += [f"![{task}]({names[0]}) ([svg]({names[1]}))" for task, names in figures["stability"]] + [""]
    lines += baselines_markdown(baselines)
    lines += paired_markdown(paired)
    if section is not None:
        lines += rliable_markdown(section, tables, config.rows)
    lines += ["## Runs", ""] + md_table(
        ["experiment", "trained on", "seeds", "run directories"],
        [[g.label, g.task, str(sum(r.config.seeds for r in g.runs)),
          ", ".join(os.path.relpath(r.path, config.runs) for r in g.runs)] for g in groups]) + [""]
    return "\n".join(lines + [f"Note: {n}" for n in notes]) + "\n"


def tables_tex(config: ReportConfig, tables: list[Table]) -> str:
    header = ["% demaddpg report: needs \\usepackage{booktabs}", f"% {command_of(config)}", ""]
    return "\n".join(header + [table_tex(t, config.rows) for t in tables if t.cells])


def write_report(config: ReportConfig) -> dict:
    """Write report.md, report.json, the figures (and tables.tex) into the output directory; returns report.json's content."""
    import matplotlib

    matplotlib.use("Agg")
    formats = parse_formats(config.format)
    pairs = parse_pairs(config.improvement)
    if config.rliable:
        rliable_modules()  # fail before any work when it is missing
    paper = read_paper_tables(config.paper_tables)
    groups, notes = collect(config)
    by_row, by_column = _order(paper, 2), _order(paper, 1)
    groups.sort(key=lambda g: (g.multi, by_column((g.task, g.config.scenario_list[0])), by_row((g.label, g.variant))))
    out = config.out if config.out is not None else os.path.join(config.runs, "report")
    os.makedirs(out, exist_ok=True)
    tables = build_tables(groups, paper)
    figures = write_figures(groups, out, config)
    section = None
    if config.rliable:
        section = {**rliable_section(tables, pairs, config.bootstrap_reps, config.bootstrap_seed),
                   "reps": config.bootstrap_reps, "seed": config.bootstrap_seed}
    baselines, paired = baseline_rows(groups), paired_rows(groups)
    rundir.atomic_write(os.path.join(out, "report.md"),
                        report_markdown(config, groups, tables, figures, baselines, section, notes, paired))
    if "tex" in formats:
        rundir.atomic_write(os.path.join(out, "tables.tex"), tables_tex(config, tables))
    result = {"runs": config.runs, "out": out, "tables": [_table_json(t) for t in tables],
              "figures": {k: [n for _, names in v for n in names] for k, v in figures.items()},
              "baselines": baselines, "paired": paired, "rliable": section, "notes": notes,
              "groups": [{"label": g.label, "task": g.task, "runs": [r.path for r in g.runs]} for g in groups]}
    rundir.atomic_write(os.path.join(out, "report.json"), json.dumps(result, indent=2))
    return result


def _table_json(table: Table) -> dict:
    cells = [{"row": r, "column": c, "n": int(cell.values.size), "values": [_json_float(v) for v in cell.values],
              "mean": cell.mean, "spread": cell.spread, "best": cell.best,
              "paper": None if cell.paper is None else {"mean": cell.paper[0], "spread": cell.paper[1]}}
             for (r, c), cell in table.cells.items()]
    return {"key": table.key, "title": table.title, "metric": table.metric, "spread_kind": table.spread_kind,
            "rows": table.rows, "columns": table.columns, "cells": cells, "notes": table.notes}


def _json_float(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


__all__ = ["ReportConfig", "build_tables", "find_run_dirs", "group_curves", "group_runs", "improvement_interval",
           "iqm_interval", "load_run", "mean_and_band", "write_report"]
