"""A batched, pure-torch TorchRL environment over a :class:`TabularMDP`."""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from .mdp import ModelSampler, TabularMDP

__all__ = ["TabularEnv"]


class TabularEnv(EnvBase):
    """``batch_size=[N]`` copies of a tabular MDP, stepped together in torch.

    The observation ``"observation"`` is the int64 state index; the action
    ``"action"`` is an int64 action index. ``("next", "terminated")`` is set when
    the successor is a terminal state; no step limit is applied here (append a
    :class:`~torchrl.envs.StepCounter` for truncation). The env owns its own
    ``torch.Generator``, so ``set_seed`` fixes every trajectory.

    Examples:
        >>> import torch
        >>> from torchrl.envs.utils import check_env_specs
        >>> from torchrl_sail.tabular import TabularEnv, TabularMDP
        >>> P = torch.softmax(torch.randn(5, 2, 5), -1)
        >>> env = TabularEnv(TabularMDP.from_dense(P, torch.full((5,), 0.2)), num_envs=3)
        >>> check_env_specs(env)
        >>> _ = env.set_seed(0)
        >>> env.rollout(4)["next", "observation"].shape
        torch.Size([3, 4])
    """

    _batch_locked = True

    def __init__(self, mdp: TabularMDP, num_envs: int = 1, *, seed: int | None = None):
        super().__init__(batch_size=torch.Size([num_envs]))
        self.mdp = mdp
        S, A = mdp.num_states, mdp.num_actions
        self._model = ModelSampler(mdp)
        self._gen = torch.Generator()
        self._state = torch.zeros(num_envs, dtype=torch.long)
        n = (num_envs,)
        self.observation_spec = Composite(
            observation=Categorical(S, shape=n, dtype=torch.int64), shape=n
        )
        self.action_spec = Categorical(A, shape=n, dtype=torch.int64)
        self.reward_spec = Unbounded(shape=(num_envs, 1))
        if seed is not None:
            self.set_seed(seed)

    def _sample_initial(self, n: int) -> torch.Tensor:
        return self._model.initial(n, self._gen)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.batch_size)
        if mask is None:
            self._state = self._sample_initial(self.batch_size[0])
        else:
            self._state = self._state.clone()
            self._state[mask] = self._sample_initial(int(mask.sum()))
        done = torch.zeros(*self.batch_size, 1, dtype=torch.bool)
        return TensorDict(
            {"observation": self._state.clone(), "done": done, "terminated": done.clone()},
            self.batch_size,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        s = tensordict.get("observation")
        a = tensordict.get("action").long()
        u = torch.rand(s.shape, generator=self._gen)
        nxt, k = self._model.successors_of(s, a, u)
        reward = self._model.rewards[s, a, k].unsqueeze(-1)
        terminated = self._model.terminal[nxt].unsqueeze(-1)
        self._state = nxt
        return TensorDict(
            {
                "observation": nxt.clone(),
                "reward": reward,
                "done": terminated.clone(),
                "terminated": terminated,
            },
            self.batch_size,
        )

    def snapshot(self) -> dict:
        """The env's hidden state (current states and RNG), for exact checkpoints."""
        return {"state": self._state.clone(), "generator": self._gen.get_state()}

    def load_snapshot(self, snapshot: dict) -> None:
        """Restore :meth:`snapshot`; the batch size must match."""
        state = snapshot["state"]
        if state.shape != self._state.shape:
            raise ValueError(f"TabularEnv snapshot is for {list(state.shape)} envs, this env has {list(self._state.shape)}")
        self._state = state.clone()
        self._gen.set_state(snapshot["generator"])

    def _set_seed(self, seed: int | None) -> None:
        self._gen.manual_seed(int(seed) if seed is not None else torch.seed())
