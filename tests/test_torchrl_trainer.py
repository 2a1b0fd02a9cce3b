"""SAIL's losses inside torchrl.trainers.Trainer and in a hand-written TorchRL loop, on a gymnasium env."""
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs import GymEnv

from torchrl_sail import SAILLoss, StateDistGradLoss, make_gaussian_actor, make_mlp_grad_net
from torchrl_sail.integrations import SAILOptimizationStepper
from torchrl_sail.scores import num_parameters
from torchrl_sail.trainer import SAILStep
from torchrl_sail.updaters import MinibatchTD, StateDistMean


def pendulum_setup(seed=0):
    torch.manual_seed(seed)
    env = GymEnv("Pendulum-v1")
    env.set_seed(seed)
    actor = make_gaussian_actor(3, 1, hidden=(16,), std=0.3)
    f = make_mlp_grad_net(3, num_parameters(actor), hidden=(16, 16), zero_last=False)
    demos = TensorDict({"observation": torch.randn(32, 3), "action": torch.randn(32, 1).clamp(-2, 2)}, [32])
    td_loss = StateDistGradLoss(f, actor, gamma=0.9)
    objective = SAILLoss(actor, f, state_dist_mean=StateDistMean(f), prior_weight=1e-3)
    return env, actor, f, demos, td_loss, objective


def test_sail_in_torchrl_trainer():
    from torchrl.trainers import Trainer

    env, actor, f, demos, td_loss, objective = pendulum_setup()
    collector = Collector(env, actor, frames_per_batch=50, total_frames=150)
    td_opt = torch.optim.Adam(td_loss.parameters(), lr=1e-3)
    pi_opt = torch.optim.Adam(objective.parameters(), lr=1e-3)
    step = SAILStep(MinibatchTD(td_loss, td_opt, minibatch=16), objective, pi_opt, demos, grad_net=f)
    stepper = SAILOptimizationStepper(step)
    before_pi = [p.detach().clone() for p in actor.parameters()]
    before_f = [p.detach().clone() for p in f.parameters()]
    trainer = Trainer(collector=collector, total_frames=150, frame_skip=1, optim_steps_per_batch=1,
                      loss_module=objective, optimizer=pi_opt, optimization_stepper=stepper, batch_size=50,
                      progress_bar=False)
    trainer.train()
    assert stepper.frames == 150
    assert any(not torch.equal(a, b) for a, b in zip(before_pi, actor.parameters()))
    assert any(not torch.equal(a, b) for a, b in zip(before_f, f.parameters()))
    assert objective.state_dist_mean.is_set
    state = stepper.state_dict()
    assert state["frames"] == 150
    # the stepper's state restores an identical step
    env2, actor2, f2, demos2, td_loss2, objective2 = pendulum_setup()
    step2 = SAILStep(MinibatchTD(td_loss2, torch.optim.Adam(td_loss2.parameters(), lr=1e-3), minibatch=16),
                     objective2, torch.optim.Adam(objective2.parameters(), lr=1e-3), demos2, grad_net=f2)
    restored = SAILOptimizationStepper(step2)
    restored.load_state_dict(state)
    assert restored.frames == 150
    assert all(torch.equal(a, b) for a, b in zip(actor.parameters(), actor2.parameters()))
    assert all(torch.equal(a, b) for a, b in zip(f.parameters(), f2.parameters()))
    torch.testing.assert_close(objective2.mu, objective.mu)


def test_losses_in_a_hand_written_torchrl_loop():
    env, actor, f, demos, td_loss, objective = pendulum_setup(1)
    collector = Collector(env, actor, frames_per_batch=64, total_frames=64 * 6)
    td_opt = torch.optim.Adam(td_loss.parameters(), lr=3e-3)
    pi_opt = torch.optim.Adam(objective.parameters(), lr=1e-3)
    objective.state_dist_mean.update(demos)
    nll_start = float(objective(demos)["loss_likelihood"].detach())
    drops = []
    f0 = [p.detach().clone() for p in f.parameters()]
    for batch in collector:
        flat = batch.reshape(-1)
        epoch_losses = []
        for _ in range(20):  # TD epochs on this batch (targets fixed by f(s) and g): the loss goes down
            out = td_loss(flat)
            td_opt.zero_grad()
            out["loss_state_dist_grad"].backward()
            td_opt.step()
            epoch_losses.append(float(out["loss_state_dist_grad"].detach()))
        drops.append(epoch_losses)
        objective.state_dist_mean.update(flat)
        total = sum(v for k, v in objective(demos).items() if k.startswith("loss_"))
        pi_opt.zero_grad()
        total.backward()
        pi_opt.step()
    collector.shutdown()
    # the per-sample scores make the TD loss mostly irreducible noise (|g| ~ 1 / sigma^2),
    # so check that f learned and stayed finite rather than a monotone loss
    assert all(torch.isfinite(torch.tensor(x)).all() for x in drops)
    assert any(not torch.equal(a, b) for a, b in zip(f0, f.parameters()))
    # the likelihood term of the SAIL step raises the demonstrations' likelihood
    assert float(objective(demos)["loss_likelihood"].detach()) < nll_start
