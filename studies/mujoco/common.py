"""Pieces shared by ``train_expert.py`` and ``record_demos.py``.

The expert file (``expert.pt``) is a plain dict of tensors, strings and numbers (it loads with
``torch.load(weights_only=True)``): the MLP's weights, the state-independent log standard
deviation, and the observation normaliser's mean and variance, folded in so that
:func:`load_expert` returns a module that maps a raw observation to the mean action.
"""
from __future__ import annotations

import os

import torch
from torch import nn
from torchrl.data import Unbounded
from torchrl.envs import Transform

EXPERT_FORMAT = "torchrl-sail-mujoco-expert-1"
ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}

#: PPO settings per environment (one batch of ``n_steps`` over all envs, observation and reward
#: normalisation). Hopper-v5 and Walker2d-v5: the common MuJoCo PPO defaults (Schulman et al. 2017;
#: CleanRL's ``ppo_continuous_action``). HalfCheetah-v5: settings in the style of rl-baselines3-zoo's
#: HalfCheetah PPO entry, not checked by a run. Every value can be overridden on the command line.
PRESETS = {
    "Hopper-v5": dict(n_steps=2048, batch_size=64, n_epochs=10, gamma=0.99, gae_lambda=0.95, lr=3e-4,
                      ent_coef=0.0, vf_coef=0.5, clip=0.2, max_grad_norm=0.5, log_std_init=0.0,
                      hidden=64, activation="tanh", anneal_lr=True),
    "Walker2d-v5": dict(n_steps=2048, batch_size=64, n_epochs=10, gamma=0.99, gae_lambda=0.95, lr=3e-4,
                        ent_coef=0.0, vf_coef=0.5, clip=0.2, max_grad_norm=0.5, log_std_init=0.0,
                        hidden=64, activation="tanh", anneal_lr=True),
    "HalfCheetah-v5": dict(n_steps=512, batch_size=64, n_epochs=20, gamma=0.98, gae_lambda=0.92, lr=2.0633e-5,
                           ent_coef=0.000401762, vf_coef=0.58096, clip=0.1, max_grad_norm=0.8, log_std_init=-2.0,
                           hidden=256, activation="relu", anneal_lr=False),
}


def quiet_mujoco_log() -> None:
    """Send MuJoCo's warnings to stderr instead of a ``MUJOCO_LOG.TXT`` in the working directory."""
    import sys

    import mujoco

    mujoco.set_mju_user_warning(lambda msg: print(f"MuJoCo warning: {msg}", file=sys.stderr))


def mlp(n_in: int, n_out: int, hidden: int, activation: str) -> nn.Sequential:
    act = ACTIVATIONS[activation]
    return nn.Sequential(nn.Linear(n_in, hidden), act(), nn.Linear(hidden, hidden), act(), nn.Linear(hidden, n_out))


class RunningMeanStd:
    """Mean and variance of a stream (Chan et al.'s parallel update), as float64 tensors."""

    def __init__(self, shape=(), epsilon: float = 1e-4):
        self.mean = torch.zeros(shape, dtype=torch.float64)
        self.var = torch.ones(shape, dtype=torch.float64)
        self.count = epsilon

    def update(self, x: torch.Tensor) -> None:
        x = x.detach().to(torch.float64).reshape(-1, *self.mean.shape)
        n = x.shape[0]
        if n == 0:
            return
        b_mean, b_var = x.mean(0), x.var(0, unbiased=False)
        delta, total = b_mean - self.mean, self.count + n
        self.mean = self.mean + delta * n / total
        m2 = self.var * self.count + b_var * n + delta.pow(2) * self.count * n / total
        self.var, self.count = m2 / total, total

    def state_dict(self) -> dict:
        return {"mean": self.mean.clone(), "var": self.var.clone(), "count": float(self.count)}

    def load_state_dict(self, state: dict) -> None:
        self.mean, self.var, self.count = state["mean"].clone(), state["var"].clone(), float(state["count"])


class RunningObsNorm(Transform):
    """Writes ``observation_norm = clip((observation - mean) / sqrt(var + eps), -clip, clip)``.

    The statistics are updated from every observation it sees while ``self.update_stats`` is
    true (as Stable-Baselines3's ``VecNormalize`` does during collection); they are plain
    tensors held by :class:`RunningMeanStd` and go into checkpoints and the expert file.
    """

    def __init__(self, shape, clip: float = 10.0, eps: float = 1e-8):
        super().__init__(in_keys=["observation"], out_keys=["observation_norm"])
        self.rms = RunningMeanStd(tuple(shape))
        self.clip, self.eps = float(clip), float(eps)
        self.update_stats = True

    def normalise(self, obs: torch.Tensor) -> torch.Tensor:
        mean = self.rms.mean.to(obs.dtype)
        std = (self.rms.var + self.eps).sqrt().to(obs.dtype)
        return ((obs - mean) / std).clamp(-self.clip, self.clip)

    def _apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        if self.update_stats:
            self.rms.update(obs)
        return self.normalise(obs)

    def _reset(self, tensordict, tensordict_reset):
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec):
        spec = observation_spec["observation"]
        observation_spec["observation_norm"] = Unbounded(shape=spec.shape, dtype=spec.dtype, device=spec.device)
        return observation_spec


class ActorNet(nn.Module):
    """``observation_norm -> (loc, scale)`` with a state-independent log standard deviation."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int, activation: str, log_std_init: float):
        super().__init__()
        self.net = mlp(obs_dim, act_dim, hidden, activation)
        self.log_std = nn.Parameter(torch.full((act_dim,), float(log_std_init)))

    def forward(self, obs):
        loc = self.net(obs)
        return loc, self.log_std.exp().expand_as(loc)


class Expert(nn.Module):
    """Raw observation -> deterministic (mean) action, clipped to ``[low, high]``."""

    def __init__(self, obs_mean, obs_var, net: nn.Sequential, low, high, clip_obs: float = 10.0, eps: float = 1e-8):
        super().__init__()
        self.register_buffer("obs_mean", torch.as_tensor(obs_mean, dtype=torch.float32))
        self.register_buffer("obs_std", (torch.as_tensor(obs_var, dtype=torch.float64) + eps).sqrt().float())
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32))
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32))
        self.net, self.clip_obs = net, float(clip_obs)

    @torch.no_grad()
    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = ((obs.float() - self.obs_mean) / self.obs_std).clamp(-self.clip_obs, self.clip_obs)
        return torch.maximum(torch.minimum(self.net(x), self.high), self.low)


def expert_payload(env_id, actor_net: ActorNet, obs_norm: RunningObsNorm, low, high, hidden, activation, frames) -> dict:
    return {
        "format": EXPERT_FORMAT, "env_id": env_id, "hidden": int(hidden), "activation": activation,
        "frames": int(frames), "state_dict": {k: v.detach().clone() for k, v in actor_net.net.state_dict().items()},
        "log_std": actor_net.log_std.detach().clone(), "obs_mean": obs_norm.rms.mean.float().clone(),
        "obs_var": obs_norm.rms.var.float().clone(), "clip_obs": obs_norm.clip,
        "action_low": torch.as_tensor(low, dtype=torch.float32), "action_high": torch.as_tensor(high, dtype=torch.float32),
    }


def load_expert(path) -> tuple[Expert, dict]:
    """The expert module of an ``expert.pt`` file, and the file's dict."""
    payload = torch.load(path, map_location="cpu", weights_only=True)
    if payload.get("format") != EXPERT_FORMAT:
        raise ValueError(f"{path!r} is not an expert file ({EXPERT_FORMAT})")
    sd = payload["state_dict"]
    obs_dim, act_dim = sd["0.weight"].shape[1], sd["4.weight"].shape[0]
    net = mlp(obs_dim, act_dim, payload["hidden"], payload["activation"])
    net.load_state_dict(sd)
    expert = Expert(payload["obs_mean"], payload["obs_var"], net, payload["action_low"], payload["action_high"],
                    payload["clip_obs"])
    return expert.eval(), payload


def atomic_save(obj, path: str) -> None:
    """``torch.save`` to ``path + '.tmp'``, then rename (a reader never sees half a file)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp"
    torch.save(obj, tmp)
    os.replace(tmp, path)
