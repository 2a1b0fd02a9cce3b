"""Regularised behaviour cloning: weight decay, a held-out slice, early stopping."""
import pytest
import torch
from tensordict import TensorDict

from torchrl_sail.baselines import behaviour_cloning
from torchrl_sail.config import ConfigError
from torchrl_sail.modules import make_gaussian_actor


def noisy_demos(n=48, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(n, 3, generator=g)
    a = torch.tanh(x @ torch.tensor([[1.0], [-0.5], [0.2]])) + 0.3 * torch.randn(n, 1, generator=g)
    return TensorDict({"observation": x, "action": a}, [n])


def make_actor(seed=0):
    torch.manual_seed(seed)
    return make_gaussian_actor(3, 1, hidden=(64, 64), std=0.1)


def heldout_nll(actor, demos, fraction):
    held = int(round(demos.batch_size[0] * fraction))
    valid = demos[-held:]
    with torch.no_grad():
        return float(-actor.get_dist(valid.copy()).log_prob(valid["action"]).reshape(held, -1).sum(-1).mean())


def test_defaults_train_exactly_as_before():
    """No decay, no held-out slice: the loop of the untuned BC, step for step (shipped BC files depend on it)."""
    demos = noisy_demos()
    ours = make_actor()
    behaviour_cloning(ours, demos, epochs=5, batch_size=16, lr=1e-3, seed=3)
    ref = make_actor()
    gen = torch.Generator().manual_seed(3)
    opt = torch.optim.RMSprop(ref.parameters(), lr=1e-3)
    for _ in range(5):
        for idx in torch.randperm(48, generator=gen).split(16):
            mb = demos[idx]
            loss = -ref.get_dist(mb.copy()).log_prob(mb["action"]).reshape(idx.numel(), -1).sum(-1).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    for p, q in zip(ours.parameters(), ref.parameters()):
        assert torch.equal(p, q)


def test_holdout_keeps_the_best_epoch_and_patience_stops():
    """A 64-64 net on 36 noisy points overfits: the held-out loss turns up, and the kept weights are its minimum."""
    demos = noisy_demos()
    actor = make_actor()
    h = behaviour_cloning(actor, demos, epochs=400, batch_size=16, lr=3e-3, holdout=0.25, patience=30)
    assert len(h) == len(h.holdout) == h.stopped_epoch + 1
    assert h.stopped_epoch < 399, "the held-out loss should have stopped improving"
    assert h.stopped_epoch - h.best_epoch == 30
    assert min(h.holdout) == h.holdout[h.best_epoch] < h.holdout[-1]
    assert heldout_nll(actor, demos, 0.25) == pytest.approx(h.holdout[h.best_epoch], rel=1e-5)
    # the held-out steps were not trained on: the training loss ends far below the held-out one
    assert h[-1] < h.holdout[-1]


def test_weight_decay_shrinks_the_weights():
    demos = noisy_demos()
    plain, decayed = make_actor(), make_actor()
    behaviour_cloning(plain, demos, epochs=60, batch_size=16, lr=1e-3)
    behaviour_cloning(decayed, demos, epochs=60, batch_size=16, lr=1e-3, weight_decay=0.5)

    def norm(actor):
        return sum(float(p.detach().pow(2).sum()) for n, p in actor.named_parameters() if "weight" in n)

    assert norm(decayed) < 0.8 * norm(plain)


@pytest.mark.parametrize("kwargs, match", [
    ({"holdout": 1.0}, "holdout must lie in"),
    ({"holdout": -0.1}, "holdout must lie in"),
    ({"weight_decay": -1.0}, "weight_decay"),
    ({"patience": 5}, "patience needs a held-out slice"),
    ({"holdout": 0.25, "patience": 0}, "patience needs a held-out slice"),
    ({"holdout": 0.001}, "leaves 0 held out"),
])
def test_bad_settings_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        behaviour_cloning(make_actor(), noisy_demos(), epochs=1, **kwargs)


def test_walker_options_are_checked_by_the_config():
    from torchrl_sail.app import compose_config
    from torchrl_sail.config import load_config

    base = ["domain=walker", "algo=bc"]
    cfg = load_config(compose_config(base + ["domain.bc_holdout=0.1", "domain.bc_patience=50",
                                             "domain.bc_weight_decay=1e-4"]))
    assert (cfg.domain.bc_holdout, cfg.domain.bc_patience, cfg.domain.bc_weight_decay) == (0.1, 50, 1e-4)
    for bad in ("domain.bc_holdout=1.0", "domain.bc_patience=0", "domain.bc_weight_decay=-1"):
        with pytest.raises(ConfigError, match=bad.split("=")[0]):
            load_config(compose_config(base + [bad]))
