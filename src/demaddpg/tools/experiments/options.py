"""The options of `demaddpg sweep` (`SweepOptions`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

import tyro

from demaddpg.tools.experiments.units import Layout


@dataclass(frozen=True)
class SweepOptions:
    """`demaddpg sweep`: run a preset's grid (--preset, --out), list the presets (--list), show a sweep (--status),
    or summarise a grid evaluated against the baselines (--summary)."""

    preset: str | None = None
    """Named preset to run (see --list)."""
    out: str | None = None
    """Sweep directory: sweep.json, status.json and cells/<scenario>/<variant>/<seeds>/ run directories."""
    list_presets: Annotated[bool, tyro.conf.arg(name="list")] = False
    """List the presets and exit."""
    status: str | None = None
    """Show the state of the sweep in this directory (done / running / failed / interrupted / pending per unit) and exit."""
    summary: str | None = None
    """Write fidelity.md of the sweep in this directory (a preset evaluated against the baselines, e.g. fidelity): per scene the learned guards beside noop and greedy on the same episodes, and learning-curve PNGs; then exit."""
    summary_out: str | None = None
    """Where --summary writes fidelity.md and its PNGs (default: the sweep directory)."""
    episodes: int | None = None
    """Training episodes per seed of every cell (default: the preset's)."""
    seeds: int | None = None
    """Seeds per cell (default: the preset's)."""
    first_seed: int = 0
    """Run seed of each cell's first seed: the cell trains seeds first_seed .. first_seed + seeds − 1 (e.g. --first-seed 2 --seeds 2 adds two seeds, on their own evaluation episodes, to a cell of seeds 0-1; a vmapped cell's directory is then seed2x2 instead of vmap2)."""
    scenarios: tuple[str, ...] = ()
    """Scenarios instead of the preset's (for a multi-scenario preset: the mix trained on and evaluated on)."""
    variants: tuple[str, ...] = ()
    """Only these variants of the preset, run in the order given (e.g. de_maddpg+td3+per maddpg)."""
    backend: Literal["local", "ray"] = "local"
    """local: processes on this machine; ray: one Ray task per unit (needs demaddpg[ray])."""
    address: str | None = None
    """Address of the Ray cluster (`ray start --head` prints it); default: a new local Ray instance."""
    workers: int | None = None
    """Layout: one unit per seed, in this many single-threaded worker processes (local backend); default on CPU, with one per core."""
    vmap_seeds: bool = False
    """Layout: one unit per cell with its seeds vmapped in one process; default on GPU."""
    cpus_per_unit: float = 1.0
    """Ray: CPUs reserved per unit (raise it with --vmap-seeds on CPU nodes, whose XLA uses every core)."""
    gpus_per_unit: float = 0.0
    """Ray: GPUs reserved per unit (e.g. 1 with --vmap-seeds on GPU nodes)."""
    max_chunks: int | None = None
    """Stop every unit after this many chunks in this invocation (a checkpoint the next run resumes from)."""
    progress: bool = True
    """Show a progress bar over units."""

    def layout(self) -> Layout | None:
        """The layout asked for (ValueError for two, or for negative resources), or None: `default_layout()`'s."""
        for name in ("cpus_per_unit", "gpus_per_unit"):
            value = getattr(self, name)
            if not value >= 0 or value != value or value == float("inf"):
                raise ValueError(f"--{name.replace('_', '-')} must be a finite number >= 0, got {value}")
        if self.workers is not None and self.vmap_seeds:
            raise ValueError("--workers and --vmap-seeds are two layouts: give one of them")
        if self.vmap_seeds:
            return Layout(vmap_seeds=True)
        return None if self.workers is None else Layout(vmap_seeds=False, workers=self.workers)


__all__ = ["SweepOptions"]
