"""`demaddpg probe`: its labels recomputed from the threat functions, its fit on a learnable target,
its scores on hand-worked cases, and the command end to end."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from demaddpg.envs import make, observe, threat
from demaddpg.envs.heuristics import random_policy
from demaddpg.envs.rollout import episode
from demaddpg.tools.research.probe import Probe, fit, format_probe, parse_hidden, probe_data, run_probe, score

pytestmark = pytest.mark.usefixtures("fast_compile")


@pytest.mark.parametrize("rule", ["center", "body"])
def test_the_labels_are_the_blocked_threat_of_the_reached_states(rule):
    env = make("random_landmarks", action_space="goal", occlusion=rule, layout="reference")
    key = jax.random.key(3)
    x, blocked = probe_data(env, key, 2)
    assert x.shape == (50, 4 * 34) and blocked.shape == (50,)
    p = env.params
    kw = dict(contact=p.vip_size + p.bystander_size, radius=p.threat_radius)
    for e, episode_key in enumerate(jax.random.split(key, 2)):
        states, _, _, _ = episode(env, random_policy, episode_key)
        for t in range(1, 26):
            s = jax.tree.map(lambda v, t=t: v[t], states)
            residual = threat.residual_threat(s.vip_pos, s.guard_pos, s.bystander_pos, rule=rule,
                                              guard_size=p.guard_size, **kw)
            unprotected = threat.unprotected_threat(s.vip_pos, s.bystander_pos, **kw)
            row = e * 25 + t - 1
            np.testing.assert_allclose(blocked[row], unprotected - residual, atol=1e-6)
            np.testing.assert_allclose(x[row], np.asarray(observe(p, s)).reshape(-1), atol=1e-6)
    assert np.all(blocked >= -1e-7)


def test_fit_learns_a_target_the_network_can_represent():
    rng = np.random.default_rng(0)
    weights = rng.normal(size=8)
    target = lambda x: (x @ weights + np.maximum(x[:, 0], 0.0)).astype(np.float32)
    x, x_test = rng.normal(size=(4096, 8)).astype(np.float32), rng.normal(size=(1024, 8)).astype(np.float32)
    predict = fit((32, 32), x, target(x), steps=1500, batch_size=256, lr=3e-3, key=jax.random.key(0))
    assert score(predict(jnp.asarray(x_test)), target(x_test))["r2"] > 0.95


def test_scores_on_hand_worked_predictions():
    blocked = np.array([0.0, 0.0, 0.2, 0.4])
    perfect = score(blocked, blocked)
    assert perfect["r2"] == pytest.approx(1.0) and perfect["pearson"] == pytest.approx(1.0)
    assert perfect["mean_predicted_where_blocked"] == pytest.approx(0.3)
    assert perfect["mean_predicted_where_not"] == pytest.approx(0.0)
    at_mean = score(np.array([0.15, 0.15, 0.15, 0.15 + 1e-9]), blocked)  # the mean of blocked
    assert at_mean["r2"] == pytest.approx(0.0, abs=1e-6)
    # predicting 0.2 everywhere: MSE = (0.04 + 0.04 + 0 + 0.04) / 4 = 0.03, variance 0.0275
    flat = score(np.array([0.2, 0.2, 0.2, 0.2 + 1e-9]), blocked)
    assert flat["r2"] == pytest.approx(1 - 0.03 / 0.0275, abs=1e-6)


@pytest.mark.slow  # collects, fits and writes: compiles the whole probe
def test_the_probe_end_to_end_writes_its_result(tmp_path):
    result = run_probe(Probe(hidden=("8x8",), train_episodes=20, test_episodes=10, steps=20, batch_size=64,
                             out=str(tmp_path)))
    saved = json.load(open(tmp_path / "probe.json"))
    assert saved == json.loads(json.dumps(result))
    assert saved["train_states"] == 500 and saved["test_states"] == 250
    assert set(saved["networks"]) == {"8x8"} and "r2" in saved["networks"]["8x8"]["test"]
    assert "20 Adam steps of 64" in format_probe(result).splitlines()[0]
    ceilings_only = dict(result, networks={})  # `--networks` empty: nothing was fitted, so no fit settings
    assert "Adam" not in format_probe(ceilings_only)


def test_standardised_inputs_have_zero_mean_and_unit_spread_on_the_training_set(monkeypatch):
    import demaddpg.tools.research.probe as probe

    seen = []
    real_fit = probe.fit
    monkeypatch.setattr(probe, "fit", lambda hidden, x, y, *a, **k: seen.append(x) or real_fit(hidden, x, y, *a, **k))
    probe.run_probe(Probe(hidden=("8x8",), train_episodes=20, test_episodes=10, steps=5, batch_size=64,
                          standardise=True))
    x = seen[0]
    varying = x.std(axis=0) > 1e-3
    np.testing.assert_allclose(x.mean(axis=0), 0.0, atol=1e-4)
    np.testing.assert_allclose(x.std(axis=0)[varying], 1.0, atol=1e-3)


def test_bad_probe_input_is_refused():
    with pytest.raises(ValueError, match="written like 64x64"):
        parse_hidden("64-64")
    with pytest.raises(ValueError, match="steps must be >= 1"):
        run_probe(Probe(steps=0))


def test_the_smoothed_blocked_amount_matches_the_normal_law_on_a_hand_worked_scene():
    # Body rule, one threatening bystander at (0.3, 0) from the VIP at the origin, one guard at
    # (0.15, d) beside the middle of the line of sight, the other guards and bystanders far away.
    # The guard's disc (radius r) meets the segment iff |d + ε_y| < r (ε_x keeps it between the
    # ends), so the smoothed amount is p Φ((r − d)/σ) − p Φ((−r − d)/σ), p = 0.01^(0.3/0.4).
    from types import SimpleNamespace

    from scipy.stats import norm

    from demaddpg.envs.scenarios import scenario_params
    from demaddpg.tools.research.probe import blocked_amount, smoothed_blocked

    p = scenario_params("random_landmarks", occlusion="body")
    r, d, sigma = p.guard_size, 0.05, 0.03
    guards = jnp.array([[0.15, d], [5.0, 5.0], [-5.0, 5.0], [5.0, -5.0]])
    bystanders = jnp.array([[0.3, 0.0]] + [[-3.0 - k, 3.0] for k in range(p.num_bystanders - 1)])
    states = SimpleNamespace(vip_pos=jnp.zeros((1, 2)), guard_pos=guards[None], bystander_pos=bystanders[None])
    chance = 0.01 ** (0.3 / p.threat_radius)
    assert float(blocked_amount(p, states.vip_pos[0], guards, bystanders)) == pytest.approx(chance, rel=1e-5)
    got = float(smoothed_blocked(p, states, sigma, jax.random.key(0), samples=8192)[0])
    expected = chance * (norm.cdf((r - d) / sigma) - norm.cdf((-r - d) / sigma))
    assert got == pytest.approx(expected, rel=0.03)
    # A resolution far finer than the scene gives back the exact amount.
    assert float(smoothed_blocked(p, states, 1e-6, jax.random.key(0), samples=8)[0]) == pytest.approx(chance, rel=1e-5)


@pytest.mark.slow  # issue 20's research tools: 10-18 s each cold; the fast suite keeps their unit tests
def test_the_ceiling_falls_as_the_resolution_coarsens_and_is_exact_at_a_fine_one():
    from demaddpg.tools.research.probe import probe_states, resolution_ceiling

    env = make("random_landmarks", action_space="goal", layout="reference")
    states, blocked = probe_states(env, jax.random.key(4), 40)
    ceiling = resolution_ceiling(env.params, states, blocked, (1e-6, 0.02, 0.08), jax.random.key(5))
    assert ceiling["1e-06"]["r2"] == pytest.approx(1.0, abs=1e-4)
    assert 1.0 > ceiling["0.02"]["r2"] > ceiling["0.08"]["r2"]


@pytest.mark.slow  # fits the relational networks: a minute
def test_the_probe_fits_the_entity_networks_and_reports_the_ceiling(tmp_path):
    result = run_probe(Probe(hidden=("8x8",), networks=("mlp", "entity", "entity-displacements"), train_episodes=20,
                             test_episodes=10, steps=5, batch_size=64, ceiling_sigmas=(0.02,)))
    assert set(result["networks"]) == {"8x8", "entity 8x8", "entity-displacements 8x8"}
    assert set(result["ceiling"]) == {"0.02"} and -1.0 <= result["ceiling"]["0.02"]["r2"] <= 1.0
    with pytest.raises(ValueError, match="valid networks: mlp, entity, entity-displacements"):
        run_probe(Probe(networks=("attention",)))
    with pytest.raises(ValueError, match="mlp network only"):
        run_probe(Probe(networks=("entity",), standardise=True, train_episodes=2, test_episodes=2))


@pytest.mark.slow  # issue 20's research tools: 10-18 s each cold; the fast suite keeps their unit tests
def test_the_probe_fits_the_line_of_sight_network():
    from demaddpg.algos.networks import LineOfSightCritic
    from demaddpg.envs import ObservationLayout
    from demaddpg.tools.research.probe import probe_model

    p = make("shopping_mall", threat_radius=0.5).params
    model = probe_model("los", (8,), p)
    assert isinstance(model, LineOfSightCritic) and model.action_dim == 0
    assert model.layout == ObservationLayout(4, 5, contact=0.1, radius=0.5)
    result = run_probe(Probe(hidden=("8x8",), networks=("los",), train_episodes=20, test_episodes=10, steps=5,
                             batch_size=64, ceiling_sigmas=()))
    assert set(result["networks"]) == {"los 8x8"} and np.isfinite(result["networks"]["los 8x8"]["test"]["r2"])
