"""Off-policy mu: the replay trainer and verify weight each transition's NEXT state by w_t.

With f set to the exact grad log d^pi plus an arbitrary constant, the only error left
in f - mu is the centring's. The next-state weighting estimates E_{d^pi}[f] better than
the current-state one (which truncating rho at c biases); benchmarks/offpolicy_mu_weighting.py
measured this with learned f (errors in mu 2-5x smaller).
"""
import torch
from torchrl.collectors import Collector

from torchrl_sail.data import OffPolicyWeights
from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net
from torchrl_sail.tabular import TabularEnv, grad_log_stationary, random_mdp, stationary_distribution
from torchrl_sail.trainer import EpisodeReplaySource
from torchrl_sail.updaters import StateDistMean


def test_next_state_weighting_centres_better_than_current_state():
    mdp, target = random_mdp(10, 3, seed=1)
    behaviour = target + 2.0 * torch.randn(target.shape, generator=torch.Generator().manual_seed(1))
    ref = grad_log_stationary(mdp, target).float()
    f = make_tabular_grad_net(10, 30)
    with torch.no_grad():
        f.module.table.copy_(ref + torch.randn(30, generator=torch.Generator().manual_seed(2)) * 3)  # + a constant
    exact_mu = stationary_distribution(mdp, target).float() @ f.module.table.detach()
    weigher = OffPolicyWeights(make_tabular_actor(10, 3, target), carry=True)
    collector = Collector(TabularEnv(mdp, num_envs=64, seed=0), make_tabular_actor(10, 3, behaviour),
                          frames_per_batch=64 * 50, total_frames=64 * 50 * 20)
    cur, nxt, w = [], [], []
    for batch in collector:
        batch = weigher(batch).reshape(-1)
        cur.append(batch.select("observation"))
        nxt.append(batch.get("next").select("observation"))
        w.append(batch.get(weigher.out_key))
    collector.shutdown()
    mean = StateDistMean(f)
    w = torch.cat(w)
    err_next = float((mean.mean(torch.cat(nxt), w) - exact_mu).norm() / ref.norm())
    err_cur = float((mean.mean(torch.cat(cur), w) - exact_mu).norm() / ref.norm())
    assert err_next < 0.5 * err_cur, (err_next, err_cur)


def test_replay_source_gives_next_states_and_their_weights():
    from tensordict import TensorDict

    from torchrl_sail.data import EpisodeReplayBuffer

    class Constant(torch.nn.Module):
        out_key = "sail_weight"

        def forward(self, td):
            td.set("sail_weight", torch.arange(td.numel(), dtype=torch.float32).reshape(td.shape))
            return td

    replay = EpisodeReplayBuffer(4, 5, transform=Constant(), seed=0)
    ep = TensorDict({"observation": torch.tensor([0, 1, 2]), "action": torch.tensor([0, 0, 0]),
                     "next": {"observation": torch.tensor([1, 2, 7]), "done": torch.tensor([[False], [False], [True]]),
                              "terminated": torch.tensor([[False], [False], [True]])}}, [3])
    replay.extend([ep])
    source = EpisodeReplaySource(replay, new_episodes=0, sample_episodes=1)
    part = next(source.iteration())
    # the terminating transition leads back to the episode's first state (the restart link)
    assert part.states["observation"].tolist() == [1, 2, 0]
    assert part.weights.tolist() == part.transitions["sail_weight"].tolist()
