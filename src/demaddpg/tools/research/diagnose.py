"""Diagnosis of a trained run's critics and of the threat signal they learn from (`diagnosis.json`).

`diagnose_run(run_dir)` plays `episodes` held-out episodes of one seed's deterministic policy
(the TEST key stream salted with `DIAGNOSIS_SALT + seed_index`, so neither training nor
`demaddpg evaluate` saw them) and reports, over the states of the episodes' first `max_steps`
steps:

(a) calibration: Q_g,1(s, π(s)) against the discounted Monte-Carlo global return from the same
    state, and the local critics Q_l,i(o_i, π_i(o_i)) against the local returns (pooled over
    agents). The rollouts continue past `max_steps` to `horizon` steps (plain `env.step`, no
    reset) so the neglected tail γ^(horizon − t) of every reported return is small
    (γ = 0.95, horizon 85: < 0.05 of the value). Baselines: each agent's critic Q_i,1 against
    the return of its entangled reward r_i = α r_g + (1 − α) r_l,i;
(b) ranking (algorithms with a team critic): Q_g,1 of the greedy policy's joint action, of noop's
    (zeros) and of the learned policy's on the same states, beside the true residual threat one step
    after each (the same env key), and how ΔQ(greedy − noop) tracks the true reward difference;
(c) action-gradients at a = π(s), per guard i and state: |∇_{a_i} Q_g,1| and |∇_{a_i} Q_l,i|, their
    ratio and cosine (baselines: |∇_{a_i} Q_i,1| only);
(d) controllability of the threat at the state each transition reached: how often any threat
    exists (T0 > 0), and how often displacing one guard by r in one of 8 directions (the others
    fixed) changes the residual threat T at all, with the mean best drop of T, under both
    occlusion rules.

Which critics an algorithm has, and which reward each learns, comes from its own module
(`state_critics` and `CRITIC_REWARDS`, see `demaddpg.algos`): a team critic named `global`
and one per-agent critic. Everything is one jitted program (vmap over episodes, `lax.scan` over
steps); the summary is numpy. Shape legend: E episodes, H horizon steps, N guards, A action size.
"""

from __future__ import annotations

import json
import math
import os

import jax
import jax.numpy as jnp
import numpy as np

from demaddpg.algos import algorithm
from demaddpg.algos.common import AlgoSpec, policy_actions
from demaddpg.envs import threat
from demaddpg.envs.heuristics import greedy_actions, shared_params
from demaddpg.envs.physics import safe_norm
from demaddpg.training import rundir, streams
from demaddpg.training.config import make_env
from demaddpg.training.loop import load_run_learner, seed_key_array

DIAGNOSIS = "diagnosis.json"
DIAGNOSIS_SALT = 1000
"""Diagnosis episodes of seed s use stream TEST salted with DIAGNOSIS_SALT + s."""
HORIZON = 85
QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)
RADII = (0.05, 0.15)
DIRECTIONS = 8
JOINT_ACTIONS = ("learned", "greedy", "noop")
CHANGE_TOL = 1e-6
TEAM_CRITIC = "global"
"""The name under which an algorithm's `state_critics` returns its team critic Q_g,1, if it has one."""


# -- the jitted rollouts -------------------------------------------------------------------------

def diagnosis_key(config, seed_index: int) -> jax.Array:
    """The key of seed `seed_index`'s diagnosis episodes (held out from training and evaluation)."""
    return streams.stream(seed_key_array(config)[seed_index], streams.TEST, DIAGNOSIS_SALT + seed_index)


def episode_keys(key: jax.Array, episodes: int, horizon: int) -> tuple[jax.Array, jax.Array]:
    """(reset keys [E], step keys [E, H]) of `collect`'s episodes: episode e resets with
    `reset[e]` and takes step t with `step[e, t]` (the same key for all joint actions of (b))."""
    per_episode = jax.random.split(key, episodes)
    reset_keys, step_keys = jax.vmap(lambda k: tuple(jax.random.split(k)))(per_episode)
    return reset_keys, jax.vmap(lambda k: jax.random.split(k, horizon))(step_keys)


def critic_rewards(spec: AlgoSpec) -> dict[str, str]:
    """{critic name: the reward it learns} of the spec's algorithm (its module's `CRITIC_REWARDS`)."""
    return algorithm(spec.algorithm.algo).CRITIC_REWARDS


def has_team_critic(spec: AlgoSpec) -> bool:
    return TEAM_CRITIC in critic_rewards(spec)


def agent_critic(spec: AlgoSpec) -> str:
    """The name of the algorithm's per-agent critic: the one that is not the team critic."""
    names = [name for name in critic_rewards(spec) if name != TEAM_CRITIC]
    if len(names) != 1:
        raise ValueError(f"diagnosis reads one per-agent critic; {spec.algorithm.algo} has {names}")
    return names[0]


def team_q(spec: AlgoSpec, learner, obs: jax.Array, actions: jax.Array, goal: jax.Array) -> jax.Array:
    """Q_g,1(s, a) of one state (algorithms with a team critic). obs: [N, O], actions: [N, A], goal: [G] -> []."""
    return algorithm(spec.algorithm.algo).state_critics(spec, learner, obs, actions, goal)[TEAM_CRITIC]


def agent_q(spec: AlgoSpec, learner, obs: jax.Array, actions: jax.Array, goal: jax.Array) -> jax.Array:
    """The per-agent critic of one state -> [N]: Q_l,i(o_i, a_i) (de_maddpg) or Q_i,1 (baselines)."""
    return algorithm(spec.algorithm.algo).state_critics(spec, learner, obs, actions, goal)[agent_critic(spec)]


def own_action_gradients(fn, actions: jax.Array) -> jax.Array:
    """∇_{a_i} of output i of fn: [N, A] -> [N] (or of a scalar fn) at `actions` -> [N, A]."""
    jac = jax.jacrev(fn)(actions)  # [N, A] for scalar fn, [N(out), N, A] for vector fn
    if jac.ndim == 2:
        return jac
    n = actions.shape[0]
    return jac[jnp.arange(n), jnp.arange(n)]


def _cosine(x: jax.Array, y: jax.Array) -> jax.Array:
    return jnp.sum(x * y, -1) / (safe_norm(x) * safe_norm(y) + 1e-12)


def controllability(p, vip: jax.Array, guards: jax.Array, bystanders: jax.Array) -> dict:
    """(d) at one state: T0, and per occlusion rule its T, and per radius whether some one-guard
    displacement changes T (`change`) and the largest decrease of T (`best_drop`)."""
    kwargs = dict(contact=p.vip_size + p.bystander_size, radius=p.threat_radius)
    n = guards.shape[0]
    angles = jnp.arange(DIRECTIONS) * (2 * jnp.pi / DIRECTIONS)
    dirs = jnp.stack([jnp.cos(angles), jnp.sin(angles)], -1)  # [8, 2]
    out = {"T0": threat.unprotected_threat(vip, bystanders, **kwargs)}
    for rule in threat.OCCLUSION_RULES:
        def residual(gs, rule=rule):
            return threat.residual_threat(vip, gs, bystanders, rule=rule, guard_size=p.guard_size, **kwargs)

        here = residual(guards)
        out[f"{rule}_T"] = here
        for r in RADII:
            moved = jnp.broadcast_to(guards, (n, DIRECTIONS, n, 2))
            moved = moved.at[jnp.arange(n), :, jnp.arange(n)].add(r * dirs[None])  # guard i moved along d
            ts = jax.vmap(jax.vmap(residual))(moved)  # [N, 8]
            out[f"{rule}_{r}_change"] = jnp.any(jnp.abs(ts - here) > CHANGE_TOL)
            out[f"{rule}_{r}_best_drop"] = here - ts.min()
    return out


def collect(trainer, learner, key: jax.Array, episodes: int, horizon: int = HORIZON) -> dict:
    """Per-step arrays [E, H, ...] of `episodes` rollouts of one seed's learner (no seed axis).

    Step t of episode e acts in `obs[e, t]` / `states[e, t]` with a = π(s) and reaches the
    state whose rewards are `r_global`, `r_local`, `r_total` [N] and whose controllability (d)
    is reported; `terminated[e, t]` ends the episode's returns there. `q` [3] (team critic) holds
    Q_g,1 of the JOINT_ACTIONS and `T_next` [3] the true residual threat one step after each;
    `q_agent` [N] the per-agent critics at π(s); `grad_team`, `grad_agent`, `cos` [N] the
    action-gradient norms and their cosine.
    """
    spec, config = trainer.spec, trainer.config
    env = make_env(config)
    p = shared_params(env)  # the greedy policy's and the threat's constants, equal over scenarios
    team = has_team_critic(spec)
    blocked_head = team and spec.global_heads == 2
    reset_keys, step_keys = episode_keys(key, episodes, horizon)

    def episode(reset_key, keys):
        obs, state = env.reset(reset_key)

        def step(carry, k):
            obs, state = carry
            goal = env.goal(state)
            a = policy_actions(spec, learner.actors, obs)
            nobs, nstate, reward, done, info = env.step(k, state, a)
            out = dict(r_global=reward.global_, r_local=reward.local, r_total=reward.total,
                       terminated=done.terminated, q_agent=agent_q(spec, learner, obs, a, goal))
            g_agent = own_action_gradients(lambda b: agent_q(spec, learner, obs, b, goal), a)
            out["grad_agent"] = safe_norm(g_agent)
            if team:
                others = (greedy_actions(p, state), jnp.zeros_like(a))
                infos = [info] + [env.step(k, state, b)[4] for b in others]
                out["T_next"] = jnp.stack([i["residual_threat"] for i in infos])
                state_critics = algorithm(spec.algorithm.algo).state_critics
                critics = [state_critics(spec, learner, obs, b, goal) for b in (a,) + others]
                out["q"] = jnp.stack([c[TEAM_CRITIC] for c in critics])
                if blocked_head:  # `global_blocked`: Q_g,1's head of the blocked threat T0 − T
                    out["blocked_next"] = jnp.stack([i["total_threat"] - i["residual_threat"] for i in infos])
                    out["q_blocked"] = jnp.stack([c["global_blocked"] for c in critics])
                g_team = own_action_gradients(lambda b: team_q(spec, learner, obs, b, goal), a)
                out["grad_team"] = safe_norm(g_team)
                out["cos"] = _cosine(g_team, g_agent)
            out.update(controllability(p, nstate.vip_pos, nstate.guard_pos, nstate.bystander_pos))
            return (nobs, nstate), (out, obs, state)

        _, (out, visited_obs, visited) = jax.lax.scan(step, (obs, state), keys)
        return dict(out, obs=visited_obs, states=visited)

    arrays = jax.jit(jax.vmap(episode))(reset_keys, step_keys)
    return jax.tree.map(np.asarray, arrays)


# -- the numpy summary ---------------------------------------------------------------------------

def discounted_returns(rewards: np.ndarray, terminated: np.ndarray, gamma: float) -> np.ndarray:
    """G_t = r_t + γ (1 − term_t) G_{t+1} along axis 1 (zero past the horizon): rewards [E, H, ...],
    terminated [E, H]."""
    rewards = np.asarray(rewards, np.float64)
    cont = 1.0 - np.asarray(terminated, np.float64).reshape(terminated.shape + (1,) * (rewards.ndim - 2))
    out = np.zeros_like(rewards)
    acc = np.zeros_like(rewards[:, 0])
    for t in range(rewards.shape[1] - 1, -1, -1):
        acc = rewards[:, t] + gamma * cont[:, t] * acc
        out[:, t] = acc
    return out


def live_steps(terminated: np.ndarray, max_steps: int) -> np.ndarray:
    """[E, max_steps] bool: steps inside the episode (no termination before them)."""
    term = np.asarray(terminated[:, :max_steps], bool)
    before = np.cumsum(term, axis=1) - term
    return before == 0


def _num(x) -> float | None:
    """A strict-JSON float: None for NaN / inf / None."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def pearson(x: np.ndarray, y: np.ndarray) -> float | None:
    """Pearson correlation of two flat samples; None with fewer than 3 points or a constant one."""
    x, y = np.asarray(x, np.float64).ravel(), np.asarray(y, np.float64).ravel()
    if x.size < 3 or x.std() == 0 or y.std() == 0:
        return None
    return _num(np.corrcoef(x, y)[0, 1])


def _mean(x: np.ndarray) -> float | None:
    return _num(np.mean(x)) if np.size(x) else None


def _quantiles(x: np.ndarray) -> dict:
    x = np.asarray(x, np.float64).ravel()
    return {f"{int(round(q * 100))}%": (_num(np.quantile(x, q)) if x.size else None) for q in QUANTILES}


def _calibration(q: np.ndarray, g: np.ndarray) -> dict:
    return dict(pearson=pearson(q, g), bias=_mean(q - g), mean_Q=_mean(q), mean_G=_mean(g),
                std_Q=_num(np.std(q)) if q.size else None, std_G=_num(np.std(g)) if g.size else None)


def summarise(arrays: dict, spec: AlgoSpec, gamma: float, max_steps: int) -> dict:
    """The report of `collect`'s arrays over the live states of the first `max_steps` steps."""
    team = has_team_critic(spec)
    live = live_steps(arrays["terminated"], max_steps)  # [E, T]
    cut = lambda x: np.asarray(x)[:, :max_steps]
    n = arrays["q_agent"].shape[-1]
    res: dict = {"states": int(live.sum())}

    # (a) calibration: each critic against the discounted return of the reward it learns
    calibration = {}
    for name, reward in critic_rewards(spec).items():
        g = cut(discounted_returns(arrays[f"r_{reward}"], arrays["terminated"], gamma))
        if name == TEAM_CRITIC:
            calibration[name] = _calibration(cut(arrays["q"])[..., 0][live], g[live])
        else:
            q = cut(arrays["q_agent"])
            calibration[name] = _calibration(q[live], g[live])
            calibration[name]["per_agent_pearson"] = [pearson(q[live][:, i], g[live][:, i]) for i in range(n)]
    res["calibration"] = calibration

    # (b) ranking of protection by Q_g
    if team:
        q, t_next = cut(arrays["q"])[live], cut(arrays["T_next"])[live]  # [M, 3]
        ranking = {name: dict(mean_Qg=_mean(q[:, j]), mean_next_T=_mean(t_next[:, j]))
                   for j, name in enumerate(JOINT_ACTIONS)}
        for j, name in ((1, "greedy"), (0, "learned")):
            dq = q[:, j] - q[:, 2]
            dr = t_next[:, 2] - t_next[:, j]  # true reward difference: r_g = −T
            differs = np.abs(dr) > CHANGE_TOL
            ranking[f"{name}_minus_noop"] = dict(
                mean_dQ=_mean(dq), mean_true_dr=_mean(dr), frac_true_differs=_mean(differs),
                pearson_dQ_dr=pearson(dq, dr), pearson_dQ_dr_where_differs=pearson(dq[differs], dr[differs]),
                sign_agreement_where_differs=_mean(np.sign(dq[differs]) == np.sign(dr[differs])))
        res["ranking"] = ranking
        if "q_blocked" in arrays:  # the blocked threat's own head: does it rank blocking?
            qb, b_next = cut(arrays["q_blocked"])[live], cut(arrays["blocked_next"])[live]  # [M, 3]
            blocked = {name: dict(mean_Qb=_mean(qb[:, j]), mean_next_blocked=_mean(b_next[:, j]))
                       for j, name in enumerate(JOINT_ACTIONS)}
            for j, name in ((1, "greedy"), (0, "learned")):
                dq, db = qb[:, j] - qb[:, 2], b_next[:, j] - b_next[:, 2]
                differs = np.abs(db) > CHANGE_TOL
                blocked[f"{name}_minus_noop"] = dict(
                    mean_dQ=_mean(dq), mean_true_db=_mean(db), frac_true_differs=_mean(differs),
                    pearson_dQ_db=pearson(dq, db), sign_agreement_where_differs=_mean(
                        np.sign(dq[differs]) == np.sign(db[differs])))
            res["blocked_head"] = blocked
    else:
        res["ranking"] = None

    # (c) action-gradients
    g_agent = cut(arrays["grad_agent"])[live]  # [M, N]
    t0_live = cut(arrays["T0"])[live]  # [M]
    if team:
        g_team = cut(arrays["grad_team"])[live]
        ratio = g_team / np.maximum(g_agent, 1e-12)
        threatened = np.broadcast_to((t0_live > 0)[:, None], ratio.shape)
        res["gradients"] = dict(global_norm=_quantiles(g_team), local_norm=_quantiles(g_agent),
                                ratio_global_over_local=_quantiles(ratio),
                                median_cosine=_num(np.median(cut(arrays["cos"])[live])) if live.any() else None,
                                median_ratio_when_threat=_num(np.median(ratio[threatened])) if threatened.any() else None)
    else:
        res["gradients"] = dict(agent_norm=_quantiles(g_agent))

    # (d) controllability of the threat
    pos = t0_live > 0
    d: dict = dict(frac_threat=_mean(pos), mean_T0=_mean(t0_live))
    for rule in threat.OCCLUSION_RULES:
        entry: dict = {"mean_T": _mean(cut(arrays[f"{rule}_T"])[live])}
        for r in RADII:
            change = cut(arrays[f"{rule}_{r}_change"])[live]
            drop = cut(arrays[f"{rule}_{r}_best_drop"])[live]
            entry[f"r={r}"] = dict(frac_changeable_when_threat=_mean(change[pos]), frac_changeable=_mean(change),
                                   mean_best_drop_when_threat=_mean(drop[pos]))
        d[rule] = entry
    res["controllability"] = d
    return res


def diagnose(trainer, learner, key: jax.Array, episodes: int = 200, horizon: int = HORIZON) -> dict:
    """`summarise(collect(...))` of one seed's learner (no seed axis) on `episodes` episodes from `key`."""
    max_steps = make_env(trainer.config).max_steps
    if horizon < max_steps:
        raise ValueError(f"horizon must be >= the episode length {max_steps}, got {horizon}")
    arrays = collect(trainer, learner, key, episodes, horizon)
    return summarise(arrays, trainer.spec, trainer.config.algorithm.gamma, max_steps)


def diagnose_run(run_dir: str, episodes: int = 200, seed_index: int = 0, horizon: int = HORIZON,
                 write: bool = True) -> dict:
    """Diagnose seed `seed_index` of a finished run directory on `episodes` held-out episodes;
    writes the report to RUN_DIR/diagnosis.json (strict JSON) unless `write` is False.

    ValueError for a run without final parameters, an own PettingZoo env, a bad seed index or
    episode count.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    config = rundir.read_config(run_dir)
    if config.task.env:
        raise ValueError(f"diagnosis needs a built-in scenario; {run_dir} trained on the own env {config.task.env!r}")
    if config.task.action_repeat != 1 or config.task.action_space != "force":
        raise ValueError(f"diagnosis compares one-step force actions (greedy's, noop's, the policy's) in the critics; "
                         f"{run_dir} acts with action_repeat={config.task.action_repeat}, action_space={config.task.action_space!r}")
    if not 0 <= seed_index < config.run.seeds:
        raise ValueError(f"seed_index must be in [0, {config.run.seeds}), got {seed_index}")
    trainer, learners = load_run_learner(run_dir)
    learner = jax.tree.map(lambda x: jnp.asarray(x[seed_index]), learners)
    env = make_env(trainer.config)
    report = dict(run_dir=os.path.abspath(run_dir), algo=trainer.config.algo_label, scenario=trainer.env_label,
                  seed_index=seed_index, episodes=episodes, horizon=horizon, gamma=trainer.config.algorithm.gamma,
                  max_steps=env.max_steps, occlusion=sorted({s.occlusion for s in env.scenarios}))
    report.update(diagnose(trainer, learner, diagnosis_key(trainer.config, seed_index), episodes, horizon))
    if write:
        rundir.atomic_write(os.path.join(run_dir, DIAGNOSIS), json.dumps(report, indent=2, allow_nan=False))
    return report


# -- Markdown ------------------------------------------------------------------------------------

def _fmt(x) -> str:
    if x is None:
        return "–"
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, int):
        return str(x)
    return f"{x:.4g}"


def _table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_fmt(c) if not isinstance(c, str) else c for c in row) + " |" for row in rows]
    return "\n".join(lines)


def format_diagnosis(result: dict) -> str:
    """Markdown tables of a `diagnose_run` report."""
    out = [f"## Diagnosis of {result.get('algo', '?')} on {result.get('scenario', '?')} "
           f"(seed {result.get('seed_index', '?')}, {result.get('episodes', '?')} episodes, "
           f"{result.get('states', '?')} states, γ = {result.get('gamma', '?')}, horizon {result.get('horizon', '?')})"]
    cal = result["calibration"]
    out += ["", "### (a) Critic calibration against discounted Monte-Carlo returns", ""]
    cols = ["pearson", "bias", "mean_Q", "mean_G", "std_Q", "std_G"]
    out.append(_table(["critic"] + cols, [[name] + [c.get(k) for k in cols] for name, c in cal.items()]))
    for name, c in cal.items():
        if c.get("per_agent_pearson") is not None:
            out.append(f"\n{name}: per-agent pearson " + ", ".join(_fmt(v) for v in c["per_agent_pearson"]))

    rank = result.get("ranking")
    out += ["", "### (b) Does Q_g rank protection? (same states, same env key)", ""]
    if rank is None:
        out.append("Not applicable: no global critic.")
    else:
        out.append(_table(["joint action", "mean Q_g,1", "mean next-step T"],
                          [[n, rank[n]["mean_Qg"], rank[n]["mean_next_T"]] for n in JOINT_ACTIONS]))
        cols = ["mean_dQ", "mean_true_dr", "frac_true_differs", "pearson_dQ_dr", "pearson_dQ_dr_where_differs",
                "sign_agreement_where_differs"]
        out += ["", _table(["difference"] + cols,
                           [[f"{n} − noop"] + [rank[f"{n}_minus_noop"][k] for k in cols] for n in ("greedy", "learned")])]

    blocked = result.get("blocked_head")
    if blocked is not None:
        out += ["", "Q_g,1's head of the blocked threat T0 − T (`--global-heads threat`) on the same states:", "",
                _table(["joint action", "mean Q_b", "mean next-step T0 − T"],
                       [[n, blocked[n]["mean_Qb"], blocked[n]["mean_next_blocked"]] for n in JOINT_ACTIONS])]
        cols = ["mean_dQ", "mean_true_db", "frac_true_differs", "pearson_dQ_db", "sign_agreement_where_differs"]
        out += ["", _table(["difference"] + cols,
                           [[f"{n} − noop"] + [blocked[f"{n}_minus_noop"][k] for k in cols] for n in ("greedy", "learned")])]

    grads = result["gradients"]
    out += ["", "### (c) Action-gradient norms at a = π(s), per guard and state", ""]
    qcols = [f"{int(round(q * 100))}%" for q in QUANTILES]
    rows = [[name] + [v[k] for k in qcols] for name, v in grads.items() if isinstance(v, dict)]
    out.append(_table(["quantity"] + qcols, rows))
    extras = [f"{k} = {_fmt(v)}" for k, v in grads.items() if not isinstance(v, dict)]
    if extras:
        out.append("\n" + ", ".join(extras))

    d = result["controllability"]
    out += ["", f"### (d) Threat controllability: T0 > 0 in {_fmt(d['frac_threat'])} of transitions "
                f"(mean T0 {_fmt(d['mean_T0'])})", ""]
    rows = []
    for rule in threat.OCCLUSION_RULES:
        for r in RADII:
            e = d[rule][f"r={r}"]
            rows.append([rule, r, d[rule]["mean_T"], e["frac_changeable_when_threat"], e["frac_changeable"],
                         e["mean_best_drop_when_threat"]])
    out.append(_table(["rule", "r", "mean T", "changeable given T0>0", "changeable (all)", "mean best drop given T0>0"], rows))
    return "\n".join(out) + "\n"
