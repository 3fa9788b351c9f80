"""A sweep's plan: the units of a preset's grid, and DIR/sweep.json that records them.

A rerun must plan exactly the units that sweep.json holds (same ids, run directories and
configs), so that it resumes the sweep instead of mixing two grids in one directory.
"""

from __future__ import annotations

import dataclasses
import json
import os

from demaddpg.envs import SCENARIOS
from demaddpg.tools.command_line import command_line
from demaddpg.tools.experiments.options import SweepOptions
from demaddpg.tools.experiments.presets import PRESETS, SweepPreset
from demaddpg.tools.experiments.units import CELLS, PLAN, Layout, Unit, read_json, shape_problem
from demaddpg.training import rundir

def get_preset(preset: SweepPreset | str) -> SweepPreset:
    """The preset itself, or the one of PRESETS with that name (ValueError naming the valid ones)."""
    if isinstance(preset, SweepPreset):
        return preset
    if preset not in PRESETS:
        raise ValueError(f"unknown sweep preset {preset!r}; valid presets: {', '.join(PRESETS)}")
    return PRESETS[preset]


def check_request(preset: SweepPreset, episodes: int | None, seeds: int | None, scenarios: tuple[str, ...],
                  variants: tuple[str, ...], layout: Layout, max_chunks: int | None, first_seed: int = 0) -> None:
    """ValueError, naming the valid choices, for options no unit could run with."""
    valid = SCENARIOS + tuple(scene.name for scene in preset.scenes)
    for name in scenarios:
        if name not in valid:
            raise ValueError(f"unknown scenario {name!r}; valid scenarios: {', '.join(valid)}")
    names = [v.name for v in preset.all_variants()]
    for name in variants:
        if name not in names:
            raise ValueError(f"preset {preset.name!r} has no variant {name!r}; its variants: {', '.join(names)}")
    for label, value in (("episodes", episodes), ("seeds", seeds), ("workers", layout.workers),
                         ("max_chunks", max_chunks)):
        if value is not None and value < 1:
            raise ValueError(f"{label} must be >= 1, got {value}")
    if first_seed < 0:
        raise ValueError(f"first_seed must be >= 0, got {first_seed}")
    from demaddpg.validation import SEED_LIMIT

    last = first_seed + (preset.seeds if seeds is None else seeds) - 1
    if last >= SEED_LIMIT:
        raise ValueError(f"seeds must lie in 0..{SEED_LIMIT - 1} (a JAX key holds 32 bits: larger seeds would replay "
                         f"smaller ones); --first-seed {first_seed} reaches {last}")
    for label, names in (("scenarios", scenarios), ("variants", variants)):
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(f"--{label} names {', '.join(repeated)} more than once; name each once")


def plan_units(preset: SweepPreset, out: str, layout: Layout, seeds: int | None = None, episodes: int | None = None,
               scenarios: tuple[str, ...] = (), variants: tuple[str, ...] = (), first_seed: int = 0) -> list[Unit]:
    """The sweep's units, cell by cell (scenario-major; variants in the order `variants` names them, else the preset's),
    seeds within a cell:
    run seeds first_seed .. first_seed + seeds − 1, one unit each (`seed<k>`) or all vmapped in one (`vmap<S>`,
    or `seed<first>x<S>` from a first seed other than 0)."""
    seeds = preset.seeds if seeds is None else seeds
    if episodes is not None:
        preset = dataclasses.replace(preset, episodes=episodes)
    sweep_dir = os.path.abspath(out)
    units = []
    chosen = sorted((v for v in preset.all_variants() if v.name in variants), key=lambda v: variants.index(v.name)) \
        if variants else preset.variants
    for scenario in preset.cell_scenarios(tuple(scenarios)):
        for variant in chosen:
            config = preset.cell_config(scenario, variant)
            evals = tuple(scenario.split("+")) if preset.multi_scenario else \
                (config.scenario_label if config.task.env else config.task.scenario,) if preset.evaluate_baselines else ()
            vmapped = f"vmap{seeds}" if first_seed == 0 else f"seed{first_seed}x{seeds}"
            groups = ([(vmapped, {"seed": first_seed, "seeds": seeds})] if layout.vmap_seeds
                      else [(f"seed{k}", {"seed": k, "seeds": 1}) for k in range(first_seed, first_seed + seeds)])
            for group, seeding in groups:
                unit_id = f"{scenario}/{variant.name}/{group}"
                units.append(Unit(unit_id, scenario, variant.name, config.replace(**seeding),
                                  os.path.join(sweep_dir, CELLS, scenario, variant.name, group), sweep_dir, evals,
                                  config.evaluation.final_eval_episodes if evals else 0, preset.evaluate_baselines))
    return units


def command_of(preset: SweepPreset, out: str, layout: Layout, episodes: int | None, seeds: int | None,
               scenarios: tuple[str, ...], variants: tuple[str, ...], first_seed: int = 0) -> str:
    """The command line that reruns (finishes) this sweep."""
    where = {"vmap_seeds": True} if layout.vmap_seeds else {"workers": layout.worker_count()}
    options = SweepOptions(preset=preset.name, out=out, episodes=episodes, seeds=seeds, first_seed=first_seed,
                           scenarios=tuple(scenarios), variants=tuple(variants), **where)
    return command_line("demaddpg sweep", options, SweepOptions())


def unit_json(unit: Unit) -> dict:
    """The unit as sweep.json records it (its run directory relative to the sweep directory)."""
    return {"id": unit.id, "scenario": unit.scenario, "variant": unit.variant,
            "path": os.path.relpath(unit.run_dir, unit.sweep_dir), "config": dataclasses.asdict(unit.config),
            "eval_scenarios": list(unit.eval_scenarios), "eval_episodes": unit.eval_episodes,
            "eval_baselines": unit.eval_baselines}


def write_or_check_plan(out: str, preset: SweepPreset, layout: Layout, units: list[Unit], command: str) -> None:
    """Write DIR/sweep.json, or check that the one there plans exactly these units, in any order (ValueError if not):
    the order is only the one they run in (`--variants` names it)."""
    plan = {"preset": preset.name, "description": preset.description, "layout": layout.name, "command": command,
            "units": [unit_json(u) for u in units]}
    if not os.path.isfile(os.path.join(out, PLAN)):
        os.makedirs(out, exist_ok=True)
        rundir.atomic_write(os.path.join(out, PLAN), json.dumps(plan, indent=2))
        return
    # Compared as parsed configs, as train_in compares a run's: an option added to TrainConfig since the
    # sweep began reads back as its default.
    saved, saved_units = load_units(out)
    if {u.id: u for u in saved_units} != {u.id: u for u in units}:
        raise ValueError(f"{out} holds another sweep (preset {saved['preset']!r}, {len(saved['units'])} units, "
                         f"{saved['layout']} layout); finish it with `{saved['command']}` or choose another --out")


PLAN_FIELDS = {"preset": str, "layout": str, "command": str, "units": list}
UNIT_FIELDS = {"id": str, "scenario": str, "variant": str, "path": str, "config": dict, "eval_scenarios": list,
               "eval_episodes": int}


def load_units(out: str) -> tuple[dict, list[Unit]]:
    """(sweep.json, its units) of the sweep directory `out` (ValueError if it is not one; RunFileError naming
    sweep.json and what it lacks if it is malformed)."""
    path = os.path.join(out, PLAN)
    plan = read_json(path, PLAN_FIELDS)
    if plan is None:
        raise ValueError(f"{out} is not a sweep directory: it has no {PLAN}")
    sweep_dir = os.path.abspath(out)
    units = []
    for i, u in enumerate(plan["units"]):
        problem = shape_problem(u, UNIT_FIELDS, f"unit {i}")
        try:
            # A plan written before `eval_baselines` existed evaluates without the baselines. A unit's options
            # are read as planned, unchecked: one that no trainer accepts is recorded as failed, and the plan
            # still loads.
            config = None if problem else rundir.config_from_dict(u["config"], check=False)
        except (KeyError, TypeError, ValueError) as error:
            problem = f"unit {i}'s config: {type(error).__name__}: {error}"
        if problem:
            raise rundir.RunFileError(f"{path} is not what `demaddpg sweep` writes: {problem}")
        units.append(Unit(u["id"], u["scenario"], u["variant"], config, os.path.join(sweep_dir, u["path"]), sweep_dir,
                          tuple(u["eval_scenarios"]), u["eval_episodes"], u.get("eval_baselines", False)))
    return plan, units

def cell_run_dirs(out: str) -> dict[tuple[str, str], list[str]]:
    """{(scenario, variant): the cell's run directories} of a sweep (one per seed in the workers layout,
    one with every seed vmapped otherwise): what a report pools over seeds."""
    cells: dict[tuple[str, str], list[str]] = {}
    for unit in load_units(out)[1]:
        cells.setdefault((unit.scenario, unit.variant), []).append(unit.run_dir)
    return cells


__all__ = ["cell_run_dirs", "check_request", "command_of", "get_preset", "load_units", "plan_units", "unit_json",
           "write_or_check_plan"]
