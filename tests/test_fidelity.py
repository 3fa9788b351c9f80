"""`demaddpg fidelity`'s grid and report, on hand-made run directories (no training)."""

import json
import os

import numpy as np
import pytest
from scipy import stats

from demaddpg.tools.fidelity import Fidelity, cell_config, command_of, fidelity, write_report
from demaddpg.training import rundir


def stats_of(values):
    return rundir.summary_stats(values)


def make_cell(root, scene, option, algo, f, learned, noop, greedy, local):
    path = os.path.join(root, scene, option, algo)
    os.makedirs(path)
    config = cell_config(f, scene, option, algo)
    rundir.atomic_write(os.path.join(path, "config.json"), rundir.config_to_json(config))
    rows = [{"seed": s, "episode": e, "env_steps": 25 * e, "wall_time": 1.0, "global_return": -1.0 - 0.1 * s - 0.01 * e,
             "local_return": -5.0 + e / 10, "residual_threat": 0.04} for e in (8, 16) for s in range(2)]
    rundir.write_metrics_csv(os.path.join(path, "metrics.csv"), rows)
    rundir.atomic_write(os.path.join(path, "final_eval.json"), "{}")
    threat = {"mean": 0.05, "ci95": 0.001, "per_seed": [0.05, 0.05]}
    result = {"policies": {
        "learned": {"global_return": stats_of(learned), "local_return": stats_of(local), "residual_threat": threat},
        "noop": {"global_return": stats_of(noop), "local_return": stats_of([-4.0, -4.0]), "residual_threat": threat},
        "greedy": {"global_return": stats_of(greedy), "local_return": stats_of([-3.0, -3.5]), "residual_threat": threat}},
        "paired": {"noop": {"global_return": stats_of(np.subtract(learned, noop))}}}
    with open(os.path.join(path, f"eval__{scene}__{f.eval_episodes}__baselines.json"), "w") as fh:
        json.dump(result, fh)
    return path


def test_report_tables_hold_the_cells_means_and_student_t_intervals(tmp_path):
    f = Fidelity(out=str(tmp_path / "runs"), report=str(tmp_path / "rep"), scenes=("shopping_mall",),
                 options=("paper", "global-weight-5"), algos=("de_maddpg+td3+per", "maddpg"), episodes=16,
                 eval_episodes=8, batch_size=32, learning_starts=100, train=False)
    make_cell(f.out, "shopping_mall", "paper", "maddpg", f, [-1.5, -1.1], [-1.2, -1.0], [-0.9, -0.7], [-12.0, -8.0])
    text = write_report(f)
    half = stats.t.ppf(0.975, 1) * np.std([-1.5, -1.1], ddof=1) / np.sqrt(2)
    assert f"| paper | maddpg | -1.30 ± {half:.2f} | -1.50, -1.10 | -10.00 ± " in text
    paired_half = stats.t.ppf(0.975, 1) * np.std([-0.3, -0.1], ddof=1) / np.sqrt(2)
    assert f"| -0.20 ± {paired_half:.2f} |" in text
    assert "| paper | *noop* | -1.10 ± " in text and "| paper | *greedy* | -0.80 ± " in text and "| 0.30 |" in text
    # global-weight applies to de_maddpg only: no maddpg cell; the missing de_maddpg cells are not invented.
    assert cell_config(f, "shopping_mall", "global-weight-5", "maddpg") is None
    assert "| global-weight-5 | de_maddpg+td3+per | (not run) |" in text and "| paper | de_maddpg+td3+per | (not run) |" in text
    assert os.path.isfile(tmp_path / "rep" / "fidelity_shopping_mall.png")
    assert command_of(f).startswith("demaddpg fidelity --out ") and "--options paper global-weight-5" in command_of(f)


def test_unknown_names_list_the_valid_ones(tmp_path):
    with pytest.raises(ValueError, match="options: paper, interval"):
        fidelity(Fidelity(out=str(tmp_path), options=("tuned",), train=False))
