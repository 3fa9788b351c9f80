"""`demaddpg bench env` and `demaddpg demo` (issue 3): structure and counts, never timings."""

import jax
import pytest

from demaddpg.tools.bench import bench_env, scan_rollout
from demaddpg.tools.cli import main
from demaddpg.tools.demo import demo
from demaddpg.envs import make


def test_scan_rollout_runs_every_env_every_step():
    env = make("shopping_mall")
    # 60 auto-reset steps of 25-step episodes: every env finishes 2 episodes
    assert int(scan_rollout(env, jax.random.key(0), 3, 60)) == 3 * 2


def test_bench_env_rows(capsys):
    rows = bench_env(scenarios=("pie_in_the_face",), num_envs=(1, 4), steps=30, repeats=1, pettingzoo_steps=30)
    assert [(r["loop"], r["num_envs"]) for r in rows] == [("jax scan", 1), ("jax scan", 4), ("pettingzoo", 1)]
    for r, envs in zip(rows, (1, 4, 1)):
        # The rate is the steps taken over the timed seconds, not anything else.
        assert r["steps_per_s"] == pytest.approx(envs * 30 / r["run_s"], rel=1e-9)
        assert 0 < r["run_s"] and 0 < r["compile_s"]
    assert rows[0]["episodes"] == 1 * (30 // 25) and rows[1]["episodes"] == 4 * (30 // 25)
    table = capsys.readouterr().out
    assert "| pie_in_the_face | jax scan | 4 |" in table and "| pie_in_the_face | pettingzoo | 1 |" in table
    with pytest.raises(ValueError, match="valid scenarios"):
        bench_env(scenarios=("moon",))


def test_cli_bench_env(capsys):
    main(["bench", "env", "--scenarios", "street", "--num-envs", "2", "--steps", "25", "--repeats", "1",
          "--pettingzoo-steps", "0"])
    assert "| street | jax scan | 2 |" in capsys.readouterr().out


def test_demo_table_and_gifs(tmp_path, capsys):
    rows = demo(out_dir=tmp_path, episodes=8, scenarios=("pie_in_the_face",), gifs=True, train_episodes=0,
                learned=tmp_path / "none")
    assert [r["policy"] for r in rows] == ["noop", "random", "greedy"]
    for r in rows:
        assert -25.0 <= r["global_return"][0] <= 0.0
        assert -100.0 <= r["local_return"][0] <= 0.0
        assert r["residual_threat"][0] <= r["unprotected_threat"][0] + 1e-6
    noop = rows[0]
    assert noop["local_return"][0] == 0.0, "still guards stay on their start circle, inside the band"
    assert noop["global_return"][0] == pytest.approx(-25 * noop["residual_threat"][0], rel=1e-4)
    assert (tmp_path / "pie_in_the_face_greedy.gif").exists()
    table = (tmp_path / "demo_table.md").read_text()
    assert "| pie_in_the_face | greedy |" in table
    with pytest.raises(ValueError, match="valid policies"):
        demo(out_dir=tmp_path, episodes=8, policies=("teleport",))
