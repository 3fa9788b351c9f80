"""The algorithms' own options (SPEC §2): what every learner of the family shares, and DE-MADDPG's two critics.

These are two groups of `training.TrainConfig` (`config.algorithm`, `config.de_maddpg`, flags `--actor-lr`,
`--global-critic`, ...) and are handed to the updates as they are, inside `AlgoSpec`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class AlgorithmOptions:
    """The learner: which algorithm of the family, its variant flags, networks, optimisers and TD3's tricks."""

    algo: Literal["ddpg", "maddpg", "matd3", "de_maddpg"] = "de_maddpg"
    """Algorithm: ddpg (independent), maddpg (centralised critics), matd3 (maddpg + twin critics, smoothing, delayed actor), de_maddpg (global + local critics)."""
    td3: bool = False
    """TD3 variant: twin critics with the minimum target, target-policy smoothing (for de_maddpg: of the global critic)."""
    per: bool = False
    """Prioritised experience replay for the global critic (for single-critic baselines: for their critics)."""
    uvfa: bool = False
    """Every critic also reads the one-hot scenario goal vector (MAUPG = maddpg+uvfa, DE-MAUPG = de_maddpg+uvfa)."""
    hidden: tuple[int, ...] = (64, 64)
    """Hidden layer widths of every actor and critic (ReLU)."""
    gamma: float = 0.95
    """Discount factor."""
    tau: float = 0.01
    """Polyak rate of the target networks: target <- tau * online + (1 - tau) * target."""
    actor_lr: float = 1e-3
    """Adam learning rate of the actors."""
    critic_lr: float = 1e-3
    """Adam learning rate of every critic."""
    grad_clip: float = 0.5
    """Gradient-norm clip, per network (each agent's actor and each critic separately)."""
    target_noise: float = 0.2
    """TD3 target-policy smoothing: standard deviation of the noise on target actions."""
    target_noise_clip: float = 0.5
    """TD3 target-policy smoothing: the noise is clipped to [-clip, clip]."""
    discrete_target: Literal["sample", "greedy"] = "sample"
    """A discrete agent's next action a'_i in every TD target: sample (a one-hot sample of its target policy's categorical, openai/maddpg's `target_act`, for the critic that judges a Gumbel-sampling actor) or greedy (its target policy's argmax one-hot, smoothed to a sample only where TD3 smooths the target: the behaviour of every discrete run before this option)."""
    policy_delay: int = 2
    """Critic steps per actor step of matd3 and of baselines with --td3 (TD3's delayed policy update)."""
    actor_features: Literal["none", "los"] = "none"
    """What every actor reads besides its observation: none (the paper) or los (its own line-of-sight features to each visible bystander, `envs.line_of_sight.PAIR_FEATURES`: offset from the bystander's line of sight to the VIP in half-widths of the center rule's ellipse, projection along it, ellipse coordinate, attack chance, distance, the move onto the line); built-in scenarios only."""

    @property
    def twin(self) -> bool:
        """Twin critics with the minimum target and target-policy smoothing (TD3; MATD3 always)."""
        return self.td3 or self.algo == "matd3"

    @property
    def label(self) -> str:
        """Name with flags, as in the paper's tables: e.g. `de_maddpg+td3+per`."""
        return "+".join([self.algo] + [f for f in ("uvfa", "td3", "per") if getattr(self, f)])


@dataclass(frozen=True)
class DEMADDPGOptions:
    """DE-MADDPG's global and local critics; any of them set to other than its default needs --algo de_maddpg."""

    global_weight: float = 1.0
    """de_maddpg: weight w of the global critic in the actor objective Q_l,i + w Q_g,1 (the paper: 1)."""
    critic_balance: Literal["none", "value-scale", "grad-norm"] = "none"
    """de_maddpg: scale of each critic in the actor objective: none (the paper: Q_g,1 + Q_l,i), value-scale (each divided by its minibatch spread), grad-norm (each divided by its mean action-gradient size)."""
    clip_local_targets: bool = False
    """de_maddpg: clip the local critics' TD targets to the returns their rewards allow, [−k/(1−γ), 0] for the built-in local reward ∈ {0, −1} per step summed over k = action_repeat steps (HER's target clipping; the paper: off; built-in scenarios only)."""
    global_critic: Literal["mlp", "entity", "los"] = "mlp"
    """de_maddpg: network of the global critic: mlp (the paper: an MLP on the concatenated observations and actions), entity (a relational network over guard-bystander pairs around the VIP, `networks.EntityCritic`) or los (a network over every guard's line-of-sight features to every visible bystander, pooled over guards and summed over bystanders, beside the paper's MLP, `networks.LineOfSightCritic`); entity and los: built-in scenarios only."""
    global_heads: Literal["one", "threat"] = "one"
    """de_maddpg: what the global critic's heads learn: one (the paper: Q_g of r_g) or threat, two heads of the two parts of r_g = −T0 + (T0 − T), the unprotected threat T0 every bystander poses and the threat T0 − T the guards block, each with its own TD target (reward decomposition, as in van Seijen et al.'s Hybrid Reward Architecture), Q_g their sum; the environment's rewards are unchanged, the blocked part is read from its info. Built-in scenarios only, action_repeat 1."""
    global_n_step: int = 1
    """de_maddpg: n of the global critic's n-step TD target, summing r_g over up to n steps within the episode and the segment (the paper: 1; built-in scenarios only)."""
    local_constraint: float | None = None
    """de_maddpg: a floor for the local return per episode (Σ_i Σ_t r_l,i, as evaluated): the actors maximise the global critic subject to the local return staying at or above it, climbing (Q_g,1 + λ Q_l,i) / (1 + λ) with the Lagrange multiplier λ >= 0 adapted online from the training episodes' local return, λ <- max(0, λ + multiplier_lr (floor − measured)) after every segment (RCPO, Tessler et al. 2019; the 1 + λ normalisation of PPO-Lagrangian, Ray et al. 2019); replaces --global-weight. None: eq. 2's fixed weights. JAX collector only (built-in scenes, own JAX envs)."""
    constraint_measure: Literal["exploring", "deterministic"] = "exploring"
    """de_maddpg with --local-constraint: which training episodes measure the local return the multiplier follows: exploring (every env's, exploration noise included: RCPO's estimate, of the behaviour policy) or deterministic (env 0 of each seed's E acts with the deterministic policy, no noise, and only its episodes move λ, so the floor is held by the policy that is evaluated and shipped; its transitions still go to the replay; needs --num-envs >= 2)."""
    multiplier_lr: float = 0.01
    """de_maddpg with --local-constraint: step size of the multiplier's dual ascent, per unit of local return below the floor, per segment."""
    multiplier_init: float = 1.0
    """de_maddpg with --local-constraint: the multiplier λ at the start (1: eq. 2's equal weights)."""
