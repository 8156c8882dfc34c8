"""Beta-PPO for decentralized multi-robot policies (docs/translation.md, "Beta-PPO").

    from rl import beta, PPO, PPOConfig, train, load_policy

``rl.beta`` the Beta distribution maths; ``rl.ppo`` the algorithm (one file:
storage, GAE, loss and its hand-written gradient, update); ``rl.trainer`` the
loop, logs, checkpoints and deployable policies; ``rl.pointmass`` a
pure-NumPy multi-agent task for learning checks.
"""

from . import beta
from .ppo import PPO, PPOConfig
from .policy import Policy, evaluate, load_policy
from .trainer import TrainConfig, train

__all__ = ["beta", "PPO", "PPOConfig", "TrainConfig", "train", "load_policy", "Policy", "evaluate"]
