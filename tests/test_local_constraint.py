"""DE-MADDPG with the band as a constraint (issue 33): max Q_g subject to the local return >= a floor, the
critics' weight a Lagrange multiplier adapted by dual ascent from the measured local return."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from demaddpg.algos import de_maddpg
from demaddpg.algos.de_maddpg import constrained_weights, dual_ascent, update_multiplier

pytestmark = pytest.mark.usefixtures("fast_compile")


def test_the_multiplier_rises_below_the_floor_falls_above_it_and_never_goes_negative():
    np.testing.assert_allclose(dual_ascent(jnp.float32(1.0), -2.0, jnp.float32(-5.0), 0.1), 1.3)  # 3 below: +0.3
    np.testing.assert_allclose(dual_ascent(jnp.float32(1.0), -2.0, jnp.float32(-1.0), 0.1), 0.9)  # 1 above: −0.1
    np.testing.assert_allclose(dual_ascent(jnp.float32(0.05), -2.0, jnp.float32(0.0), 0.1), 0.0)  # clipped at 0
    np.testing.assert_allclose(constrained_weights(jnp.float32(3.0)), (0.25, 0.75))


def solve(floor: float, steps: int = 20_000, actor_lr: float = 0.01, multiplier_lr: float = 0.05):
    """A one-action problem worked by hand: Q_g(a) = a (the team wants a = 1), the local return −a², a in [−1, 1].
    The actor climbs (Q_g + λ Q_l) / (1 + λ); λ follows the local return measured at the current a."""

    def step(carry, _):
        a, lam = carry
        w_g, w_l = constrained_weights(lam)
        a = jnp.clip(a + actor_lr * jax.grad(lambda x: w_g * x + w_l * -(x**2))(a), -1.0, 1.0)
        return (a, dual_ascent(lam, floor, -(a**2), multiplier_lr)), lam

    (a, lam), history = jax.lax.scan(step, (jnp.float32(0.0), jnp.float32(1.0)), None, length=steps)
    return float(a), float(lam), np.asarray(history)


def test_a_binding_constraint_is_solved_where_the_hand_worked_lagrangian_says():
    # floor −0.25 binds: the best feasible a is 0.5; stationarity 1 − 2 λ a = 0 gives λ = 1.
    a, lam, _ = solve(-0.25)
    assert a == pytest.approx(0.5, abs=0.01) and lam == pytest.approx(1.0, abs=0.03)


def test_a_slack_constraint_lets_the_multiplier_fall_to_zero_and_the_team_reward_win():
    # floor −2 never binds (−a² >= −1): λ falls to 0 and a goes to the team's optimum 1.
    a, lam, history = solve(-2.0)
    assert a == pytest.approx(1.0, abs=1e-3) and lam == pytest.approx(0.0, abs=1e-6)
    assert history[100] < history[0]  # it fell from the start


def test_the_actor_loss_weighs_the_two_critics_by_the_multiplier():
    from demaddpg.algos.common import AlgoSpec
    from demaddpg.algos.options import AlgorithmOptions, DEMADDPGOptions
    from demaddpg.algos.replay import Transition

    spec = AlgoSpec(algorithm=AlgorithmOptions(algo="de_maddpg", td3=True, hidden=(16,)), num_agents=2, obs_dim=4,
                    action_dim=2, goal_dim=1, critic_steps=2, actor_steps=1, batch_size=8,
                    de_maddpg=DEMADDPGOptions(local_constraint=-1.0, multiplier_init=3.0))
    learner = de_maddpg.init(spec, jax.random.PRNGKey(0))
    assert float(learner.multiplier) == 3.0
    k = jax.random.split(jax.random.PRNGKey(1), 3)
    batch = Transition(obs=jax.random.normal(k[0], (8, 2, 4)), actions=jax.random.uniform(k[1], (8, 2, 2), minval=-1),
                       reward_global=jnp.zeros(8), reward_local=jnp.zeros((8, 2)), reward_total=jnp.zeros((8, 2)),
                       next_obs=jax.random.normal(k[2], (8, 2, 4)), terminated=jnp.zeros(8), goal=jnp.ones((8, 1)))
    q_global, q_local = de_maddpg.actor_objectives(spec, learner.actors, learner, batch)
    np.testing.assert_allclose(de_maddpg.actor_loss(spec, learner.actors, learner, batch),
                               -(0.25 * q_global.sum() + 0.75 * q_local.sum()), rtol=1e-5)
    # one segment whose 4 finished episodes lost 20 in all (−5 each) against a floor of −1: λ += 0.01 · 4
    stepped = update_multiplier(spec, learner, jnp.int32(4), jnp.float32(-20.0))
    np.testing.assert_allclose(stepped.multiplier, 3.04, rtol=1e-6)
    assert float(update_multiplier(spec, learner, jnp.int32(0), jnp.float32(0.0)).multiplier) == 3.0


def test_the_deterministic_measure_acts_env_0_without_noise_and_counts_only_its_episodes():
    from demaddpg.algos.common import AlgoSpec, policy_actions
    from demaddpg.algos.options import AlgorithmOptions, DEMADDPGOptions
    from demaddpg.training.collectors import constraint_episodes, measuring_lane_actions

    spec = AlgoSpec(algorithm=AlgorithmOptions(algo="de_maddpg", td3=True, hidden=(16,)), num_agents=2, obs_dim=4,
                    action_dim=2, goal_dim=1, critic_steps=2, actor_steps=1, batch_size=8,
                    de_maddpg=DEMADDPGOptions(local_constraint=-1.0, constraint_measure="deterministic"))
    actors = de_maddpg.init(spec, jax.random.PRNGKey(0)).actors
    k_obs, k_explored = jax.random.split(jax.random.PRNGKey(1))
    obs = jax.random.normal(k_obs, (3, 2, 4))  # [E, N, O]
    explored = jax.random.uniform(k_explored, (3, 2, 2), minval=-1.0, maxval=1.0)  # the noisy actions, [E, N, A]
    acted = measuring_lane_actions(spec, actors, obs, explored, jnp.bool_(False))
    np.testing.assert_array_equal(acted[0], policy_actions(spec, actors, obs[0]))  # env 0: the evaluated policy
    np.testing.assert_array_equal(acted[1:], explored[1:])
    assert not np.allclose(acted[0], explored[0])
    # before learning starts every env, env 0 too, acts at random
    np.testing.assert_array_equal(measuring_lane_actions(spec, actors, obs, explored, jnp.bool_(True)), explored)

    # a segment of 4 steps in 3 envs: env 0's episode ends at step 1 (−2), env 1's at steps 1 and 3 (−5, −1),
    # env 2's at step 2 (−7); the returns sit where their episodes ended, 0 elsewhere
    ended = jnp.array([[0, 0, 0], [1, 1, 0], [0, 0, 1], [0, 1, 0]], bool)
    local = jnp.array([[0, 0, 0], [-2.0, -5.0, 0], [0, 0, -7.0], [0, -1.0, 0]])
    count, total = constraint_episodes(ended, local, "exploring")
    assert (int(count), float(total)) == (4, -15.0)
    count, total = constraint_episodes(ended, local, "deterministic")
    assert (int(count), float(total)) == (1, -2.0)


def test_the_measure_is_refused_without_a_constraint_or_a_second_env():
    from test_input_errors import TINY
    from demaddpg.training import resolve

    with pytest.raises(ValueError, match="--local-constraint"):
        resolve(TINY.replace(constraint_measure="deterministic"))
    with pytest.raises(ValueError, match="--num-envs >= 2"):
        resolve(TINY.replace(local_constraint=-1.0, constraint_measure="deterministic", num_envs=1))
    assert resolve(TINY.replace(local_constraint=-1.0, constraint_measure="deterministic")).de_maddpg.constraint_measure \
        == "deterministic"


@pytest.mark.slow
@pytest.mark.parametrize("measure", ["exploring", "deterministic"])
def test_a_constrained_run_trains_and_logs_its_multiplier(tmp_path, measure):
    import csv
    import os

    from test_input_errors import TINY
    from demaddpg.training import train_run

    run = train_run(TINY.replace(run_root=str(tmp_path), local_constraint=-1.0, multiplier_lr=0.05,
                                 constraint_measure=measure))
    with open(os.path.join(run, "metrics.csv")) as f:
        rows = list(csv.DictReader(f))
    multipliers = [float(r["multiplier"]) for r in rows]
    assert all(np.isfinite(multipliers)) and multipliers != [1.0] * len(multipliers)
