"""Data handling: episodes, demonstrations, replay-buffer transforms."""
from .episodes import episode_starts, link_episode_restarts

__all__ = ["episode_starts", "link_episode_restarts"]
