"""`demaddpg bench env` and `demaddpg demo` (issue 3): structure and counts, never timings."""

import jax
import pytest

from demaddpg.tools.bench.env import bench_env, scan_rollout
from demaddpg.tools.cli import main
from demaddpg.tools.demo import demo
from demaddpg.envs import make


def test_scan_rollout_runs_every_env_every_step():
    env = make("shopping_mall")
    # 60 auto-reset steps of 25-step episodes: every env finishes 2 episodes
    assert int(scan_rollout(env, jax.random.key(0), 3, 60)) == 3 * 2


@pytest.mark.slow  # a benchmark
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


@pytest.mark.slow  # make demo's table and GIFs: a minute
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


def test_matmul_flops_counts_scan_bodies_by_length_and_the_dearer_cond_branch():
    from demaddpg.tools.bench.updates import matmul_flops

    def f(x, w, flag):
        y = jax.lax.scan(lambda c, _: (c @ w, None), x, None, length=3)[0]  # 3 x [4,5]@[5,5]
        z = jax.lax.cond(flag, lambda: y @ jnp.ones((5, 7)), lambda: y[:, :2] @ jnp.ones((2, 7)))
        return jnp.einsum("kbd,kdh->kbh", jnp.ones((2, 4, 5)), jnp.ones((2, 5, 3))), z  # batched: 2 x [4,5]@[5,3]

    import jax.numpy as jnp
    jaxpr = jax.make_jaxpr(f)(jnp.ones((4, 5)), jnp.ones((5, 5)), True)
    assert matmul_flops(jaxpr) == 3 * 2 * 4 * 5 * 5 + 2 * 4 * 5 * 7 + 2 * 2 * 4 * 5 * 3


@pytest.mark.slow  # a benchmark: compiles every variant's phase
def test_bench_updates_rows_and_phase_parts():
    from demaddpg.tools.bench.updates import UpdatesBench, bench_updates

    rows, parts = bench_updates(UpdatesBench(batch_size=32, phases=1, repeats=1, capacity=256,
                                             variants="de_maddpg+td3+per,maddpg", breakdown=True))
    assert [r["variant"] for r in rows] == ["de_maddpg+td3+per", "maddpg"]
    for r in rows:
        assert r["phases_per_s"] == pytest.approx(1e3 / r["ms_per_phase"])
        assert r["of_matmul_rate"] == pytest.approx(r["gflop_per_s"] / r["matmul_gflop_per_s"])
        assert r["gflop_per_phase"] > 0
    assert [p["part"] for p in parts] == ["sample (global critic)", "global critic step", "priority update",
                                          "sample (uniform)", "local critic + actor step"]
    assert [p["calls_per_phase"] for p in parts] == [4, 4, 4, 2, 2]  # the paper's 4 global, 2 local steps (E = 1)
    (los,), _ = bench_updates(UpdatesBench(batch_size=32, phases=1, repeats=1, capacity=256, variants="de_maddpg+td3+per",
                                           global_critic="los", actor_features="los"))
    assert los["gflop_per_phase"] > rows[0]["gflop_per_phase"]  # the paper's MLP is one part of the los critic


@pytest.mark.slow  # a benchmark: trains paper-sized chunks
def test_bench_train_extrapolates_from_its_measured_chunks():
    from demaddpg.tools.bench.train import TrainBench, bench_train

    # 8 chunks of 16 episodes; 48 episodes' transitions act at random: chunks 0-2 warm, 3-7 train.
    args = TrainBench(variants="de_maddpg+td3+per", episodes=128, batch_size=32, num_envs=2, hidden=(8,),
                      eval_every=16, learning_starts=48 * 25, train_chunks=1)
    (row,) = bench_train(args)
    assert (row["warm_chunks"], row["chunks"]) == (3, 8)
    expected = (3 * row["warm_chunk_s"] + 5 * row["chunk_s"] + row["final_eval_s"]) / 60
    assert row["minutes_per_run"] == pytest.approx(expected)
    assert row["train_episodes_per_s"] == pytest.approx(16 / row["chunk_s"])
    with pytest.raises(ValueError, match="multiple of workers"):
        bench_train(TrainBench(seeds=3, workers=2))
