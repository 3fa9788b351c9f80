"""Physics (SPEC §1.1) against hand-computed values."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from demaddpg.envs import physics


def test_contact_force_of_one_overlapping_pair_matches_hand_computation():
    pos = jnp.array([[0.0, 0.0], [0.1, 0.0]])
    size = jnp.array([0.08, 0.05])
    force = physics.contact_forces(pos, size, jnp.array([True, True]), jnp.array([True, True]))
    # dist 0.1, dist_min 0.13: penetration = 1e-3 * softplus(30) = 0.03 (+1e-3·log1p(e^-30));
    # force on a = 100 · (a − b)/|a − b| · 0.03 = (−3, 0), on b the opposite.
    penetration = 1e-3 * np.logaddexp(0.0, 30.0)
    np.testing.assert_allclose(force, [[-100 * penetration, 0.0], [100 * penetration, 0.0]], rtol=1e-5)


def test_contact_force_diagonal_pair_and_three_bodies_superpose():
    pos = jnp.array([[0.0, 0.0], [0.06, 0.08], [-0.05, 0.0]])
    size = jnp.array([0.05, 0.05, 0.05])
    ones = jnp.ones(3, bool)
    force = np.asarray(physics.contact_forces(pos, size, ones, ones))

    def pair(a, b):
        d = np.linalg.norm(np.subtract(a, b))
        pen = 1e-3 * np.logaddexp(0.0, -(d - 0.1) / 1e-3)
        return 100.0 * np.subtract(a, b) / d * pen

    p = np.asarray(pos)
    expected = np.array([pair(p[0], p[1]) + pair(p[0], p[2]), pair(p[1], p[0]) + pair(p[1], p[2]), pair(p[2], p[0]) + pair(p[2], p[1])])
    np.testing.assert_allclose(force, expected, rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(force.sum(axis=0), 0.0, atol=1e-5)  # Newton's third law


def test_non_colliding_and_immovable_entities():
    pos = jnp.array([[0.0, 0.0], [0.1, 0.0]])
    size = jnp.array([0.08, 0.05])
    both = jnp.array([True, True])
    no_collide = physics.contact_forces(pos, size, jnp.array([True, False]), both)
    np.testing.assert_array_equal(no_collide, 0.0)
    landmark = physics.contact_forces(pos, size, both, jnp.array([True, False]))
    assert float(landmark[0, 0]) == pytest.approx(-3.0, rel=1e-3)
    np.testing.assert_array_equal(landmark[1], 0.0)


def test_far_apart_pair_exerts_no_force():
    pos = jnp.array([[0.0, 0.0], [0.5, 0.0]])
    force = physics.contact_forces(pos, jnp.array([0.05, 0.05]), jnp.ones(2, bool), jnp.ones(2, bool))
    np.testing.assert_allclose(force, 0.0, atol=1e-30)


def test_coincident_entities_give_no_nan_and_no_force():
    pos = jnp.zeros((3, 2))
    size = jnp.full(3, 0.05)
    ones = jnp.ones(3, bool)
    force = physics.contact_forces(pos, size, ones, ones)
    assert np.all(np.isfinite(force))
    np.testing.assert_array_equal(force, 0.0)
    grad = jax.grad(lambda p: physics.contact_forces(p, size, ones, ones).sum())(pos)
    assert np.all(np.isfinite(grad))


def test_softplus_matches_numpy():
    x = np.linspace(-60.0, 60.0, 20001, dtype=np.float32)
    ref = np.logaddexp(0.0, x.astype(np.float64))
    got = np.asarray(physics.softplus(jnp.asarray(x)), np.float64)
    np.testing.assert_allclose(got, ref, rtol=2e-5, atol=1e-30)


def test_integration_step_velocity_first():
    pos, vel = jnp.array([[0.5, -0.5]]), jnp.array([[1.0, 0.0]])
    force = jnp.array([[2.0, -1.0]])
    new_pos, new_vel = physics.integrate(pos, vel, force, damping=0.25, dt=0.1)
    # v = (1, 0)·0.75 + (2, −1)·0.1 = (0.95, −0.1); p = (0.5, −0.5) + 0.1·v
    np.testing.assert_allclose(new_vel, [[0.95, -0.1]], rtol=1e-6)
    np.testing.assert_allclose(new_pos, [[0.595, -0.51]], rtol=1e-6)


def test_integration_clamps_to_max_speed_per_entity():
    pos = jnp.zeros((2, 2))
    vel = jnp.zeros((2, 2))
    force = jnp.array([[30.0, 40.0], [30.0, 40.0]])
    new_pos, new_vel = physics.integrate(pos, vel, force, max_speed=jnp.array([1.0, jnp.inf]))
    # entity 0: v = (3, 4), speed 5 > 1 → (0.6, 0.8); entity 1 has no limit
    np.testing.assert_allclose(new_vel, [[0.6, 0.8], [3.0, 4.0]], rtol=1e-6)
    np.testing.assert_allclose(new_pos, [[0.06, 0.08], [0.3, 0.4]], rtol=1e-6)


def test_physics_broadcasts_over_a_batch_axis():
    pos = jnp.array([[[0.0, 0.0], [0.1, 0.0]], [[0.0, 0.0], [0.0, 0.1]]])
    size = jnp.array([[0.08, 0.05]] * 2)
    ones = jnp.ones((2, 2), bool)
    batched = physics.contact_forces(pos, size, ones, ones)
    vmapped = jax.vmap(physics.contact_forces)(pos, size, ones, ones)
    np.testing.assert_allclose(batched, vmapped)
    np.testing.assert_allclose(batched[1, 0], [0.0, -3.0], rtol=1e-3)


def test_pair_contact_forces_match_the_general_rule_unbatched_vmapped_and_in_switch():
    pos = jax.random.uniform(jax.random.key(0), (3, 5, 15, 2)) * 0.5
    size = jnp.full((15,), 0.06)
    ones = jnp.ones(pos.shape[:-1], bool)
    # Each side jitted whole: eager dispatch would compile every primitive of it on its own.
    ref = jax.jit(physics.contact_forces)(pos, jnp.broadcast_to(size, pos.shape[:-1]), ones, ones)
    np.testing.assert_allclose(jax.jit(physics.pair_contact_forces)(pos[0, 0], size), ref[0, 0], rtol=1e-4, atol=1e-6)
    nested = jax.jit(jax.vmap(jax.vmap(physics.pair_contact_forces, in_axes=(0, None)), in_axes=(0, None)))(pos, size)
    np.testing.assert_allclose(nested, ref, rtol=1e-4, atol=1e-6)
    branch = lambda i, p: jax.lax.switch(i, [lambda q: physics.pair_contact_forces(q, size), lambda q: -q], p)
    switched = jax.jit(jax.vmap(branch))(jnp.zeros(5, jnp.int32), pos[0])
    np.testing.assert_allclose(switched, ref[0], rtol=1e-4, atol=1e-6)
    walls = jax.random.uniform(jax.random.key(1), (20, 2))
    solid = jnp.arange(20) < 17
    cross = jax.jit(jax.vmap(lambda p: physics.pair_contact_forces(p, size, walls, jnp.full(20, 0.05), solid)))(pos[0])
    every = jnp.concatenate([pos[0], jnp.broadcast_to(walls, (5, 20, 2))], axis=1)
    every_size = jnp.concatenate([jnp.broadcast_to(size, (5, 15)), jnp.full((5, 20), 0.05)], axis=1)
    collide = jnp.concatenate([jnp.ones((5, 15), bool), jnp.broadcast_to(solid, (5, 20))], axis=1)
    general = jax.jit(physics.contact_forces)(every, every_size, collide, jnp.ones_like(collide))[:, :15]
    np.testing.assert_allclose(nested[0] + cross, general, rtol=1e-4, atol=1e-6)
