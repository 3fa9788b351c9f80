"""Training (SPEC §2–3): typed config, schedule, the one driver with its two collectors,
evaluation and the run directory. Importing it needs no pettingzoo."""

from demaddpg.training.config import PRESETS, TrainConfig, make_env, resolve, train_config
from demaddpg.training.loop import (
    Progress, TrainResult, load_run_learner, make_train, make_trainer, resume_run, train, train_run,
)
from demaddpg.training.state import Trainer, TrainState

__all__ = [
    "PRESETS", "Progress", "TrainConfig", "TrainResult", "TrainState", "Trainer", "load_run_learner", "make_env",
    "make_train", "make_trainer", "resolve", "resume_run", "train", "train_config", "train_run",
]
