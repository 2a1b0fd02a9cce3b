"""Plug SAIL into :class:`torchrl.trainers.Trainer` through an ``OptimizationStepper``."""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.trainers import OptimizationStepper

from ..trainer.step import SAILStep

__all__ = ["SAILOptimizationStepper"]


class SAILOptimizationStepper(OptimizationStepper):
    """One SAIL step per Trainer sub-batch, through the package's own :class:`~torchrl_sail.trainer.SAILStep`.

    For each sub-batch: ``step.td_step`` (the TD update of ``f_w``),
    ``step.end_td`` (one divergence check), ``step.refresh_mu`` on the
    sub-batch's states and, once ``policy_start_frames`` frames have been seen,
    ``step.policy_step``. The Trainer's own ``loss_module`` / ``optimizer`` are
    not used for the step (pass the objective and the policy optimiser to keep
    its bookkeeping happy). Sub-batches are flat transitions from the Trainer's
    collector (use a ``batch_size`` equal to the collector's batch); they are
    not restart-linked here, unlike in :class:`~torchrl_sail.trainer.SAILTrainer`.

    Args:
        step: the :class:`~torchrl_sail.trainer.SAILStep` (TD updater, objective,
            policy optimiser, demonstrations).

    Keyword Args:
        policy_start_frames (int): frames before the policy starts moving.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.collectors import Collector
        >>> from torchrl.trainers import Trainer
        >>> from torchrl_sail import SAILLoss, StateDistGradLoss, make_tabular_actor, make_tabular_grad_net
        >>> from torchrl_sail.integrations import SAILOptimizationStepper
        >>> from torchrl_sail.tabular import TabularEnv, random_mdp
        >>> from torchrl_sail.trainer import SAILStep
        >>> from torchrl_sail.updaters import SequentialTabularTD, StateDistMean
        >>> mdp, _ = random_mdp(5, 2, seed=0)
        >>> actor, f = make_tabular_actor(5, 2), make_tabular_grad_net(5, 10)
        >>> objective = SAILLoss(actor, f, state_dist_mean=StateDistMean(f))
        >>> pi_opt = torch.optim.RMSprop(objective.parameters(), lr=0.01)
        >>> demos = TensorDict({"observation": torch.tensor([0, 1]), "action": torch.tensor([1, 0])}, [2])
        >>> step = SAILStep(SequentialTabularTD(StateDistGradLoss(f, actor), lr=0.1), objective, pi_opt, demos,
        ...                 grad_net=f)
        >>> collector = Collector(TabularEnv(mdp, 4, seed=0), actor, frames_per_batch=40, total_frames=80)
        >>> stepper = SAILOptimizationStepper(step)
        >>> trainer = Trainer(collector=collector, total_frames=80, frame_skip=1, optim_steps_per_batch=1,
        ...                   loss_module=objective, optimizer=pi_opt, optimization_stepper=stepper,
        ...                   batch_size=40, progress_bar=False)
        >>> trainer.train()
        >>> stepper.frames
        80
    """

    def __init__(self, step: SAILStep, *, policy_start_frames: int = 0) -> None:
        self.sail_step = step
        self.policy_start_frames = int(policy_start_frames)
        self.frames = 0

    def step(self, trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        flat = sub_batch.reshape(-1)
        metrics = dict(self.sail_step.td_step(flat))
        metrics.update(self.sail_step.end_td())
        self.sail_step.refresh_mu(flat)
        self.frames += flat.batch_size.numel()
        if self.frames >= self.policy_start_frames:
            metrics.update(self.sail_step.policy_step())
        return TensorDict({k: torch.as_tensor(v) for k, v in metrics.items()}, batch_size=[])

    def state_dict(self) -> dict:
        return {"frames": self.frames, "step": self.sail_step.state_dict()}

    def load_state_dict(self, state_dict: dict) -> None:
        self.frames = state_dict["frames"]
        self.sail_step.load_state_dict(state_dict["step"])
