"""Time-aware Soft Actor-Critic in pure JAX: networks, losses, one update, ring buffer, sharded
trainer. It knows the brax env interface and nothing of envs, specs or tubes."""
from .features import make_features
from .networks import Actor, TwinCritic, MLP, squashed_sample
from .trainer import TrainState, Trainer, make_train, choose_devices, AXIS
from .update import Batch, Learner, SACParams, sac_update
from . import buffer, losses

__all__ = [
    "Actor", "TwinCritic", "MLP", "squashed_sample", "TrainState", "Trainer", "make_train",
    "make_features", "choose_devices", "AXIS", "buffer", "losses", "sac_update", "Learner",
    "SACParams", "Batch",
]
