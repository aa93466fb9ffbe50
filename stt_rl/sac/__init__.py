"""Time-aware Soft Actor-Critic in pure JAX: networks, losses, ring buffer, sharded trainer."""
from .networks import Actor, TwinCritic, MLP, squashed_sample
from .trainer import TrainState, Trainer, make_train, make_features, choose_devices, AXIS
from . import buffer, losses

__all__ = [
    "Actor", "TwinCritic", "MLP", "squashed_sample", "TrainState", "Trainer", "make_train",
    "make_features", "choose_devices", "AXIS", "buffer", "losses",
]
