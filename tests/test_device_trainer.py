"""The whole neural SAIL path (actor, f, scores, TD updater, mu, policy step, trainer) on a chosen device."""
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_sail.modules import make_gaussian_actor, make_mlp_grad_net
from torchrl_sail.objectives import SAILLoss, StateDistGradLoss
from torchrl_sail.scores import num_parameters
from torchrl_sail.trainer import OnPolicySource, SAILStep, SAILTrainer
from torchrl_sail.updaters import MinibatchTD, StateDistMean

DEVICES = [
    pytest.param("cpu", id="cpu"),
    pytest.param("cuda", id="cuda", marks=pytest.mark.skipif(not torch.cuda.is_available(),
                                                             reason="no CUDA device on this machine")),
]


class _DeviceBatches:
    """A collector stand-in: [N, T] batches of the current policy's actions, built on ``device``."""

    def __init__(self, actor, device, batches=3, N=4, T=8, obs_dim=3, seed=0):
        self.actor, self.device, self.shape, self.obs_dim = actor, device, (N, T), obs_dim
        self.batches, self.gen = batches, torch.Generator().manual_seed(seed)

    def __iter__(self):
        N, T = self.shape
        for _ in range(self.batches):
            obs = torch.randn(N, T, self.obs_dim, generator=self.gen).to(self.device)
            nxt = torch.randn(N, T, self.obs_dim, generator=self.gen).to(self.device)
            done = torch.zeros(N, T, 1, dtype=torch.bool, device=self.device)
            done[:, -1] = True
            td = TensorDict({"observation": obs, "next": {"observation": nxt, "done": done, "terminated": done.clone()}},
                            [N, T], device=self.device)
            with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
                td = self.actor(td)
            yield td  # outside the no_grad block: the consumer's TD step needs autograd

    def update_policy_weights_(self):
        pass

    def shutdown(self):
        pass


def run_on(device: str | None, seed: int = 0):
    """The run with everything on ``device`` (None: no device argument anywhere, the defaults)."""
    torch.manual_seed(seed)
    dev = torch.device(device or "cpu")
    kw = {} if device is None else {"device": dev}
    actor = make_gaussian_actor(3, 2, hidden=(8,), std=0.3, **kw)
    f = make_mlp_grad_net(3, num_parameters(actor), hidden=(16,), zero_last=False, **kw)
    td_loss = StateDistGradLoss(f, actor)
    mu = StateDistMean(f)
    objective = SAILLoss(actor, f, state_dist_mean=mu, prior_weight=1e-3)
    demos = TensorDict({"observation": torch.randn(10, 3), "action": torch.rand(10, 2) - 0.5}, [10])
    demos = demos if device is None else demos.to(dev)
    step = SAILStep(MinibatchTD(td_loss, torch.optim.RMSprop(td_loss.parameters(), lr=1e-3), minibatch=16),
                    objective, torch.optim.RMSprop(objective.parameters(), lr=1e-3), demos, grad_net=f,
                    demo_batch_size=4)
    trainer = SAILTrainer(OnPolicySource(_DeviceBatches(actor, dev), episodes_per_iteration=4), step, iterations=3)
    trainer.train()
    return actor, f, mu, trainer


@pytest.mark.parametrize("device", DEVICES)
def test_neural_path_runs_on_the_device(device):
    actor, f, mu, trainer = run_on(device)
    dev = torch.device(device)
    assert trainer.state.iteration == 3 and trainer.state.frames == 3 * 32
    for p in [*actor.parameters(), *f.parameters(), mu.mu]:
        assert p.device.type == dev.type and torch.isfinite(p).all()
    if device != "cpu":  # the same numbers as on the CPU, to float tolerance
        actor_cpu, f_cpu, mu_cpu, _ = run_on("cpu")
        for a, b in zip(actor.parameters(), actor_cpu.parameters()):
            torch.testing.assert_close(a.cpu(), b, atol=1e-4, rtol=1e-4)


def test_explicit_cpu_equals_the_default():
    actor, f, mu, _ = run_on("cpu", seed=3)
    actor2, f2, mu2, _ = run_on(None, seed=3)
    assert all(torch.equal(a, b) for a, b in zip(actor.parameters(), actor2.parameters()))
    assert all(torch.equal(a, b) for a, b in zip(f.parameters(), f2.parameters()))
    torch.testing.assert_close(mu.mu, mu2.mu, rtol=0, atol=0)


def run_reuse_on(device: str, seed: int = 0):
    """Neural off-policy SAIL (SegmentReplaySource) with the actor, f, the replay storage and the weights on
    ``device``."""
    from torchrl_sail.data import OffPolicyWeights, SegmentReplayBuffer
    from torchrl_sail.trainer import SegmentReplaySource

    torch.manual_seed(seed)
    dev = torch.device(device)
    actor = make_gaussian_actor(3, 2, hidden=(8,), std=0.3, device=dev)
    f = make_mlp_grad_net(3, num_parameters(actor), hidden=(16,), zero_last=False, device=dev)
    td_loss = StateDistGradLoss(f, actor)
    weigher = OffPolicyWeights(actor, truncation=2.0, trace_clip=2.0)  # the policy moves fast here (lr 1e-3)
    td_loss.set_keys(weight=weigher.out_key)
    mu = StateDistMean(f)
    objective = SAILLoss(actor, f, state_dist_mean=mu, prior_weight=1e-3)
    demos = TensorDict({"observation": torch.randn(10, 3), "action": torch.rand(10, 2) - 0.5}, [10]).to(dev)
    step = SAILStep(MinibatchTD(td_loss, torch.optim.RMSprop(td_loss.parameters(), lr=1e-3), minibatch=16),
                    objective, torch.optim.RMSprop(objective.parameters(), lr=1e-3), demos, grad_net=f,
                    demo_batch_size=4)
    replay = SegmentReplayBuffer(200, transform=weigher, seed=seed, device=dev)
    source = SegmentReplaySource(replay, _DeviceBatches(actor, dev, batches=4), replay_ratio=2.0)
    trainer = SAILTrainer(source, step, iterations=4)
    trainer.train()
    return actor, f, mu, trainer, replay


@pytest.mark.parametrize("device", DEVICES)
def test_neural_replay_path_runs_on_the_device(device):
    actor, f, mu, trainer, replay = run_reuse_on(device)
    dev = torch.device(device)
    assert trainer.state.iteration == 4 and trainer.state.frames == 4 * 32 and len(replay) == 16
    sample = replay.sample(3)
    assert sample["observation"].device.type == dev.type and sample["sail_weight"].device.type == dev.type
    for p in [*actor.parameters(), *f.parameters(), mu.mu]:
        assert p.device.type == dev.type and torch.isfinite(p).all()
    if device != "cpu":
        actor_cpu, *_ = run_reuse_on("cpu")
        for a, b in zip(actor.parameters(), actor_cpu.parameters()):
            torch.testing.assert_close(a.cpu(), b, atol=1e-4, rtol=1e-4)
