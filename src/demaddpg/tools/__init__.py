"""The tools around training: `cli` (the `demaddpg` command line, argument wiring only), `demo`,
`params`, `command_line`, and one room each for the experiment grids and their runner
(`experiments`), the report (`report`), the research probes (`research`) and the benchmarks (`bench`).
Every interval they print comes from `demaddpg.stats`."""
