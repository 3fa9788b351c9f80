"""Math shared by every algorithm, written once: the static spec, network stacks and their
optimisers, critic inputs, TD targets, target-policy smoothing and Polyak averaging.

Each algorithm's own update (targets, losses, actor objective, phase schedule) lives in its
own file: `de_maddpg.py` and `baselines.py`.

Shape legend: B minibatch, N agents, O observation, A action, G goal (scenario one-hot),
K critics of a twin (1 or 2), D critic input.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import optax

from demaddpg.algos.actions import (action_masks, by_kind, greedy_one_hot, sample_one_hot,
                                    straight_through_sample)
from demaddpg.algos.options import AlgorithmOptions, DEMADDPGOptions
from demaddpg.algos.networks import (
    MLP, EntityCritic, FeatureMLP, LineOfSightCritic, Params, actor_apply, critic_apply, critic_heads, init_stacked,
)

GLOBAL_CRITIC_NETWORKS = ("mlp", "entity", "los")
"""de_maddpg's global critic networks: the paper's MLP, `EntityCritic`, `LineOfSightCritic`."""
GLOBAL_HEADS = ("one", "threat")
"""What the global critic's heads learn: r_g (the paper), or its two parts −T0 and T0 − T (`Transition.reward_blocked`)."""
ACTOR_SALT = 7
"""Folded into a key the actor step already has, for the discrete agents' Gumbel samples (no other draw changes)."""
ACTOR_FEATURES = ("none", "los")
"""What the actors read besides their observation: nothing (the paper), or `layout.own_features` (`FeatureMLP`)."""


@dataclass(frozen=True)
class AlgoSpec:
    """Static description of one variant (hashable: jitted functions close over it): the algorithm's own
    options as the config holds them, and what the environment and the schedule fix."""

    algorithm: AlgorithmOptions
    """The algorithm, its flags, networks, optimisers and TD3's tricks."""
    num_agents: int
    obs_dim: int
    action_dim: int
    goal_dim: int
    critic_steps: int
    """Critic steps per training phase (de_maddpg: global critic), all parallel envs included."""
    actor_steps: int
    """Actor steps per training phase (de_maddpg: local critics + actors), all parallel envs included."""
    batch_size: int = 2048
    de_maddpg: DEMADDPGOptions = DEMADDPGOptions()
    """de_maddpg's two critics (ignored by the baselines)."""
    local_target_range: tuple[float, float] | None = None
    """de_maddpg: (low, high) that the local critics' TD targets are clipped to; None: not clipped (the paper)."""
    num_visible: int = 0
    """Bystanders in each observation (the built-in layout: `layout.num_visible`; 0 without a layout)."""
    layout: Any = None
    """The environment's reader of the observation (`envs.ObservationLayout`, hashable, equal by value),
    handed in by whoever builds the spec; needed by the entity and los critics and the los actor features."""
    action_sizes: tuple[int, ...] = ()
    """Each agent's action size where agents differ or act discretely (`algos.actions`); () for N continuous
    agents of `action_dim` each (the built-in scenes)."""
    discrete: tuple[bool, ...] = ()
    """Which agents act discretely (a one-hot over their `action_sizes[i]` choices); () for none."""
    global_team: tuple[bool, ...] = ()
    """de_maddpg, a mixed game (`--team`): which agents' actors ascend the global critic (the others ascend their
    local critic alone); () for every agent."""
    available_in_obs: bool = False
    """The env reports which actions are available (SMAX, Hanabi): the last `action_dim` entries of every agent's
    observation are its availability mask, 1 where a choice may be taken (`envs.jax_env.JaxEnv`); an actor never
    chooses, samples or differentiates an unavailable one (`action_mask`)."""

    def replace(self, **changes) -> AlgoSpec:
        """A copy with fields changed, the options of `algorithm` and `de_maddpg` by their own names
        (`spec.replace(gamma=0.9, global_weight=3.0, critic_steps=2)`; ValueError naming an unknown one)."""
        groups = {"algorithm": {}, "de_maddpg": {}}
        own = {}
        for name, value in changes.items():
            group = next((g for g in groups if name in _FIELDS[g]), None)
            if group is None and name not in _FIELDS["spec"]:
                raise ValueError(f"AlgoSpec has no option {name!r}")
            (groups[group] if group else own)[name] = value
        own.update({g: dataclasses.replace(getattr(self, g), **fields) for g, fields in groups.items() if fields})
        return dataclasses.replace(self, **own)

    @property
    def actor_optimiser(self) -> optax.GradientTransformation:
        return optimiser(self.algorithm.actor_lr, self.algorithm.grad_clip)

    @property
    def critic_optimiser(self) -> optax.GradientTransformation:
        return optimiser(self.algorithm.critic_lr, self.algorithm.grad_clip)

    @property
    def masked_actions(self) -> bool:
        """Whether some agent uses less than `action_dim` continuous entries, acts discretely or has actions that
        may be unavailable."""
        return self.available_in_obs or (
            bool(self.action_sizes) and (any(self.discrete) or min(self.action_sizes) < self.action_dim))

    @property
    def any_discrete(self) -> bool:
        return any(self.discrete)

    def action_layout(self) -> tuple[jax.Array, jax.Array]:
        """(mask [N, A] float32, discrete [N] bool) of `algos.actions`."""
        sizes = self.action_sizes or (self.action_dim,) * self.num_agents
        discrete = self.discrete or (False,) * self.num_agents
        return jnp.asarray(action_masks(sizes, self.action_dim)), jnp.asarray(discrete, bool)

    def action_mask(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        """(mask, discrete) of the actions open at `obs` [..., N, O]: `action_layout`'s padding mask [N, A], times the
        availability mask the observation ends with where the env reports one ([..., N, A])."""
        mask, discrete = self.action_layout()
        if self.available_in_obs:
            mask = mask * obs[..., -self.action_dim:]
        return mask, discrete

    @property
    def twin(self) -> bool:
        """Twin critics with the minimum target and target-policy smoothing (TD3): de_maddpg's global
        critic, or the baselines' per-agent critics."""
        return self.algorithm.twin

    @property
    def centralised(self) -> bool:
        """Baselines whose critics read the joint observation and action (MADDPG, MATD3)."""
        return self.algorithm.algo in ("maddpg", "matd3")

    @property
    def num_twins(self) -> int:
        return 2 if self.twin else 1

    @property
    def rounds(self) -> int:
        """A phase is `rounds` repetitions of (critic_steps/rounds critic steps, actor_steps/rounds actor steps)."""
        return math.gcd(self.critic_steps, self.actor_steps)

    def _layout(self, what: str):
        if self.layout is None:
            raise ValueError(f"{what} reads the observation's layout: build the AlgoSpec with layout= "
                             "(envs.observation_layout(env) for the built-in scenarios)")
        return self.layout

    @property
    def actor_model(self) -> MLP | FeatureMLP:
        if self.algorithm.actor_features == "los":
            return FeatureMLP(hidden=self.algorithm.hidden, out=self.action_dim,
                              layout=self._layout("actor_features='los'"))
        if self.algorithm.actor_features != "none":
            raise ValueError(f"unknown actor_features {self.algorithm.actor_features!r}; "
                             f"valid: {', '.join(ACTOR_FEATURES)}")
        return MLP(hidden=self.algorithm.hidden, out=self.action_dim)

    @property
    def critic_model(self) -> MLP:
        return MLP(hidden=self.algorithm.hidden, out=1)

    @property
    def global_critic_model(self) -> MLP | EntityCritic | LineOfSightCritic:
        """de_maddpg's global critic network (the baselines' centralised critics are `critic_model`)."""
        shape = dict(num_agents=self.num_agents, obs_dim=self.obs_dim, action_dim=self.action_dim,
                     hidden=self.algorithm.hidden, out=self.global_heads)
        if self.de_maddpg.global_critic == "entity":
            return EntityCritic(**shape, layout=self._layout("global_critic='entity'"))
        if self.de_maddpg.global_critic == "los":
            return LineOfSightCritic(**shape, layout=self._layout("global_critic='los'"))
        if self.de_maddpg.global_critic != "mlp":
            raise ValueError(f"unknown global_critic {self.de_maddpg.global_critic!r}; "
                             f"valid: {', '.join(GLOBAL_CRITIC_NETWORKS)}")
        return MLP(hidden=self.algorithm.hidden, out=self.global_heads)

    @property
    def global_heads(self) -> int:
        """Heads of the global critic: 2 with `global_heads="threat"` (Q of −T0, Q of T0 − T), else 1."""
        if self.de_maddpg.global_heads not in GLOBAL_HEADS:
            raise ValueError(f"unknown global_heads {self.de_maddpg.global_heads!r}; valid: {', '.join(GLOBAL_HEADS)}")
        return 2 if self.de_maddpg.global_heads == "threat" else 1

    @property
    def local_input_dim(self) -> int:
        return self.obs_dim + self.action_dim + (self.goal_dim if self.algorithm.uvfa else 0)

    @property
    def central_input_dim(self) -> int:
        return self.num_agents * (self.obs_dim + self.action_dim) + (self.goal_dim if self.algorithm.uvfa else 0)


_FIELDS = {"algorithm": {f.name for f in dataclasses.fields(AlgorithmOptions)},
           "de_maddpg": {f.name for f in dataclasses.fields(DEMADDPGOptions)},
           "spec": {f.name for f in dataclasses.fields(AlgoSpec)}}


def optimiser(lr: float, clip: float) -> optax.GradientTransformation:
    """Adam after a gradient-norm clip (applied per network of a stack, see `stacked_step`)."""
    return optax.chain(optax.clip_by_global_norm(clip), optax.adam(lr))


def _vmap_n(fn, depth: int):
    for _ in range(depth):
        fn = jax.vmap(fn)
    return fn


def stacked_opt_init(tx: optax.GradientTransformation, params: Params, depth: int) -> optax.OptState:
    """One optimiser state per network of a stack with `depth` leading axes."""
    return _vmap_n(tx.init, depth)(params)


def stacked_step(tx: optax.GradientTransformation, grads: Params, opt_state, params: Params, depth: int):
    """One optimiser step of every network of a stack, each clipped on its own -> (params, opt_state)."""

    def step_one_network(g, s, p):
        updates, s = tx.update(g, s, p)
        return optax.apply_updates(p, updates), s

    return _vmap_n(step_one_network, depth)(grads, opt_state, params)


def polyak(target: Params, online: Params, tau: float) -> Params:
    """Soft target update: target <- tau * online + (1 - tau) * target."""
    return optax.incremental_update(online, target, tau)


def td_target(reward: jax.Array, terminated: jax.Array, next_q: jax.Array, gamma: float) -> jax.Array:
    """y = r + γ (1 − term) Q'(s', a'): bootstraps through truncation, not through termination."""
    return reward + gamma * (1.0 - terminated) * next_q


def global_bootstrap(batch, gamma: float) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(rewards [B, H], bootstrap observation [B, N, O], discount [B]) of the global critic's targets
    y_h = reward_h + discount · Q'_h(s', π'(s')): one-step (discount γ (1 − term)), or the batch's n-step
    targets. One head (H = 1): r_g. Two (`batch.reward_blocked` stored): −T0 = r_g − (T0 − T), and T0 − T."""
    if batch.global_n_step is None:
        reward, blocked = batch.reward_global, batch.reward_blocked
        next_obs, discount = batch.next_obs, gamma * (1.0 - batch.terminated)
    else:
        target = batch.global_n_step
        reward, blocked, next_obs, discount = target.reward, target.blocked, target.next_obs, target.discount
    rewards = reward[..., None] if blocked is None else jnp.stack([reward - blocked, blocked], axis=-1)
    return rewards, next_obs, discount


def smooth_target_actions(key: jax.Array, actions: jax.Array, sigma: float, clip: float) -> jax.Array:
    """TD3 smoothing: a' + clip(N(0, σ), −c, c), then clipped to the action bounds [−1, 1]."""
    noise = jnp.clip(sigma * jax.random.normal(key, actions.shape), -clip, clip)
    return jnp.clip(actions + noise, -1.0, 1.0)


def init_actors(spec: AlgoSpec, key: jax.Array) -> Params:
    """[N] stacked actors."""
    return init_stacked(spec.actor_model, key, (spec.num_agents,), spec.obs_dim)


def actor_outputs(spec: AlgoSpec, actors: Params, obs: jax.Array) -> jax.Array:
    """Every actor's raw outputs (pre-tanh, or logits). obs: [..., N, O] -> [..., N, A]."""
    lead = obs.shape[:-2]
    flat = obs.reshape((-1,) + obs.shape[-2:])
    per_agent = jax.vmap(lambda p, o: spec.actor_model.apply(p, o), in_axes=(0, 1), out_axes=1)
    return per_agent(actors, flat).reshape(lead + (spec.num_agents, spec.action_dim))


def policy_actions(spec: AlgoSpec, actors: Params, obs: jax.Array) -> jax.Array:
    """Deterministic actions of all agents (discrete agents: the greedy one-hot). obs: [..., N, O] -> [..., N, A]."""
    if not spec.masked_actions:
        lead = obs.shape[:-2]
        flat = obs.reshape((-1,) + obs.shape[-2:])
        per_agent = jax.vmap(lambda p, o: actor_apply(spec.actor_model, p, o), in_axes=(0, 1), out_axes=1)
        return per_agent(actors, flat).reshape(lead + (spec.num_agents, spec.action_dim))
    mask, discrete = spec.action_mask(obs)
    raw = actor_outputs(spec, actors, obs)
    return by_kind(discrete, greedy_one_hot(raw, mask), jnp.tanh(raw) * mask)


def actor_actions(spec: AlgoSpec, actors: Params, obs: jax.Array, key: jax.Array | None) -> jax.Array:
    """The actions an actor objective differentiates: `policy_actions`, with each discrete agent's a
    straight-through Gumbel-softmax sample (`key` is needed then only). obs: [..., N, O] -> [..., N, A]."""
    if not spec.any_discrete:
        return policy_actions(spec, actors, obs)
    mask, discrete = spec.action_mask(obs)
    raw = actor_outputs(spec, actors, obs)
    return by_kind(discrete, straight_through_sample(key, raw, mask), jnp.tanh(raw) * mask)


def exploration_actions(spec: AlgoSpec, actors: Params, obs: jax.Array, key: jax.Array, acting_randomly,
                        continuous: jax.Array) -> jax.Array:
    """Exploration of unlike agents: `continuous` ([..., N, A], the noisy or uniform continuous actions) masked
    to each agent's size, and each discrete agent's one-hot sampled from its policy's categorical, or uniformly
    over its choices while acting at random."""
    mask, discrete = spec.action_mask(obs)
    raw = actor_outputs(spec, actors, obs)
    sampled = sample_one_hot(key, jnp.where(acting_randomly, jnp.zeros_like(raw), raw), mask)
    return by_kind(discrete, sampled, continuous * mask)


def target_actions(spec: AlgoSpec, target_actors: Params, next_obs: jax.Array, key: jax.Array | None,
                   smoothed: bool = True) -> jax.Array:
    """π'(o') of all agents for a TD target, smoothed when the critics are twins (TD3) and `smoothed`.
    A discrete agent's is a sample of its target policy's categorical (`discrete_target="sample"`, openai/maddpg's
    `target_act`; with "greedy" only where TD3 smooths, `algos.actions`). next_obs: [B, N, O] -> [B, N, A]."""
    a = policy_actions(spec, target_actors, next_obs)
    twin = smoothed and spec.twin
    if twin:
        a = smooth_target_actions(key, a, spec.algorithm.target_noise, spec.algorithm.target_noise_clip)
    sample = spec.any_discrete and spec.algorithm.discrete_target == "sample"
    if not spec.masked_actions or not (twin or sample):
        return a
    mask, discrete = spec.action_mask(next_obs)
    sampled = sample_one_hot(jax.random.fold_in(key, 1), actor_outputs(spec, target_actors, next_obs), mask)
    return by_kind(discrete, sampled, a * mask)


def _with_goal(spec: AlgoSpec, x: jax.Array, goal: jax.Array) -> jax.Array:
    return jnp.concatenate([x, goal], axis=-1) if spec.algorithm.uvfa else x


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


def central_action_rows(spec: AlgoSpec, kernel: jax.Array) -> jax.Array:
    """The rows of a centralised critic's first-layer kernel [D, H] that multiply the actions:
    [N, A, H] (row block i multiplies a_i; `central_inputs` lays out s, then a_1..a_N, then g)."""
    start = spec.num_agents * spec.obs_dim
    rows = kernel[start:start + spec.num_agents * spec.action_dim]
    return rows.reshape(spec.num_agents, spec.action_dim, kernel.shape[-1])


def joint_with_own_policy(actions: jax.Array, own: jax.Array) -> jax.Array:
    """For every agent i, the minibatch's joint action with agent i's replaced by its policy's.

    actions, own: [B, N, A] -> [N(i), B, N, A] (paper eq. 2: the others' actions from the minibatch).
    """
    n = actions.shape[1]
    is_own = jnp.eye(n, dtype=bool)[:, None, :, None]  # [N(i), 1, N, 1]
    return jnp.where(is_own, own[None], actions[None])


def apply_per_agent(spec: AlgoSpec, critics: Params, inputs: jax.Array) -> jax.Array:
    """Per-agent critics (K twins each) on per-agent inputs. critics: [N, K], inputs: [N, B, D] -> q: [N, K, B]."""
    apply = lambda p, x: critic_apply(spec.critic_model, p, x)
    return jax.vmap(jax.vmap(apply, in_axes=(0, None)), in_axes=(0, 0))(critics, inputs)


def apply_twin_heads(model: MLP | EntityCritic | LineOfSightCritic, critic: Params, inputs: jax.Array) -> jax.Array:
    """Every head of one (twin) critic network on shared inputs. critic: [K], inputs: [..., D] -> q: [K, ..., H]."""
    return jax.vmap(lambda p: critic_heads(model, p, inputs))(critic)


def first_twin(critic: Params) -> Params:
    """Q_1 of a [K] twin stack (the actor climbs the first twin, as in TD3)."""
    return jax.tree.map(lambda x: x[0], critic)
