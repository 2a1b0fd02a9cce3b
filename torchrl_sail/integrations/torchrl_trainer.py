"""Plug SAIL into :class:`torchrl.trainers.Trainer` through an ``OptimizationStepper``."""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.trainers import OptimizationStepper

from ..objectives import SAILObjective, StateDistGradLoss

__all__ = ["SAILOptimizationStepper"]


class SAILOptimizationStepper(OptimizationStepper):
    """One SAIL step per Trainer sub-batch: TD update of ``f_w``, ``mu``, policy step.

    The Trainer's own ``loss_module`` / ``optimizer`` are not used for the step
    (pass the :class:`SAILObjective` and the policy optimiser to keep its
    bookkeeping happy); this stepper holds both losses and both optimisers.
    Sub-batches are flat transitions from the Trainer's collector (use a
    ``batch_size`` equal to the collector's batch, or a replay buffer).

    Args:
        td_loss, objective: the two SAIL losses.
        td_optimizer, policy_optimizer: their optimisers.
        demonstrations: flat TensorDict ``[N]`` of demonstrated pairs.

    Keyword Args:
        demo_batch_size (int, optional): demonstration pairs per policy step (None: all).
        policy_start_frames (int): frames before the policy starts moving.
        seed (int): for the demonstration minibatches.

    Examples:
        >>> # see tests/test_torchrl_trainer.py and examples/torchrl_trainer_pendulum.py
    """

    def __init__(
        self,
        td_loss: StateDistGradLoss,
        objective: SAILObjective,
        td_optimizer: torch.optim.Optimizer,
        policy_optimizer: torch.optim.Optimizer,
        demonstrations: TensorDictBase,
        *,
        demo_batch_size: int | None = None,
        policy_start_frames: int = 0,
        seed: int = 0,
    ) -> None:
        if demonstrations.batch_size.numel() == 0:
            raise ValueError("SAILOptimizationStepper: the demonstrations are empty")
        self.td_loss, self.objective = td_loss, objective
        self.td_optimizer, self.policy_optimizer = td_optimizer, policy_optimizer
        self.demonstrations = demonstrations.reshape(-1)
        self.demo_batch_size = demo_batch_size
        self.policy_start_frames = int(policy_start_frames)
        self.frames = 0
        self._gen = torch.Generator().manual_seed(seed)

    def step(self, trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        flat = sub_batch.reshape(-1)
        out = self.td_loss(flat)
        self.td_optimizer.zero_grad(set_to_none=True)
        out["loss_state_dist_grad"].backward()
        self.td_optimizer.step()
        self.objective.update_mu(flat)
        self.frames += flat.batch_size.numel()
        metrics = {"loss_state_dist_grad": out["loss_state_dist_grad"].detach(), "td_error": out["td_error"]}
        if self.frames >= self.policy_start_frames:
            demos = self.demonstrations
            n = self.demo_batch_size
            if n is not None and n < demos.batch_size.numel():
                demos = demos[torch.randint(demos.batch_size.numel(), (n,), generator=self._gen)]
            losses = self.objective(demos)
            total = sum(v for k, v in losses.items() if k.startswith("loss_"))
            self.policy_optimizer.zero_grad(set_to_none=True)
            total.backward()
            self.policy_optimizer.step()
            metrics.update({k: v.detach() for k, v in losses.items()})
        return TensorDict(metrics, batch_size=[])

    def state_dict(self) -> dict:
        return {"frames": self.frames, "td_optimizer": self.td_optimizer.state_dict(),
                "policy_optimizer": self.policy_optimizer.state_dict(), "generator": self._gen.get_state()}

    def load_state_dict(self, state_dict: dict) -> None:
        self.frames = state_dict["frames"]
        self.td_optimizer.load_state_dict(state_dict["td_optimizer"])
        self.policy_optimizer.load_state_dict(state_dict["policy_optimizer"])
        self._gen.set_state(state_dict["generator"])
