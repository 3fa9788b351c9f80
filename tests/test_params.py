"""`demaddpg params`: main Q-network parameter counts against the closed form of the layer sizes."""

from __future__ import annotations

import csv

import jax
import pytest

from demaddpg.algos import algorithm
from demaddpg.algos.networks import count_params
from demaddpg.tools.cli import main
from demaddpg.tools.params import count_critic_params, parse_agents, variant_config

HIDDEN = (64, 64)
ACTION_DIM, GOAL_DIM, VISIBLE = 2, 4, 5


def mlp_params(inputs: int, hidden=HIDDEN) -> int:
    """in*h1 + h1 + h1*h2 + h2 + h2*1 + 1: weights and biases of a critic with one output."""
    sizes = (inputs, *hidden, 1)
    return sum(a * b + b for a, b in zip(sizes, sizes[1:]))


def closed_form(variant: str, n: int) -> int:
    algo, *flags = variant.split("+")
    obs = 8 + 4 * VISIBLE + 2 * (n - 1)  # SPEC §1.4
    goal = GOAL_DIM if "uvfa" in flags else 0
    central = n * (obs + ACTION_DIM) + goal
    local = obs + ACTION_DIM + goal
    if algo == "maddpg":
        return n * mlp_params(central)
    twins = 2 if "td3" in flags else 1
    return twins * mlp_params(central) + n * mlp_params(local)


VARIANTS = ("maddpg", "de_maddpg", "de_maddpg+td3", "maddpg+uvfa", "de_maddpg+uvfa", "de_maddpg+uvfa+td3")


@pytest.mark.parametrize("n", [1, 2, 5, 13, 25])
@pytest.mark.parametrize("variant", VARIANTS)
def test_counts_equal_the_closed_form_of_the_layer_sizes(variant, n):
    row = count_critic_params(variant, n)
    assert row["obs_dim"] == 8 + 4 * VISIBLE + 2 * (n - 1)
    assert row["total"] == closed_form(variant, n)
    assert row["centralised"] + row["local"] == row["total"]


def test_maddpg_grows_faster_than_de_maddpg():
    # Paper §V: 25 DE-MADDPG agents take about the parameters of 10 MADDPG agents.
    de_25 = count_critic_params("de_maddpg", 25)["total"]
    assert count_critic_params("maddpg", 10)["total"] <= de_25 < count_critic_params("maddpg", 11)["total"]


@pytest.mark.parametrize("variant", ["maddpg", "de_maddpg+td3"])
def test_shape_count_equals_a_really_initialised_learner(variant):
    from demaddpg.training.config import make_env
    from demaddpg.training.schedule import algo_spec, make_plan

    config = variant_config(variant, 3, "shopping_mall", HIDDEN)
    env = make_env(config)
    spec = algo_spec(config, make_plan(config, env.max_steps), env.num_agents, env.obs_dim, env.action_dim, env.goal_dim)
    learner = algorithm(config.algorithm.algo).init(spec, jax.random.key(0))
    fields = ("critics",) if variant == "maddpg" else ("global_critic", "local_critics")
    assert sum(count_params(getattr(learner, f)) for f in fields) == count_critic_params(variant, 3)["total"]


def test_agent_lists_and_ranges():
    assert parse_agents("2..5") == [2, 3, 4, 5]
    assert parse_agents("2..4, 8,3") == [2, 3, 4, 8]
    for bad, message in [("2-5", "expected a range A..B"), ("5..2", "A <= B"), ("0,4", "must be in 1..32"),
                         ("30..40", "must be in 1..32")]:
        with pytest.raises(ValueError, match=message):
            parse_agents(bad)


def test_cli_writes_table_csv_and_plots(tmp_path, capsys):
    main(["params", "--agents", "2,4,25", "--variants", "maddpg,de_maddpg", "--out", str(tmp_path)])
    text = capsys.readouterr().out
    assert f"{closed_form('maddpg', 25):,}" in text and f"{closed_form('de_maddpg', 25):,}" in text
    within = max(n for n in range(1, 33) if closed_form("maddpg", n) <= closed_form("de_maddpg", 25))
    assert f"MADDPG stays within that budget up to {within} agents" in text
    with open(tmp_path / "params.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["variant"], int(r["agents"]), int(r["total"])) for r in rows] == [
        (v, n, closed_form(v, n)) for v in ("maddpg", "de_maddpg") for n in (2, 4, 25)]
    assert (tmp_path / "params.png").stat().st_size > 0 and (tmp_path / "params.svg").stat().st_size > 0
    with pytest.raises(SystemExit, match="valid flags: td3, per, uvfa"):
        main(["params", "--variants", "maddpg+twin", "--out", str(tmp_path)])
