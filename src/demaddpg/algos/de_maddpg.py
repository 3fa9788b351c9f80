"""DE-MADDPG (Algorithm 1 of Sheikh & Bölöni 2020): one global centralised critic Q_g(s, a_1..a_N)
learns the team reward r_g, one local critic Q_l,i(o_i, a_i) per agent learns r_l,i, and actor i
climbs Q_g,1(s, a_1..π_i(o_i)..a_N) + Q_l,i(o_i, π_i(o_i)) (eq. 2).

With `twin` (TD3) the global critic is a twin with the minimum target and target-policy
smoothing; with PER its minibatches are prioritised by the twins' mean |TD error|. The local
critics are plain DDPG critics on uniform minibatches, as in the paper.

Shape legend: B minibatch, N agents, O observation, A action, K twins of the global critic.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import optax
from flax import struct

from demaddpg.algos.common import (
    ACTOR_SALT, AlgoSpec, apply_twin_heads, central_action_rows, central_inputs, first_twin, global_bootstrap, init_actors,
    actor_actions, joint_with_own_policy, local_inputs, polyak, stacked_opt_init, stacked_step,
    target_actions, td_target,
)
from demaddpg.algos.networks import (
    Params, critic_apply, critic_from_first_preactivation, critic_heads, first_layer, init_stacked,
    target_critic_init,
)
from demaddpg.algos.replay import Replay, ReplayState, Transition, sample_uniform


@struct.dataclass
class Learner:
    """All parameters and optimiser states of one seed."""

    actors: Params
    """[N] stacked actors."""
    target_actors: Params
    actor_opt: optax.OptState
    global_critic: Params
    """[K] the global critic Q_g (a twin with TD3)."""
    target_global_critic: Params
    global_critic_opt: optax.OptState
    local_critics: Params
    """[N] local critics Q_l,i."""
    target_local_critics: Params
    local_critic_opt: optax.OptState
    multiplier: jax.Array | None = None
    """[] the Lagrange multiplier λ of `local_constraint` (None without one)."""


@functools.partial(jax.jit, static_argnums=0)  # called once per run; eagerly, every op would compile alone
def init(spec: AlgoSpec, key: jax.Array) -> Learner:
    """Fresh networks (SPEC §2 initialisation): targets are copies, target critics' outputs redrawn."""
    k_actor, k_global, k_global_target, k_local, k_local_target = jax.random.split(key, 5)
    critic_tx = spec.critic_optimiser
    actors = init_actors(spec, k_actor)
    global_critic = init_stacked(spec.global_critic_model, k_global, (spec.num_twins,), spec.central_input_dim)
    local_critics = init_stacked(spec.critic_model, k_local, (spec.num_agents,), spec.local_input_dim)
    return Learner(
        actors=actors, target_actors=actors,
        actor_opt=stacked_opt_init(spec.actor_optimiser, actors, 1),
        global_critic=global_critic, target_global_critic=target_critic_init(k_global_target, global_critic),
        global_critic_opt=stacked_opt_init(critic_tx, global_critic, 1),
        local_critics=local_critics, target_local_critics=target_critic_init(k_local_target, local_critics),
        local_critic_opt=stacked_opt_init(critic_tx, local_critics, 1),
        multiplier=None if spec.de_maddpg.local_constraint is None else jnp.float32(spec.de_maddpg.multiplier_init),
    )


def apply_local(spec: AlgoSpec, local_critics: Params, inputs: jax.Array) -> jax.Array:
    """local_critics: [N], inputs: [N, B, D] -> q: [N, B]."""
    return jax.vmap(lambda p, x: critic_apply(spec.critic_model, p, x))(local_critics, inputs)


def global_critic_loss(spec: AlgoSpec, global_critic: Params, learner: Learner, batch: Transition,
                       weights: jax.Array, key: jax.Array):
    """IS-weighted MSE of the global (twin) critic, summed over its heads -> (loss, |δ| of Q_g averaged
    over the twins: [B]).

    Each head h learns its own part of r_g (`global_bootstrap`), y_h = r_h + discount · Q'_h(s', a')
    with Q' the target twin whose Q'_g = Σ_h Q'_h is the smaller (TD3's minimum, taken on the sum)."""
    rewards, next_obs, discount = global_bootstrap(batch, spec.algorithm.gamma)  # [B, H]
    next_a = target_actions(spec, learner.target_actors, next_obs, key)
    next_q = apply_twin_heads(spec.global_critic_model, learner.target_global_critic,
                              central_inputs(spec, next_obs, next_a, batch.goal))  # [K, B, H]
    lowest = jnp.argmin(next_q.sum(-1), axis=0)  # [B]
    y = rewards + discount[:, None] * jnp.take_along_axis(next_q, lowest[None, :, None], axis=0)[0]  # [B, H]
    q = apply_twin_heads(spec.global_critic_model, global_critic,
                         central_inputs(spec, batch.obs, batch.actions, batch.goal))  # [K, B, H]
    delta = q - jax.lax.stop_gradient(y)
    loss = jnp.sum(jnp.mean(weights[:, None] * delta**2, axis=-2))
    return loss, jnp.abs(delta.sum(-1)).mean(axis=0)


def local_critic_loss(spec: AlgoSpec, local_critics: Params, learner: Learner, batch: Transition,
                      key: jax.Array | None = None) -> jax.Array:
    """Σ_i MSE of the local critics: y_i = r_l,i + γ (1 − term) Q'_l,i(o'_i, π'_i(o'_i)), clipped to
    `spec.local_target_range` when set (π' unsmoothed: TD3's tricks are the global critic's; `key` draws the
    discrete agents' sampled targets)."""
    next_a = target_actions(spec, learner.target_actors, batch.next_obs, key, smoothed=False)
    next_q = apply_local(spec, learner.target_local_critics, local_inputs(spec, batch.next_obs, next_a, batch.goal))
    y = td_target(batch.reward_local.T, batch.terminated[None], next_q, spec.algorithm.gamma)  # [N, B]
    if spec.local_target_range is not None:  # the returns that rewards in {0, −1} allow (HER's clipping)
        y = jnp.clip(y, *spec.local_target_range)
    q = apply_local(spec, local_critics, local_inputs(spec, batch.obs, batch.actions, batch.goal))
    return jnp.sum(jnp.mean((q - jax.lax.stop_gradient(y)) ** 2, axis=-1))


CRITIC_REWARDS = {"global": "global", "local": "local"}
"""The critics `state_critics` returns, each with the reward it learns: `global` (the team critic Q_g,1) r_g,
`local` (Q_l,i) r_l,i."""


def state_critics(spec: AlgoSpec, learner: Learner, obs: jax.Array, actions: jax.Array,
                  goal: jax.Array) -> dict[str, jax.Array]:
    """The critics at one state and joint action (what `demaddpg diagnose` reads): `global` Q_g,1(s, a) [],
    `local` Q_l,i(o_i, a_i) [N], and with `global_heads="threat"` also `global_blocked`, Q_g,1's head of the
    blocked threat T0 − T []. obs: [N, O], actions: [N, A], goal: [G]."""
    heads = critic_heads(spec.global_critic_model, first_twin(learner.global_critic),
                         central_inputs(spec, obs, actions, goal))  # [H]
    q_local = apply_local(spec, learner.local_critics, local_inputs(spec, obs[None], actions[None], goal[None]))[:, 0]
    critics = {"global": heads.sum(-1), "local": q_local}
    if spec.global_heads == 2:
        critics["global_blocked"] = heads[1]
    return critics


def critic_values(spec: AlgoSpec, learner: Learner, batch: Transition, own: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Q_g,1(s, a_1..own_i..a_N) and Q_l,i(o_i, own_i) for every agent i: ([N, B], [N, B]).

    own: [B, N, A] the agents' own actions; the others' come from the minibatch (eq. 2). Row i
    depends on own[:, i] only, so gradients of the sums reach each agent's own action alone.

    Agent i's joint input differs from the minibatch's only in a_i and the first layer is linear,
    so for the MLP its first pre-activation is the minibatch's plus (own_i − a_i) W_{a_i}: one
    first-layer product serves all N agents instead of N products on N joint inputs. The entity
    and los critics are applied to the N joint inputs.
    """
    critic = first_twin(learner.global_critic)
    if spec.de_maddpg.global_critic != "mlp":
        joint = joint_with_own_policy(batch.actions, own)  # [N(i), B, N, A]
        n = spec.num_agents
        obs = jnp.broadcast_to(batch.obs, (n,) + batch.obs.shape)
        goal = jnp.broadcast_to(batch.goal, (n,) + batch.goal.shape)
        q_global = critic_apply(spec.global_critic_model, critic, central_inputs(spec, obs, joint, goal))
    else:
        kernel, bias = first_layer(critic)
        shared = central_inputs(spec, batch.obs, batch.actions, batch.goal) @ kernel + bias  # [B, H]
        swapped = jnp.einsum("bna,nah->nbh", own - batch.actions, central_action_rows(spec, kernel))  # [N(i), B, H]
        q_global = critic_from_first_preactivation(critic, shared + swapped)
    q_local = apply_local(spec, learner.local_critics, local_inputs(spec, batch.obs, own, batch.goal))
    return q_global, q_local


def actor_objectives(spec: AlgoSpec, actors: Params, learner: Learner, batch: Transition,
                     key: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
    """Per-agent means over the batch of Q_g,1 and Q_l,i at the agents' policy actions: ([N], [N])."""
    q_global, q_local = critic_values(spec, learner, batch, actor_actions(spec, actors, batch.obs, key))
    return q_global.mean(-1), q_local.mean(-1)


def balance_scales(spec: AlgoSpec, learner: Learner, batch: Transition, own: jax.Array,
                   q_global: jax.Array, q_local: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Per-agent divisors ([N], [N], no gradient) that put the two critics on one scale in the actor objective.

    `weight` / `none`: 1 and 1 (the global term is then weighted by `global_weight`);
    `value-scale`: each critic's spread over the minibatch, sd_B(Q) (PopArt-like: values in units of their own spread);
    `grad-norm`: each critic's mean action-gradient size, mean_B ‖∇_{a_i} Q‖ at a_i = π_i(o_i).
    """
    if spec.de_maddpg.critic_balance == "value-scale":
        scales = (q_global.std(-1) + 1e-6, q_local.std(-1) + 1e-6)
    elif spec.de_maddpg.critic_balance == "grad-norm":
        grad_global = jax.grad(lambda a: critic_values(spec, learner, batch, a)[0].sum())(own)  # [B, N, A]
        grad_local = jax.grad(lambda a: critic_values(spec, learner, batch, a)[1].sum())(own)
        norm = lambda g: jnp.linalg.norm(g, axis=-1).mean(0) + 1e-6  # [N]
        scales = (norm(grad_global), norm(grad_local))
    else:
        ones = jnp.ones((spec.num_agents,))
        scales = (ones, ones)
    return jax.tree.map(jax.lax.stop_gradient, scales)


def actor_loss(spec: AlgoSpec, actors: Params, learner: Learner, batch: Transition,
               key: jax.Array | None = None) -> jax.Array:
    """−Σ_i mean_B (m_i w Q_g,1 / c_g,i + Q_l,i / c_l,i): eq. 2 with w = 1, c = 1 (`critic_balance="none"`) and m_i = 1;
    in a mixed game (`spec.global_team`) m_i = 0 for the opponents, whose actors ascend their local critic alone.

    Agent i's term depends on actor i only, so one gradient serves all. `key`: the discrete agents' samples.
    """
    own = actor_actions(spec, actors, batch.obs, key)
    q_global, q_local = critic_values(spec, learner, batch, own)
    c_global, c_local = balance_scales(spec, learner, batch, own, q_global, q_local)
    team = jnp.asarray(spec.global_team, jnp.float32) if spec.global_team else 1.0  # [N]
    if learner.multiplier is not None:  # the Lagrangian of max Q_g s.t. local return >= floor, normalised by 1 + λ
        weight_global, weight_local = constrained_weights(jax.lax.stop_gradient(learner.multiplier))
        return -jnp.sum(team * weight_global * q_global.mean(-1) / c_global + weight_local * q_local.mean(-1) / c_local)
    return -jnp.sum(team * spec.de_maddpg.global_weight * q_global.mean(-1) / c_global + q_local.mean(-1) / c_local)


def constrained_weights(multiplier: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(1 / (1 + λ), λ / (1 + λ)): the weights of Q_g and Q_l in the constrained actor objective."""
    return 1.0 / (1.0 + multiplier), multiplier / (1.0 + multiplier)


def dual_ascent(multiplier: jax.Array, floor: float, measured: jax.Array, lr: float) -> jax.Array:
    """λ <- max(0, λ + lr (floor − measured)): λ rises while the local return is below its floor, falls above it."""
    return jnp.maximum(0.0, multiplier + lr * (floor - measured))


def update_multiplier(spec: AlgoSpec, learner: Learner, episodes: jax.Array, local_sum: jax.Array) -> Learner:
    """One dual-ascent step of the multiplier from a segment's finished training episodes (`episodes` of them,
    their local returns summing to `local_sum`); unchanged when none finished or without a constraint."""
    if learner.multiplier is None:
        return learner
    measured = local_sum / jnp.maximum(episodes, 1)
    stepped = dual_ascent(learner.multiplier, spec.de_maddpg.local_constraint, measured, spec.de_maddpg.multiplier_lr)
    return learner.replace(multiplier=jnp.where(episodes > 0, stepped, learner.multiplier))


def global_critic_step(spec: AlgoSpec, learner: Learner, batch: Transition, weights: jax.Array, key: jax.Array):
    """One step of the global critic and its Polyak target -> (learner, |δ| [B], loss)."""
    (loss, td_abs), grads = jax.value_and_grad(global_critic_loss, argnums=1, has_aux=True)(
        spec, learner.global_critic, learner, batch, weights, key)
    critic, opt = stacked_step(spec.critic_optimiser, grads, learner.global_critic_opt,
                               learner.global_critic, 1)
    learner = learner.replace(global_critic=critic, global_critic_opt=opt,
                              target_global_critic=polyak(learner.target_global_critic, critic, spec.algorithm.tau))
    return learner, td_abs, loss


def local_and_actor_step(spec: AlgoSpec, learner: Learner, batch: Transition, key: jax.Array | None = None):
    """One step of the local critics, then of the actors, on one uniform minibatch; Polyak targets of both."""
    local_key = None if key is None else jax.random.fold_in(key, 2)
    local_loss, grads = jax.value_and_grad(local_critic_loss, argnums=1)(spec, learner.local_critics, learner, batch,
                                                                         local_key)
    critics, opt = stacked_step(spec.critic_optimiser, grads, learner.local_critic_opt,
                                learner.local_critics, 1)
    learner = learner.replace(local_critics=critics, local_critic_opt=opt,
                              target_local_critics=polyak(learner.target_local_critics, critics, spec.algorithm.tau))
    loss, grads = jax.value_and_grad(actor_loss, argnums=1)(spec, learner.actors, learner, batch, key)
    actors, opt = stacked_step(spec.actor_optimiser, grads, learner.actor_opt, learner.actors, 1)
    target_actors = polyak(learner.target_actors, actors, spec.algorithm.tau)
    learner = learner.replace(actors=actors, actor_opt=opt, target_actors=target_actors)
    return learner, {"local_critic_loss": local_loss, "actor_loss": loss}


def train_phase(spec: AlgoSpec, replay: Replay, learner: Learner, buffer: ReplayState, key: jax.Array,
                beta: jax.Array):
    """One training phase: `spec.rounds` times, the round's global-critic steps (prioritised under
    PER, priorities refreshed) then its local-critic + actor steps (uniform minibatches).

    With the paper's 4 global and 2 local steps a round is 2 global steps then 1 local + actor
    step: TD3's delayed policy update. Returns (learner, buffer, mean losses of the phase).
    """
    global_steps, local_steps = spec.critic_steps // spec.rounds, spec.actor_steps // spec.rounds

    def global_once(carry, key):
        learner, buffer = carry
        k_sample, k_smooth = jax.random.split(key)
        batch, slots, weights = replay.sample(buffer, k_sample, beta)
        learner, td_abs, loss = global_critic_step(spec, learner, batch, weights, k_smooth)
        return (learner, replay.update_priorities(buffer, slots, td_abs)), loss

    def one_round(carry, key):
        k_global, k_local = jax.random.split(key)
        (learner, buffer), global_losses = jax.lax.scan(global_once, carry, jax.random.split(k_global, global_steps))

        def local_once(learner, key):
            return local_and_actor_step(spec, learner, sample_uniform(buffer, key, spec.batch_size).batch,
                                        jax.random.fold_in(key, ACTOR_SALT))

        learner, losses = jax.lax.scan(local_once, learner, jax.random.split(k_local, local_steps))
        return (learner, buffer), {"critic_loss": global_losses.mean(), **jax.tree.map(jnp.mean, losses)}

    (learner, buffer), losses = jax.lax.scan(one_round, (learner, buffer), jax.random.split(key, spec.rounds))
    return learner, buffer, jax.tree.map(jnp.mean, losses)
