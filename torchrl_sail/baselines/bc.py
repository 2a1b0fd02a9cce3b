"""Behaviour cloning for any probabilistic actor (Algorithm 1, line 2)."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase

__all__ = ["behaviour_cloning"]


def behaviour_cloning(
    actor, demonstrations: TensorDictBase, *, epochs: int = 100, batch_size: int = 128, lr: float = 1e-3,
    seed: int = 0, action_key="action", progress: bool = False,
) -> list[float]:
    """Maximise ``mean log pi(a|s)`` on the demonstrations with RMSprop; returns the loss per epoch.

    For a fixed-std Gaussian actor this is least squares on the mean (the
    network's output is the torque), for a Categorical actor cross-entropy on
    its logits.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.baselines import behaviour_cloning
        >>> from torchrl_sail.modules import make_categorical_mlp_actor
        >>> actor = make_categorical_mlp_actor(2, 2, hidden=(8,))
        >>> x = torch.randn(64, 2)
        >>> demos = TensorDict({"observation": x, "action": (x[:, 0] > 0).long()}, [64])
        >>> losses = behaviour_cloning(actor, demos, epochs=200, lr=1e-2)
        >>> losses[-1] < 0.5 * losses[0]
        True
    """
    demos = demonstrations.reshape(-1)
    n = demos.batch_size.numel()
    if n == 0:
        raise ValueError("behaviour_cloning: the demonstrations are empty")
    gen = torch.Generator().manual_seed(seed)
    opt = torch.optim.RMSprop(actor.parameters(), lr=lr)
    history = []
    epochs_iter = range(int(epochs))
    if progress:
        from tqdm.auto import tqdm

        epochs_iter = tqdm(epochs_iter, desc="behaviour cloning", dynamic_ncols=True)
    for _ in epochs_iter:
        perm = torch.randperm(n, generator=gen)
        total = 0.0
        for idx in perm.split(batch_size):
            mb = demos[idx]
            lp = actor.get_dist(mb.copy()).log_prob(mb.get(action_key))
            loss = -lp.reshape(idx.numel(), -1).sum(-1).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * idx.numel()
        history.append(total / n)
        if progress:
            epochs_iter.set_postfix(nll=round(history[-1], 4))
    return history
