"""Shared math of the algorithm family, written once: the algorithm specification, learner state,
critic inputs, TD targets, target-policy smoothing, Polyak averaging and per-network optimisers.

Shape legend: B minibatch, N agents, O observation, A action, G goal (scenario one-hot),
K critics of a twin (1 or 2), D critic input.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import optax
from flax import struct

from demaddpg.algos.buffer import Transition
from demaddpg.algos.networks import MLP, Params, actor_apply, critic_apply, init_stacked, target_critic_init


@dataclass(frozen=True)
class AlgoSpec:
    """Static description of one variant (hashable: it closes over jitted functions)."""

    num_agents: int
    obs_dim: int
    action_dim: int
    goal_dim: int
    hidden: tuple[int, ...]
    decomposed: bool
    """DE-MADDPG: a global critic on r_g plus per-agent local critics on r_l,i."""
    centralised: bool
    """Agent critics read all observations and actions (maddpg, matd3) instead of their own."""
    twin: bool
    """Twin critics with the minimum target (the global critic for de_maddpg, agent critics otherwise)."""
    smoothing: bool
    """Target-policy smoothing in the targets of the twin critics."""
    per: bool
    """Prioritised replay for the critic steps (the global critic for de_maddpg)."""
    uvfa: bool
    """Critics also read the goal one-hot."""
    critic_steps: int
    """Critic steps per training phase and parallel env (global critic for de_maddpg)."""
    actor_steps: int
    """Actor steps (with de_maddpg: local critic + actor) per training phase and parallel env."""
    global_term: bool = True
    """de_maddpg: the actor also climbs the global critic (off: independent DDPG on r_l)."""
    batch_size: int = 2048
    gamma: float = 0.95
    tau: float = 0.01
    actor_lr: float = 1e-3
    critic_lr: float = 1e-3
    grad_clip: float = 0.5
    target_noise: float = 0.2
    target_noise_clip: float = 0.5
    per_alpha: float = 0.6
    per_eps: float = 1e-6

    @property
    def policy_delay(self) -> int:
        return self.critic_steps // self.actor_steps

    @property
    def num_twins(self) -> int:
        return 2 if self.twin else 1

    @property
    def agent_critic_twins(self) -> int:
        """K of the per-agent critics: de_maddpg's local critics are single (paper: plain DDPG)."""
        return 1 if self.decomposed else self.num_twins

    @property
    def actor_model(self) -> MLP:
        return MLP(hidden=self.hidden, out=self.action_dim)

    @property
    def critic_model(self) -> MLP:
        return MLP(hidden=self.hidden, out=1)

    @property
    def local_input_dim(self) -> int:
        return self.obs_dim + self.action_dim + (self.goal_dim if self.uvfa else 0)

    @property
    def central_input_dim(self) -> int:
        return self.num_agents * (self.obs_dim + self.action_dim) + (self.goal_dim if self.uvfa else 0)

    @property
    def agent_critic_input_dim(self) -> int:
        return self.central_input_dim if self.centralised and not self.decomposed else self.local_input_dim


@struct.dataclass
class Learner:
    """All parameters and optimiser states of one seed."""

    actors: Params
    """[N] stacked actors."""
    target_actors: Params
    actor_opt: optax.OptState
    critics: Params
    """[N, K] agent critics: the baselines' critics, or de_maddpg's local critics (K = 1)."""
    target_critics: Params
    critic_opt: optax.OptState
    global_critic: Params | None
    """[K] de_maddpg's global (twin) critic; None for the baselines."""
    target_global_critic: Params | None
    global_opt: optax.OptState | None


def optimiser(lr: float, clip: float) -> optax.GradientTransformation:
    return optax.chain(optax.clip_by_global_norm(clip), optax.adam(lr))


def _vmap_n(fn, depth: int):
    for _ in range(depth):
        fn = jax.vmap(fn)
    return fn


def stacked_opt_init(tx: optax.GradientTransformation, params: Params, depth: int) -> optax.OptState:
    """One optimiser state per network of a stack with `depth` leading axes (clipping is per network)."""
    return _vmap_n(tx.init, depth)(params)


def stacked_opt_step(tx, grads: Params, opt_state, params: Params, depth: int):
    """Apply one optimiser step to every network of a stack -> (params, opt_state)."""

    def one(g, s, p):
        updates, s = tx.update(g, s, p)
        return optax.apply_updates(p, updates), s

    return _vmap_n(one, depth)(grads, opt_state, params)


def polyak(target: Params, online: Params, tau: float) -> Params:
    """Soft target update: target <- tau * online + (1 - tau) * target."""
    return optax.incremental_update(online, target, tau)


def td_target(reward: jax.Array, terminated: jax.Array, next_q: jax.Array, gamma: float) -> jax.Array:
    """y = r + γ (1 − term) Q'(s', a'): bootstraps through truncation, not through termination."""
    return reward + gamma * (1.0 - terminated) * next_q


def smooth_target_actions(key: jax.Array, actions: jax.Array, sigma: float, clip: float) -> jax.Array:
    """TD3 smoothing: a' + clip(N(0, σ), −c, c), then clipped to the action bounds [−1, 1]."""
    noise = jnp.clip(sigma * jax.random.normal(key, actions.shape), -clip, clip)
    return jnp.clip(actions + noise, -1.0, 1.0)


def init_learner(spec: AlgoSpec, key: jax.Array) -> Learner:
    """Fresh networks (SPEC §2 initialisation); targets are copies, target critics' outputs redrawn."""
    keys = jax.random.split(key, 6)
    n = spec.num_agents
    actor_tx = optimiser(spec.actor_lr, spec.grad_clip)
    critic_tx = optimiser(spec.critic_lr, spec.grad_clip)
    actors = init_stacked(spec.actor_model, keys[0], (n,), spec.obs_dim)
    critics = init_stacked(spec.critic_model, keys[1], (n, spec.agent_critic_twins), spec.agent_critic_input_dim)
    global_critic = target_global = global_opt = None
    if spec.decomposed:
        global_critic = init_stacked(spec.critic_model, keys[2], (spec.num_twins,), spec.central_input_dim)
        target_global = target_critic_init(keys[3], global_critic)
        global_opt = stacked_opt_init(critic_tx, global_critic, 1)
    return Learner(
        actors=actors,
        target_actors=actors,
        actor_opt=stacked_opt_init(actor_tx, actors, 1),
        critics=critics,
        target_critics=target_critic_init(keys[4], critics),
        critic_opt=stacked_opt_init(critic_tx, critics, 2),
        global_critic=global_critic,
        target_global_critic=target_global,
        global_opt=global_opt,
    )


def policy_actions(spec: AlgoSpec, actors: Params, obs: jax.Array) -> jax.Array:
    """Deterministic actions of all agents. obs: [..., N, O] -> [..., N, A]."""
    lead = obs.shape[:-2]
    flat = obs.reshape((-1,) + obs.shape[-2:])
    per_agent = jax.vmap(lambda p, o: actor_apply(spec.actor_model, p, o), in_axes=(0, 1), out_axes=1)
    return per_agent(actors, flat).reshape(lead + (spec.num_agents, spec.action_dim))


def _with_goal(spec: AlgoSpec, x: jax.Array, goal: jax.Array) -> jax.Array:
    return jnp.concatenate([x, goal], axis=-1) if spec.uvfa else x


def local_inputs(spec: AlgoSpec, obs: jax.Array, actions: jax.Array, goal: jax.Array) -> jax.Array:
    """Per-agent critic inputs (o_i, a_i[, g]). obs: [B, N, O], actions: [B, N, A], goal: [B, G] -> [N, B, D]."""
    goal = jnp.broadcast_to(goal[:, None, :], obs.shape[:2] + goal.shape[-1:])
    x = _with_goal(spec, jnp.concatenate([obs, actions], axis=-1), goal)
    return jnp.swapaxes(x, 0, 1)


def central_inputs(spec: AlgoSpec, obs: jax.Array, actions: jax.Array, goal: jax.Array) -> jax.Array:
    """Centralised critic input (s, a_1..a_N[, g]). obs: [..., N, O], actions: [..., N, A], goal: [..., G] -> [..., D]."""
    lead = obs.shape[:-2]
    x = jnp.concatenate([obs.reshape(lead + (-1,)), actions.reshape(lead + (-1,))], axis=-1)
    return _with_goal(spec, x, goal)


def agent_critic_inputs(spec: AlgoSpec, obs, actions, goal) -> jax.Array:
    """Inputs of the [N, K] agent critics -> [N, B, D]."""
    if spec.centralised and not spec.decomposed:
        x = central_inputs(spec, obs, actions, goal)
        return jnp.broadcast_to(x[None], (spec.num_agents,) + x.shape)
    return local_inputs(spec, obs, actions, goal)


def apply_agent_critics(spec: AlgoSpec, critics: Params, inputs: jax.Array) -> jax.Array:
    """critics: [N, K], inputs: [N, B, D] -> q: [N, K, B]."""
    one = lambda p, x: critic_apply(spec.critic_model, p, x)
    return jax.vmap(jax.vmap(one, in_axes=(0, None)), in_axes=(0, 0))(critics, inputs)


def apply_global_critic(spec: AlgoSpec, global_critic: Params, inputs: jax.Array) -> jax.Array:
    """global_critic: [K], inputs: [..., D] -> q: [K, ...]."""
    return jax.vmap(lambda p: critic_apply(spec.critic_model, p, inputs))(global_critic)


def target_actions(spec: AlgoSpec, learner: Learner, next_obs: jax.Array, key: jax.Array, smooth: bool) -> jax.Array:
    """π'(o') for all agents, optionally smoothed (TD3). next_obs: [B, N, O] -> [B, N, A]."""
    a = policy_actions(spec, learner.target_actors, next_obs)
    if smooth:
        a = smooth_target_actions(key, a, spec.target_noise, spec.target_noise_clip)
    return a


def agent_critic_loss(spec: AlgoSpec, critics: Params, learner: Learner, batch: Transition, reward: jax.Array,
                      weights: jax.Array, key: jax.Array):
    """MSE of the [N, K] agent critics on `reward: [B, N]` -> (loss, |δ| averaged over N and K: [B]).

    y_i = r_i + γ (1 − term) min_k Q'_{i,k}(x'_i, π'(o')) (paper eq. 3; min over twins with TD3).
    """
    smooth = spec.smoothing and not spec.decomposed
    next_a = target_actions(spec, learner, batch.next_obs, key, smooth)
    next_q = apply_agent_critics(spec, learner.target_critics, agent_critic_inputs(spec, batch.next_obs, next_a, batch.goal))
    y = td_target(reward.T, batch.terminated[None], next_q.min(axis=1), spec.gamma)  # [N, B]
    q = apply_agent_critics(spec, critics, agent_critic_inputs(spec, batch.obs, batch.actions, batch.goal))
    delta = q - jax.lax.stop_gradient(y)[:, None, :]
    loss = jnp.sum(jnp.mean(weights * delta**2, axis=-1))
    return loss, jnp.abs(delta).mean(axis=(0, 1))


def global_critic_loss(spec: AlgoSpec, global_critic: Params, learner: Learner, batch: Transition,
                       weights: jax.Array, key: jax.Array):
    """(IS-weighted) MSE of the global critic(s) -> (loss, mean over twins of |δ|: [B]).

    y_g = r_g + γ (1 − term) min_k Q'_{g,k}(s', π'(o')) (Algorithm 1).
    """
    next_a = target_actions(spec, learner, batch.next_obs, key, spec.smoothing)
    next_q = apply_global_critic(spec, learner.target_global_critic, central_inputs(spec, batch.next_obs, next_a, batch.goal))
    y = td_target(batch.reward_global, batch.terminated, next_q.min(axis=0), spec.gamma)
    q = apply_global_critic(spec, global_critic, central_inputs(spec, batch.obs, batch.actions, batch.goal))
    delta = q - jax.lax.stop_gradient(y)[None]
    loss = jnp.sum(jnp.mean(weights * delta**2, axis=-1))
    return loss, jnp.abs(delta).mean(axis=0)


def actor_losses(spec: AlgoSpec, actors: Params, learner: Learner, batch: Transition) -> jax.Array:
    """Per-agent actor losses −mean_B [Q_g,1(s, a_1..π_i(o_i)..a_N) + Q_i,1(x_i with a_i = π_i(o_i))]: [N].

    Paper eq. 2; other agents' actions come from the minibatch; the global term exists for
    de_maddpg only (its first twin, as in TD3).
    """
    n = spec.num_agents
    a_pi = policy_actions(spec, actors, batch.obs)  # [B, N, A]
    own = jnp.eye(n, dtype=bool)[:, None, :, None]  # [N(i), 1, N, 1]: agent i's slot
    joint = jnp.where(own, a_pi[None], batch.actions[None])  # [N(i), B, N, A]
    if spec.centralised and not spec.decomposed:
        inputs = jax.vmap(lambda a: central_inputs(spec, batch.obs, a, batch.goal))(joint)
    else:
        inputs = local_inputs(spec, batch.obs, a_pi, batch.goal)
    q = apply_agent_critics(spec, learner.critics, inputs)[:, 0]  # [N, B]
    if spec.decomposed and spec.global_term:
        first = jax.tree.map(lambda x: x[0], learner.global_critic)
        q_global = jax.vmap(lambda a: critic_apply(spec.critic_model, first, central_inputs(spec, batch.obs, a, batch.goal)))(joint)
        q = q + q_global
    return -jnp.mean(q, axis=-1)


def actor_loss(spec: AlgoSpec, actors: Params, learner: Learner, batch: Transition) -> jax.Array:
    """Σ_i of `actor_losses`: agent i's term depends on actor i only, so one gradient serves all."""
    return jnp.sum(actor_losses(spec, actors, learner, batch))


def update_agent_critics(spec: AlgoSpec, learner: Learner, batch: Transition, reward: jax.Array,
                         weights: jax.Array, key: jax.Array):
    """One step of the [N, K] agent critics and their Polyak targets -> (learner, |δ| [B], loss)."""
    (loss, td), grads = jax.value_and_grad(agent_critic_loss, argnums=1, has_aux=True)(
        spec, learner.critics, learner, batch, reward, weights, key)
    tx = optimiser(spec.critic_lr, spec.grad_clip)
    critics, opt = stacked_opt_step(tx, grads, learner.critic_opt, learner.critics, 2)
    learner = learner.replace(critics=critics, critic_opt=opt, target_critics=polyak(learner.target_critics, critics, spec.tau))
    return learner, td, loss


def update_global_critic(spec: AlgoSpec, learner: Learner, batch: Transition, weights: jax.Array, key: jax.Array):
    """One step of the global (twin) critic and its Polyak target -> (learner, |δ| [B], loss)."""
    (loss, td), grads = jax.value_and_grad(global_critic_loss, argnums=1, has_aux=True)(
        spec, learner.global_critic, learner, batch, weights, key)
    tx = optimiser(spec.critic_lr, spec.grad_clip)
    critic, opt = stacked_opt_step(tx, grads, learner.global_opt, learner.global_critic, 1)
    learner = learner.replace(global_critic=critic, global_opt=opt,
                              target_global_critic=polyak(learner.target_global_critic, critic, spec.tau))
    return learner, td, loss


def update_actors(spec: AlgoSpec, learner: Learner, batch: Transition):
    """One step of every actor (each its own Adam and clip) and their Polyak targets -> (learner, loss)."""
    loss, grads = jax.value_and_grad(actor_loss, argnums=1)(spec, learner.actors, learner, batch)
    tx = optimiser(spec.actor_lr, spec.grad_clip)
    actors, opt = stacked_opt_step(tx, grads, learner.actor_opt, learner.actors, 1)
    learner = learner.replace(actors=actors, actor_opt=opt, target_actors=polyak(learner.target_actors, actors, spec.tau))
    return learner, loss
