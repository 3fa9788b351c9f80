"""`demaddpg report`'s figures and added outputs on hand-made run directories: readable learning curves
(short ticks, bands inside the feasible range, per-seed lines, the scripted baselines as reference lines),
the α question (figure, section, report.json) and marl_eval.json."""

from __future__ import annotations

import csv
import json
import os

import matplotlib
import numpy as np
import pytest
from scipy import stats
from test_report import MADDPG, MALL, MULTI, REPS, BOOT_SEED, make_run, write_baselines, write_fixture

from demaddpg.stats import bootstrap_band, mean_and_band
from demaddpg.tools.report import ReportConfig, write_report
from demaddpg.tools.report.alpha import alpha_figure, alpha_rows
from demaddpg.tools.report.figures import PER_SEED_MAX, curves_figure, legend_below, short_number
from demaddpg.tools.report.runs import group_runs, load_run

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

EPISODES = list(range(400, 20001, 400))


def groups_of(*paths: str):
    return group_runs([load_run(p) for p in paths])


def curve_of(global_: np.ndarray, local: np.ndarray) -> dict:
    """make_run's curve from [S, P] arrays on EPISODES."""
    return {e: (global_[:, i].tolist(), local[:, i].tolist()) for i, e in enumerate(EPISODES)}


def t_interval(values) -> tuple[float, float]:
    values = np.asarray(values)
    return values.mean(), stats.t.ppf(0.975, values.size - 1) * values.std(ddof=1) / np.sqrt(values.size)


def seed_lines(ax) -> list:
    return [line for line in ax.get_lines() if " seed " in line.get_label() and line.get_label().startswith("_")]


def test_episode_ticks_are_short_and_do_not_run_together(tmp_path):
    assert [short_number(x) for x in (0, 400, 2500, 5000, 12500, 20000, 2_000_000)] == \
        ["0", "400", "2.5k", "5k", "12.5k", "20k", "2M"]
    values = -np.ones((2, len(EPISODES)))
    (group,) = groups_of(make_run(tmp_path, "run", MALL, [-1.0, -1.0], [-1.0, -1.0], curve=curve_of(values, values)))
    fig = curves_figure([group], group.task, "eval")
    fig.canvas.draw()
    for ax in fig.axes:
        low, high = ax.get_xlim()
        labels = [t.get_text() for t, x in zip(ax.get_xticklabels(), ax.get_xticks()) if low <= x <= high]
        assert labels == ["0", "5k", "10k", "15k", "20k"]
    plt.close(fig)


@pytest.mark.parametrize("label_chars, columns", [(12, 2), (110, 1)])
def test_the_legend_fits_the_figures_width_below_the_panels_which_keep_their_height(label_chars, columns):
    fig, ax = plt.subplots(figsize=(11.0, 4.0))
    handles = [ax.plot([0, 1], [k, k], label=f"{k}" + "x" * (label_chars - 1))[0] for k in range(4)]
    bottom = legend_below(fig, handles)
    rows = -(-4 // columns)
    assert fig.get_figheight() == pytest.approx(4.0 + 0.17 * rows + 0.1)  # grown by the legend's rows
    assert bottom == pytest.approx((0.17 * rows + 0.1) / fig.get_figheight())
    fig.tight_layout(rect=(0, bottom, 1, 1))
    fig.canvas.draw()
    (legend,) = fig.legends
    assert legend._ncols == columns
    renderer = fig.canvas.get_renderer()
    box, panel = legend.get_window_extent(renderer), ax.get_tightbbox(renderer)
    assert 0 <= box.x0 and box.x1 <= fig.bbox.width  # no label cut off at the sides
    assert box.y1 <= panel.y0 + 1  # below the panel's tick labels, not over them
    plt.close(fig)


def test_the_band_stays_below_zero_where_every_return_is(tmp_path):
    rng = np.random.default_rng(0)
    values = -np.abs(rng.normal(0.0, 3.0, size=(5, len(EPISODES))))  # 5 seeds, returns <= 0, some near 0
    values[:, :3] = [[-0.01], [-8.0], [-0.02], [-9.0], [-0.01]]  # a t band reaches far above 0 here
    _, half = mean_and_band(values)
    assert np.max(values.mean(axis=0) + half) > 1.0
    (group,) = groups_of(make_run(tmp_path, "run", MALL.replace(seeds=5), [-1.0] * 5, [-1.0] * 5,
                                  curve=curve_of(values, values)))
    fig = curves_figure([group], group.task, "eval")
    for ax in fig.axes:
        (band,) = ax.collections
        y = np.concatenate([path.vertices[:, 1] for path in band.get_paths()])
        assert np.all(y <= 0.0) and np.all(y >= values.min())
        assert not seed_lines(ax)  # more than PER_SEED_MAX seeds: a band, no per-seed lines
    plt.close(fig)
    low, high = bootstrap_band(values, 500, 3)
    assert np.all(low <= high) and np.all(high <= values.max(axis=0)) and np.all(low >= values.min(axis=0))
    assert np.array_equal(bootstrap_band(values, 500, 3)[0], low)  # seeded: the same band every time
    one = values.copy()
    one[1:, 0] = np.nan
    assert np.isnan(bootstrap_band(one, 100, 0)[0][0]) and np.isfinite(bootstrap_band(one, 100, 0)[0][1])


def test_groups_of_two_seeds_show_each_seed_instead_of_a_band(tmp_path):
    g = np.array([np.linspace(-6.0, -4.0, len(EPISODES)), np.linspace(-7.0, -3.0, len(EPISODES))])
    (group,) = groups_of(make_run(tmp_path, "run", MALL, [-4.0, -3.0], [-1.0, -1.0], curve=curve_of(g, g / 10)))
    assert group.config.run.seeds == 2 <= PER_SEED_MAX
    fig = curves_figure([group], group.task, "eval")
    for ax, scale in zip(fig.axes, (1.0, 0.1)):
        assert not ax.collections  # no band
        lines = seed_lines(ax)
        assert len(lines) == 2
        for line, row in zip(lines, g * scale):
            assert np.allclose(line.get_xdata(), EPISODES) and np.allclose(line.get_ydata(), row)
        (mean,) = [line for line in ax.get_lines() if line.get_label() == "de_maddpg+td3+per (n=2)"]
        assert np.allclose(mean.get_ydata(), g.mean(axis=0) * scale)
        assert mean.get_linewidth() > lines[0].get_linewidth()
    plt.close(fig)


def test_noop_and_greedy_are_reference_lines_where_a_baselines_file_exists(tmp_path):
    values = -np.ones((2, len(EPISODES)))
    a = make_run(tmp_path, "a", MALL, [-4.0, -5.0], [-0.3, -0.5], curve=curve_of(values, values))
    b = make_run(tmp_path, "b", MADDPG.replace(seeds=2), [-4.5, -4.8], [-2.0, -1.0],
                 curve=curve_of(values, values))
    # the same two seeds' episodes in both files: each counts once in the reference line
    for path in (a, b):
        write_baselines(path, "shopping_mall", 1000, {"learned": ([-4.0, -5.0], [-0.3, -0.5]),
                                                      "noop": ([-5.2, -5.4], [-4.0, -4.2]),
                                                      "greedy": ([-4.3, -4.1], [-6.0, -6.4])})
    groups = groups_of(a, b)
    fig = curves_figure(groups, "shopping_mall", "eval")
    for ax, expected in zip(fig.axes, ({"noop": -5.3, "greedy": -4.2}, {"noop": -4.1, "greedy": -6.2})):
        references = {line.get_label().split(" (")[0]: line for line in ax.get_lines()
                      if line.get_label().split(" (")[0] in ("noop", "greedy")}
        assert set(references) == {"noop", "greedy"}
        for policy, line in references.items():
            assert np.allclose(line.get_ydata(), expected[policy])
            assert line.get_label() == f"{policy} ({expected[policy]:.2f}, n=2)"
        assert [t.get_text() for t in ax.get_legend().get_texts()] == [
            f"noop ({expected['noop']:.2f}, n=2)", f"greedy ({expected['greedy']:.2f}, n=2)"]
    plt.close(fig)
    plain = curves_figure(groups_of(make_run(tmp_path, "c", MALL, [-4.0, -5.0], [-0.3, -0.5],
                                             curve=curve_of(values, values))), "shopping_mall", "eval")
    assert not [line for ax in plain.axes for line in ax.get_lines() if line.get_label().startswith(("noop", "greedy"))]
    plt.close(plain)


def test_a_multi_scenario_curves_reference_is_the_baselines_mean_over_its_scenarios(tmp_path):
    values = -np.ones((2, len(EPISODES)))
    whole = make_run(tmp_path, "whole", MULTI, [-3.0, -3.1], [-0.2, -0.3], curve=curve_of(values, values))
    write_baselines(whole, "shopping_mall", 1000, {"learned": ([-4.0, -5.0], [-0.3, -0.5]),
                                                   "noop": ([-5.2, -5.4], [-4.0, -4.2])})
    write_baselines(whole, "street", 1000, {"learned": ([-2.5, -2.6], [-0.1, -0.2]),
                                            "noop": ([-3.0, -3.6], [-2.0, -2.2])})
    fig = curves_figure(groups_of(whole), MULTI.scenario_label, "eval")
    # each evaluation episode draws one of the two scenarios uniformly: seed 0 expects -4.1, seed 1 -4.5
    for ax, expected in zip(fig.axes, (-4.3, -3.1)):
        (noop,) = [line for line in ax.get_lines() if line.get_label().startswith("noop (")]
        assert np.allclose(noop.get_ydata(), expected) and noop.get_label() == f"noop ({expected:.2f}, n=2)"
    assert "their mean over the scenarios" in fig._suptitle.get_text()
    plt.close(fig)
    partial = make_run(tmp_path, "partial", MULTI, [-3.0, -3.1], [-0.2, -0.3], curve=curve_of(values, values))
    write_baselines(partial, "street", 1000, {"learned": ([-2.5, -2.6], [-0.1, -0.2]),
                                              "noop": ([-3.0, -3.6], [-2.0, -2.2])})
    fig = curves_figure(groups_of(partial), MULTI.scenario_label, "eval")  # no file on shopping_mall: no line
    assert not [line for ax in fig.axes for line in ax.get_lines() if line.get_label().startswith("noop")]
    plt.close(fig)


ALPHA_RUNS = {  # name: (config, [S] global, [S] local): MADDPG at the default α 0.8 and two others, DE-MADDPG
    "maddpg": (MADDPG.replace(seeds=2), [-7.0, -8.0], [-1.4, -1.6]),
    "maddpg_a025": (MADDPG.replace(seeds=2, alpha=0.25), [-9.0, -9.5], [-0.5, -0.7]),
    "maddpg_a05": (MADDPG.replace(seeds=3, alpha=0.5), [-8.0, -8.5, -8.2], [-0.9, -1.0, -1.1]),
    "de": (MALL, [-4.0, -5.0], [-0.3, -0.5]),
    "ddpg": (MADDPG.replace(algo="ddpg", alpha=0.5), [-10.0, -10.0, -10.0], [-0.1, -0.1, -0.1]),
}


NOOP_EPISODES = ([-5.2, -5.4, -5.0], [-4.0, -4.2, -4.4])
"""noop's per-seed returns on the episodes of seeds 0, 1, 2 (run seed 0): the same for every run."""


def test_the_alpha_question_has_its_figure_section_and_numbers(tmp_path):
    root = tmp_path / "runs"
    paths = {}
    for name, (config, g, l) in ALPHA_RUNS.items():
        paths[name] = make_run(root, name, config, g, l)
        seeds = len(g)
        write_baselines(paths[name], "shopping_mall", 1000, {
            "learned": (g, l), "noop": (NOOP_EPISODES[0][:seeds], NOOP_EPISODES[1][:seeds]),
            "greedy": ([-4.0] * seeds, [-6.0] * seeds)})
    make_run(root, "landmarks_maddpg", MADDPG.replace(scenario="random_landmarks"), [-1.0] * 3, [-1.0] * 3)
    result = write_report(ReportConfig(runs=str(root), out=str(tmp_path / "out"), rliable=False))
    (row,) = result["alpha"]  # random_landmarks has MADDPG at one α only: no row
    assert row["task"] == "shopping_mall" and row["default_alpha"] == 0.8
    assert [(p["label"], p["experiment"], p["alpha"]) for p in row["maddpg"]] == [
        ("maddpg", "maddpg [alpha=0.25]", 0.25), ("maddpg", "maddpg [alpha=0.5]", 0.5), ("maddpg", "maddpg", 0.8)]
    for point, name in zip(row["maddpg"], ("maddpg_a025", "maddpg_a05", "maddpg")):
        for metric, values in zip(("global_return", "local_return"), ALPHA_RUNS[name][1:]):
            mean, half = t_interval(values)
            assert point["metrics"][metric]["per_seed"] == values
            assert point["metrics"][metric]["mean"] == pytest.approx(mean)
            assert point["metrics"][metric]["ci95"] == pytest.approx(half)
    # Paired per seed on the same episodes: α 0.25 and the default are seeds 0-1 of a 2-seed run, and α 0.5's
    # 3-seed run plays their episodes on its seeds 0-1 (split(key(0), 3)[:2] is split(key(0), 2)).
    a025, a05, default = row["maddpg"]
    assert default["vs_default"] is None
    assert a025["vs_default"]["seeds"] == [[0, 0], [0, 1]] and a05["vs_default"]["seeds"] == [[0, 0], [0, 1]]
    difference = np.array([-9.0, -9.5]) - np.array([-7.0, -8.0])
    mean, half = t_interval(difference)
    assert a025["vs_default"]["metrics"]["global_return"]["per_seed"] == pytest.approx(difference.tolist())
    assert a025["vs_default"]["metrics"]["global_return"]["ci95"] == pytest.approx(half)
    local = np.array([-0.5, -0.7]) - np.array([-1.4, -1.6])
    assert a025["vs_default"]["metrics"]["local_return"]["mean"] == pytest.approx(local.mean())
    assert a05["vs_default"]["metrics"]["global_return"]["per_seed"] == pytest.approx([-1.0, -0.5])
    versus_de = a025["vs_de_maddpg"]["de_maddpg+td3+per"]["metrics"]["global_return"]
    assert versus_de["per_seed"] == pytest.approx([-9.0 + 4.0, -9.5 + 5.0])
    assert a05["vs_de_maddpg"]["de_maddpg+td3+per"]["metrics"]["global_return"]["per_seed"] == pytest.approx([-4.0, -3.5])
    (de,) = row["de_maddpg"]
    assert de["label"] == "de_maddpg+td3+per" and de["metrics"]["local_return"]["per_seed"] == [-0.3, -0.5]
    # noop's level: the episodes of seeds 0, 1 and 2, each once however many runs played them
    noop = {"global_return": np.mean([-5.2, -5.4, -5.0]), "local_return": np.mean([-4.0, -4.2, -4.4])}
    assert {p: {m: (pytest.approx(v[0]), v[1]) for m, v in by.items()} for p, by in row["baselines"].items()} == {
        "noop": {m: (pytest.approx(v), 3) for m, v in noop.items()},
        "greedy": {"global_return": (pytest.approx(-4.0), 3), "local_return": (pytest.approx(-6.0), 3)}}
    out = tmp_path / "out"
    assert result["figures"]["alpha"] == ["alpha__shopping_mall.png", "alpha__shopping_mall.svg"]
    assert os.path.getsize(out / "alpha__shopping_mall.png") > 0 and os.path.getsize(out / "alpha__shopping_mall.svg") > 0
    markdown = (out / "report.md").read_text()
    section = markdown.split("## The α question")[1].split("\n## ")[0]
    mean, half = t_interval([-8.0, -8.5, -8.2])
    assert f"| maddpg | 0.5 | 3 | {mean:.2f} ± {half:.2f} |" in section
    assert "(overlaps 0, n=2) |" in section  # -1.75 ± 3.18: the α 0.25 row against the default
    assert "| maddpg | 0.8 (default) | 2 |" in section
    mean, half = t_interval([-0.3, -0.5])
    assert section.count("| de_maddpg+td3+per | no α | 2 |") == 1 and f"{mean:.2f} ± {half:.2f}" in section
    assert "MADDPG − DE-MADDPG, global return, on the same episodes:" in section
    assert (f"Scripted baselines, mean over the seeds' final-evaluation episodes: noop global return "
            f"{noop['global_return']:.2f}, local return {noop['local_return']:.2f} (n=3); greedy global return -4.00, "
            "local return -6.00 (n=3).") in section
    assert "![α on shopping_mall](alpha__shopping_mall.png)" in section and "| ddpg |" not in section  # no α
    # α names the experiment, not the task: one shopping_mall column, a row per α, and the pairs of
    # "Between experiments" include the α runs against the default and against DE-MADDPG.
    table = next(t for t in result["tables"] if t["key"] == "I")
    assert [c for c in table["columns"] if c.startswith("shopping_mall")] == ["shopping_mall"]
    assert {"maddpg", "maddpg [alpha=0.25]", "maddpg [alpha=0.5]", "ddpg [alpha=0.5]"} <= set(table["rows"])
    pairs = {frozenset((p["x"], p["y"])) for p in result["paired"]}
    assert {frozenset(("maddpg", "maddpg [alpha=0.25]")), frozenset(("de_maddpg+td3+per", "maddpg [alpha=0.25]"))} <= pairs
    # α 0.5 pairs with every other run: with ddpg's on 3 seeds, with the 2-seed runs on their 2
    assert {p for p in pairs if "maddpg [alpha=0.5]" in p} == {frozenset(("maddpg [alpha=0.5]", other)) for other in (
        "ddpg [alpha=0.5]", "maddpg", "maddpg [alpha=0.25]", "de_maddpg+td3+per")}
    assert {len(p["seeds"]) for p in result["paired"] if {p["x"], p["y"]} == {"maddpg [alpha=0.5]", "ddpg [alpha=0.5]"}} == {3}
    # The figure: MADDPG's means against α and its seeds as dots; DE-MADDPG's level and, with 2 seeds, each
    # seed's level instead of a band (no interval is drawn for 2 or 3 seeds, as in the learning curves).
    fig = alpha_figure(row)
    ax = fig.axes[0]
    (bars,) = ax.containers
    assert np.allclose(bars.lines[0].get_xdata(), [0.25, 0.5, 0.8])
    assert np.allclose(bars.lines[0].get_ydata(), [np.mean(ALPHA_RUNS[n][1]) for n in ("maddpg_a025", "maddpg_a05", "maddpg")])
    assert np.allclose(np.ptp(np.asarray(bars.lines[2][0].get_segments())[:, :, 1], axis=1), 0.0)  # no error bar
    dots = [line for line in ax.get_lines() if line.get_label() == "_maddpg seeds"]
    assert sorted(v for d in dots for v in d.get_ydata()) == sorted(sum((ALPHA_RUNS[n][1] for n in
                                                                        ("maddpg_a025", "maddpg_a05", "maddpg")), []))
    (level,) = [line for line in ax.get_lines() if line.get_label() == "de_maddpg+td3+per (no α, n=2)"]
    assert np.allclose(level.get_ydata(), -4.5)
    seeds = [line for line in ax.get_lines() if line.get_label() == "_de_maddpg+td3+per seed"]
    assert sorted(line.get_ydata()[0] for line in seeds) == [-5.0, -4.0] and not ax.patches
    for panel, metric in zip(fig.axes, ("global_return", "local_return")):  # the scripted baselines' grey lines
        (reference,) = [line for line in panel.get_lines() if line.get_label().startswith("noop (")]
        assert np.allclose(reference.get_ydata(), noop[metric])
        assert reference.get_label() == f"noop ({noop[metric]:.2f}, n=3)"
        assert [line.get_label() for line in panel.get_lines() if line.get_label().startswith("greedy (")] == [
            f"greedy ({-4.0 if metric == 'global_return' else -6.0:.2f}, n=3)"]
    plt.close(fig)


def test_the_alpha_figure_draws_bootstrap_intervals_inside_the_returns_range_for_more_seeds():
    """5 seeds: the 95% bootstrap interval of the mean, which stays between the seeds' extremes (a
    Student-t interval of these values reaches above 0, where no return lies)."""
    from demaddpg.stats import summary_stats

    maddpg, de = [-0.01, -0.02, -0.9, -0.015, -0.03], [-0.005, -0.4, -0.01, -0.02, -0.3]
    row = {"task": "t", "default_alpha": 0.8,
           "maddpg": [{"label": "maddpg", "experiment": "maddpg", "alpha": 0.8, "runs": 1,
                       "metrics": {m: summary_stats(maddpg) for m in ("global_return", "local_return")}}],
           "de_maddpg": [{"label": "de", "runs": 1,
                          "metrics": {m: summary_stats(de) for m in ("global_return", "local_return")}},
                         {"label": "de9", "runs": 1, "global_weight": 9.0,
                          "metrics": {m: summary_stats([-0.2, -0.3]) for m in ("global_return", "local_return")}}]}
    assert summary_stats(de)["mean"] + summary_stats(de)["ci95"] > 0  # what the figure must not draw
    fig = alpha_figure(row)
    ax = fig.axes[0]
    (band,) = ax.patches
    low, high = bootstrap_band(np.array(de)[:, None], 2000, 0)
    assert (band.get_y(), band.get_y() + band.get_height()) == pytest.approx((low[0], high[0]))
    assert min(de) <= band.get_y() and band.get_y() + band.get_height() <= max(de) < 0
    # a DE-MADDPG whose actors weigh the global critic w : 1 is labelled with the α of the same ratio, w / (1 + w)
    assert {"de (no α, n=5)", "de9 (no α; weights 9 : 1, as α 0.9, n=2)"} <= {line.get_label() for line in ax.get_lines()}
    (bars,) = ax.containers
    (segment,) = np.asarray(bars.lines[2][0].get_segments())
    low, high = bootstrap_band(np.array(maddpg)[:, None], 2000, 0)
    assert sorted(segment[:, 1]) == pytest.approx([low[0], high[0]]) and max(segment[:, 1]) < 0
    plt.close(fig)


def test_no_alpha_section_without_two_alphas(tmp_path):
    result = write_report(ReportConfig(runs=write_fixture(tmp_path / "runs"), out=str(tmp_path / "out"), rliable=False))
    assert result["alpha"] == [] and result["figures"]["alpha"] == []
    assert "The α question" not in (tmp_path / "out" / "report.md").read_text()
    assert not [f for f in os.listdir(tmp_path / "out") if f.startswith("alpha__")]
    assert alpha_rows([]) == []


def test_marl_eval_json_has_marl_evals_structure_and_the_run_files_numbers(tmp_path):
    runs = write_fixture(tmp_path / "runs")
    result = write_report(ReportConfig(runs=runs, out=str(tmp_path / "out"), bootstrap_reps=REPS,
                                       bootstrap_seed=BOOT_SEED, rliable=False))
    assert result["marl_eval"] == "marl_eval.json"
    with open(tmp_path / "out" / "marl_eval.json") as f:
        data = json.load(f)
    assert list(data) == ["vip_protection", "vip_protection_multi_scenario"]
    tasks = data["vip_protection"]
    assert set(tasks) == {g["task"] for g in result["groups"]}
    # de_a (2 seeds) then de_b (1 seed), pooled: seed_0 .. seed_2 in that order
    de = tasks["shopping_mall"]["de_maddpg+td3+per"]
    assert list(de) == ["seed_0", "seed_1", "seed_2"]
    expected = [("de_a", 0), ("de_a", 1), ("de_b", 0)]
    for (name, s), seed in zip(expected, de.values()):
        path = os.path.join(runs, "mall", name)
        with open(os.path.join(path, "metrics.csv")) as f:
            rows = [r for r in csv.DictReader(f) if int(r["seed"]) == s]
        with open(os.path.join(path, "final_eval.json")) as f:
            final = json.load(f)
        assert list(seed) == [f"step_{i}" for i in range(len(rows))] + ["absolute_metrics"]  # absolute last
        for i, r in enumerate(rows):
            assert seed[f"step_{i}"] == {"step_count": int(r["env_steps"]), "global_return": [float(r["global_return"])],
                                         "local_return": [float(r["local_return"])]}
        assert seed["absolute_metrics"] == {"global_return": [final["global_return"]["per_seed"][s]],
                                            "local_return": [final["local_return"]["per_seed"][s]]}
    assert de["seed_0"]["step_1"] == {"step_count": 5000, "global_return": [-4.0], "local_return": [-0.3]}
    # The same algorithms and seed counts as the report's groups; names without commas (marl-eval refuses them).
    for g in result["groups"]:
        seeds = sum(len(json.load(open(os.path.join(p, "final_eval.json")))["global_return"]["per_seed"]) for p in g["runs"])
        assert len(tasks[g["task"]][g["label"].replace(",", ";")]) == seeds
    assert not any("," in name for algorithms in tasks.values() for name in algorithms)
    # The multi-scenario runs per evaluated scenario, as Tables III-IV: the evaluation with the most episodes
    # (street: 16, not 8), only where a run has one (MAUPG was evaluated on shopping_mall alone).
    multi = data["vip_protection_multi_scenario"]
    assert multi["street"] == {"de_maddpg+uvfa+td3+per": {
        "seed_0": {"absolute_metrics": {"global_return": [-2.5], "local_return": [-0.1]}},
        "seed_1": {"absolute_metrics": {"global_return": [-2.6], "local_return": [-0.2]}}}}
    assert multi["shopping_mall"]["maddpg+uvfa"]["seed_1"] == {"absolute_metrics": {"global_return": [-7.0],
                                                                                      "local_return": [-1.1]}}
    assert set(multi) == {"shopping_mall", "street"}
    assert "[marl_eval.json](marl_eval.json)" in (tmp_path / "out" / "report.md").read_text()
