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
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.collectors import Collector
        >>> from torchrl.trainers import Trainer
        >>> from torchrl_sail import SAILObjective, StateDistGradLoss, make_tabular_actor, make_tabular_grad_net
        >>> from torchrl_sail.integrations import SAILOptimizationStepper
        >>> from torchrl_sail.tabular import TabularEnv, random_mdp
        >>> mdp, _ = random_mdp(5, 2, seed=0)
        >>> actor, f = make_tabular_actor(5, 2), make_tabular_grad_net(5, 10)
        >>> td_loss, objective = StateDistGradLoss(f, actor), SAILObjective(actor, f)
        >>> pi_opt = torch.optim.RMSprop(objective.parameters(), lr=0.01)
        >>> demos = TensorDict({"observation": torch.tensor([0, 1]), "action": torch.tensor([1, 0])}, [2])
        >>> stepper = SAILOptimizationStepper(td_loss, objective, torch.optim.SGD(td_loss.parameters(), lr=0.1),
        ...                                   pi_opt, demos)
        >>> collector = Collector(TabularEnv(mdp, 4, seed=0), actor, frames_per_batch=40, total_frames=80)
        >>> trainer = Trainer(collector=collector, total_frames=80, frame_skip=1, optim_steps_per_batch=1,
        ...                   loss_module=objective, optimizer=pi_opt, optimization_stepper=stepper,
        ...                   batch_size=40, progress_bar=False)
        >>> trainer.train()
        >>> stepper.frames
        80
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
