"""gee: the Global Entity Encoder network with hand-written backprop.

``gee/network.py`` is the core (encoders, actor-critic), built on
``gee/layers.py`` (``Module``, Linear and activation layers, MLP, masked
max-pool); ``optim.py`` has Adam and gradient clipping, ``gradcheck.py`` the
finite-difference check, ``checkpoint.py`` save/load, the network-from-spec
builder (``build_actor_critic``) and the project's one atomic file writer
(``atomic_path``).
"""

from gee.checkpoint import (CheckpointError, assign_params, atomic_path, build_actor_critic, load_actor_critic,
                            load_checkpoint, save_actor_critic, save_checkpoint, write_json_atomic,
                            write_text_atomic)
from gee.gradcheck import gradcheck, rel_error, rel_error_norm
from gee.network import (ELU, MLP, ActorCritic, ConcatEncoder, GlobalEntityEncoder, Linear,
                         MaskedMaxPool, Module, ReLU, Tanh, softplus)
from gee.optim import Adam, clip_grad_norm

__all__ = [
    "ActorCritic", "GlobalEntityEncoder", "ConcatEncoder", "MaskedMaxPool", "MLP", "Linear", "Module",
    "ELU", "Tanh", "ReLU", "softplus", "Adam", "clip_grad_norm", "gradcheck", "rel_error", "rel_error_norm",
    "save_checkpoint", "load_checkpoint", "save_actor_critic", "load_actor_critic", "build_actor_critic",
    "assign_params", "CheckpointError", "atomic_path", "write_text_atomic", "write_json_atomic",
]
