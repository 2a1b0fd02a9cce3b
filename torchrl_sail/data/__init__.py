"""Data handling: episodes, demonstrations, replay-buffer transforms."""
from .demonstrations import DemonstrationError, load_demonstrations, save_demonstrations, validate_demonstrations
from .episode_buffer import EpisodeAssembler, EpisodeReplayBuffer
from .episodes import RestartLinker, episode_starts, link_episode_restarts
from .offpolicy import OffPolicyWeights, emphatic_trace
from .segment_replay import SegmentReplayBuffer
from .state_distance import DemoStateDistance

__all__ = [
    "DemoStateDistance",
    "DemonstrationError",
    "EpisodeAssembler",
    "EpisodeReplayBuffer",
    "OffPolicyWeights",
    "RestartLinker",
    "SegmentReplayBuffer",
    "emphatic_trace",
    "episode_starts",
    "link_episode_restarts",
    "load_demonstrations",
    "save_demonstrations",
    "validate_demonstrations",
]
