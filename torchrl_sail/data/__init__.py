"""Data handling: episodes, demonstrations, replay-buffer transforms."""
from .demonstrations import DemonstrationError, load_demonstrations, save_demonstrations, validate_demonstrations
from .episodes import RestartLinker, episode_starts, link_episode_restarts

__all__ = [
    "DemonstrationError",
    "RestartLinker",
    "episode_starts",
    "link_episode_restarts",
    "load_demonstrations",
    "save_demonstrations",
    "validate_demonstrations",
]
