"""The collector-driven trainer follows Algorithm 1 and is reproducible."""
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs import StepCounter, TransformedEnv

from torchrl_sail import SAILObjective, SAILTrainer, StateDistGradLoss, TrainerConfig
from torchrl_sail.data import RestartLinker
from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net
from torchrl_sail.tabular import TabularEnv, TabularMDP


def episodic_mdp(seed=0, S=6, A=2):
    gen = torch.Generator().manual_seed(seed)
    P = torch.rand(S, A, S, generator=gen) + 0.05
    P = P / P.sum(-1, keepdim=True)
    initial = torch.zeros(S)
    initial[0] = 1.0
    terminal = torch.zeros(S, dtype=torch.bool)
    terminal[S - 1] = True
    return TabularMDP.from_dense(P, initial, terminal=terminal)


def demos_for(S):
    return TensorDict({"observation": torch.tensor([0, 1, 2, 2]), "action": torch.tensor([1, 0, 1, 1])}, [4])


def make_trainer(seed, iterations=3, lr=0.05, optimizer=torch.optim.SGD, collector=None, episodes=4):
    torch.manual_seed(seed)
    mdp = episodic_mdp()
    S, A = mdp.num_states, mdp.num_actions
    actor = make_tabular_actor(S, A, torch.randn(S, A, generator=torch.Generator().manual_seed(1)))
    f = make_tabular_grad_net(S, S * A)
    td_loss = StateDistGradLoss(f, actor)
    objective = SAILObjective(actor, f, prior_weight=0.1)
    opt = optimizer(objective.parameters(), lr=lr)
    if collector is None:
        env = TransformedEnv(TabularEnv(mdp, 4, seed=seed), StepCounter(30))
        collector = Collector(env, actor, frames_per_batch=4 * 5, total_frames=-1)
    cfg = TrainerConfig(iterations=iterations, episodes_per_iteration=episodes, td_lr=0.1, progress=False)
    trainer = SAILTrainer(collector, td_loss, objective, opt, demos_for(S), cfg)
    return trainer, actor, f


def test_one_iteration_matches_algorithm_1_by_hand():
    """After one iteration: f from per-transition TD on the batch, mu from its states,
    theta moved by lr * (mean_D g + mean_D f - mu - prior * theta)."""
    mdp = episodic_mdp()
    S, A = mdp.num_states, mdp.num_actions
    # a fixed [N, T] batch, as the collector gives it (episodes reset in place)
    env = TransformedEnv(TabularEnv(mdp, 3, seed=3), StepCounter(20))
    torch.manual_seed(0)
    batch = env.rollout(20, make_tabular_actor(S, A), break_when_any_done=False)
    assert batch["next", "terminated"].any()
    trainer, actor, f = make_trainer(0, iterations=1, collector=[batch], episodes=None)
    logits0 = actor.module[0].module.logits.detach().clone()
    trainer.train()

    # --- by hand, plain torch
    pi = torch.softmax(logits0, -1)
    linked = RestartLinker()(batch)
    # a terminating step is linked to the reset state that follows it
    t_idx = batch["next", "terminated"].squeeze(-1)[:, :-1].nonzero()
    for n, t in t_idx.tolist():
        assert int(batch["observation"][n, t + 1]) in linked["next", "observation"].tolist()
    table = torch.zeros(S, S * A)
    for s, a, sn in zip(linked["observation"].tolist(), linked["action"].tolist(), linked["next", "observation"].tolist()):
        g = torch.zeros(S * A)
        g[s * A : (s + 1) * A] = -pi[s]
        g[s * A + a] += 1
        table[sn] = table[sn] + 0.1 * (table[s] + g - table[sn])
    assert torch.allclose(f.module.table.detach(), table, atol=1e-6)
    mu = table[batch["observation"].reshape(-1)].mean(0)
    demos = demos_for(S)
    gbar = torch.zeros(S * A)
    for s, a in zip(demos["observation"].tolist(), demos["action"].tolist()):
        gbar[s * A : (s + 1) * A] -= pi[s]
        gbar[s * A + a] += 1
    gbar /= demos.numel()
    direction = gbar + table[demos["observation"]].mean(0) - mu - 0.1 * logits0.flatten()
    expected = logits0.flatten() + 0.05 * direction
    assert torch.allclose(actor.module[0].module.logits.detach().flatten(), expected, atol=1e-6)
    assert trainer.state.iteration == 1
    assert trainer.state.episodes == int(batch["next", "done"].sum())


def test_same_seed_same_result_and_other_seed_differs():
    results = []
    for seed in (5, 5, 6):
        trainer, actor, f = make_trainer(seed, iterations=4)
        trainer.train()
        trainer.collector.shutdown()
        results.append((actor.module[0].module.logits.detach().clone(), f.module.table.detach().clone()))
    assert torch.equal(results[0][0], results[1][0])
    assert torch.equal(results[0][1], results[1][1])
    assert not torch.equal(results[0][1], results[2][1])


def test_collector_sees_policy_updates():
    """The collector acts with the CURRENT policy (Algorithm 1 is on-policy).

    Episodes already under way when the policy changes finish with the steps
    they had (the collector carries them over, which avoids a bias toward short
    episodes), so the change shows fully within a few batches."""
    trainer, actor, f = make_trainer(0, iterations=1, lr=0.5)
    trainer.train()
    policy = actor.module[0].module
    with torch.no_grad():
        policy.logits.zero_()
        policy.logits[:, 0] = 50.0  # deterministic action 0 everywhere
    fractions = [float((trainer._next_batch()["action"] == 0).double().mean()) for _ in range(4)]
    trainer.collector.shutdown()
    assert fractions[-1] == 1.0, fractions
    assert all(p is q for p, q in zip(trainer.collector.policy.parameters(), actor.parameters()))


def test_empty_demonstrations_rejected():
    import pytest

    trainer, actor, f = make_trainer(0)
    with pytest.raises(ValueError, match="empty"):
        SAILTrainer(trainer.collector, trainer.td_loss, trainer.objective, trainer.policy_optimizer,
                    TensorDict({"observation": torch.zeros(0, dtype=torch.long), "action": torch.zeros(0, dtype=torch.long)}, [0]))
    trainer.collector.shutdown()


class _StackedWorkers:
    """A collector that hands out its batches as two stacked workers, ``[2, N/2, T]``,
    like TorchRL's MultiSyncCollector."""

    def __init__(self, collector):
        self.collector = collector

    def __iter__(self):
        for batch in self.collector:
            yield batch.reshape(2, batch.shape[0] // 2, batch.shape[1])

    def update_policy_weights_(self):
        pass

    def shutdown(self):
        self.collector.shutdown()


def test_stacked_worker_batches_train_like_one_batch():
    """[W, N/W, T] batches are flattened to [N, T] in order: the same run as one collector."""
    plain, actor_a, f_a = make_trainer(5, iterations=4)
    plain.train()
    plain.collector.shutdown()
    stacked, actor_b, f_b = make_trainer(5, iterations=4)
    stacked.collector = _StackedWorkers(stacked.collector)
    stacked.train()
    stacked.collector.shutdown()
    assert torch.equal(f_a.module.table, f_b.module.table)
    assert torch.equal(actor_a.module[0].module.logits, actor_b.module[0].module.logits)
    assert plain.state.frames == stacked.state.frames > 0
