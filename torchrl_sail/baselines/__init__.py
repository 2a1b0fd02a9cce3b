"""Baselines SAIL is compared with."""
from .supervised import tabular_supervised_logits, tabular_supervised_policy

__all__ = ["tabular_supervised_logits", "tabular_supervised_policy"]
