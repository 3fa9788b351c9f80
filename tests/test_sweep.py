"""`demaddpg sweep`: presets, the local and Ray backends on the smoke grid, restart safety, failures, --status."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import socket
import subprocess
import sys

import pytest

from demaddpg.envs import SCENARIOS
from demaddpg.tools.cli import main
from demaddpg.tools.experiments import presets
from demaddpg.tools.experiments.backends import SINGLE_THREAD_XLA_FLAGS
from demaddpg.tools.experiments.driver import run_sweep
from demaddpg.tools.experiments.plan import command_of, plan_units, write_or_check_plan
from demaddpg.tools.experiments.presets import PRESETS, SMOKE_BASE, SweepPreset, Variant, algorithm
from demaddpg.tools.experiments.status import StatusFile, duration, format_status, sweep_status
from demaddpg.tools.experiments.units import Layout, UnitResult, run_unit, training_pace, unit_lock
from demaddpg.training import resolve
from demaddpg.training.rundir import is_finished, read_config

pytestmark = pytest.mark.usefixtures("fast_compile")

WORKERS = Layout(vmap_seeds=False, workers=2)
SMOKE_VARIANTS = ("maddpg",)
"""The local sweep's grid: the smoke preset narrowed to its cheaper cell (a second cell would compile a second
program in each worker and test nothing more)."""
SMOKE_IDS = [f"shopping_mall/maddpg/seed{k}" for k in (0, 1)]
TABLE_I_COLUMNS = {"de_maddpg+td3+per", "de_maddpg+td3", "de_maddpg+per", "de_maddpg", "maddpg", "ddpg"}
TABLE_III_COLUMNS = {"de_maddpg+uvfa+td3+per", "de_maddpg+uvfa+td3", "de_maddpg+uvfa+per", "de_maddpg+uvfa",
                     "maddpg+uvfa", "ddpg+uvfa"}
"""The algorithm names of the paper's tables (`docs/paper/tables.csv`)."""


def run_dir(out, unit_id):
    return os.path.join(out, "cells", *unit_id.split("/"))


def csv_rows(path, drop_wall=True):
    with open(os.path.join(path, "metrics.csv")) as f:
        return [{k: v for k, v in row.items() if not (drop_wall and k == "wall_time")} for row in csv.DictReader(f)]


def final_eval(path):
    with open(os.path.join(path, "final_eval.json")) as f:
        final = json.load(f)
    final.pop("wall_time")
    return final


def read_bytes(path):
    with open(path, "rb") as f:
        return f.read()


def assert_same_run(a, b):
    """Two run directories trained the very same thing: final evaluation, learning curve and parameters."""
    assert final_eval(a) == final_eval(b)
    assert csv_rows(a) == csv_rows(b)
    assert read_bytes(os.path.join(a, "params.msgpack")) == read_bytes(os.path.join(b, "params.msgpack"))


def mtimes(root, skip=("status.json",)):
    return {os.path.join(d, f): os.stat(os.path.join(d, f)).st_mtime_ns
            for d, _, files in os.walk(root) for f in files if f not in skip}


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory, fast_compile):
    """The smoke preset's MADDPG cell on the local backend: 2 seeds in 2 single-threaded worker processes."""
    out = str(tmp_path_factory.mktemp("sweep") / "smoke")
    return out, run_sweep("smoke", out, variants=SMOKE_VARIANTS, layout=WORKERS, progress=False)


def test_paper_presets_are_the_papers_grids(tmp_path):
    single = plan_units(PRESETS["paper-single"], str(tmp_path), WORKERS)
    assert len(single) == 4 * 6 * 8
    assert {u.variant for u in single} == TABLE_I_COLUMNS and {u.scenario for u in single} == set(SCENARIOS)
    for unit in single:
        if unit.id.endswith("/seed0"):
            config = resolve(unit.config)
            assert config.schedule.episodes == (10_000 if unit.scenario == "pie_in_the_face" else 20_000)
            assert (config.evaluation.final_eval_episodes, config.replay.batch_size, config.algorithm.hidden) == (1000, 2048, (64, 64))
            assert config.scenario_list == (unit.scenario,) and config.algo_label == unit.variant
    assert sorted((u.config.run.seed, u.config.run.seeds) for u in single if u.variant == "maddpg"
                  and u.scenario == "street") == [(k, 1) for k in range(8)]
    assert all(u.run_dir == os.path.join(str(tmp_path), "cells", u.scenario, u.variant, f"seed{u.config.run.seed}")
               for u in single)

    multi = plan_units(PRESETS["paper-multi"], str(tmp_path), Layout(vmap_seeds=True))
    assert len(multi) == 6 and {u.variant for u in multi} == TABLE_III_COLUMNS
    for unit in multi:
        config = resolve(unit.config)
        assert config.scenario_list == SCENARIOS and config.algorithm.uvfa and config.schedule.episodes == 20_000
        assert (config.run.seed, config.run.seeds) == (0, 8) and unit.id == f"{'+'.join(SCENARIOS)}/{unit.variant}/vmap8"
        assert unit.eval_scenarios == SCENARIOS and unit.eval_episodes == 1000
    # --episodes, --seeds, --scenarios and --variants narrow the grid.
    narrow = plan_units(PRESETS["paper-single"], str(tmp_path), WORKERS, seeds=3, episodes=500,
                        scenarios=("street",), variants=("ddpg",))
    assert [(u.id, u.config.schedule.episodes) for u in narrow] == [(f"street/ddpg/seed{k}", 500) for k in range(3)]
    # --variants runs in the order it names them (the preset lists ddpg last); a sweep begun in one order
    # resumes in another, and a different set of units is still another sweep.
    ordered = plan_units(PRESETS["paper-single"], str(tmp_path), Layout(vmap_seeds=True), scenarios=("street",),
                         variants=("ddpg", "de_maddpg+td3+per"))
    assert [u.id for u in ordered] == ["street/ddpg/vmap8", "street/de_maddpg+td3+per/vmap8"]
    out, layout = str(tmp_path / "ordered"), Layout(vmap_seeds=True)
    ordered = plan_units(PRESETS["paper-single"], out, layout, scenarios=("street",), variants=("ddpg", "de_maddpg+td3+per"))
    write_or_check_plan(out, PRESETS["paper-single"], layout, ordered[::-1], "the first command")
    write_or_check_plan(out, PRESETS["paper-single"], layout, ordered, "the same units in another order")
    with pytest.raises(ValueError, match="holds another sweep"):
        write_or_check_plan(out, PRESETS["paper-single"], layout, ordered[:1], "fewer units")


def test_issue_19_presets_name_their_grids_and_evaluate_beside_the_baselines(tmp_path):
    """One command per grid of the paper's empty columns, each cell evaluated on 1 000 episodes per seed
    beside noop, random and greedy (the report's baselines and between-experiment sections read them)."""
    expected = {  # preset: its unit ids
        "scenes-protect-maddpg": {f"{s}/{v}/vmap4" for s in ("pie_in_the_face", "street") for v in ("protect", "maddpg")},
        "scenes-paper": {f"{s}/{v}/vmap2" for s in ("pie_in_the_face", "street") for v in ("de_maddpg+td3+per", "ddpg")},
        "alpha": {f"{s}/{v}/vmap2" for s in ("random_landmarks_reference", "shopping_mall")
                  for v in ("maddpg", "maddpg+alpha0.25", "maddpg+alpha0.5", "maddpg+alpha0.9", "protect+weight9")},
        "multi-protect": {f"{'+'.join(SCENARIOS)}/{v}/vmap2" for v in ("protect+uvfa", "de_maddpg+uvfa+td3+per",
                                                                       "maddpg+uvfa")},
        "constrained": {f"{s}/{v}/vmap4" for s in ("shopping_mall", "random_landmarks", "street",
                                                   "random_landmarks_reference")
                        for v in ("protect+local_floor",)},
    }
    floors = {"shopping_mall": -3.9, "random_landmarks": -6.0, "street": -14.0, "random_landmarks_reference": -24.0}
    # the noise-free measure (measured worse, results/pareto) runs only where --variants names it
    by_name = {f"{s}/protect+local_floor+deterministic/vmap4" for s in floors}
    for name, ids in (*expected.items(), ("constrained", by_name)):
        named = ("protect+local_floor+deterministic",) if ids is by_name else ()
        units = plan_units(PRESETS[name], str(tmp_path / name), Layout(vmap_seeds=True), variants=named)
        assert {u.id for u in units} == ids, name
        for unit in units:
            config = resolve(unit.config)
            assert unit.eval_baselines and unit.eval_episodes == 1000, unit.id
            assert unit.eval_scenarios == (SCENARIOS if PRESETS[name].multi_scenario else (config.task.scenario,))
            assert config.schedule.episodes == (10_000 if unit.scenario == "pie_in_the_face" else 20_000)
            if "protect" in unit.variant:
                assert (config.de_maddpg.global_n_step, config.de_maddpg.clip_local_targets) == (5, True)
            if "+alpha" in unit.variant:
                assert config.task.alpha == float(unit.variant.split("alpha")[1])
            if unit.variant.startswith("protect+local_floor"):  # noop's local return, eq. 2's weights at the start
                assert config.de_maddpg.local_constraint == floors[unit.scenario]
                assert (config.de_maddpg.global_weight, config.de_maddpg.multiplier_init) == (1.0, 1.0)
                measure = "deterministic" if unit.variant.endswith("deterministic") else "exploring"
                assert config.de_maddpg.constraint_measure == measure
            if unit.variant == "protect+weight9":  # DE-MADDPG's 9 : 1, as α 0.9 weighs r_g and r_l; no α of its own
                assert config.de_maddpg.global_weight == 9.0 and config.task.alpha is None
        if name in ("alpha", "constrained"):
            reference = [u for u in units if u.scenario == "random_landmarks_reference"]
            assert all(resolve(u.config).task.env_overrides == {"layout": "reference"} for u in reference)


def test_first_seed_adds_seeds_to_a_cell_on_their_own_episodes(tmp_path):
    """--first-seed 2 --seeds 2: run seeds 2-3, one vmapped unit `seed2x2` (the layout `demaddpg train --seed 2
    --seeds 2` writes) or one unit per seed, and the rerun command says so."""
    preset = PRESETS["alpha"]
    (vmapped,) = plan_units(preset, str(tmp_path), Layout(vmap_seeds=True), seeds=2, first_seed=2,
                            scenarios=("shopping_mall",), variants=("maddpg+alpha0.9",))
    assert vmapped.id == "shopping_mall/maddpg+alpha0.9/seed2x2"
    assert (vmapped.config.run.seed, vmapped.config.run.seeds) == (2, 2) and vmapped.run_dir.endswith("seed2x2")
    (first,) = plan_units(preset, str(tmp_path), Layout(vmap_seeds=True), seeds=2, scenarios=("shopping_mall",),
                          variants=("maddpg+alpha0.9",))
    assert first.id.endswith("/vmap2") and first.config.run.seed == 0  # the default plan is unchanged
    assert first.config.replace(seed=2) == vmapped.config
    apart = plan_units(preset, str(tmp_path), WORKERS, seeds=2, first_seed=2, scenarios=("shopping_mall",),
                       variants=("maddpg",))
    assert [(u.id.split("/")[-1], u.config.run.seed, u.config.run.seeds) for u in apart] == [("seed2", 2, 1), ("seed3", 3, 1)]
    command = command_of(preset, "OUT", Layout(vmap_seeds=True), None, 2, ("shopping_mall",), (), first_seed=2)
    assert "--seeds 2 --first-seed 2" in command
    assert "--first-seed" not in command_of(preset, "OUT", Layout(vmap_seeds=True), None, 2, (), ())
    with pytest.raises(ValueError, match="first_seed must be >= 0, got -1"):
        run_sweep("alpha", str(tmp_path / "bad"), first_seed=-1, layout=Layout(vmap_seeds=True))


def test_list_and_bad_input(tmp_path, capsys):
    main(["sweep", "--list"])
    listing = capsys.readouterr().out
    for name in PRESETS:
        assert f"{name}: " in listing
    assert "24 cells x 8 seeds" in listing and "de_maddpg+uvfa+td3+per" in listing
    constrained = listing.split("constrained: ")[1].split("\n\n")[0]
    assert "by name:   protect+local_floor+deterministic (--variants)" in constrained
    assert "4 cells x 4 seeds" in constrained
    out = str(tmp_path / "s")
    for args, message in [
        (["--preset", "tables"], f"valid presets: {', '.join(PRESETS)}"),
        (["--preset", "smoke", "--out", out, "--scenarios", "mall"], "valid scenarios: random_landmarks"),
        (["--preset", "smoke", "--out", out, "--variants", "ddpg"], r"its variants: de_maddpg\+td3\+per, maddpg"),
        (["--preset", "smoke", "--out", out, "--workers", "2", "--vmap-seeds"], "two layouts"),
        (["--preset", "smoke", "--out", out, "--address", "10.0.0.1:6379"], "needs --backend ray"),
        (["--preset", "smoke", "--out", out, "--seeds", "0"], "seeds must be >= 1"),
        (["--preset", "smoke"], "needs --out"),
        (["--status", str(tmp_path)], "not a sweep directory"),
        (["--list", "--preset", "smoke"], "give one of"),
        (["--summary", str(tmp_path)], "not a sweep directory"),
    ]:
        with pytest.raises(SystemExit, match=message):
            main(["sweep"] + args)
    assert not os.path.exists(out)


def test_local_sweep_trains_every_unit_in_its_own_run_directory(local_sweep, capsys):
    out, summary = local_sweep
    assert sorted(summary.results) == sorted(SMOKE_IDS) and summary.failed == [] and summary.skipped == []
    for unit_id in SMOKE_IDS:
        result = summary.results[unit_id]
        path = run_dir(out, unit_id)
        config = read_config(path)
        assert result.state == "done" and (result.start_episode, result.end_episode) == (0, 8)
        assert is_finished(path) and (config.run.seed, config.run.seeds) == (int(unit_id[-1]), 1)
        assert config.algo_label == unit_id.split("/")[1] and config.schedule.episodes == 8
        assert result.pid != os.getpid() and result.xla_flags.endswith(SINGLE_THREAD_XLA_FLAGS)
    # Each seed is its own experiment.
    seed0, seed1 = (run_dir(out, f"shopping_mall/maddpg/seed{k}") for k in (0, 1))
    assert read_bytes(os.path.join(seed0, "params.msgpack")) != read_bytes(os.path.join(seed1, "params.msgpack"))

    # Ordinary run directories: train --resume and evaluate work on them.
    capsys.readouterr()
    main(["train", "--resume", seed0])
    assert "already finished" in capsys.readouterr().out
    main(["evaluate", seed0, "--episodes", "2", "--json"])
    evaluated = json.loads(capsys.readouterr().out)
    assert evaluated["algo"] == "maddpg" and evaluated["seeds"] == 1

    main(["sweep", "--status", out])
    status = capsys.readouterr().out
    assert "cells done: 100%" in status and "| 1/1" in status
    assert "done 2, running 0, failed 0, interrupted 0, pending 0" in status
    for unit_id in SMOKE_IDS:
        assert any(line.split()[:2] == [unit_id, "done"] and "8/8" in line for line in status.splitlines())

    # A rerun finds every unit finished and runs none of them again: no file of the sweep changes.
    before = mtimes(out)
    main(["sweep", "--preset", "smoke", "--out", out, "--variants", "maddpg", "--workers", "2", "--no-progress"])
    assert "0 done, 0 stopped after --max-chunks, 0 failed, 2 already done" in capsys.readouterr().out
    assert mtimes(out) == before
    with open(os.path.join(out, "status.json")) as f:
        assert all(entry["attempts"] == 1 for entry in json.load(f)["units"].values())
    # Another grid in the same directory is refused with the command that finishes this one.
    with pytest.raises(SystemExit, match=r"holds another sweep .* `demaddpg sweep --preset smoke --out .* --variants maddpg --workers 2`"):
        main(["sweep", "--preset", "smoke", "--out", out, "--seeds", "3"])


def test_interrupted_unit_resumes_to_the_uninterrupted_result(local_sweep, tmp_path):
    reference, _ = local_sweep
    out, unit_id = str(tmp_path / "resumed"), "shopping_mall/maddpg/seed0"
    one_worker = Layout(vmap_seeds=False, workers=1)
    stopped = run_sweep("smoke", out, seeds=1, variants=("maddpg",), layout=one_worker, max_chunks=1, progress=False)
    assert stopped.results[unit_id].state == "stopped" and stopped.results[unit_id].end_episode == 4
    path = run_dir(out, unit_id)
    assert not is_finished(path)
    first_chunk = csv_rows(path, drop_wall=False)
    assert [int(r["episode"]) for r in first_chunk] == [4]
    assert [(s.unit.id, s.state, s.episodes, s.total_episodes) for s in sweep_status(out)[1]] == \
        [(unit_id, "interrupted", 4, 8)]

    resumed = run_sweep("smoke", out, seeds=1, variants=("maddpg",), layout=one_worker, progress=False)
    result = resumed.results[unit_id]
    assert (result.state, result.start_episode, result.end_episode) == ("done", 4, 8)
    # It continued from the checkpoint (the first chunk's row, wall time included, is the one written before) ...
    assert csv_rows(path, drop_wall=False)[0] == first_chunk[0]
    # ... to exactly what the uninterrupted sweep trained in the same unit.
    assert_same_run(path, run_dir(reference, unit_id))
    with open(os.path.join(out, "status.json")) as f:
        entry = json.load(f)["units"][unit_id]
    assert entry["attempts"] == 2 and entry["state"] == "done"


@pytest.mark.slow  # trains the other units of the grid
def test_a_failing_unit_is_recorded_and_the_others_go_on(tmp_path, monkeypatch, capsys):
    broken = SweepPreset(
        "broken", "a unit whose options no trainer accepts beside a good one (multi-scenario, vmapped seeds)",
        (Variant("bad-schedule", (("algo", "maddpg"), ("uvfa", True), ("schedule", "hourly"))),
         algorithm("maddpg", uvfa=True)),
        ("shopping_mall", "street"), multi_scenario=True, seeds=2, base=SMOKE_BASE)
    monkeypatch.setitem(presets.PRESETS, "broken", broken)
    out = str(tmp_path / "broken")
    with pytest.raises(SystemExit) as exit_status:
        main(["sweep", "--preset", "broken", "--out", out, "--vmap-seeds", "--no-progress"])
    assert exit_status.value.code == 1
    with open(os.path.join(out, "status.json")) as f:
        units = json.load(f)["units"]
    bad, good = units["shopping_mall+street/bad-schedule/vmap2"], units["shopping_mall+street/maddpg+uvfa/vmap2"]
    assert bad["state"] == "failed"
    assert bad["error"] == "ValueError: schedule must be one of per-episode, interval, got 'hourly'"
    assert "Traceback" in bad["traceback"] and "in resolve" in bad["traceback"]
    assert good["state"] == "done" and good["pid"] == os.getpid() and good["xla_flags"] == os.environ.get("XLA_FLAGS", "")

    # The good cell trained on the mix with both seeds vmapped, then was evaluated on each scenario.
    good_dir = run_dir(out, "shopping_mall+street/maddpg+uvfa/vmap2")
    config = read_config(good_dir)
    assert config.scenario_list == ("shopping_mall", "street") and config.run.seeds == 2
    per_scenario = {}
    for scenario in ("shopping_mall", "street"):
        with open(os.path.join(good_dir, f"eval__{scenario}__4.json")) as f:
            result = json.load(f)
        assert (result["trained_on"], result["scenario"], result["episodes"]) == ("shopping_mall+street", scenario, 4)
        per_scenario[scenario] = result["policies"]["learned"]["global_return"]["per_seed"]
        assert len(per_scenario[scenario]) == 2
    assert per_scenario["shopping_mall"] != per_scenario["street"]

    capsys.readouterr()
    main(["sweep", "--status", out])
    status = capsys.readouterr().out
    assert "done 1, running 0, failed 1, interrupted 0, pending 0" in status and "| 1/2" in status
    assert "failed shopping_mall+street/bad-schedule/vmap2: ValueError: schedule must be one of per-episode, interval" in status
    assert "to finish or resume: demaddpg sweep --preset broken --out" in status

    # A rerun tries the failed unit again and leaves the finished one alone.
    before = mtimes(good_dir)
    with pytest.raises(SystemExit):
        main(["sweep", "--preset", "broken", "--out", out, "--vmap-seeds", "--no-progress"])
    with open(os.path.join(out, "status.json")) as f:
        units = json.load(f)["units"]
    assert units["shopping_mall+street/bad-schedule/vmap2"]["attempts"] == 2
    assert units["shopping_mall+street/maddpg+uvfa/vmap2"]["attempts"] == 1 and mtimes(good_dir) == before


def test_status_tells_running_failed_interrupted_and_pending_units(tmp_path):
    out = str(tmp_path / "s")
    preset = PRESETS["smoke"]
    units = plan_units(preset, out, WORKERS)
    write_or_check_plan(out, preset, WORKERS, units, command_of(preset, out, WORKERS, None, None, (), ()))
    running, failed, interrupted, _ = units
    status = StatusFile(out)
    status.begin()
    status.record(UnitResult(failed.id, "failed", 0, 0, 100.0, 1.0, "h", 1, "", "ValueError: x", "tb"))
    os.makedirs(interrupted.run_dir)
    with open(os.path.join(interrupted.run_dir, "metrics.csv"), "w") as f:
        f.write("seed,episode\n0,4\n")
    # The running unit's metrics.csv: 2 seeds a point, the training wall time across resumes; a fast warm-up, then
    # 2 episodes per 100 s. The pace is that of the last 4 points (the last 3: the updates' alone).
    os.makedirs(running.run_dir)
    with open(os.path.join(running.run_dir, "metrics.csv"), "w") as f:
        f.write("seed,episode,wall_time\n" + "".join(f"{k},{e},{w}\n" for e, w in
                                                    [(1, 1.0), (2, 2.0), (4, 102.0), (6, 202.0)] for k in (0, 1)))
    assert training_pace(running.run_dir) == (202.0, (6 - 1) / (202.0 - 1.0))
    assert training_pace(running.run_dir, points=3) == (202.0, 0.02)
    assert training_pace(interrupted.run_dir) == (None, None)  # no wall time: it cannot tell
    assert (duration(100.0), duration(20.0), duration(3900.0)) == ("~2m", "~1m", "~1h05m")
    with unit_lock(running):  # as run_unit holds it while it trains
        states = {s.unit.id: (s.state, s.episodes) for s in sweep_status(out)[1]}
        assert list(states.values()) == [("running", 6), ("failed", 0), ("interrupted", 4), ("pending", 0)]
        text = format_status(out)
        assert "done 0, running 1, failed 1, interrupted 1, pending 1" in text and "| 0/2" in text
        line = next(line for line in text.splitlines() if line.split()[:2] == [running.id, "running"])
        # 2 of 8 episodes left at the last 4 points' pace of 5 episodes per 201 s: 80 s.
        assert line.split()[2:] == ["6/8", "0", "202.0", "~1m"]
        # A second process on the same unit (say a rerun while a killed driver's worker still trains it) gives way.
        busy = run_unit(running)
        assert busy.state == "failed" and busy.error.startswith(f"UnitBusy: {running.id} is being trained by another")
    # The lock goes with its holder: nothing is running now.
    assert [s.state for s in sweep_status(out)[1]] == ["interrupted", "failed", "interrupted", "pending"]
    status.end()

    # One driver per sweep: a second one is refused while the first is alive, not once it is gone.
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        status.data.update(active=True, driver={"host": socket.gethostname(), "pid": other.pid, "started": 0.0})
        status.save()
        with pytest.raises(ValueError, match=f"another sweep driver \\(pid {other.pid}\\) is running this sweep"):
            StatusFile(out).begin()
    finally:
        other.kill()
        other.wait()
    StatusFile(out).begin()


@pytest.mark.slow  # minutes: a Ray instance starts and trains every unit again
@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # Ray starts its processes by fork + exec
def test_ray_backend_runs_the_same_units_to_the_same_results(local_sweep, tmp_path):
    ray = pytest.importorskip("ray")
    reference, _ = local_sweep
    out = str(tmp_path / "ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        summary = run_sweep("smoke", out, variants=SMOKE_VARIANTS, backend="ray", layout=WORKERS, progress=False)
        assert sorted(summary.results) == sorted(SMOKE_IDS) and summary.failed == []
        for unit_id in SMOKE_IDS:
            result = summary.results[unit_id]
            assert result.state == "done" and result.pid != os.getpid()
            assert result.xla_flags.endswith(SINGLE_THREAD_XLA_FLAGS)
            # One code path: a Ray task trains exactly what a local worker trains.
            assert_same_run(run_dir(out, unit_id), run_dir(reference, unit_id))
        before = mtimes(out)
        again = run_sweep("smoke", out, variants=SMOKE_VARIANTS, backend="ray", layout=WORKERS, progress=False)
        assert again.results == {} and sorted(again.skipped) == sorted(SMOKE_IDS) and mtimes(out) == before
    finally:
        ray.shutdown()


def test_presets_are_frozen_typed_objects():
    preset = PRESETS["smoke"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        preset.seeds = 3
    assert algorithm("de_maddpg", td3=True, per=True, uvfa=True).name == "de_maddpg+uvfa+td3+per"
    assert preset.cell_config("street", preset.variants[1]).task.scenario == "street"


@pytest.mark.parametrize("file, text, words", [
    ("sweep.json", "[1, 2]", "sweep.json is not what `demaddpg sweep` writes: it is an array, not an object"),
    ("sweep.json", '{"preset": "smoke"}', "lacks 'layout', 'command', 'units'"),
    ("sweep.json", '{"preset": "s", "layout": "l", "command": "c", "units": [{"id": "a"}]}',
     "unit 0 lacks 'scenario', 'variant', 'path', 'config'"),
    ("sweep.json", '{"preset": "s", "layout": "l", "command": "c", "units": {}}', "'units' is an object, not an array"),
    ("status.json", '{"units": []}', "status.json is not what `demaddpg sweep` writes: 'units' is an array, not an "
                                     "object"),
    ("status.json", '{"units": {"a": {"attempts": "1", "state": "done"}}}',
     "unit 'a': 'attempts' is a string, not an integer"),
    ("status.json", '{"units": ', "status.json does not hold a JSON object"),
])
def test_a_malformed_sweep_file_is_named_with_what_it_lacks(tmp_path, capsys, file, text, words):
    out = str(tmp_path / "s")
    preset = PRESETS["smoke"]
    units = plan_units(preset, out, WORKERS)
    write_or_check_plan(out, preset, WORKERS, units, command_of(preset, out, WORKERS, None, None, (), ()))
    main(["sweep", "--status", out])  # well formed: it reads
    assert "pending 4" in capsys.readouterr().out
    with open(os.path.join(out, file), "w") as f:
        f.write(text)
    with pytest.raises(SystemExit) as error:
        main(["sweep", "--status", out])
    message = str(error.value.code)
    assert message.startswith(f"error: {os.path.join(out, file)}") and words in message and "\n" not in message
