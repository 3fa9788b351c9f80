"""`demaddpg report`'s options (`ReportConfig`), their parsing, and the command line that regenerates a report."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

import tyro

from demaddpg.tools.command_line import command_line

METRICS = ("global_return", "local_return")
"""The returns every table, curve and paired section reports."""
FORMATS = ("md", "tex")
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


def parse_formats(text: str) -> tuple[str, ...]:
    formats = tuple(f.strip() for f in text.split(",") if f.strip())
    unknown = [f for f in formats if f not in FORMATS]
    if unknown or not formats:
        raise ValueError(f"unknown --format {unknown or text!r}; valid formats: {', '.join(FORMATS)} (comma-separated)")
    return formats


def parse_pairs(text: str) -> list[tuple[str, str]]:
    pairs = []
    for item in (p.strip() for p in text.split(",") if p.strip()):
        if item.count(":") != 1:
            raise ValueError(f"--improvement wants X:Y pairs of variants (e.g. {DEFAULT_IMPROVEMENT}), got {item!r}")
        x, y = item.split(":")
        pairs.append((x.strip(), y.strip()))
    return pairs


def command_of(config: ReportConfig) -> str:
    """The command line that regenerates this report."""
    return command_line("demaddpg report", config, ReportConfig(runs=config.runs), positional=("runs",))


__all__ = ["DEFAULT_IMPROVEMENT", "FORMATS", "METRICS", "ReportConfig", "command_of", "parse_formats", "parse_pairs"]
