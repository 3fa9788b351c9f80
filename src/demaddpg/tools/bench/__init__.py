"""Throughput benchmarks, `demaddpg bench env | updates | replay | train`.

- `env`: jitted environment rollouts and the PettingZoo host loop (`bench env`);
- `updates`: one training phase per variant, and the prioritised-replay back ends (`bench updates`,
  `bench replay`);
- `train`: a paper-budget training run, truncated, in one process or in single-threaded workers
  (`bench train`);
- `command`: the `bench` subcommand, which runs one of them and prints its rows.
"""
