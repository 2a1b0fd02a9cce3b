"""Behaviour cloning for any probabilistic actor (Algorithm 1, line 2)."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase

__all__ = ["BCHistory", "behaviour_cloning"]


class BCHistory(list):
    """The training loss per epoch (a list, as before), plus the held-out record when there is one.

    Attributes:
        holdout: held-out loss per epoch ([] without a held-out slice).
        best_epoch: the epoch whose weights were kept (the last one without a held-out slice).
        stopped_epoch: the last epoch run (earlier than ``epochs`` when patience ran out).
    """

    def __init__(self) -> None:
        super().__init__()
        self.holdout: list[float] = []
        self.best_epoch = -1
        self.stopped_epoch = -1


def bc_record(history: BCHistory) -> dict:
    """What a run records of a BC history: the held-out figures when there was a held-out slice."""
    if not history.holdout:
        return {}
    return {"bc_best_epoch": history.best_epoch, "bc_stopped_epoch": history.stopped_epoch,
            "bc_best_holdout_nll": history.holdout[history.best_epoch]}


def tuned_bc_kwargs(opts) -> dict:
    """:func:`behaviour_cloning`'s regularisation arguments from a domain's ``bc_*`` options."""
    return {"weight_decay": float(opts.bc_weight_decay), "holdout": float(opts.bc_holdout),
            "patience": None if opts.bc_patience is None else int(opts.bc_patience)}


def _nll(actor, demos: TensorDictBase, action_key) -> torch.Tensor:
    lp = actor.get_dist(demos.copy()).log_prob(demos.get(action_key))
    return -lp.reshape(demos.batch_size.numel(), -1).sum(-1).mean()


def behaviour_cloning(
    actor, demonstrations: TensorDictBase, *, epochs: int = 100, batch_size: int = 128, lr: float = 1e-3,
    seed: int = 0, action_key="action", progress: bool = False, weight_decay: float = 0.0,
    holdout: float = 0.0, patience: int | None = None,
) -> BCHistory:
    """Maximise ``mean log pi(a|s)`` on the demonstrations with RMSprop; returns the loss per epoch.

    For a fixed-std Gaussian actor this is least squares on the mean (the
    network's output is the torque), for a Categorical actor cross-entropy on
    its logits.

    Regularised BC (the "tuned BC" baseline): ``weight_decay`` is RMSprop's L2
    term; ``holdout`` keeps the last fraction of the demonstration steps (a
    contiguous slice in recorded order: neighbouring steps of one trajectory
    are nearly copies, so a random split would leak) out of training and
    evaluates its loss after every epoch; the weights of the best held-out
    epoch are restored at the end, and with ``patience`` training stops once
    that many epochs have passed without a better held-out loss.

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
        >>> h = behaviour_cloning(actor, demos, epochs=50, lr=1e-2, holdout=0.25, patience=5)
        >>> len(h.holdout) == h.stopped_epoch + 1 and 0 <= h.best_epoch <= h.stopped_epoch
        True
    """
    demos = demonstrations.reshape(-1)
    n = demos.batch_size.numel()
    if n == 0:
        raise ValueError("behaviour_cloning: the demonstrations are empty")
    if not 0.0 <= holdout < 1.0:
        raise ValueError(f"behaviour_cloning: holdout must lie in [0, 1), got {holdout}")
    if weight_decay < 0:
        raise ValueError(f"behaviour_cloning: weight_decay must be >= 0, got {weight_decay}")
    if patience is not None and (patience < 1 or holdout == 0.0):
        raise ValueError("behaviour_cloning: patience needs a held-out slice (holdout > 0) and must be >= 1, "
                         f"got patience={patience}, holdout={holdout}")
    held = int(round(n * holdout))
    if holdout > 0 and not 1 <= held < n:
        raise ValueError(f"behaviour_cloning: holdout={holdout} of {n} steps leaves {held} held out and "
                         f"{n - held} to train on; both must be >= 1")
    train, valid = (demos[: n - held], demos[n - held:]) if held else (demos, None)
    n_train = n - held
    gen = torch.Generator().manual_seed(seed)
    opt = torch.optim.RMSprop(actor.parameters(), lr=lr, weight_decay=weight_decay)
    history = BCHistory()
    best, best_state = float("inf"), None
    epochs_iter = range(int(epochs))
    if progress:
        from tqdm.auto import tqdm

        epochs_iter = tqdm(epochs_iter, desc="behaviour cloning", dynamic_ncols=True)
    for epoch in epochs_iter:
        perm = torch.randperm(n_train, generator=gen)
        total = 0.0
        for idx in perm.split(batch_size):
            loss = _nll(actor, train[idx], action_key)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * idx.numel()
        history.append(total / n_train)
        history.stopped_epoch = epoch
        if valid is not None:
            with torch.no_grad():
                v = float(_nll(actor, valid, action_key))
            history.holdout.append(v)
            if v < best:
                best, history.best_epoch = v, epoch
                best_state = {k: t.detach().clone() for k, t in actor.state_dict().items()}
            elif patience is not None and epoch - history.best_epoch >= patience:
                break
        if progress:
            post = {"nll": round(history[-1], 4)}
            if valid is not None:
                post["holdout_nll"] = round(history.holdout[-1], 4)
            epochs_iter.set_postfix(post)
    if best_state is not None:
        actor.load_state_dict(best_state)
    else:
        history.best_epoch = history.stopped_epoch
    return history
