"""The fidelity grid as sweep presets, and `demaddpg sweep --summary` on hand-made run directories (no training)."""

import json
import os

import numpy as np
import pytest
from scipy import stats

from demaddpg.stats import summary_stats
from demaddpg.tools.cli import main
from demaddpg.tools.experiments.plan import command_of, plan_units, write_or_check_plan
from demaddpg.tools.experiments.presets import FIDELITY_OPTIONS, PRESETS, fidelity_variant
from demaddpg.tools.experiments.summary import write_summary
from demaddpg.tools.experiments.units import Layout, eval_path, unit_done
from demaddpg.training import rundir
from demaddpg.training.config import train_config

VMAP = Layout(vmap_seeds=True)


def test_fidelity_presets_are_the_grid_of_scenes_options_and_algorithms(tmp_path):
    units = plan_units(PRESETS["fidelity"], str(tmp_path), VMAP)
    assert [u.id for u in units] == [f"{scene}/paper/{algo}/vmap2" for scene in
                                     ("shopping_mall", "random_landmarks", "random_landmarks_reference")
                                     for algo in ("de_maddpg+td3+per", "maddpg", "ddpg")]
    reference = units[-1]
    assert reference.run_dir == os.path.join(str(tmp_path), "cells", "random_landmarks_reference", "paper", "ddpg",
                                             "vmap2")
    assert reference.config == train_config(
        scenario="random_landmarks", env_overrides={"layout": "reference"}, algo="ddpg", seed=0, seeds=2,
        episodes=3000, batch_size=2048, hidden=(64, 64), learning_starts=10_000, eval_every=200, eval_episodes=100,
        final_eval_episodes=500, progress=False)
    # Each cell is evaluated on its scenario beside the scripted baselines, on final_eval_episodes episodes.
    assert (reference.eval_scenarios, reference.eval_episodes, reference.eval_baselines) == (("random_landmarks",), 500,
                                                                                           True)
    assert eval_path(reference, "random_landmarks").endswith("eval__random_landmarks__500__baselines.json")
    # The critic-balance options exist for de_maddpg only; action repeat shortens the random warm-up.
    assert fidelity_variant("global-weight-5", "maddpg") is None
    assert dict(fidelity_variant("repeat-5", "maddpg").overrides)["learning_starts"] == 2048
    options = {u.variant for u in plan_units(PRESETS["fidelity-options"], str(tmp_path), VMAP)}
    assert len(options) == 10 * 3 + 10 * 1 and {v.split("/")[0] for v in options} == set(FIDELITY_OPTIONS)


def make_cell(unit, learned, noop, greedy, local):
    """A finished run directory at the unit's path with its baselines evaluation written by hand."""
    os.makedirs(unit.run_dir)
    rundir.atomic_write(os.path.join(unit.run_dir, "config.json"), rundir.config_to_json(unit.config))
    rows = [{"seed": s, "episode": e, "env_steps": 25 * e, "wall_time": 1.0, "global_return": -1.0 - 0.1 * s - 0.01 * e,
             "local_return": -5.0 + e / 10, "residual_threat": 0.04} for e in (8, 16) for s in range(2)]
    rundir.write_metrics_csv(os.path.join(unit.run_dir, "metrics.csv"), rows)
    rundir.atomic_write(os.path.join(unit.run_dir, "final_eval.json"), "{}")
    threat = {"mean": 0.05, "ci95": 0.001, "per_seed": [0.05, 0.05]}
    result = {"policies": {
        "learned": {"global_return": summary_stats(learned), "local_return": summary_stats(local),
                    "residual_threat": threat},
        "noop": {"global_return": summary_stats(noop), "local_return": summary_stats([-4.0, -4.0]),
                 "residual_threat": threat},
        "greedy": {"global_return": summary_stats(greedy), "local_return": summary_stats([-3.0, -3.5]),
                   "residual_threat": threat}},
        "paired": {"noop": {"global_return": summary_stats(np.subtract(learned, noop))}}}
    with open(eval_path(unit, unit.eval_scenarios[0]), "w") as fh:
        json.dump(result, fh)


def test_summary_tables_hold_the_cells_means_and_student_t_intervals(tmp_path):
    out, report = str(tmp_path / "sweep"), str(tmp_path / "rep")
    preset = PRESETS["fidelity-options"]
    narrow = dict(episodes=16, scenarios=("shopping_mall",), variants=(
        "paper/de_maddpg+td3+per", "paper/maddpg", "global-weight-5/de_maddpg+td3+per"))
    units = plan_units(preset, out, VMAP, **narrow)
    write_or_check_plan(out, preset, VMAP, units, command_of(preset, out, VMAP, 16, None, narrow["scenarios"],
                                                               narrow["variants"]))
    maddpg = next(u for u in units if u.variant == "paper/maddpg")
    make_cell(maddpg, [-1.5, -1.1], [-1.2, -1.0], [-0.9, -0.7], [-12.0, -8.0])
    assert unit_done(maddpg)
    text = write_summary(out, report)
    half = stats.t.ppf(0.975, 1) * np.std([-1.5, -1.1], ddof=1) / np.sqrt(2)
    assert f"| paper | maddpg | -1.30 ± {half:.2f} | -1.50, -1.10 | -10.00 ± " in text
    paired_half = stats.t.ppf(0.975, 1) * np.std([-0.3, -0.1], ddof=1) / np.sqrt(2)
    assert f"| -0.20 ± {paired_half:.2f} |" in text
    assert "| paper | *noop* | -1.10 ± " in text and "| paper | *greedy* | -0.80 ± " in text and "| 0.30 |" in text
    # The cells not trained yet are listed as such, and global-weight has no maddpg cell.
    assert "| global-weight-5 | de_maddpg+td3+per | (not run) |" in text and "| paper | de_maddpg+td3+per | (not run) |" in text
    assert "global-weight-5 | maddpg" not in text
    assert os.path.isfile(os.path.join(report, "fidelity_shopping_mall.png"))
    assert f"Regenerate: `demaddpg sweep --preset fidelity-options --out {out} --episodes 16 --scenarios shopping_mall " \
           f"--variants paper/de_maddpg+td3+per paper/maddpg global-weight-5/de_maddpg+td3+per --vmap-seeds` " \
           f"(restart-safe), then `demaddpg sweep --summary {out} --summary-out {report}`" in text
    assert "over 2 seeds, each seed's value the mean of 500 evaluation episodes. Budget: 16 training episodes" in text


def test_summary_pools_the_units_of_a_cell_in_the_workers_layout(tmp_path):
    out = str(tmp_path / "sweep")
    workers = Layout(vmap_seeds=False, workers=2)
    preset = PRESETS["fidelity"]
    units = plan_units(preset, out, workers, scenarios=("street",), variants=("paper/ddpg",))
    write_or_check_plan(out, preset, workers, units, command_of(preset, out, workers, None, None, ("street",),
                                                                  ("paper/ddpg",)))
    assert [u.id for u in units] == ["street/paper/ddpg/seed0", "street/paper/ddpg/seed1"]
    for unit, learned, noop in zip(units, (-1.5, -1.1), (-1.2, -1.0)):
        make_cell(unit, [learned], [noop], [-0.8], [-10.0])
    text = write_summary(out, out)
    pooled = summary_stats([-1.5, -1.1])
    assert f"| paper | ddpg | -1.30 ± {pooled['ci95']:.2f} | -1.50, -1.10 |" in text
    assert f"| {summary_stats([-0.3, -0.1])['mean']:.2f} ± {summary_stats([-0.3, -0.1])['ci95']:.2f} |" in text
    assert "then `demaddpg sweep --summary " + out + "`." in text


def test_summary_needs_a_grid_evaluated_against_the_baselines(tmp_path, capsys):
    out = str(tmp_path / "smoke")
    preset = PRESETS["smoke"]
    units = plan_units(preset, out, VMAP)
    write_or_check_plan(out, preset, VMAP, units, command_of(preset, out, VMAP, None, None, (), ()))
    with pytest.raises(SystemExit, match="is not evaluated against the baselines"):
        main(["sweep", "--summary", out])
    with pytest.raises(SystemExit, match="valid scenarios: random_landmarks, .*, random_landmarks_reference"):
        main(["sweep", "--preset", "fidelity", "--out", str(tmp_path / "f"), "--scenarios", "mall"])
