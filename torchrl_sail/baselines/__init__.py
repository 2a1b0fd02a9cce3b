"""Baselines SAIL is compared with."""
from .bc import BCHistory, behaviour_cloning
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
    "tabular_supervised_logits",
    "tabular_supervised_policy",
    "sample_uniform_episodes",
    "relent_irl_reward",
    "relent_irl_policy",
    "relent_irl_score",
]
