"""Baselines SAIL is compared with: BC, the tabular supervised policy, RelEntIRL, GAIL, SQIL, and DAgger (a reference with an interactive expert)."""
from .bc import BCHistory, behaviour_cloning
from .dagger import tabular_dagger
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
    "tabular_dagger",
    "demonstration_transitions",
    "tabular_supervised_logits",
    "tabular_supervised_policy",
    "sample_uniform_episodes",
    "relent_irl_reward",
    "relent_irl_policy",
    "relent_irl_score",
]
