"""`demaddpg params`: trainable parameters of the main Q-networks against the number of agents N
(the paper's "O(n²) vs O(n)" figure), counted from the project's own initialised networks.

Only the *main* (online) critics are counted, as in the paper: not the target copies (no gradient
step trains them) nor the actors (the same for every algorithm). With M = 5 visible bystanders the
observation grows with N (`obs_dim = 8 + 4M + 2(N − 1)`), so a centralised critic reads
`N (obs_dim + action_dim)` inputs:
- MADDPG: N centralised critics -> N · O(N (obs_dim + action_dim)) parameters;
- DE-MADDPG: one centralised global critic (two with TD3) + N local critics on (o_i, a_i) ->
  O(N (obs_dim + action_dim)) each;
- the UVFA versions (MAUPG, DE-MAUPG) add the goal one-hot to every critic's input.
"""

from __future__ import annotations

import csv
import io
import os
import re
from dataclasses import dataclass

import jax
import numpy as np

from demaddpg.algos import algorithm
from demaddpg.algos.networks import count_params
from demaddpg.training.config import TrainConfig, make_env, resolve
from demaddpg.training.config import variant_config as config_of_variant  # this module's variant_config resolves
from demaddpg.training.rundir import atomic_write
from demaddpg.training.schedule import algo_spec, make_plan

VARIANT_NAMES: dict[str, str] = {
    "maddpg": "MADDPG",
    "de_maddpg": "DE-MADDPG",
    "de_maddpg+td3": "DE-MADDPG (TD3)",
    "maddpg+uvfa": "MAUPG",
    "de_maddpg+uvfa": "DE-MAUPG",
    "de_maddpg+uvfa+td3": "DE-MAUPG (TD3)",
}
"""The variants of the paper's figure (algo[+uvfa][+td3]) and their names in the paper."""
CRITIC_FIELDS = ("critics", "global_critic", "local_critics")
"""Learner fields holding main Q-networks (baselines: `critics`; DE-MADDPG: the global and the local ones)."""
MAX_AGENTS = 32
"""The environments' limit on num_guards."""


@dataclass(frozen=True)
class Params:
    """Count the main Q-network parameters of each variant for each number of agents."""

    agents: str = "2..25"
    """Numbers of agents: a range `A..B` (inclusive), a comma-separated list, or both (`2..10,16,25`)."""
    variants: str = ",".join(VARIANT_NAMES)
    """Comma-separated variants: algo[+uvfa][+td3] with algo in ddpg, maddpg, matd3, de_maddpg."""
    scenario: str = "shopping_mall"
    """Scenario giving the observation layout (every scenario has the same one)."""
    hidden: tuple[int, ...] = (64, 64)
    """Hidden layer widths of every critic (SPEC §2: 64, 64)."""
    out: str = "params"
    """Directory for params.csv, params.png and params.svg."""


def parse_agents(text: str) -> list[int]:
    """`"2..5,8"` -> [2, 3, 4, 5, 8] (sorted, unique); ValueError on anything else."""
    counts: set[int] = set()
    for item in (part.strip() for part in text.split(",")):
        span = re.fullmatch(r"(\d+)\s*\.\.\s*(\d+)", item)
        if span:
            low, high = int(span[1]), int(span[2])
            if low > high:
                raise ValueError(f"empty agent range {item!r}: write A..B with A <= B")
            counts.update(range(low, high + 1))
        elif item.isdigit():
            counts.add(int(item))
        else:
            raise ValueError(f"cannot read {item!r} in --agents {text!r}: expected a range A..B or numbers, e.g. 2..25 or 2,4,8")
    bad = sorted(n for n in counts if not 1 <= n <= MAX_AGENTS)
    if bad:
        raise ValueError(f"numbers of agents must be in 1..{MAX_AGENTS}, got {bad}")
    return sorted(counts)


def variant_config(variant: str, num_agents: int, scenario: str, hidden: tuple[int, ...]) -> TrainConfig:
    """The resolved TrainConfig of `variant` (algo[+uvfa][+td3][+per]) with `num_agents` guards."""
    return resolve(config_of_variant(variant, scenario=scenario, num_guards=num_agents, hidden=tuple(hidden),
                                     progress=False))


def count_critic_params(variant: str, num_agents: int, scenario: str = "shopping_mall",
                        hidden: tuple[int, ...] = (64, 64)) -> dict:
    """Main Q-network parameters of one variant with `num_agents` agents.

    The learner comes from the algorithm's own `init(spec, key)` (its shapes, via `jax.eval_shape`,
    so no arrays are filled). Returns {variant, agents, obs_dim, centralised, local, total}:
    `centralised` counts the critics that read the joint observation and action (MADDPG's N critics,
    DE-MADDPG's global one or twin), `local` the per-agent critics on (o_i, a_i[, g]).
    """
    config = variant_config(variant, num_agents, scenario, hidden)
    env = make_env(config)
    spec = algo_spec(config, make_plan(config, env.max_steps), env.num_agents, env.obs_dim, env.action_dim,
                     env.goal_dim)
    learner = jax.eval_shape(lambda key: algorithm(config.algorithm.algo).init(spec, key), jax.random.key(0))
    counts = {field: count_params(getattr(learner, field)) for field in CRITIC_FIELDS if hasattr(learner, field)}
    if "critics" in counts:
        centralised = counts["critics"] if spec.centralised else 0
        local = 0 if spec.centralised else counts["critics"]
    else:
        centralised, local = counts["global_critic"], counts["local_critics"]
    return {"variant": variant, "agents": num_agents, "obs_dim": env.obs_dim, "centralised": centralised,
            "local": local, "total": centralised + local}


def count_table(args: Params) -> list[dict]:
    """One `count_critic_params` row per variant and number of agents."""
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    if not variants:
        raise ValueError(f"no variants given; e.g. {', '.join(VARIANT_NAMES)}")
    return [count_critic_params(v, n, args.scenario, args.hidden) for v in variants for n in parse_agents(args.agents)]


def display_name(variant: str) -> str:
    return VARIANT_NAMES.get(variant, variant)


def format_table(rows: list[dict]) -> str:
    """A text table: one line per number of agents, one column of totals per variant."""
    variants = list(dict.fromkeys(r["variant"] for r in rows))
    agents = sorted({r["agents"] for r in rows})
    total = {(r["variant"], r["agents"]): r["total"] for r in rows}
    obs = {r["agents"]: r["obs_dim"] for r in rows}
    names = [display_name(v) for v in variants]
    widths = [max(len(n), 10) for n in names]
    lines = ["agents  obs_dim  " + "  ".join(n.rjust(w) for n, w in zip(names, widths))]
    for n in agents:
        lines.append(f"{n:6d}  {obs[n]:7d}  " + "  ".join(f"{total[(v, n)]:{w},d}" for v, w in zip(variants, widths)))
    return "\n".join(lines)


def matching_agents(rows: list[dict], variant: str, reference: str, args: Params) -> str | None:
    """In words: up to how many agents `reference` fits in what `variant` needs at its largest N."""
    mine = sorted((r["agents"], r["total"]) for r in rows if r["variant"] == variant)
    if not mine or variant == reference:
        return None
    n, budget = mine[-1]
    within = 0
    for m in range(1, MAX_AGENTS + 1):
        if count_critic_params(reference, m, args.scenario, args.hidden)["total"] > budget:
            break
        within = m
    if within == 0:
        return None
    return (f"{display_name(variant)} with {n} agents: {budget:,} parameters; {display_name(reference)} stays "
            f"within that budget up to {within} agents")


def write_csv(path: str, rows: list[dict]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(path, buf.getvalue())


def plot(rows: list[dict], out_dir: str) -> list[str]:
    """params.png and params.svg: parameters of the main Q-networks against N, one line per variant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.0))
    bases = list(dict.fromkeys(r["variant"].replace("+uvfa", "") for r in rows))
    for variant in dict.fromkeys(r["variant"] for r in rows):
        points = sorted((r["agents"], r["total"]) for r in rows if r["variant"] == variant)
        n, total = np.array(points).T
        # A UVFA variant shares its base's colour, dashed: the goal one-hot adds only a few inputs.
        style = {"color": f"C{bases.index(variant.replace('+uvfa', '')) % 10}",
                 "ls": "--" if "uvfa" in variant else "-", "marker": "o", "ms": 3, "label": display_name(variant)}
        for ax in axes:
            ax.plot(n, total, **style)
    axes[0].ticklabel_format(axis="y", style="sci", scilimits=(0, 0))
    axes[1].set_xscale("log")
    axes[1].set_yscale("log")
    axes[1].set_title("log-log: the slope is the growth order", fontsize=9)
    agents = sorted({r["agents"] for r in rows})
    axes[1].set_xticks([n for n in (1, 2, 4, 8, 16, 32) if agents[0] <= n <= agents[-1]] + [agents[-1]])
    axes[1].xaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
    axes[1].xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    for ax in axes:
        ax.set_xlabel("number of agents N")
        ax.set_ylabel("trainable parameters, main Q-networks")
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    paths = []
    for ext in ("png", "svg"):
        buf = io.BytesIO()
        fig.savefig(buf, format=ext, dpi=120)
        path = os.path.join(out_dir, f"params.{ext}")
        atomic_write(path, buf.getvalue())
        paths.append(path)
    plt.close(fig)
    return paths


def run_params(args: Params) -> tuple[list[dict], str]:
    """Count, write params.csv / .png / .svg into `args.out`, and return (rows, the text table with notes)."""
    rows = count_table(args)
    os.makedirs(args.out, exist_ok=True)
    write_csv(os.path.join(args.out, "params.csv"), rows)
    plot(rows, args.out)
    notes = [note for v in dict.fromkeys(r["variant"] for r in rows) if v.startswith("de_maddpg")
             for note in [matching_agents(rows, v, "maddpg+uvfa" if "uvfa" in v else "maddpg", args)] if note]
    text = format_table(rows)
    if notes:
        text += "\n\n" + "\n".join(notes)
    return rows, text + f"\n\nwrote {os.path.join(args.out, 'params.csv')}, params.png, params.svg"


__all__ = ["Params", "VARIANT_NAMES", "count_critic_params", "count_table", "format_table", "parse_agents",
           "run_params"]
