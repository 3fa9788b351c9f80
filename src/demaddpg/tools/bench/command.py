"""The `demaddpg bench` subcommand: run the benchmark its options name and print its rows."""

from __future__ import annotations

import json

from demaddpg.tools.bench.env import EnvBench, run_env_bench
from demaddpg.tools.bench.train import TrainBench, bench_train
from demaddpg.tools.bench.updates import ReplayBench, UpdatesBench, bench_replay, bench_updates, print_table


def run_bench(what: EnvBench | UpdatesBench | ReplayBench | TrainBench) -> None:
    """Run the benchmark of `what` and print its table (ValueError on bad options)."""
    if isinstance(what, EnvBench):
        run_env_bench(what)
    elif isinstance(what, UpdatesBench):
        rows, parts = bench_updates(what)
        print_table(rows)
        if parts:
            print("\nparts of a phase, each jitted alone:")
            print_table(parts)
    elif isinstance(what, ReplayBench):
        print_table(bench_replay(what))
    elif isinstance(what, TrainBench):
        rows = bench_train(what)
        if what.json:
            print(json.dumps(rows))
        else:
            print_table(rows)


__all__ = ["run_bench"]
