"""The report's fronts (issue 33): each family's points, fronts and dominance, checked by hand."""

from __future__ import annotations

import math

import pytest
from scipy import stats

from demaddpg.tools.report import ReportConfig, write_report
from demaddpg.tools.report.pareto import front, pareto_figure, pareto_view
from tests.test_report import MADDPG, MALL, make_run, write_baselines

PROTECT = MALL.replace(seeds=2, global_n_step=5, clip_local_targets=True)
NOOP = ([-1.2, -1.3], [-4.0, -3.8])
GREEDY = ([-0.9, -1.0], [-3.5, -3.4])


def t_half(values) -> float:
    values = list(values)
    return float(stats.t.ppf(0.975, len(values) - 1) * stats.tstd(values) / math.sqrt(len(values)))


def point(label, g, l):
    return {"label": label, "metrics": {"global_return": {"mean": g}, "local_return": {"mean": l}}}


def test_a_front_keeps_exactly_the_points_no_other_beats_on_both_means():
    points = [point("a", -1.0, -5.0), point("b", -2.0, -1.0), point("c", -2.0, -5.0), point("d", -1.0, -5.0),
              point("e", -3.0, -0.5), point("f", -2.5, -1.0)]
    # c is beaten by a (and d, b); f by b (same local, lower global); a and d tie on both and both stay
    assert front(points) == ["a", "b", "d", "e"]


def test_the_figure_frames_the_experiments_and_draws_a_far_baseline_at_its_edge():
    """Limits by hand: local means −5.0, −1.0 and noop's −4.0, greedy's −3.0 span 4.0, padded by 0.6 a side; global
    means −1.0, −2.0, noop −1.5, greedy −0.5 span 1.5, padded by 0.225. Random (local −64) lies outside."""
    row = {"task": "shopping_mall", "points": [
        {**point("a", -1.0, -5.0), "family": "maddpg", "setting": "α 0.9", "on_front": True},
        {**point("b", -2.0, -1.0), "family": "de_maddpg", "setting": "weight 1", "on_front": True}],
        "baselines": {"noop": {"global_return": (-1.5, 2), "local_return": (-4.0, 2)},
                      "greedy": {"global_return": (-0.5, 2), "local_return": (-3.0, 2)},
                      "random": {"global_return": (-1.2, 2), "local_return": (-64.0, 2)}}}
    for p in row["points"]:
        for m in p["metrics"].values():
            m["ci95"] = 30.0  # intervals far wider than the view do not widen it
    (x_lo, x_hi), (y_lo, y_hi) = pareto_view(row)
    assert (x_lo, x_hi) == pytest.approx((-5.6, -0.4)) and (y_lo, y_hi) == pytest.approx((-2.225, -0.275))
    fig = pareto_figure(row)
    ax = fig.axes[0]
    assert ax.get_xlim() == pytest.approx((-5.6, -0.4)) and ax.get_ylim() == pytest.approx((-2.225, -0.275))
    assert "random (-64, -1.2)" in [t.get_text() for t in ax.texts]
    edge = [line for line in ax.get_lines() if line.get_label().startswith("random")]
    assert [(tuple(line.get_xdata()), tuple(line.get_ydata())) for line in edge] == [((-5.6,), (-1.2,))]
    import matplotlib.pyplot as plt

    plt.close(fig)


def _write(root, shared=True):
    """MADDPG at α 0.25, the default (0.8) and 0.9; DE-MADDPG (protect) at weights 1 and 9. With `shared`, every run
    has a baselines file of the same episodes (noop agrees), so the differences are paired per seed."""
    runs = {
        "a025": (MADDPG.replace(seeds=2, alpha=0.25), [-1.25, -1.23], [-0.10, -0.12]),
        "a08": (MADDPG.replace(seeds=2), [-1.10, -1.10], [-2.0, -2.0]),
        "a09": (MADDPG.replace(seeds=2, alpha=0.9), [-0.45, -0.50], [-5.8, -5.6]),
        "w1": (PROTECT, [-1.00, -0.99], [-0.05, -0.07]),
        "w9": (PROTECT.replace(global_weight=9.0), [-0.60, -0.62], [-4.2, -4.4]),
    }
    for name, (config, g, l) in runs.items():
        path = make_run(root, name, config, g, l)
        if shared:
            write_baselines(path, "shopping_mall", 1000, {"learned": (g, l), "noop": NOOP, "greedy": GREEDY})
    return runs


def test_the_fronts_pair_per_seed_and_say_which_family_reaches_beyond(tmp_path):
    runs = _write(tmp_path / "runs")
    result = write_report(ReportConfig(runs=str(tmp_path / "runs"), out=str(tmp_path / "out"), rliable=False))
    (row,) = result["pareto"]
    assert row["task"] == "shopping_mall"
    settings = {p["label"]: (p["family"], p["setting"], p["on_front"]) for p in row["points"]}
    assert settings == {"maddpg [alpha=0.25]": ("maddpg", "α 0.25", True), "maddpg": ("maddpg", "α 0.8", True),
                        "maddpg [alpha=0.9]": ("maddpg", "α 0.9", True),
                        "de_maddpg+td3+per [clip_local_targets=True, global_n_step=5]": ("de_maddpg", "weight 1", True),
                        "de_maddpg+td3+per [clip_local_targets=True, global_n_step=5, global_weight=9.0]":
                            ("de_maddpg", "weight 9", True)}
    w1 = "de_maddpg+td3+per [clip_local_targets=True, global_n_step=5]"
    # α 0.25 − weight 1, by hand: global −0.25, −0.24 (t half-width 12.71 · 0.00707 / √2 = 0.064); local −0.05,
    # −0.05 -> below 0 on both: α 0.25 is dominated
    d = row["versus"]["maddpg [alpha=0.25]"][w1]
    assert d["paired"] and d["seeds"] == 2 and d["verdict"] == "is dominated"
    assert d["metrics"]["global_return"]["mean"] == pytest.approx(-0.245)
    assert d["metrics"]["global_return"]["ci95"] == pytest.approx(t_half([-0.25, -0.24]))
    assert d["metrics"]["local_return"]["ci95"] == pytest.approx(0.0, abs=1e-9)
    # Weight 1 also dominates the default α (global +0.10, +0.11; local +1.95, +1.93): every MADDPG point but α 0.9,
    # which no DE-MADDPG point beats on the global return (weight 9: −0.15, −0.12 below it).
    assert row["versus"]["maddpg"][w1]["verdict"] == "is dominated"
    assert row["versus"]["maddpg [alpha=0.9]"][w1]["verdict"] == "neither"
    de_over = row["verdicts"]["de_maddpg over maddpg"]
    assert de_over["verdict"] == "reaches beyond"
    assert [(x, sorted(ys)) for x, ys in de_over["by"]] == [(w1, ["maddpg", "maddpg [alpha=0.25]"])]
    assert row["verdicts"]["maddpg over de_maddpg"] == {"verdict": "does not reach beyond", "by": []}
    assert row["baselines"]["noop"]["global_return"] == (pytest.approx(-1.25), 2)
    text = open(tmp_path / "out" / "report.md").read().split("## Both returns at once")[1].split("\n## ")[0]
    assert f"- DE-MADDPG's front reaches beyond MADDPG's: {w1} above and right of " in text
    assert "- MADDPG's front does not reach beyond DE-MADDPG's." in text
    assert "| noop | scripted |  | 2 | -1.250 | -3.900 |  |" in text
    assert result["figures"]["pareto"] == ["pareto__shopping_mall.png", "pareto__shopping_mall.svg"]
    assert (tmp_path / "out" / "pareto__shopping_mall.png").stat().st_size > 10_000


def test_without_shared_episodes_the_difference_is_unpaired_and_wider(tmp_path):
    _write(tmp_path / "runs", shared=False)
    result = write_report(ReportConfig(runs=str(tmp_path / "runs"), out=str(tmp_path / "out"), rliable=False))
    (row,) = result["pareto"]
    w9 = "de_maddpg+td3+per [clip_local_targets=True, global_n_step=5, global_weight=9.0]"
    d = row["versus"]["maddpg [alpha=0.9]"][w9]
    assert not d["paired"] and d["seeds"] is None
    assert d["metrics"]["global_return"]["mean"] == pytest.approx(-0.475 + 0.61)
    assert d["metrics"]["global_return"]["ci95"] == pytest.approx(math.hypot(t_half([-0.45, -0.50]),
                                                                            t_half([-0.60, -0.62])))
    assert row["baselines"] == {}


def test_a_task_with_one_family_only_has_no_front_section(tmp_path):
    root = tmp_path / "runs"
    make_run(root, "a", MADDPG.replace(seeds=2, alpha=0.25), [-1.0, -1.1], [-0.1, -0.2])
    make_run(root, "b", MADDPG.replace(seeds=2, alpha=0.9), [-0.5, -0.6], [-5.0, -5.2])
    result = write_report(ReportConfig(runs=str(root), out=str(tmp_path / "out"), rliable=False))
    assert result["pareto"] == [] and "Both returns at once" not in open(tmp_path / "out" / "report.md").read()


def test_a_constrained_run_is_a_point_of_the_de_maddpg_family_named_by_its_floor(tmp_path):
    root = tmp_path / "runs"
    _write(root)
    g, l = [-0.70, -0.72], [-3.5, -3.7]
    path = make_run(root, "floor", PROTECT.replace(local_constraint=-3.9), g, l)
    write_baselines(path, "shopping_mall", 1000, {"learned": (g, l), "noop": NOOP, "greedy": GREEDY})
    (row,) = write_report(ReportConfig(runs=str(root), out=str(tmp_path / "out"), rliable=False))["pareto"]
    label = "de_maddpg+td3+per [clip_local_targets=True, global_n_step=5, local_constraint=-3.9]"
    (constrained,) = [p for p in row["points"] if p["label"] == label]
    # Between weight 1 (−0.995, −0.06) and weight 9 (−0.61, −4.3), beaten by neither on both means: on the front.
    assert (constrained["family"], constrained["setting"], constrained["on_front"]) == ("de_maddpg", "local ≥ -3.9", True)
    # α 0.9 (−0.475, −5.7) minus it, paired per seed: global +0.25, +0.22 (above), local −2.3, −1.9 (below): neither.
    d = row["versus"]["maddpg [alpha=0.9]"][label]
    assert d["paired"] and d["verdict"] == "neither"
    assert d["metrics"]["global_return"]["mean"] == pytest.approx(0.235)
    assert d["metrics"]["local_return"]["mean"] == pytest.approx(-2.1)
    # the noise-free measure's cell is told apart by its setting
    noise_free = make_run(root, "noise_free", PROTECT.replace(local_constraint=-3.9, constraint_measure="deterministic"),
                          g, l)
    write_baselines(noise_free, "shopping_mall", 1000, {"learned": (g, l), "noop": NOOP, "greedy": GREEDY})
    (row,) = write_report(ReportConfig(runs=str(root), out=str(tmp_path / "out2"), rliable=False))["pareto"]
    assert sorted(p["setting"] for p in row["points"] if p["setting"].startswith("local")) == [
        "local ≥ -3.9", "local ≥ -3.9, noise-free measure"]


def test_a_baseline_seed_rounded_apart_by_another_program_counts_once(tmp_path):
    """The same episodes' greedy return, written by two runs' jitted programs, can differ in float32's last bit
    (−2.4731690883636475 against −2.4731693267822266 in `results/scenes/street__*__seed2x2`): one seed, not two."""
    runs = _write(tmp_path / "runs", shared=False)
    bit_apart = (GREEDY[0][0], math.nextafter(GREEDY[0][1], 0.0)), GREEDY[1]
    for name, greedy in (("a025", GREEDY), ("w1", bit_apart)):
        config, g, l = runs[name]
        write_baselines(tmp_path / "runs" / name, "shopping_mall", 1000,
                        {"learned": (g, l), "noop": NOOP, "greedy": greedy})
    result = write_report(ReportConfig(runs=str(tmp_path / "runs"), out=str(tmp_path / "out"), rliable=False))
    (row,) = result["pareto"]
    assert row["baselines"]["greedy"]["global_return"] == (pytest.approx(-0.95), 2)
    assert row["baselines"]["noop"]["local_return"] == (pytest.approx(-3.9), 2)


def test_each_point_carries_its_late_periodic_evaluations_by_hand(tmp_path):
    """Evaluations at episodes 100–500: the last 40 % are those past 300, so 400 and 500. Seed means by hand: global
    (−1.0 − 0.8) / 2 = −0.9 and (−1.2 − 1.0) / 2 = −1.1; local −2.5 and −3.5. The final draw (−0.5) is not among
    them, nor are the early evaluations (−9)."""
    root = tmp_path / "runs"
    _write(root)
    curve = {100: ([-9.0, -9.0], [-9.0, -9.0]), 200: ([-9.0, -9.0], [-9.0, -9.0]), 300: ([-9.0, -9.0], [-9.0, -9.0]),
             400: ([-1.0, -1.2], [-2.0, -3.0]), 500: ([-0.8, -1.0], [-3.0, -4.0])}
    make_run(root, "late", PROTECT.replace(global_weight=3.0), [-0.5, -0.5], [-1.0, -1.0], curve=curve)
    (row,) = write_report(ReportConfig(runs=str(root), out=str(tmp_path / "out"), rliable=False))["pareto"]
    (late,) = [p["late"] for p in row["points"] if p["setting"] == "weight 3"]
    assert late["evaluations"] == 2
    assert late["global_return"]["mean"] == pytest.approx(-1.0)
    assert late["global_return"]["ci95"] == pytest.approx(t_half([-0.9, -1.1]))
    assert late["local_return"]["mean"] == pytest.approx(-3.0)
    assert late["local_return"]["ci95"] == pytest.approx(t_half([-2.5, -3.5]))
    # a run evaluated once (episode 100) has that one evaluation as its late one
    (w1,) = [p["late"] for p in row["points"] if p["setting"] == "weight 1"]
    assert w1["evaluations"] == 1 and w1["global_return"]["mean"] == pytest.approx(-0.995)
    text = open(tmp_path / "out" / "report.md").read()
    assert f"| -1.000 ± {t_half([-0.9, -1.1]):.3f} / -3.000 ± {t_half([-2.5, -3.5]):.3f} (2 per seed) |" in text


def test_a_figure_saved_twice_is_byte_identical(tmp_path):
    """No date in the SVG and element ids hashed from the file's stem: regenerating a report leaves unchanged figures
    unchanged in git."""
    import matplotlib.pyplot as plt

    from demaddpg.tools.report.figures import save_figure

    row = {"task": "street", "baselines": {}, "points": [
        {**point("a", -3.3, -0.7), "family": "maddpg", "setting": "α 0.714", "on_front": True},
        {**point("b", -2.9, -0.4), "family": "de_maddpg", "setting": "weight 1", "on_front": True}]}
    for p in row["points"]:
        for m in p["metrics"].values():
            m["ci95"] = 0.2
    for out in ("one", "two"):
        (tmp_path / out).mkdir()
        fig = pareto_figure(row)
        assert save_figure(fig, str(tmp_path / out), "pareto__street") == ["pareto__street.png", "pareto__street.svg"]
        plt.close(fig)
    for name in ("pareto__street.png", "pareto__street.svg"):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes()
    assert b"<dc:date>" not in (tmp_path / "one" / "pareto__street.svg").read_bytes()


def test_each_point_says_how_far_the_vip_got_and_a_point_that_pushed_it_back_is_marked(tmp_path):
    """VIP progress from the baselines files: weight 3's seeds −0.2 and −0.1 (mean −0.15, pushed back), noop's 0.03
    and 0.02 (level 0.025 over its two seeds); points whose files predate the metric read n/a."""
    import matplotlib.pyplot as plt

    root = tmp_path / "runs"
    _write(root)
    g, l = [-0.40, -0.44], [-6.0, -6.2]
    path = make_run(root, "w3", PROTECT.replace(global_weight=3.0), g, l)
    threats = ([0.03, 0.04], [0.03, 0.04])
    write_baselines(path, "shopping_mall", 1000, {"learned": (g, l, *threats, [-0.2, -0.1]),
                                                  "noop": (*NOOP, *threats, [0.03, 0.02]),
                                                  "greedy": (*GREEDY, *threats, [0.04, 0.04])})
    (row,) = write_report(ReportConfig(runs=str(root), out=str(tmp_path / "out"), rliable=False))["pareto"]
    (w3,) = [p for p in row["points"] if p["setting"] == "weight 3"]
    assert w3["vip_progress"]["mean"] == pytest.approx(-0.15)
    assert w3["vip_progress"]["ci95"] == pytest.approx(t_half([-0.2, -0.1]))
    assert all(p["vip_progress"] is None for p in row["points"] if p["setting"] != "weight 3")
    assert row["baselines"]["noop"]["vip_progress"] == (pytest.approx(0.025), 2)
    assert row["baselines"]["noop"]["global_return"] == (pytest.approx(-1.25), 2)  # the older files still count
    text = open(tmp_path / "out" / "report.md").read().split("## Both returns at once")[1].split("\n## ")[0]
    assert f"(1 per seed) | -0.150 ± {t_half([-0.2, -0.1]):.3f} |" in text
    assert "| weight 1 | 2 | -0.995 ± 0.064 | -0.060 ± 0.127 | yes | -0.995 ± 0.064 / -0.060 ± 0.127 (1 per seed) | n/a |" in text
    assert "| noop | scripted |  | 2 | -1.250 | -3.900 |  |  | +0.025 |" in text
    fig = pareto_figure(row)
    labels = [t.get_text() for t in fig.axes[0].texts]
    assert "weight 3, VIP pushed back" in labels and "weight 1" in labels
    plt.close(fig)
    # a point of runs of which only some have it: over those seeds, and said so
    more = make_run(root, "w3_more", PROTECT.replace(global_weight=3.0, seed=7, seeds=1), [-0.5], [-6.1])
    write_baselines(more, "shopping_mall", 1000, {"learned": ([-0.5], [-6.1]), "noop": ([-1.2], [-4.0]),
                                                  "greedy": ([-0.9], [-3.5])})
    (row,) = write_report(ReportConfig(runs=str(root), out=str(tmp_path / "out2"), rliable=False))["pareto"]
    (w3,) = [p for p in row["points"] if p["setting"] == "weight 3"]
    assert w3["seeds"] == 3 and w3["vip_progress"]["per_seed"] == pytest.approx([-0.2, -0.1])
    text = open(tmp_path / "out2" / "report.md").read()
    assert f"(1 per seed) | -0.150 ± {t_half([-0.2, -0.1]):.3f} (2 of 3 seeds) |" in text
