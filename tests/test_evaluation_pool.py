"""`demaddpg evaluate RUN_A RUN_B ...`: results of one experiment pooled over all their seeds, by hand."""

import math

import pytest
from scipy import stats

from demaddpg.training.evaluation import pool_results


def result(run_dir, learned, noop, seed=0):
    """An `evaluate_run` result of per-seed global returns (the local return the same, negated)."""
    summary = lambda xs: {"global_return": {"per_seed": xs}, "local_return": {"per_seed": [-x for x in xs]}}
    out = {"run_dir": run_dir, "algo": "de_maddpg+td3+per", "trained_on": "street", "scenario": "street",
           "episodes": 1000, "seeds": len(learned), "seed_indices": list(range(len(learned))),
           "policies": {"learned": summary(learned), "noop": summary(noop)}, "paired": {"noop": {}}}
    if seed is not None:
        out["seed"] = seed
    return out


def test_pooling_concatenates_the_seeds_and_pairs_per_seed():
    # The second file predates `--seed`: read as seed 0, as it was evaluated.
    pooled = pool_results([result("a", [-3.0, -4.0], [-5.0, -5.0]), result("b", [-2.0], [-6.0], seed=None)])
    assert pooled["seeds"] == 3 and pooled["run_dir"] == ["a", "b"] and pooled["seed_indices"] == [[0, 1], [0]]
    g = pooled["policies"]["learned"]["global_return"]
    assert g["per_seed"] == [-3.0, -4.0, -2.0] and g["mean"] == pytest.approx(-3.0)
    assert g["ci95"] == pytest.approx(stats.t.ppf(0.975, 2) * 1.0 / math.sqrt(3))  # sample sd of −3, −4, −2 is 1
    d = pooled["paired"]["noop"]["global_return"]  # per seed: +2, +1, +4
    assert d["mean"] == pytest.approx(7 / 3)
    assert d["ci95"] == pytest.approx(stats.t.ppf(0.975, 2) * stats.tstd([2, 1, 4]) / math.sqrt(3))
    assert pooled["paired"]["noop"]["local_return"]["mean"] == pytest.approx(-7 / 3)
    assert pooled["paired"]["noop"]["ci_over"] == "seeds"


def test_results_of_other_evaluations_are_not_pooled():
    with pytest.raises(ValueError, match="at least two"):
        pool_results([result("a", [-3.0, -4.0], [-5.0, -5.0])])
    with pytest.raises(ValueError, match="differ in seed: a: 0, b: 1"):
        pool_results([result("a", [-3.0], [-5.0]), result("b", [-2.0], [-6.0], seed=1)])
    other = result("b", [-2.0], [-6.0])
    del other["policies"]["noop"]
    with pytest.raises(ValueError, match="different policies"):
        pool_results([result("a", [-3.0], [-5.0]), other])
