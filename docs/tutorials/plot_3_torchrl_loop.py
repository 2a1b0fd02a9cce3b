"""
The losses in a hand-written TorchRL loop
=========================================

SAIL's two losses are plain TorchRL ``LossModule``\\ s: use them in your own loop with your
own collector and optimisers. Here on gymnasium's ``Pendulum-v1`` with a few demonstrations
of a hand-written controller, for a handful of batches (the numbers are not a result: the
point is the loop).
"""

# %%
import warnings

# TorchRL's note on transforms it will add to collectors in a later version says nothing
# about this script.
warnings.filterwarnings("ignore", message=".*missing transforms required by the policy")

import math

import torch
from tensordict import TensorDict
from torchrl.collectors import Collector

from torchrl_sail.baselines import behaviour_cloning
from torchrl_sail.data import RestartLinker
from torchrl_sail.envs import make_gym_env
from torchrl_sail.modules import make_gaussian_actor, make_mlp_grad_net
from torchrl_sail.objectives import SAILLoss, StateDistGradLoss
from torchrl_sail.scores import num_parameters
from torchrl_sail.updaters import StateDistMean

torch.set_num_threads(1)
torch.manual_seed(0)

# %%
# Demonstrations: a TensorDict of ``observation`` and ``action`` pairs. Any source works; here
# an energy-shaping swing-up controller on the gymnasium env.
import gymnasium as gym


def controller(obs):
    cos, sin, speed = obs
    angle = math.atan2(sin, cos)
    if cos > 0.8:  # near the top: a PD controller
        return max(-2.0, min(2.0, -10.0 * angle - 2.0 * speed))
    energy = 0.5 * speed**2 + 10.0 * (cos - 1.0)  # 0 at the top
    return 2.0 if speed * energy <= 0 else -2.0


env = gym.make("Pendulum-v1")
observations, actions = [], []
for episode in range(2):
    obs, _ = env.reset(seed=episode)
    for _ in range(200):
        act = controller(obs)
        observations.append(torch.as_tensor(obs, dtype=torch.float32))
        actions.append(torch.tensor([act], dtype=torch.float32))
        obs, *_ = env.step([act])
demos = TensorDict({"observation": torch.stack(observations), "action": torch.stack(actions)},
                   batch_size=[len(actions)])
print(demos)

# %%
# The policy (a Gaussian MLP actor), its behaviour-cloning start, ``f_w`` (observation ->
# one entry per policy parameter), the two losses and two optimisers.
actor = make_gaussian_actor(3, 1, hidden=(32,), std=0.3)
behaviour_cloning(actor, demos, epochs=50)
f = make_mlp_grad_net(3, num_parameters(actor), hidden=(32, 32))
td_loss = StateDistGradLoss(f, actor, gamma=1.0)  # TD objective of f_w (eq. 5)
mu = StateDistMean(f)  # mu = E_{d^pi}[f_w] (Alg. 1 line 6)
objective = SAILLoss(actor, f, state_dist_mean=mu)  # likelihood + state term + prior (Alg. 1 line 7)
f_opt = torch.optim.RMSprop(td_loss.parameters(), lr=1e-4)
pi_opt = torch.optim.RMSprop(objective.parameters(), lr=1e-5)

# %%
# The loop: TD on sequential minibatches of the restart-linked stream, ``mu`` from the
# sampled states, then one policy step on the demonstrations.
linker = RestartLinker()  # links a finished episode to the next one's start (a no-op on Pendulum)
collector = Collector(make_gym_env("Pendulum-v1", num_envs=4, seed=0), actor, frames_per_batch=100, total_frames=500)
for batch in collector:
    for mb in linker(batch).split(16):
        loss = td_loss(mb)["loss_state_dist_grad"]
        f_opt.zero_grad()
        loss.backward()
        f_opt.step()
    mu.update(batch.reshape(-1))
    losses = objective(demos)
    total = sum(v for k, v in losses.items() if k.startswith("loss_"))
    pi_opt.zero_grad()
    total.backward()
    pi_opt.step()
    print({k: round(float(v.detach()), 3) for k, v in losses.items() if k.startswith("loss_")})
collector.shutdown()
