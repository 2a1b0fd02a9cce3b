"""DAgger (Ross, Gordon & Bagnell 2011) on a tabular MDP, with the oracle as the interactive expert.

An upper reference, not a peer: it asks the expert for the right action in every state the
learner visits, information SAIL, GAIL and BC do not have. Each round runs the current
policy for ``episodes_per_round`` episodes, labels every state they visited with the
expert's action, adds them to the dataset and refits the tabular supervised policy (the
labelled action where labelled, uniform elsewhere).
"""
from __future__ import annotations

from collections.abc import Callable

import torch

from ..tabular import sample_episodes

__all__ = ["tabular_dagger"]


def tabular_dagger(mdp, demo_states: torch.Tensor, demo_actions: torch.Tensor, expert_actions: torch.Tensor, *,
                   rounds: int, episodes_per_round: int, max_steps: int, seed: int = 0,
                   evaluate: Callable[[torch.Tensor], dict] | None = None,
                   eval_interval: int = 0) -> tuple[torch.Tensor, list[dict], int]:
    """``(probs [S, A], history, frames)`` after ``rounds`` rounds of DAgger.

    ``history`` holds ``{"iteration", "episodes", "frames", **evaluate(probs)}`` every
    ``eval_interval`` rounds (and at 0 and the end) when ``evaluate`` is given.

    Examples:
        >>> import torch
        >>> from torchrl_sail.baselines.dagger import tabular_dagger
        >>> from torchrl_sail.tabular import random_mdp
        >>> mdp, _ = random_mdp(6, 2, seed=0)
        >>> expert = torch.zeros(6, dtype=torch.long)
        >>> probs, _, frames = tabular_dagger(mdp, torch.tensor([0]), torch.tensor([0]), expert, rounds=3,
        ...                                   episodes_per_round=5, max_steps=20)
        >>> bool((probs[:, 0] >= 0.5).all()), frames > 0
        (True, True)
    """
    if rounds < 0 or episodes_per_round < 1:
        raise ValueError(f"rounds must be >= 0 and episodes_per_round >= 1, got {rounds} and {episodes_per_round}")
    S, A = mdp.num_states, mdp.num_actions
    if expert_actions.shape != (S,):
        raise ValueError(f"expert_actions must have shape [{S}], got {list(expert_actions.shape)}")
    labels = torch.full((S,), -1, dtype=torch.long)
    labels[demo_states.long()] = demo_actions.long()

    def policy() -> torch.Tensor:
        probs = torch.full((S, A), 1.0 / A)
        known = labels >= 0
        probs[known] = torch.nn.functional.one_hot(labels[known], A).float()
        return probs

    history: list[dict] = []
    frames = episodes = 0

    def record(k: int) -> None:
        if evaluate is not None:
            history.append({"iteration": k, "episodes": episodes, "frames": frames, **evaluate(policy())})

    record(0)
    for k in range(1, rounds + 1):
        stats = sample_episodes(mdp, policy(), episodes_per_round, max_steps, seed=seed * 1_000_003 + k)
        frames += int(stats.lengths.sum())
        episodes += episodes_per_round
        new = stats.visited & (labels < 0)
        labels[new] = expert_actions[new]
        if eval_interval and k % eval_interval == 0 and k != rounds:
            record(k)
    if rounds:
        record(rounds)
    return policy(), history, frames
