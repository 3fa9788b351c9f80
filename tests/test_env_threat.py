"""Threat model and rewards (SPEC §1.3) against hand values and a brute-force reference."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from demaddpg.envs import entangled_reward, local_reward, make, threat


@pytest.mark.parametrize(
    "d, p", [(0.05, 1.0), (0.15, 0.1778), (0.2, 0.1000), (0.3, 0.0316), (0.4, 0.0100), (0.41, 0.0)]
)
def test_attack_chance_spec_values(d, p):
    assert float(threat.attack_chance(d)) == pytest.approx(p, abs=5e-5)


VIP = jnp.array([0.0, 0.0])
BYSTANDER = jnp.array([[0.4, 0.0]])


@pytest.mark.parametrize(
    "guard, center, body",
    [
        ((0.2, 0.0), True, True),  # on the segment
        ((0.2, 0.1), False, False),  # beside it, beyond a guard's radius
        ((0.2, 0.05), False, True),  # off the centre line, but its disc covers the segment
        ((0.6, 0.0), False, False),  # behind the bystander
        ((-0.2, 0.0), False, False),  # beyond the VIP
        ((0.4 - 1e-3, 1e-4), True, True),  # just in front of the bystander
    ],
)
def test_occlusion_cases_for_both_rules(guard, center, body):
    guards = jnp.array([guard])
    assert bool(threat.blocked_by(VIP, guards, BYSTANDER, rule="center")[0]) is center
    assert bool(threat.blocked_by(VIP, guards, BYSTANDER, rule="body")[0]) is body


def test_unknown_occlusion_rule_is_rejected():
    with pytest.raises(ValueError, match="center, body"):
        threat.blocked_by(VIP, jnp.zeros((1, 2)), BYSTANDER, rule="ray")


def brute_force_threat(vip, guards, bystanders, rule, guard_size=0.08, contact=0.1, radius=0.4):
    """Independent float64 reference: explicit loops over bystanders and guards."""
    survive = 1.0
    for k in bystanders:
        d = math.dist(k, vip)
        p = 0.0 if d > radius else (1.0 if d < contact else 0.01 ** (d / radius))
        blocked = False
        for g in guards:
            if rule == "center":
                lhs, rhs = math.dist(k, vip), math.dist(g, vip) + math.dist(k, g)
                blocked |= abs(lhs - rhs) <= 1e-8 + 0.01 * abs(rhs)
            else:
                sx, sy = vip[0] - k[0], vip[1] - k[1]
                t = ((g[0] - k[0]) * sx + (g[1] - k[1]) * sy) / (sx * sx + sy * sy)
                t = min(max(t, 0.0), 1.0)
                blocked |= math.dist(g, (k[0] + t * sx, k[1] + t * sy)) < guard_size
        survive *= 1.0 - (0.0 if blocked else p)
    return 1.0 - survive


@pytest.mark.parametrize("rule", ["center", "body"])
def test_residual_threat_matches_brute_force_on_random_states(rule):
    rng = np.random.default_rng(0)
    fn = jax.jit(jax.vmap(lambda v, g, b: threat.residual_threat(v, g, b, rule=rule)))
    vips = rng.uniform(-0.2, 0.2, (300, 2))
    bystanders = vips[:, None, :] + rng.uniform(-0.45, 0.45, (300, 10, 2))
    # half the guards are put on a line of sight, so blocking really happens
    alongside = rng.uniform(0.2, 0.8, (300, 4, 1))
    guards = vips[:, None, :] + alongside * (bystanders[:, :4, :] - vips[:, None, :])
    guards[:, 2:] += rng.uniform(-0.1, 0.1, (300, 2, 2))
    got = np.asarray(fn(jnp.asarray(vips, jnp.float32), jnp.asarray(guards, jnp.float32), jnp.asarray(bystanders, jnp.float32)))
    want = np.array([brute_force_threat(v, g, b, rule) for v, g, b in zip(vips, guards, bystanders)])
    unprotected = np.array([brute_force_threat(v, [], b, rule) for v, b in zip(vips, bystanders)])
    assert np.mean(want < unprotected - 1e-3) > 0.3  # the sample really exercises occlusion
    # the centre rule's thin ellipse is a float boundary: allow a rare borderline flip
    close = np.isclose(got, want, atol=2e-5)
    assert close.mean() >= 0.99, np.flatnonzero(~close)


def test_unprotected_threat_and_nothing_in_range():
    bystanders = jnp.array([[0.3, 0.0], [0.0, 0.2], [0.9, 0.9]])
    expected = 1.0 - (1.0 - 0.01**0.75) * (1.0 - 0.1)
    assert float(threat.unprotected_threat(VIP, bystanders)) == pytest.approx(expected, rel=1e-5)
    assert float(threat.residual_threat(VIP, jnp.array([[5.0, 5.0]]), bystanders)) == pytest.approx(expected, rel=1e-5)
    assert float(threat.unprotected_threat(VIP, jnp.array([[0.5, 0.0]]))) == 0.0


def test_local_reward_band_edges_are_inclusive():
    offsets = jnp.array([[0.2, 0.0], [0.0, 0.4], [0.19, 0.0], [0.0, -0.41], [0.3, 0.0], [0.0, 0.0]])
    np.testing.assert_array_equal(local_reward(offsets, jnp.zeros(2)), [0, 0, -1, -1, 0, -1])
    np.testing.assert_array_equal(local_reward(offsets, jnp.zeros(2), band_min=0.1, band_max=0.3), [0, -1, 0, -1, 0, -1])


@pytest.mark.parametrize(
    "scenario, alpha",
    [("random_landmarks", 0.667), ("shopping_mall", 0.8), ("street", 0.714), ("pie_in_the_face", 0.889)],
)
def test_entangled_reward_uses_the_scenario_alpha_and_global_is_minus_threat(scenario, alpha):
    env = make(scenario)
    assert env.alpha == alpha
    _, state = env.reset(jax.random.key(3))
    # push guards to known distances so that the local rewards differ
    state = state.replace(guard_pos=state.vip_pos + jnp.array([[0.3, 0.0], [0.0, 0.5], [-0.1, 0.0], [0.0, -0.25]]))
    actions = jnp.zeros((4, 2))
    _, nxt, reward, _, info = jax.jit(env.step)(jax.random.key(4), state, actions)
    residual = threat.residual_threat(nxt.vip_pos, nxt.guard_pos, nxt.bystander_pos)
    assert float(reward.global_) == pytest.approx(-float(residual), abs=1e-7)
    assert float(info["residual_threat"]) == pytest.approx(float(residual), abs=1e-7)
    expected_local = np.where((np.linalg.norm(nxt.guard_pos - nxt.vip_pos, axis=1) >= 0.2)
                              & (np.linalg.norm(nxt.guard_pos - nxt.vip_pos, axis=1) <= 0.4), 0.0, -1.0)
    np.testing.assert_array_equal(reward.local, expected_local)
    np.testing.assert_allclose(reward.total, alpha * float(reward.global_) + (1 - alpha) * expected_local, rtol=1e-6)
    assert float(info["guards_in_band"]) == pytest.approx(np.mean(expected_local == 0.0))
    np.testing.assert_allclose(entangled_reward(-0.5, jnp.array([0.0, -1.0]), 0.25), [-0.125, -0.875])


def test_alpha_override():
    assert make("street", alpha=0.5).alpha == 0.5


_coords = st.floats(-0.5, 0.5, allow_nan=False, width=32)


def _points(n):
    return st.lists(st.tuples(_coords, _coords), min_size=n, max_size=n)


_threat = jax.jit(threat.residual_threat, static_argnames=("rule",))


@settings(max_examples=60, deadline=None)
@given(guards=_points(3), extra=_points(1), bystanders=_points(6), rule=st.sampled_from(["center", "body"]))
def test_threat_invariants(guards, extra, bystanders, rule):
    """0 <= T <= T0 <= 1, and one more guard never raises the residual threat."""
    vip = jnp.zeros(2)
    g, b = jnp.asarray(guards), jnp.asarray(bystanders)
    t = float(_threat(vip, g, b, rule=rule))
    t0 = float(threat.unprotected_threat(vip, b))
    more = float(_threat(vip, jnp.concatenate([g, jnp.asarray(extra)]), b, rule=rule))
    assert 0.0 <= t <= t0 + 1e-6 <= 1.0 + 1e-6
    assert more <= t + 1e-6
