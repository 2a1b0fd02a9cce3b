"""Baselines SAIL is compared with: BC, the tabular supervised policy, RelEntIRL, GAIL, SQIL."""
from .bc import BCHistory, behaviour_cloning
from .gail import GAIL_REWARDS, GAILUpdater, discriminator_reward
from .sqil import SQILUpdater, demonstration_transitions
from .relent_irl import (
    relent_irl_policy,
    relent_irl_reward,
    relent_irl_score,
    sample_uniform_episodes,
)
from .supervised import tabular_supervised_logits, tabular_supervised_policy

__all__ = [
    "BCHistory",
    "behaviour_cloning",
    "GAIL_REWARDS",
    "GAILUpdater",
    "discriminator_reward",
    "SQILUpdater",
    "demonstration_transitions",
    "tabular_supervised_logits",
    "tabular_supervised_policy",
    "sample_uniform_episodes",
    "relent_irl_reward",
    "relent_irl_policy",
    "relent_irl_score",
]
