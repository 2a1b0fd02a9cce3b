"""Supervised (behaviour-cloning) baselines."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

__all__ = ["tabular_supervised_policy"]


def tabular_supervised_policy(
    demonstrations: TensorDictBase,
    num_states: int,
    num_actions: int,
    *,
    logit_scale: float | None = None,
    observation_key: NestedKey = "observation",
    action_key: NestedKey = "action",
) -> tuple[torch.Tensor, torch.Tensor]:
    """The paper's tabular supervised baseline (section 4.1.1).

    In a state that appears in the demonstrations: the demonstrated action (the
    most frequent one, ties to the lowest index); elsewhere: uniformly random.

    Returns ``(probs [S, A], seen [S] bool)``. With ``logit_scale`` the
    returned probabilities are those of the softmax table SAIL starts from,
    ``softmax(logit_scale * onehot(a*))`` in seen states (finite logits, so the
    policy stays trainable); without it they are exactly 0/1 in seen states.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.baselines import tabular_supervised_policy
        >>> demos = TensorDict({"observation": torch.tensor([0, 0, 2]), "action": torch.tensor([1, 1, 0])}, [3])
        >>> probs, seen = tabular_supervised_policy(demos, 3, 2)
        >>> probs
        tensor([[0.0000, 1.0000],
                [0.5000, 0.5000],
                [1.0000, 0.0000]])
    """
    s = demonstrations.get(observation_key).reshape(-1).long()
    a = demonstrations.get(action_key).reshape(-1).long()
    counts = torch.zeros(num_states, num_actions)
    counts.index_put_((s, a), torch.ones_like(s, dtype=torch.float32), accumulate=True)
    seen = counts.sum(-1) > 0
    best = counts.argmax(-1)
    onehot = torch.nn.functional.one_hot(best, num_actions).float()
    if logit_scale is None:
        probs = torch.where(seen[:, None], onehot, torch.full_like(onehot, 1.0 / num_actions))
    else:
        logits = torch.where(seen[:, None], logit_scale * onehot, torch.zeros_like(onehot))
        probs = torch.softmax(logits, -1)
    return probs, seen


def tabular_supervised_logits(
    demonstrations: TensorDictBase, num_states: int, num_actions: int, *, logit_scale: float = 5.0, **keys
) -> torch.Tensor:
    """Logits of the softmax table SAIL starts from: ``logit_scale`` on the demonstrated action."""
    probs, seen = tabular_supervised_policy(demonstrations, num_states, num_actions, **keys)
    return torch.where(seen[:, None], logit_scale * (probs == 1).float(), torch.zeros_like(probs))


__all__.append("tabular_supervised_logits")
