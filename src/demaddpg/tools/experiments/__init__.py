"""The experiments room: every grid of training runs (`presets`) and the one runner that trains them,
`demaddpg sweep`: restart-safe, on local processes or on a Ray cluster.

A sweep is a list of units of work, each an ordinary run directory with a fixed path, trained by
the one function `run_unit(unit) -> UnitResult` whatever the backend: in the driver process, in
a `concurrent.futures.ProcessPoolExecutor` of spawned workers (`--backend local`), or as one Ray
task per unit (`--backend ray`). How a cell's seeds become units is the layout:

- workers (`--workers W`): one unit per seed (`seed=k`, `seeds=1`), W single-threaded worker
  processes (XLA's CPU thread pools off), one per core;
- vmapped seeds (`--vmap-seeds`): one unit per cell, its S seeds vmapped in one process (`seeds=S`).

The sweep directory DIR holds:

    sweep.json                 the plan: preset, options, and every unit (id, run directory, config)
    status.json                the driver's record of each unit's last attempt (done, stopped or
                               failed with its error and traceback tail), written atomically
    started/<unit>.json        written by run_unit as it starts (host, pid, time)
    started/<unit>.lock        held (flock) by the process training the unit: never two at once,
                               and how --status tells running units
    cells/<scenario>/<variant>/seed<k>   (workers layout) or .../vmap<S> (vmapped seeds): run directories
                               (a fidelity variant `<option>/<algo>` is two directory levels)

A rerun with the same options skips finished units and resumes interrupted ones from their
checkpoints (`training.loop.train_in`); an error in one unit is recorded and the others go on.
On a Ray cluster DIR must be on a filesystem every node sees at the same path.

Modules: `presets` (the grids), `units` (a unit, its layout and `run_unit`), `plan` (a preset's
units and sweep.json), `backends` (in-process, worker pool, Ray), `status` (status.json, `--status`,
`--list`), `summary` (`--summary`: a baselines-evaluated grid's learned guards beside noop and
greedy), `options` (`SweepOptions`) and `driver` (`run_sweep`, the `sweep` subcommand).
"""
