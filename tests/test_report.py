"""`demaddpg report` on hand-made run directories: every number checked against a hand computation."""

from __future__ import annotations

import csv
import json
import os
import sys

import numpy as np
import pytest
from scipy import stats

from demaddpg.tools.cli import main
from demaddpg.stats import mean_and_band
from demaddpg.tools.report import ReportConfig, write_report
from demaddpg.tools.report.figures import group_curves
from demaddpg.tools.report.runs import group_runs, load_run
from demaddpg.training.config import TrainConfig, train_config
from demaddpg.training.rundir import config_to_json

HEADER = ("seed,episode,env_steps,wall_time,global_return,local_return,residual_threat,train_global_return,"
          "train_local_return,critic_loss,actor_loss,local_critic_loss")
"""metrics.csv's header as `demaddpg train` writes it."""
REPS, BOOT_SEED = 300, 7


def stats_of(values) -> dict:
    return {"mean": float(np.mean(values)), "ci95": None, "per_seed": list(values)}


def make_run(root, name: str, config: TrainConfig, global_: list[float] | None = None, local: list[float] | None = None,
             wall_time: float = 60.0, curve: dict | None = None, per_scenario: dict | None = None) -> str:
    """A run directory written by hand: config.json, metrics.csv (curve: episode -> ([S] global, [S] local)),
    final_eval.json when `global_` is given, and eval__<scenario>__<episodes>.json files."""
    path = os.path.join(root, name)
    os.makedirs(path)
    with open(os.path.join(path, "config.json"), "w") as f:
        f.write(config_to_json(config))
    curve = curve or {100: (global_ or [0.0] * config.run.seeds, local or [0.0] * config.run.seeds)}
    lines = [HEADER]
    for episode, (g, l) in curve.items():
        lines += [f"{s},{episode},{episode * 25},1.0,{g[s]},{l[s]},0.1,{g[s] - 1},{l[s] - 1},nan,nan,nan"
                  for s in range(config.run.seeds)]
    with open(os.path.join(path, "metrics.csv"), "w") as f:
        f.write("\n".join(lines) + "\n")
    if global_ is not None:
        final = {"scenario": config.scenario_label, "algo": config.algo_label, "episodes": 16, "seeds": config.run.seeds,
                 "wall_time": wall_time, "global_return": stats_of(global_), "local_return": stats_of(local),
                 "residual_threat": stats_of([0.1] * config.run.seeds)}
        with open(os.path.join(path, "final_eval.json"), "w") as f:
            json.dump(final, f)
    for (scenario, episodes), (g, l) in (per_scenario or {}).items():
        result = {"policies": {"learned": {"global_return": stats_of(g), "local_return": stats_of(l)}}}
        with open(os.path.join(path, f"eval__{scenario}__{episodes}.json"), "w") as f:
            json.dump(result, f)
    return path


MALL = train_config(scenario="shopping_mall", algo="de_maddpg", td3=True, per=True, seeds=2)
MADDPG = MALL.replace(algo="maddpg", td3=False, per=False, seeds=3)
MULTI = train_config(scenarios="shopping_mall,street", algo="de_maddpg", uvfa=True, td3=True, per=True, seeds=2)


def write_fixture(root) -> str:
    """A small results tree under `root`: two run directories pooled into one cell, other variants,
    options, a multi-scenario run and an unfinished run."""
    make_run(root, "mall/de_a", MALL, [-4.0, -5.0], [-0.3, -0.5], wall_time=600,
             curve={100: ([-6.0, -7.0], [-1.0, -2.0]), 200: ([-4.0, -5.0], [-0.3, -0.5])})
    make_run(root, "mall/de_b", MALL.replace(seed=1, seeds=1, run_root="elsewhere"), [-4.6], [-0.4],
             wall_time=540, curve={100: ([-8.0], [-3.0]), 200: ([-4.6], [-0.4])})
    make_run(root, "mall/maddpg", MADDPG, [-7.0, -8.0, -7.5], [-1.4, -1.5, -1.2], wall_time=1200)
    make_run(root, "mall/ddpg", MADDPG.replace(algo="ddpg"), [-9.0, -9.5, -10.0], [-0.1, -0.2, -0.3])
    make_run(root, "mall/de_plain", MALL.replace(td3=False, per=False), [-6.0, -6.2], [-0.3, -0.3])
    make_run(root, "mall/de_interval", MALL.replace(td3=False, per=False, schedule="interval"),
             [-5.0, -5.4], [-0.2, -0.4])
    make_run(root, "mall_body/maddpg", MADDPG.replace(occlusion="body", seeds=2), [-3.0, -3.5], [-1.0, -1.1])
    landmarks = MALL.replace(scenario="random_landmarks")
    make_run(root, "landmarks/de", landmarks, [-4.4, -4.5], [-0.15, -0.16])
    make_run(root, "landmarks/maddpg", landmarks.replace(algo="maddpg", td3=False, per=False),
             [-4.45, -7.7], [-1.4, -1.5])
    make_run(root, "multi/de", MULTI, [-3.0, -3.1], [-0.2, -0.3], per_scenario={
        ("shopping_mall", 16): ([-3.8, -3.9], [-0.5, -0.6]), ("street", 16): ([-2.5, -2.6], [-0.1, -0.2]),
        ("street", 8): ([-9.0, -9.0], [-9.0, -9.0])})
    make_run(root, "multi/maupg", MULTI.replace(algo="maddpg", td3=False, per=False), [-5.0, -5.5],
             [-1.0, -1.1], per_scenario={("shopping_mall", 16): ([-6.9, -7.0], [-1.0, -1.1])})
    make_run(root, "unfinished", MADDPG.replace(scenario="street"))
    return str(root)


@pytest.fixture
def runs(tmp_path):
    return write_fixture(tmp_path / "runs")


def report_of(runs, tmp_path, **options) -> dict:
    """write_report on `runs` (rliable's section only where asked: its bootstraps take most of the time)."""
    options = {"rliable": False, **options}
    return write_report(ReportConfig(runs=runs, out=str(tmp_path / "out"), bootstrap_reps=REPS,
                                     bootstrap_seed=BOOT_SEED, **options))


def cell(result: dict, table: str, row: str, column: str) -> dict:
    (table_json,) = [t for t in result["tables"] if t["key"] == table]
    matches = [c for c in table_json["cells"] if c["row"] == row and c["column"] == column]
    assert len(matches) == 1, f"no single cell {row} / {column} in table {table}"
    return matches[0]


def t_interval(values) -> tuple[float, float]:
    values = np.asarray(values)
    return values.mean(), stats.t.ppf(0.975, values.size - 1) * values.std(ddof=1) / np.sqrt(values.size)


def md_row(markdown: str, table: str, row: str) -> list[str]:
    """Cells of `row` in Table `table` of report.md."""
    section = markdown.split(f"### Table {table}:")[1].split("###")[0]
    for line in section.splitlines():
        parts = [p.strip() for p in line.strip().strip("|").split("|")]
        if parts[0] == row:
            return parts[1:]
    raise AssertionError(f"no row {row} in Table {table}")


def test_seeds_of_several_run_directories_are_pooled_into_one_cell(runs, tmp_path):
    result = report_of(runs, tmp_path)
    c = cell(result, "I", "de_maddpg+td3+per", "shopping_mall")
    mean, half = t_interval([-4.0, -5.0, -4.6])
    assert c["values"] == [-4.0, -5.0, -4.6] and c["n"] == 3
    assert c["mean"] == pytest.approx(mean) and c["spread"] == pytest.approx(half)
    assert c["paper"] == {"mean": -4.87, "spread": 0.06}
    local = cell(result, "II", "de_maddpg+td3+per", "shopping_mall")
    assert local["spread"] == pytest.approx(t_interval([-0.3, -0.5, -0.4])[1])
    assert cell(result, "I", "de_maddpg+td3+per", "random_landmarks")["spread"] == pytest.approx(
        t_interval([-4.4, -4.5])[1])


def test_a_pool_of_links_to_run_directories_reports_like_the_runs_themselves(runs, tmp_path):
    pool = tmp_path / "pool"
    pool.mkdir()
    for name in ("de_a", "de_b"):
        (pool / name).symlink_to(os.path.join(runs, "mall", name))
    (pool / "de_a_again").symlink_to(os.path.join(runs, "mall", "de_a"))  # one run linked twice counts once
    (pool / "loop").symlink_to(pool)  # a cycle neither hangs nor duplicates
    result = write_report(ReportConfig(runs=str(pool), out=str(tmp_path / "pool_out"), bootstrap_reps=REPS,
                                       bootstrap_seed=BOOT_SEED, rliable=False))
    c = cell(result, "I", "de_maddpg+td3+per", "shopping_mall")
    assert sorted(c["values"]) == [-5.0, -4.6, -4.0] and c["n"] == 3


def write_baselines(path: str, scenario: str, episodes: int, policies: dict) -> None:
    """An evaluate --baselines file: policy -> ([S] global, [S] local[, [S] residual T, [S] unprotected T0[,
    [S] VIP progress]]) on the same episodes."""
    names = ("global_return", "local_return", "residual_threat", "unprotected_threat", "vip_progress")
    result = {"policies": {name: {m: stats_of(v) for m, v in zip(names, values)} for name, values in policies.items()}}
    with open(os.path.join(path, f"eval__{scenario}__{episodes}__baselines.json"), "w") as f:
        json.dump(result, f)


def test_the_scripted_baselines_are_compared_per_seed_on_the_same_episodes(tmp_path):
    root = tmp_path / "runs"
    a = make_run(root, "de_a", MALL, [-4.0, -5.0], [-0.3, -0.5])
    b = make_run(root, "de_b", MALL.replace(seed=1, seeds=1), [-4.6], [-0.4])
    make_run(root, "de_c", MALL.replace(seed=2, seeds=1), [-9.0], [-9.0])  # never evaluated so
    write_baselines(a, "shopping_mall", 1000, {"learned": ([-4.0, -5.0], [-0.3, -0.5]),
                                               "noop": ([-5.2, -5.2], [-4.0, -4.0]),
                                               "greedy": ([-4.3, -4.3], [-6.0, -6.0])})
    write_baselines(a, "shopping_mall", 10, {"learned": ([9.0, 9.0], [9.0, 9.0]), "noop": ([0.0, 0.0], [0.0, 0.0]),
                                             "greedy": ([0.0, 0.0], [0.0, 0.0])})  # fewer episodes: not read
    write_baselines(b, "shopping_mall", 1000, {"learned": ([-4.6], [-0.4]), "noop": ([-5.0], [-4.5]),
                                               "greedy": ([-4.2], [-5.5])})
    result = write_report(ReportConfig(runs=str(root), out=str(tmp_path / "out"), rliable=False))
    (row,) = result["baselines"]
    assert row["experiment"] == "de_maddpg+td3+per" and row["task"] == "shopping_mall" and row["runs_without"] == 1
    glob_ = row["metrics"]["global_return"]
    assert glob_["learned"]["per_seed"] == [-4.0, -5.0, -4.6]
    gain = np.array([-4.0 + 5.2, -5.0 + 5.2, -4.6 + 5.0])
    mean, half = t_interval(gain)
    assert glob_["learned - noop"]["per_seed"] == pytest.approx(gain.tolist())
    assert glob_["learned - noop"]["mean"] == pytest.approx(mean) and glob_["learned - noop"]["ci95"] == pytest.approx(half)
    assert glob_["learned - greedy"]["per_seed"] == pytest.approx([0.3, -0.7, -0.4])
    local = row["metrics"]["local_return"]["learned - noop"]["per_seed"]
    assert local == pytest.approx([3.7, 3.5, 4.1])
    markdown = open(tmp_path / "out" / "report.md").read()
    section = markdown.split("## Against the scripted baselines")[1].split("\n## ")[0]
    # mean 0.667, half-width 1.24: the interval of learned − noop straddles 0
    assert f"{mean:.2f} ± {half:.2f} (overlaps 0)" in section
    assert "(above)" in section.split("**local return**")[1]  # +3.77 ± 0.76 on the local return
    assert "1 run directories have no baselines file" in section


def test_the_blocked_and_the_unprotected_threat_of_each_policy_are_tabled(tmp_path):
    root = tmp_path / "runs"
    run = make_run(root, "de", MALL, [-4.0, -5.0], [-0.3, -0.5])
    write_baselines(run, "shopping_mall", 1000, {
        "learned": ([-4.0, -5.0], [-0.3, -0.5], [0.050, 0.052], [0.050, 0.053], [0.05, -0.01]),
        "noop": ([-5.2, -5.4], [-4.0, -4.0], [0.046, 0.049], [0.046, 0.049], [0.6, 0.7]),
        "greedy": ([-4.3, -4.3], [-6.0, -6.0], [0.041, 0.044], [0.046, 0.050], [0.5, 0.7])})
    no_threats = make_run(root, "maddpg", MADDPG.replace(seeds=2), [-4.5, -4.8], [-2.0, -1.0])
    write_baselines(no_threats, "shopping_mall", 1000, {"learned": ([-4.5, -4.8], [-2.0, -1.0]),
                                                       "noop": ([-5.2, -5.4], [-4.0, -4.0])})
    result = write_report(ReportConfig(runs=str(root), out=str(tmp_path / "out"), rliable=False))
    rows = {row["experiment"]: row for row in result["baselines"]}
    assert "threat" not in rows["maddpg"]  # files written before the threats were evaluated
    threat = rows["de_maddpg+td3+per"]["threat"]
    assert threat["learned"]["blocked"]["per_seed"] == pytest.approx([0.0, 0.001])
    assert threat["greedy"]["blocked"]["per_seed"] == pytest.approx([0.005, 0.006])
    assert threat["noop"]["blocked"]["per_seed"] == pytest.approx([0.0, 0.0])
    assert threat["learned"]["unprotected"]["mean"] == pytest.approx(0.0515)
    assert threat["learned - noop T0"]["per_seed"] == pytest.approx([0.004, 0.004])
    section = open(tmp_path / "out" / "report.md").read().split("**threat per step**")[1].split("\n## ")[0]
    assert "| de_maddpg+td3+per | shopping_mall | 2 |" in section and "| maddpg |" not in section
    assert "(above)" in section  # +0.004 in both seeds: walkers nearer than when nobody moves
    assert threat["learned"]["vip_progress"]["mean"] == pytest.approx(0.02) and "VIP progress" in section
    assert "vip_progress" in threat["noop"] and threat["greedy"]["vip_progress"]["per_seed"] == [0.5, 0.7]


def test_two_experiments_are_paired_per_seed_only_where_they_played_the_same_episodes(tmp_path):
    root = tmp_path / "runs"
    de_a = make_run(root, "de_a", MALL, [-4.0, -5.0], [-0.3, -0.5])
    de_b = make_run(root, "de_b", MALL.replace(seed=2, seeds=1), [-4.6], [-0.4])
    maddpg_a = make_run(root, "maddpg_a", MADDPG.replace(seeds=2), [-4.5, -4.8], [-2.0, -1.0])
    maddpg_b = make_run(root, "maddpg_b", MADDPG.replace(seed=2, seeds=1), [-5.5], [-3.0])
    maddpg_c = make_run(root, "maddpg_c", MADDPG.replace(seed=1, seeds=1), [-5.1], [-3.0])
    other_task = make_run(root, "landmarks", MALL.replace(scenario="random_landmarks"), [-2.0, -2.0], [0.0, 0.0])
    write_baselines(de_a, "shopping_mall", 1000, {"learned": ([-4.0, -5.0], [-0.3, -0.5]), "noop": ([-5.2, -5.4], [-4.0, -4.0])})
    write_baselines(de_b, "shopping_mall", 1000, {"learned": ([-4.6], [-0.4]), "noop": ([-5.0], [-4.0])})
    write_baselines(maddpg_a, "shopping_mall", 1000, {"learned": ([-4.5, -4.8], [-2.0, -1.0]), "noop": ([-5.2, -5.4], [-4.0, -4.0])})
    # the same seed key as de_b, but another noop return: other evaluation episodes, not paired
    write_baselines(maddpg_b, "shopping_mall", 1000, {"learned": ([-5.5], [-3.0]), "noop": ([-4.9], [-4.0])})
    # noop's return equals de_a's first seed's, but the key (seed 1 of 1) is another seed's
    write_baselines(maddpg_c, "shopping_mall", 1000, {"learned": ([-5.1], [-3.0]), "noop": ([-5.2], [-4.0])})
    write_baselines(other_task, "random_landmarks", 1000, {"learned": ([-2.0, -2.0], [0.0, 0.0]), "noop": ([-5.2, -5.4], [0.0, 0.0])})
    result = write_report(ReportConfig(runs=str(root), out=str(tmp_path / "out"), rliable=False))
    (row,) = result["paired"]
    assert (row["x"], row["y"], row["task"]) == ("de_maddpg+td3+per", "maddpg", "shopping_mall")
    assert row["seeds"] == [[0, 0], [0, 1]]
    glob_, local = row["metrics"]["global_return"], row["metrics"]["local_return"]
    assert glob_["per_seed"] == pytest.approx([0.5, -0.2])
    assert local["per_seed"] == pytest.approx([1.7, 0.5])
    mean, half = t_interval([1.7, 0.5])  # 1.10 ± 7.62: t with 1 degree of freedom is 12.7
    assert local["mean"] == pytest.approx(mean) and local["ci95"] == pytest.approx(half)
    section = open(tmp_path / "out" / "report.md").read().split("## Between experiments")[1].split("\n## ")[0]
    assert "| de_maddpg+td3+per | maddpg | shopping_mall | 2 |" in section
    assert f"{mean:.2f} ± {half:.2f} (overlaps 0)" in section


def test_an_own_envs_kwargs_and_reward_reading_name_its_task_and_runs_on_two_tasks_are_never_paired(tmp_path):
    root = tmp_path / "runs"
    continuous = train_config(env="jaxmarl:MPE_simple_spread_v3", env_kwargs={"action_type": "Continuous"},
                              env_reward="spread", episode_steps=25, algo="maddpg", seeds=2)
    discrete = continuous.replace(env_kwargs={})
    noop = ([-48.0, -47.0], [-0.5, -0.4])  # standing still plays alike with either action kind
    for name, config, learned in (("c_maddpg", continuous, [-21.0, -20.0]), ("c_ddpg", continuous.replace(algo="ddpg"), [-26.0, -24.0]),
                                  ("d_maddpg", discrete, [-30.0, -31.0])):
        path = make_run(root, name, config, learned, [-2.0, -2.0])
        write_baselines(path, "MPE_simple_spread_v3", 1000, {"learned": (learned, [-2.0, -2.0]), "noop": noop})
    result = write_report(ReportConfig(runs=str(root), out=str(tmp_path / "out"), rliable=False))
    (row,) = result["paired"]
    assert (row["x"], row["y"]) == ("maddpg", "ddpg")
    assert row["task"] == "MPE_simple_spread_v3 [action_type=Continuous, env_reward=spread]"
    assert row["metrics"]["global_return"]["per_seed"] == pytest.approx([5.0, 4.0])
    assert {r["task"] for r in result["baselines"]} == {"MPE_simple_spread_v3 [action_type=Continuous, env_reward=spread]",
                                                         "MPE_simple_spread_v3 [env_reward=spread]"}


def test_a_2_seed_and_a_4_seed_run_pair_on_their_shared_seeds_where_both_baselines_agree(tmp_path):
    """split(key(seed), n)[i] does not depend on n (partitionable Threefry): seeds 0-1 of a 4-seed run play a
    2-seed run's episodes. noop and greedy scoring alike is the check; greedy differing on equal noop is not paired."""
    import jax
    assert jax.random.key_data(jax.random.split(jax.random.key(0), 2))[1].tolist() == \
        jax.random.key_data(jax.random.split(jax.random.key(0), 4))[1].tolist()
    root = tmp_path / "runs"
    de = make_run(root, "de", MALL, [-4.0, -5.0], [-0.3, -0.5])
    maddpg = make_run(root, "maddpg", MADDPG.replace(seeds=4), [-4.5, -4.8, -4.0, -4.1], [-2.0, -1.0, -1.0, -1.0])
    write_baselines(de, "shopping_mall", 1000, {"learned": ([-4.0, -5.0], [-0.3, -0.5]),
                                                "noop": ([-5.2, -5.4], [-4.0, -4.0]), "greedy": ([-4.3, -4.1], [-6.0, -6.0])})
    write_baselines(maddpg, "shopping_mall", 1000, {"learned": ([-4.5, -4.8, -4.0, -4.1], [-2.0, -1.0, -1.0, -1.0]),
                                                    "noop": ([-5.2, -5.4, -5.0, -5.1], [-4.0] * 4),
                                                    "greedy": ([-4.3, -4.1, -4.0, -4.2], [-6.0] * 4)})
    (row,) = write_report(ReportConfig(runs=str(root), out=str(tmp_path / "out"), rliable=False))["paired"]
    assert row["seeds"] == [[0, 0], [0, 1]]
    assert row["metrics"]["global_return"]["per_seed"] == pytest.approx([0.5, -0.2])
    write_baselines(maddpg, "shopping_mall", 1000, {"learned": ([-4.5, -4.8, -4.0, -4.1], [-2.0, -1.0, -1.0, -1.0]),
                                                    "noop": ([-5.2, -5.4, -5.0, -5.1], [-4.0] * 4),
                                                    "greedy": ([-4.3, -4.6, -4.0, -4.2], [-6.0] * 4)})
    (row,) = write_report(ReportConfig(runs=str(root), out=str(tmp_path / "again"), rliable=False))["paired"]
    assert row["seeds"] == [[0, 0]]  # seed 1's greedy scored otherwise: other episodes


def test_two_multi_scenario_experiments_are_paired_on_each_scenario_they_were_both_evaluated_on(tmp_path):
    root = tmp_path / "runs"
    maupg = MULTI.replace(algo="maddpg", td3=False, per=False)
    de = make_run(root, "multi/de", MULTI, [-3.0, -3.1], [-0.2, -0.3])
    ma = make_run(root, "multi/maupg", maupg, [-5.0, -5.5], [-1.0, -1.1])
    single = make_run(root, "mall/maddpg", MADDPG.replace(seeds=2), [-4.5, -4.8], [-2.0, -1.0])
    noop_mall, noop_street = ([-5.2, -5.4], [-4.0, -4.0]), ([-3.3, -3.6], [-2.0, -2.0])
    write_baselines(de, "shopping_mall", 1000, {"learned": ([-4.0, -5.0], [-0.3, -0.5]), "noop": noop_mall})
    write_baselines(de, "street", 1000, {"learned": ([-2.5, -2.6], [-0.1, -0.2]), "noop": noop_street})
    write_baselines(ma, "shopping_mall", 1000, {"learned": ([-4.5, -4.6], [-1.0, -1.5]), "noop": noop_mall})
    write_baselines(ma, "street", 1000, {"learned": ([-3.0, -2.4], [-0.6, -0.4]), "noop": noop_street})
    # the single-scenario MADDPG played the same mall episodes, but trained on another task: not paired with either
    write_baselines(single, "shopping_mall", 1000, {"learned": ([-4.5, -4.8], [-2.0, -1.0]), "noop": noop_mall})
    result = write_report(ReportConfig(runs=str(root), out=str(tmp_path / "out"), rliable=False))
    rows = {row["task"]: row for row in result["paired"]}
    assert sorted(rows) == ["shopping_mall", "street"]
    assert {(row["x"], row["y"]) for row in rows.values()} == {("de_maddpg+uvfa+td3+per", "maddpg+uvfa")}
    assert rows["shopping_mall"]["metrics"]["global_return"]["per_seed"] == pytest.approx([0.5, -0.4])
    assert rows["street"]["metrics"]["global_return"]["per_seed"] == pytest.approx([0.5, -0.2])
    assert rows["street"]["metrics"]["local_return"]["per_seed"] == pytest.approx([0.5, 0.2])
    section = open(tmp_path / "out" / "report.md").read().split("## Between experiments")[1].split("\n## ")[0]
    assert "| de_maddpg+uvfa+td3+per | maddpg+uvfa | street | 2 |" in section


def write_agent_baselines(path: str, scenario: str, policies: dict) -> None:
    """An own env's evaluate --baselines file: policy -> {agent: [S] returns}; global is agent_0's, local the sum."""
    result = {"agents": ["adversary_0", "agent_0"], "policies": {}}
    for name, returns in policies.items():
        entry = {"global_return": stats_of(returns["agent_0"]),
                 "local_return": stats_of(list(np.sum([returns[a] for a in result["agents"]], axis=0)))}
        entry.update({f"local_return__{a}": stats_of(returns[a]) for a in result["agents"]})
        result["policies"][name] = entry
    with open(os.path.join(path, f"eval__{scenario}__1000__baselines.json"), "w") as f:
        json.dump(result, f)


def test_each_agents_return_and_random_actions_are_tabled_and_paired_per_seed(tmp_path):
    """A mixed game: each side against noop and random on the same episodes, and X − Y per side; the VIP
    scenes' files have no random policy and no per-agent returns, so neither reaches their rows."""
    root = tmp_path / "runs"
    adversary = train_config(env="jaxmarl:MPE_simple_adversary_v3", env_kwargs={"action_type": "Continuous"},
                             team=("agent",), episode_steps=25, algo="maddpg", seeds=3)
    noop = {"adversary_0": [-26.0, -25.0, -24.0], "agent_0": [6.0, 7.0, 5.0]}
    random = {"adversary_0": [-27.0, -26.0, -25.5], "agent_0": [6.5, 7.5, 5.5]}
    sides = {"maddpg": {"adversary_0": [-17.0, -16.0, -15.0], "agent_0": [6.0, 6.0, 6.0]},
             "ddpg": {"adversary_0": [-15.0, -14.0, -16.0], "agent_0": [1.0, -2.0, 3.0]}}
    for algo, learned in sides.items():
        path = make_run(root, algo, adversary.replace(algo=algo), learned["agent_0"], [-9.0] * 3)
        write_agent_baselines(path, "MPE_simple_adversary_v3", {"learned": learned, "noop": noop, "random": random})
    mall = make_run(root, "mall", MALL, [-4.0, -5.0], [-0.3, -0.5])
    write_baselines(mall, "shopping_mall", 1000, {"learned": ([-4.0, -5.0], [-0.3, -0.5]), "noop": ([-5.2, -5.4], [-4.0, -4.0])})
    result = write_report(ReportConfig(runs=str(root), out=str(tmp_path / "out"), rliable=False))
    rows = {(r["experiment"], r["agent"]): r["returns"] for r in result["agents"]}
    assert sorted(rows) == [("ddpg", "adversary_0"), ("ddpg", "agent_0"), ("maddpg", "adversary_0"), ("maddpg", "agent_0")]
    assert rows[("maddpg", "adversary_0")]["learned - noop"]["per_seed"] == pytest.approx([9.0, 9.0, 9.0])
    assert rows[("maddpg", "adversary_0")]["learned - random"]["per_seed"] == pytest.approx([10.0, 10.0, 10.5])
    mean, half = t_interval([1.0 - 6.0, -2.0 - 7.0, 3.0 - 5.0])
    good = rows[("ddpg", "agent_0")]["learned - noop"]
    assert good["mean"] == pytest.approx(mean) and good["ci95"] == pytest.approx(half)
    (between,) = [r for r in result["paired"] if r["task"] != "shopping_mall"]
    assert (between["x"], between["y"]) == ("maddpg", "ddpg")
    assert between["agents"]["adversary_0"]["per_seed"] == pytest.approx([-2.0, -2.0, 1.0])
    assert between["agents"]["agent_0"]["per_seed"] == pytest.approx([5.0, 8.0, 3.0])
    (mall_row,) = [r for r in result["baselines"] if r["task"] == "shopping_mall"]
    assert "random" not in mall_row["metrics"]["global_return"]
    (own_row,) = [r for r in result["baselines"] if r["experiment"] == "ddpg"]
    assert own_row["metrics"]["global_return"]["learned - random"]["per_seed"] == pytest.approx([-5.5, -9.5, -2.5])
    markdown = open(tmp_path / "out" / "report.md").read()
    section = markdown.split("## Each agent's return")[1].split("\n## ")[0]
    assert f"| ddpg | {between['task']} | agent_0 | 3 |" in section
    assert f"{mean:.2f} ± {half:.2f} (overlaps 0)" in section  # −5.33 ± 8.72: DDPG's good agents, level with noop
    assert "| maddpg | ddpg |" in section.split("**X − Y per agent**")[1]
    baselines = markdown.split("## Against the scripted baselines")[1].split("\n## ")[0]
    assert "| learned − noop | learned − random |" in baselines

def test_the_papers_claim_sets_each_de_maddpg_experiment_against_plain_maddpg_by_its_own_measure(tmp_path):
    """(DE − MADDPG) / |DE| on the paired seeds' means, beside the paper's Table I / III values and measure;
    MADDPG with an option (α 0.9) and DDPG are not the reference; the multi-scenario run is paired per scenario."""
    root = tmp_path / "runs"
    de = make_run(root, "de", MALL, [-4.0, -5.0], [-0.3, -0.5])
    maddpg = make_run(root, "maddpg", MADDPG.replace(seeds=2), [-4.5, -4.8], [-2.0, -1.0])
    alpha = make_run(root, "alpha", MADDPG.replace(seeds=2, alpha=0.9), [-1.0, -1.0], [-5.0, -5.0])
    ddpg = make_run(root, "ddpg", MADDPG.replace(seeds=2, algo="ddpg"), [-9.0, -9.0], [-5.0, -5.0])
    noop = ([-5.2, -5.4], [-4.0, -4.0])
    write_baselines(de, "shopping_mall", 1000, {"learned": ([-4.0, -5.0], [-0.3, -0.5]), "noop": noop})
    write_baselines(maddpg, "shopping_mall", 1000, {"learned": ([-4.5, -4.8], [-2.0, -1.0]), "noop": noop})
    write_baselines(alpha, "shopping_mall", 1000, {"learned": ([-1.0, -1.0], [-5.0, -5.0]), "noop": noop})
    write_baselines(ddpg, "shopping_mall", 1000, {"learned": ([-9.0, -9.0], [-5.0, -5.0]), "noop": noop})
    multi_de = make_run(root, "multi/de", MULTI, [-3.0, -3.1], [-0.2, -0.3])
    multi_ma = make_run(root, "multi/maupg", MULTI.replace(algo="maddpg", td3=False, per=False), [-5.0, -5.5], [-1.0, -1.1])
    write_baselines(multi_de, "shopping_mall", 1000, {"learned": ([-4.0, -4.4], [-0.3, -0.5]), "noop": noop})
    write_baselines(multi_ma, "shopping_mall", 1000, {"learned": ([-4.5, -4.6], [-1.0, -1.5]), "noop": noop})
    result = write_report(ReportConfig(runs=str(root), out=str(tmp_path / "out"), rliable=False))
    single, multi = result["claim"]
    assert (single["task"], single["x"], single["y"]) == ("shopping_mall", "de_maddpg+td3+per", "maddpg")
    assert single["seeds"] == [[0, 0], [0, 1]] and single["higher_in"] == 1
    assert single["difference"]["per_seed"] == pytest.approx([0.5, -0.2])
    assert (single["de_maddpg"], single["maddpg"]) == pytest.approx((-4.5, -4.65))
    assert single["margin"] == pytest.approx(0.15 / 4.5)
    assert single["paper"] == pytest.approx({"de_maddpg": -4.87, "maddpg": -7.59, "margin": (7.59 - 4.87) / 4.87})
    assert (multi["task"], multi["x"], multi["y"]) == ("shopping_mall", "de_maddpg+uvfa+td3+per", "maddpg+uvfa")
    assert multi["difference"]["per_seed"] == pytest.approx([0.5, 0.2]) and multi["higher_in"] == 2
    assert multi["margin"] == pytest.approx((-4.2 + 4.55) / 4.2)
    assert multi["paper"]["margin"] == pytest.approx((6.97 - 3.85) / 3.85)
    section = open(tmp_path / "out" / "report.md").read().split("## The paper's claim")[1].split("\n## ")[0]
    mean, half = t_interval([0.5, -0.2])
    assert (f"| shopping_mall | de_maddpg+td3+per | 2 | -4.50 | -4.65 | {mean:.2f} ± {half:.2f} (overlaps 0) | 1 of 2 "
            "| +3 % | -4.87 / -7.59 | +56 % |") in section
    assert "| +8 % | -3.85 / -6.97 | +81 % |" in section


def test_best_of_each_column_is_bold_beside_the_paper_value(runs, tmp_path):
    result = report_of(runs, tmp_path)
    with open(os.path.join(result["out"], "report.md")) as f:
        markdown = f.read()
    columns = next(t for t in result["tables"] if t["key"] == "I")["columns"]
    mall = columns.index("shopping_mall")
    mean, half = t_interval([-4.0, -5.0, -4.6])
    # Table I: DE-MADDPG (TD3+PER) has the highest global return in the mall.
    assert md_row(markdown, "I", "de_maddpg+td3+per")[mall] == f"**{mean:.2f} ± {half:.2f}** <sub>n=3</sub> (-4.87 ± 0.06)"
    mean, half = t_interval([-7.0, -8.0, -7.5])
    assert md_row(markdown, "I", "maddpg")[mall] == f"{mean:.2f} ± {half:.2f} <sub>n=3</sub> (-7.59 ± 0.13)"
    bold = [c["row"] for c in next(t for t in result["tables"] if t["key"] == "I")["cells"]
            if c["column"] == "shopping_mall" and c["best"]]
    assert bold == ["de_maddpg+td3+per"]
    # Table II: DDPG keeps the band best; the paper's Table II value stands beside it.
    mean, half = t_interval([-0.1, -0.2, -0.3])
    assert md_row(markdown, "II", "ddpg")[mall] == f"**{mean:.2f} ± {half:.2f}** <sub>n=3</sub> (-0.92 ± 0.05)"
    # Bodyguard-disc occlusion is another task: its own column, with no paper value.
    body = cell(result, "I", "maddpg", "shopping_mall [occlusion=body]")
    assert body["paper"] is None and body["best"]


def test_options_that_split_a_cell_name_the_rows(runs, tmp_path):
    result = report_of(runs, tmp_path)
    plain = cell(result, "I", "de_maddpg", "shopping_mall")
    interval = cell(result, "I", "de_maddpg [schedule=interval]", "shopping_mall")
    assert plain["values"] == [-6.0, -6.2] and plain["paper"] == {"mean": -6.27, "spread": 0.07}
    assert interval["values"] == [-5.0, -5.4] and interval["paper"] is None
    # The seed, number of seeds and run_root do not split: de_a and de_b are one experiment.
    assert {g["label"] for g in result["groups"]} >= {"de_maddpg+td3+per", "maddpg", "ddpg"}
    assert len(next(g for g in result["groups"] if g["label"] == "de_maddpg+td3+per"
                    and g["task"] == "shopping_mall")["runs"]) == 2


def test_an_option_every_run_shares_is_named_and_keeps_the_papers_value_away(tmp_path):
    """A pool of `protect` runs alone: their non-default options are named although no run differs in them,
    so the row is not taken for the paper's configuration, and the paper's value stays off it; a budget
    field shared off its default (here 2 000 episodes) is not named."""
    root = tmp_path / "runs"
    protect = MALL.replace(global_n_step=5, clip_local_targets=True, episodes=2000)
    make_run(root, "protect", protect, [-4.0, -5.0], [-0.3, -0.5])
    make_run(root, "heads", protect.replace(global_heads="threat"), [-4.2, -4.4], [-0.3, -0.5])
    result = report_of(str(root), tmp_path)
    (table,) = [t for t in result["tables"] if t["key"] == "I"]
    assert sorted(table["rows"]) == ["de_maddpg+td3+per [clip_local_targets=True, global_heads=threat, global_n_step=5]",
                                     "de_maddpg+td3+per [clip_local_targets=True, global_n_step=5]"]
    assert all(c["paper"] is None for c in table["cells"])
    plain = report_of(str(root / "protect"), tmp_path / "plain")  # one group: still named
    assert [t for t in plain["tables"] if t["key"] == "I"][0]["rows"] == [
        "de_maddpg+td3+per [clip_local_targets=True, global_n_step=5]"]


def test_a_protocol_every_experiment_shares_is_stated_once_and_unread_schedule_fields_never_split(tmp_path):
    """MPE's protocol (lr 0.01, batch 1 024, one phase per 100 steps) on every run: stated once above the tables,
    not on each label; the update counts of the other algorithm's schedule (a baseline's `global_updates`)
    are not read, so two MADDPG runs differing only in one pool; the paper's value stays off the rows, whose
    configuration is not the paper's; an option that tells two rows apart is still named."""
    root = tmp_path / "runs"
    protocol = dict(actor_lr=0.01, critic_lr=0.01, batch_size=1024, train_every=100)
    de = MALL.replace(**protocol, global_updates=2, local_updates=1, baseline_updates=1)
    maddpg = MADDPG.replace(**protocol, baseline_updates=1, seeds=2)
    make_run(root, "de", de, [-4.0, -5.0], [-0.3, -0.5])
    make_run(root, "de_n5", de.replace(global_n_step=5), [-3.0, -3.5], [-0.3, -0.5])
    make_run(root, "maddpg_a", maddpg, [-7.0, -8.0], [-1.4, -1.5])
    make_run(root, "maddpg_b", maddpg.replace(seed=2, global_updates=8), [-7.5, -7.7], [-1.3, -1.2])
    result = report_of(str(root), tmp_path)
    assert result["shared_protocol"] == {"actor_lr": "0.01", "baseline_updates": "1", "batch_size": "1024",
                                         "critic_lr": "0.01", "global_updates": "2", "local_updates": "1",
                                         "train_every": "100"}
    (table,) = [t for t in result["tables"] if t["key"] == "I"]
    assert sorted(table["rows"]) == ["de_maddpg+td3+per", "de_maddpg+td3+per [global_n_step=5]", "maddpg"]
    assert all(c["paper"] is None for c in table["cells"])
    assert cell(result, "I", "maddpg", "shopping_mall")["values"] == [-7.0, -8.0, -7.5, -7.7]
    markdown = open(os.path.join(result["out"], "report.md")).read()
    assert ("Every experiment here sets, off the library's defaults, `actor_lr=0.01`, `baseline_updates=1`, "
            "`batch_size=1024`, `critic_lr=0.01`, `global_updates=2`, `local_updates=1`, `train_every=100`") in markdown
    # A protocol field that differs between experiments stays on their labels.
    make_run(root, "maddpg_lr", maddpg.replace(actor_lr=0.003), [-9.0, -9.5], [-1.0, -1.1])
    result = report_of(str(root), tmp_path / "lr")
    assert "actor_lr" not in result["shared_protocol"]
    assert sorted(t for t in next(t for t in result["tables"] if t["key"] == "I")["rows"] if "maddpg [" in t) == [
        "maddpg [actor_lr=0.003]", "maddpg [actor_lr=0.01]"]


def test_multi_scenario_tables_read_each_scenarios_evaluation(runs, tmp_path):
    result = report_of(runs, tmp_path)
    street = cell(result, "III", "de_maddpg+uvfa+td3+per", "street")
    assert street["values"] == [-2.5, -2.6]  # the 16-episode file, not the 8-episode one
    assert street["paper"] == {"mean": -2.54, "spread": 0.08}
    assert cell(result, "IV", "maddpg+uvfa", "shopping_mall")["values"] == [-1.0, -1.1]
    table = next(t for t in result["tables"] if t["key"] == "III")
    assert not any(c["row"] == "maddpg+uvfa" and c["column"] == "street" for c in table["cells"])
    assert "has no evaluation on street" in table["notes"][0]
    # Multi-scenario runs stay out of the single-scenario tables.
    assert not any("uvfa" in c["row"] for c in next(t for t in result["tables"] if t["key"] == "I")["cells"])


def test_training_time_table_in_minutes_lowest_bold(runs, tmp_path):
    result = report_of(runs, tmp_path)
    de = cell(result, "V", "de_maddpg+td3+per", "shopping_mall")
    assert de["values"] == [10.0, 9.0] and de["mean"] == pytest.approx(9.5)
    assert de["spread"] == pytest.approx(np.std([10.0, 9.0], ddof=1))
    assert de["paper"] == {"mean": 168.25, "spread": 7.22}
    assert cell(result, "V", "maddpg", "shopping_mall")["values"] == [20.0]
    assert cell(result, "V", "ddpg", "shopping_mall")["best"]  # 1 minute


@pytest.mark.slow  # imports rliable and bootstraps
def test_iqm_and_probability_of_improvement_equal_rliable_called_directly(runs, tmp_path):
    from rliable import library, metrics

    result = report_of(runs, tmp_path, rliable=True)
    section = result["rliable"]
    values = np.array([-4.0, -5.0, -4.6])
    np.random.seed(BOOT_SEED)  # rliable resamples with NumPy's global RNG
    point, interval = library.get_interval_estimates(
        {"x": values[:, None]}, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=REPS)
    (entry,) = [e for e in section["iqm"] if e["table"] == "I" and e["row"] == "de_maddpg+td3+per"
                and e["column"] == "shopping_mall"]
    assert entry["iqm"] == pytest.approx(point["x"][0])
    assert (entry["low"], entry["high"]) == pytest.approx(tuple(interval["x"][:, 0]))
    # 3 seeds, 25% trimmed from each end: scipy keeps all three, so the IQM is the mean.
    assert entry["iqm"] == pytest.approx(values.mean())
    # Random Landmarks: x = (-4.4, -4.5) beats y = (-4.45, -7.7) in 3 of the 4 pairs.
    (poi,) = [e for e in section["improvement"] if e["table"] == "I" and e["column"] == "random_landmarks"]
    assert (poi["x"], poi["y"], poi["probability"]) == ("de_maddpg+td3+per", "maddpg", pytest.approx(0.75))
    x, y = np.array([-4.4, -4.5])[:, None], np.array([-4.45, -7.7])[:, None]
    np.random.seed(BOOT_SEED)
    _, direct = library.get_interval_estimates(
        {"p": (x, y)}, lambda a, b: np.array([metrics.probability_of_improvement(a, b)]), reps=REPS)
    assert (poi["low"], poi["high"]) == pytest.approx(tuple(direct["p"][:, 0]))
    multi = [e for e in section["improvement"] if e["table"] == "III"]
    assert [(e["x"], e["y"], e["column"]) for e in multi] == [("de_maddpg+uvfa+td3+per", "maddpg+uvfa", "shopping_mall")]
    assert multi[0]["probability"] == 1.0
    # Reproducible: the same report twice gives the same intervals.
    assert report_of(runs, tmp_path, rliable=True)["rliable"] == section


@pytest.mark.slow  # imports rliable and bootstraps
def test_every_variation_of_x_is_compared_with_the_plain_y_when_y_has_no_row_of_its_options(tmp_path):
    root = tmp_path / "runs"
    make_run(root, "de", MALL, [-4.0, -5.0], [-0.3, -0.5])
    make_run(root, "de_n5", MALL.replace(global_n_step=5), [-3.0, -3.5], [-0.3, -0.5])
    make_run(root, "maddpg", MADDPG, [-4.5, -3.2, -6.0], [-1.4, -1.5, -1.2])
    section = report_of(str(root), tmp_path, rliable=True)["rliable"]
    found = {(e["x"], e["y"]): e["probability"] for e in section["improvement"] if e["table"] == "I"}
    # P(X > Y) counted by hand over the 2 x 3 seed pairs: (-4, -5) against (-4.5, -3.2, -6) wins 3 of 6;
    # (-3, -3.5) wins all but -3.5 < -3.2: 5 of 6.
    assert found == {("de_maddpg+td3+per", "maddpg"): pytest.approx(3 / 6),
                     ("de_maddpg+td3+per [global_n_step=5]", "maddpg"): pytest.approx(5 / 6)}


def test_iqm_is_the_mean_of_the_middle_half():
    from demaddpg.stats import iqm_interval

    value, low, high = iqm_interval(np.array([7.0, 1.0, 100.0, 3.0, 2.0, 6.0, 5.0, 4.0]), REPS, BOOT_SEED)
    assert value == pytest.approx(np.mean([3.0, 4.0, 5.0, 6.0]))
    assert 1.0 <= low <= value <= high <= 100.0


def test_learning_curves_pool_seeds_on_shared_points(runs):
    groups = group_runs([load_run(os.path.join(runs, "mall", name)) for name in ("de_a", "de_b")])
    (group,) = groups
    curves = group_curves(group)
    assert curves.episodes.tolist() == [100, 200]
    assert curves.values["global_return"].tolist() == [[-6.0, -4.0], [-7.0, -5.0], [-8.0, -4.6]]
    mean, half = mean_and_band(curves.values["global_return"])
    for i, column in enumerate(([-6.0, -7.0, -8.0], [-4.0, -5.0, -4.6])):
        assert (mean[i], half[i]) == pytest.approx(t_interval(column))
    train = group_curves(group, "train")  # the training returns: written as eval - 1 above
    assert train.values["local_return"].tolist() == [[-2.0, -1.3], [-3.0, -1.5], [-4.0, -1.4]]


def test_figures_and_latex_are_written(runs, tmp_path):
    result = report_of(runs, tmp_path, format="md,tex")
    out = result["out"]
    for name in ("curves__shopping_mall", "stability__shopping_mall", "curves__shopping_mall_street",
                 "curves__shopping_mall_occlusion_body"):
        for ext in ("png", "svg"):
            assert os.path.getsize(os.path.join(out, f"{name}.{ext}")) > 0
    assert not os.path.exists(os.path.join(out, "stability__shopping_mall_street.png"))  # single-scenario only
    with open(os.path.join(out, "report.md")) as f:
        markdown = f.read()
    assert "![shopping_mall](curves__shopping_mall.png)" in markdown
    assert "unfinished (no final_eval.json" in markdown and "unfinished" in markdown.split("## Runs")[1]
    with open(os.path.join(out, "tables.tex")) as f:
        tex = f.read()
    mean, half = t_interval([-4.0, -5.0, -4.6])
    assert f"{{\\boldmath ${mean:.2f} \\pm {half:.2f}$}} {{\\scriptsize ($-4.87 \\pm 0.06$)}}" in tex
    mean, half = t_interval([-7.0, -8.0, -7.5])
    assert f"& ${mean:.2f} \\pm {half:.2f}$ {{\\scriptsize ($-7.59 \\pm 0.13$)}}" in tex  # not the best: not bold
    assert "±" not in tex
    assert "de\\_maddpg+td3+per" in tex and tex.count("\\begin{tabular}") == 5


def test_rows_can_be_scenarios_as_printed_in_the_paper(runs, tmp_path):
    result = report_of(runs, tmp_path, rows="scenarios")
    with open(os.path.join(result["out"], "report.md")) as f:
        markdown = f.read()
    section = markdown.split("### Table I:")[1]
    assert "| scenario | de_maddpg+td3+per |" in section
    assert md_row(markdown, "I", "random_landmarks")[0].startswith("**-4.45 ± 0.64**")
    assert result["rliable"] is None and "rliable" not in markdown.split("## Runs")[0].split("## Stability")[1]


def test_paper_tables_can_be_given_as_a_file(runs, tmp_path):
    path = tmp_path / "paper.csv"
    path.write_text("table,metric,scenario,algorithm,mean,spread,spread_kind\n"
                    "I,global_return,shopping_mall,maddpg,-1.5,0.25,ci95_over_seeds\n")
    result = report_of(runs, tmp_path, paper_tables=str(path))
    assert cell(result, "I", "maddpg", "shopping_mall")["paper"] == {"mean": -1.5, "spread": 0.25}
    assert cell(result, "I", "de_maddpg+td3+per", "shopping_mall")["paper"] is None


def test_bad_input_gives_clear_errors(runs, tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="is not a directory"):
        write_report(ReportConfig(runs=str(tmp_path / "nowhere")))
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no run directories under"):
        write_report(ReportConfig(runs=str(tmp_path / "empty")))
    only = tmp_path / "only_unfinished"
    make_run(only, "run", MADDPG)
    with pytest.raises(ValueError, match="none of the 1 run directories .* is finished"):
        write_report(ReportConfig(runs=str(only), rliable=False))
    with pytest.raises(ValueError, match="valid formats: md, tex"):
        write_report(ReportConfig(runs=runs, format="md,html"))
    with pytest.raises(ValueError, match="X:Y pairs"):
        write_report(ReportConfig(runs=runs, improvement="de_maddpg>maddpg"))
    with pytest.raises(ValueError, match="does not exist"):
        write_report(ReportConfig(runs=runs, paper_tables=str(tmp_path / "missing.csv")))
    with pytest.raises(SystemExit, match="no run directories under"):
        main(["report", str(tmp_path / "empty")])
    monkeypatch.setitem(sys.modules, "rliable", None)  # as if not installed
    with pytest.raises(ValueError, match=r"pip install 'demaddpg\[report\]'"):
        write_report(ReportConfig(runs=runs))


def test_a_run_of_an_unknown_config_is_skipped_with_a_note(runs, tmp_path):
    path = make_run(runs, "old", MADDPG, [-1.0, -1.0, -1.0], [0.0, 0.0, 0.0])
    with open(os.path.join(path, "config.json")) as f:
        raw = json.load(f)
    raw["retired_option"] = 1
    with open(os.path.join(path, "config.json"), "w") as f:
        json.dump(raw, f)
    result = report_of(runs, tmp_path)
    assert any(n.startswith(f"skipped {path}") and "retired_option" in n for n in result["notes"])


# ---------------------------------------------------------------------------------------------
# What the library really writes

TINY = train_config(
    algo="de_maddpg", td3=True, per=True, scenario="shopping_mall", seeds=2, episodes=8, num_envs=2, batch_size=32,
    hidden=(16,), eval_every=4, eval_episodes=4, final_eval_episodes=4, learning_starts=50, buffer_size=150,
    progress=False,
)
"""tests/test_train.py's tiny config (the same program: its compilation is cached across the session)."""


@pytest.mark.usefixtures("fast_compile")
def test_report_reads_a_real_run_directory(tmp_path, capsys):
    from demaddpg.training.loop import train_run

    path = train_run(TINY.replace(run_root=str(tmp_path / "runs")))
    main(["report", str(tmp_path / "runs"), "--out", str(tmp_path / "out"), "--format", "md,tex",
          "--bootstrap-reps", "200"])
    assert "report.md" in capsys.readouterr().out
    with open(tmp_path / "out" / "report.json") as f:
        result = json.load(f)
    with open(os.path.join(path, "final_eval.json")) as f:
        final = json.load(f)
    (label,) = [t for t in result["tables"] if t["key"] == "I"][0]["rows"]
    assert label == "de_maddpg+td3+per [batch_size=32, buffer_size=150, hidden=(16), num_envs=2]"  # TINY's options
    c = cell(result, "I", label, "shopping_mall")
    assert c["values"] == pytest.approx(final["global_return"]["per_seed"])
    assert c["spread"] == pytest.approx(final["global_return"]["ci95"])
    assert cell(result, "V", label, "shopping_mall")["values"] == pytest.approx([final["wall_time"] / 60])
    with open(os.path.join(path, "metrics.csv")) as f:
        rows = list(csv.DictReader(f))
    curves = group_curves(group_runs([load_run(path)])[0])
    assert curves.episodes.tolist() == sorted({int(r["episode"]) for r in rows})
    assert curves.values["local_return"][1].tolist() == pytest.approx(
        [float(r["local_return"]) for r in rows if r["seed"] == "1"])
    assert os.path.getsize(tmp_path / "out" / "curves__shopping_mall.svg") > 0


@pytest.mark.slow
@pytest.mark.usefixtures("fast_compile")
def test_evaluate_multi_fills_the_multi_scenario_tables_from_a_real_run(tmp_path):
    from demaddpg.training.evaluation import evaluate_run
    from demaddpg.training.loop import train_run

    config = TINY.replace(scenarios="shopping_mall,street", uvfa=True, run_root=str(tmp_path / "runs"))
    path = train_run(config)
    before = report_of(str(tmp_path / "runs"), tmp_path)
    assert not next(t for t in before["tables"] if t["key"] == "III")["cells"]
    assert "has no evaluation on shopping_mall" in next(t for t in before["tables"] if t["key"] == "III")["notes"][0]
    after = report_of(str(tmp_path / "runs"), tmp_path, evaluate_multi=True)
    assert os.path.isfile(os.path.join(path, "eval__street__4.json"))
    # The very numbers `demaddpg evaluate RUN --scenario street --episodes 4` gives.
    direct = evaluate_run(path, episodes=4, scenario="street")["policies"]["learned"]["local_return"]
    assert cell(after, "IV", "de_maddpg+uvfa+td3+per", "street")["values"] == pytest.approx(direct["per_seed"])
