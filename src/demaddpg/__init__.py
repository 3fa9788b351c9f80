"""demaddpg: dual-reward cooperative multi-agent RL (DE-MADDPG and baselines) in JAX."""

__version__ = "0.1.0"
