"""The collector-driven SAIL trainer (paper Algorithm 1), in pieces.

* :mod:`~torchrl_sail.trainer.sources`: where an iteration's transitions come from
  (:class:`OnPolicySource`, :class:`EpisodeReplaySource`);
* :mod:`~torchrl_sail.trainer.step`: :class:`SAILStep`, the TD / ``mu`` / policy updates;
* :mod:`~torchrl_sail.trainer.split_half`: :class:`SplitHalfSAILStep`, two half-data ``f_w`` and a step scaled
  by their agreement;
* :mod:`~torchrl_sail.trainer.loop`: :class:`SAILTrainer`, source -> step -> hooks;
* :mod:`~torchrl_sail.trainer.rounds`: :class:`RoundTrainer`, collector -> updater -> hooks (GAIL, SQIL);
* :mod:`~torchrl_sail.trainer.hooks`: evaluation, policy selection, logging, progress, checkpoints;
* :mod:`~torchrl_sail.trainer.hook_states`: the hooks' states in a checkpoint, by name;
* :mod:`~torchrl_sail.trainer.collector`: :class:`ResumableCollector`.
"""
from .collector import ResumableCollector
from .hooks import CheckpointError, CheckpointHook, EvaluationHook, LoggingHook, PolicySelectionHook, ProgressHook
from .loop import SAILTrainer, TrainerState
from .rounds import RoundTrainer
from .sources import (FIRST_STATE_RULES, EpisodeReplaySource, GroupedSource, OnPolicySource, SegmentReplaySource,
                      Transitions)
from .split_half import AveragedStateDistMean, SplitHalfSAILStep
from .step import SAILStep

__all__ = [
    "CheckpointError",
    "CheckpointHook",
    "EpisodeReplaySource",
    "EvaluationHook",
    "PolicySelectionHook",
    "GroupedSource",
    "AveragedStateDistMean",
    "SplitHalfSAILStep",
    "FIRST_STATE_RULES",
    "LoggingHook",
    "OnPolicySource",
    "SegmentReplaySource",
    "ProgressHook",
    "ResumableCollector",
    "RoundTrainer",
    "SAILStep",
    "SAILTrainer",
    "TrainerState",
    "Transitions",
]
