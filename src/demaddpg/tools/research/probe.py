"""`demaddpg probe`: can a network of the global critic's shape learn how much the guards block?

The global critic must rank actions by the residual threat they leave, and the part of that
threat an action controls is the *blocked amount* `T0 − T` (unprotected minus residual threat).
This probe asks the easiest version of that question, without TD targets, exploration or
dynamics: supervised regression of `T0 − T` of a state from the concatenated observations of all
guards (the global critic's state input), on states where every guard stands at a random place
around the VIP (episodes of uniformly random goal actions, `--action-space goal`), scored on
held-out states. If the blocked amount cannot be regressed from labelled states, the critic
cannot learn it from its noisier TD targets either.

Shape legend: S states, N guards, O observation size.
"""

from __future__ import annotations

import itertools
import json
import os
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import linen as nn

from demaddpg.algos.networks import MLP, EntityCritic, LineOfSightCritic
from demaddpg.envs import ObservationLayout, make, observe, threat
from demaddpg.envs.heuristics import random_policy
from demaddpg.envs.rollout import episode
from demaddpg.training import rundir


@dataclass(frozen=True)
class Probe:
    """A probe of the global critic's function class on one scene."""

    scenario: str = "random_landmarks"
    """Scenario whose states are regressed."""
    layout: str = "reference"
    """Scene layout: reference (the authors' fixed scene) or random."""
    occlusion: str = "center"
    """Line-of-sight rule whose blocked amount is the target: center or body."""
    hidden: tuple[str, ...] = ("64x64",)
    """Hidden layers of each network tried, e.g. 64x64 (the critic's) 256x256 512x512x512."""
    networks: tuple[str, ...] = ("mlp",)
    """Network classes tried with every `hidden`: mlp (the critic's), entity (`--global-critic entity`'s
    relational network), entity-displacements (the same without the pairs' distances), los
    (`--global-critic los`'s network over the guards' line-of-sight features)."""
    train_episodes: int = 4000
    """Episodes of random goal actions whose states (25 each) are the training set."""
    test_episodes: int = 1000
    """Episodes whose states are the held-out test set."""
    steps: int = 10_000
    """Adam steps per network."""
    batch_size: int = 2048
    """Minibatch size (the critic's, SPEC §2)."""
    lr: float = 1e-3
    """Adam learning rate (the critic's, SPEC §2)."""
    ceiling_sigmas: tuple[float, ...] = (0.01, 0.02, 0.04, 0.08)
    """Resolutions σ of the guards' positions at which the test set's blocked amount is smoothed and scored
    against the true one (`resolution_ceiling`); empty: none."""
    standardise: bool = False
    """Standardise every input by the training set's mean and standard deviation first."""
    seed: int = 0
    """Seed of the episodes, the initialisation and the minibatches."""
    out: str = ""
    """Write probe.json here when set."""


def parse_hidden(text: str) -> tuple[int, ...]:
    """`"256x256"` -> (256, 256) (ValueError naming the expected form)."""
    try:
        widths = tuple(int(w) for w in text.split("x"))
    except ValueError:
        widths = ()
    if not widths or min(widths) < 1:
        raise ValueError(f"hidden layers are written like 64x64 or 512x512x512, got {text!r}")
    return widths


def probe_states(env, key: jax.Array, episodes: int):
    """`(states: EnvState with leading axis [S], blocked: [S])`: every state reached in `episodes`
    episodes of uniformly random actions in `env` (S = episodes · max_steps) and its blocked amount T0 − T."""

    @jax.jit
    def run(keys):
        states, _, infos, _ = jax.vmap(lambda k: episode(env, random_policy, k))(keys)
        reached = jax.tree.map(lambda v: v[:, 1:].reshape((-1,) + v.shape[2:]), states)  # the states the steps reached
        return reached, (infos["total_threat"] - infos["residual_threat"]).reshape(-1)

    return run(jax.random.split(key, episodes))


def joint_observations(env, states) -> np.ndarray:
    """`[S, N*O]`: the concatenated observations of all guards in every state of `states`."""
    obs = jax.jit(jax.vmap(lambda s: observe(env.scenarios[0], s)))(states)
    return np.asarray(obs.reshape(obs.shape[0], -1))


def probe_data(env, key: jax.Array, episodes: int) -> tuple[np.ndarray, np.ndarray]:
    """`(x: [S, N*O], blocked: [S])`: the joint observation and the blocked amount T0 − T of every
    state of `probe_states`."""
    states, blocked = probe_states(env, key, episodes)
    return joint_observations(env, states), np.asarray(blocked)


def blocked_amount(p, vip: jax.Array, guards: jax.Array, bystanders: jax.Array) -> jax.Array:
    """T0 − T of one state of scenario `p` (`vip: [2]`, `guards: [N, 2]`, `bystanders: [K, 2]`)."""
    reach = dict(contact=p.vip_size + p.bystander_size, radius=p.threat_radius)
    return (threat.unprotected_threat(vip, bystanders, **reach)
            - threat.residual_threat(vip, guards, bystanders, rule=p.occlusion, guard_size=p.guard_size, **reach))


def smoothed_blocked(p, states, sigma: float, key: jax.Array, samples: int = 256) -> jax.Array:
    """`[S]`: E_ε[T0 − T with every guard moved by ε ~ N(0, σ² I)], by `samples` draws of ε per state:
    the blocked amount seen at a resolution of σ in the guards' positions."""
    one = jax.vmap(lambda v, g, b: blocked_amount(p, v, g, b))

    def add(total, k):
        eps = sigma * jax.random.normal(k, states.guard_pos.shape)
        return total + one(states.vip_pos, states.guard_pos + eps, states.bystander_pos), None

    total, _ = jax.lax.scan(add, jnp.zeros(states.guard_pos.shape[0]), jax.random.split(key, samples))
    return total / samples


def resolution_ceiling(p, states, blocked: jax.Array, sigmas: tuple[float, ...], key: jax.Array) -> dict:
    """`{σ: score}`: how well the blocked amount smoothed at resolution σ (`smoothed_blocked`) predicts
    the true one. A predictor that resolves the guards' positions only to about σ cannot score much
    better, so this is the ceiling that a network's R² is read against."""
    smooth = jax.jit(smoothed_blocked, static_argnums=(0, 2))
    return {f"{s:g}": score(np.asarray(smooth(p, states, s, key)), np.asarray(blocked)) for s in sigmas}


NETWORKS = ("mlp", "entity", "entity-displacements", "los")


def probe_model(network: str, hidden: tuple[int, ...], params) -> nn.Module:
    """The scalar-output network `network` of `hidden` on the joint observation of scenario `params`."""
    if network not in NETWORKS:
        raise ValueError(f"unknown network {network!r}; valid networks: {', '.join(NETWORKS)}")
    if network == "mlp":
        return MLP(hidden=hidden, out=1)
    shape = dict(num_agents=params.num_guards, obs_dim=params.obs_dim, action_dim=0, hidden=hidden,
                 layout=ObservationLayout.of_scenario(params))
    if network == "los":
        return LineOfSightCritic(**shape)
    return EntityCritic(**shape, distances=network == "entity")


def fit(hidden: tuple[int, ...], x: np.ndarray, y: np.ndarray, steps: int, batch_size: int, lr: float,
        key: jax.Array, model: nn.Module | None = None):
    """`model` (default: an MLP of `hidden`, the project's critic network, scalar output) fitted to
    `y: [S]` from `x: [S, D]` by Adam on minibatches; returns `predict(x) -> [S]`."""
    model = MLP(hidden=hidden, out=1) if model is None else model
    k_init, k_batches = jax.random.split(key)
    params = model.init(k_init, jnp.zeros((1, x.shape[1])))
    tx = optax.adam(lr)
    x_dev, y_dev = jnp.asarray(x), jnp.asarray(y)

    def loss(p, xb, yb):
        return jnp.mean(jnp.square(model.apply(p, xb)[..., 0] - yb))

    @jax.jit
    def train(params):
        def step(carry, k):
            p, opt = carry
            idx = jax.random.randint(k, (batch_size,), 0, x_dev.shape[0])
            grads = jax.grad(loss)(p, x_dev[idx], y_dev[idx])
            updates, opt = tx.update(grads, opt, p)
            return (optax.apply_updates(p, updates), opt), None

        (params, _), _ = jax.lax.scan(step, (params, tx.init(params)), jax.random.split(k_batches, steps))
        return params

    params = train(params)
    return jax.jit(lambda xs: model.apply(params, xs)[..., 0])


def score(predicted: np.ndarray, blocked: np.ndarray) -> dict:
    """R² (1 − MSE / variance; negative: worse than predicting the mean), Pearson, and the mean
    prediction on states where something is blocked and where nothing is."""
    predicted, blocked = np.asarray(predicted, np.float64), np.asarray(blocked, np.float64)
    some = blocked > 0
    return {
        "r2": float(1.0 - np.mean((predicted - blocked) ** 2) / blocked.var()),
        "pearson": float(np.corrcoef(predicted, blocked)[0, 1]),
        "mean_predicted_where_blocked": float(predicted[some].mean()) if some.any() else None,
        "mean_true_where_blocked": float(blocked[some].mean()) if some.any() else None,
        "mean_predicted_where_not": float(predicted[~some].mean()) if (~some).any() else None,
    }


def run_probe(p: Probe) -> dict:
    """Fit every network of `p.hidden` and score it on held-out states; writes probe.json to `p.out` if set."""
    widths = [parse_hidden(h) for h in p.hidden]
    unknown = [n for n in p.networks if n not in NETWORKS]
    if unknown:
        raise ValueError(f"unknown network(s) {unknown}; valid networks: {', '.join(NETWORKS)}")
    for name in ("train_episodes", "test_episodes", "steps", "batch_size"):
        if getattr(p, name) < 1:
            raise ValueError(f"{name} must be >= 1, got {getattr(p, name)}")
    env = make(p.scenario, action_space="goal", occlusion=p.occlusion, layout=p.layout)
    k_train, k_test, k_fit = jax.random.split(jax.random.key(p.seed), 3)
    x, y = probe_data(env, k_train, p.train_episodes)
    test_states, test_blocked = probe_states(env, k_test, p.test_episodes)
    x_test, y_test = joint_observations(env, test_states), np.asarray(test_blocked)
    if any(s <= 0 for s in p.ceiling_sigmas):
        raise ValueError(f"ceiling_sigmas must be > 0, got {p.ceiling_sigmas}")
    if p.standardise and set(p.networks) - {"mlp"}:
        raise ValueError("--standardise applies to the mlp network only: the entity and los networks read the "
                         "observation's layout")
    if p.standardise:
        mean, spread = x.mean(axis=0), x.std(axis=0) + 1e-6
        x, x_test = (x - mean) / spread, (x_test - mean) / spread
    result = {
        "scene": f"{p.scenario} ({p.layout} layout), occlusion {p.occlusion}"
                 + (", standardised inputs" if p.standardise else ""),
        "train_states": int(len(y)), "test_states": int(len(y_test)), "steps": p.steps, "batch_size": p.batch_size,
        "blocked_share": float(np.mean(y_test > 0)), "mean_blocked": float(y_test.mean()),
        "networks": {},
    }
    if p.ceiling_sigmas:
        result["ceiling"] = resolution_ceiling(env.params, test_states, test_blocked, tuple(p.ceiling_sigmas),
                                               jax.random.fold_in(k_fit, 1))
    for network, (hidden, label) in itertools.product(p.networks, zip(widths, p.hidden)):
        model = probe_model(network, hidden, env.params)
        predict = fit(hidden, x, y, p.steps, p.batch_size, p.lr, k_fit, model)
        result["networks"][label if network == "mlp" else f"{network} {label}"] = {
            "test": score(predict(x_test), y_test), "train": score(predict(x[:len(y_test)]), y[:len(y_test)])}
    if p.out:
        os.makedirs(p.out, exist_ok=True)
        rundir.atomic_write(os.path.join(p.out, "probe.json"), json.dumps(result, indent=2))
    return result


def format_probe(result: dict) -> str:
    fits = f"; {result['steps']} Adam steps of {result['batch_size']}" if result["networks"] else ""
    lines = [f"{result['scene']}: {result['train_states']} training / {result['test_states']} test states, "
             f"something blocked in {100 * result['blocked_share']:.1f}% (mean T0 − T {result['mean_blocked']:.4f})"
             + fits,
             f"  {'network':>30s} {'test R²':>9s} {'Pearson':>8s} {'train R²':>9s} {'pred | blocked':>15s} "
             f"{'true | blocked':>15s} {'pred | not':>11s}"]
    for label, s in result["networks"].items():
        t = s["test"]
        fmt = lambda v: "n/a" if v is None else f"{v:.4f}"
        lines.append(f"  {label:>30s} {t['r2']:9.3f} {t['pearson']:8.3f} {s['train']['r2']:9.3f} "
                     f"{fmt(t['mean_predicted_where_blocked']):>15s} {fmt(t['mean_true_where_blocked']):>15s} "
                     f"{fmt(t['mean_predicted_where_not']):>11s}")
    for sigma, s in result.get("ceiling", {}).items():
        lines.append(f"  {'guards resolved to σ = ' + sigma:>30s} {s['r2']:9.3f} {s['pearson']:8.3f}")
    return "\n".join(lines)


__all__ = ["NETWORKS", "Probe", "blocked_amount", "fit", "format_probe", "joint_observations", "parse_hidden",
           "probe_data", "probe_model", "probe_states", "resolution_ceiling", "run_probe", "score", "smoothed_blocked"]
