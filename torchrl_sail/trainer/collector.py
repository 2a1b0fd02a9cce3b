"""A TorchRL ``Collector`` whose ``state_dict`` is complete enough for an exact resume."""
from __future__ import annotations

from torchrl.collectors import Collector

from ..utils.state import tensordict_from_state, tensordict_state

__all__ = ["ResumableCollector"]


class ResumableCollector(Collector):
    """``torchrl.collectors.Collector`` plus the in-flight step and the env's hidden state.

    TorchRL's ``Collector.state_dict()`` holds the env transforms' and the
    policy's state and the frame counters, but not the step it will feed the
    policy next (the observation each env is in, its step count) nor an env's
    hidden state (its random generator). This subclass adds both, so a run
    restored from a checkpoint at an iteration boundary continues with the
    same episodes. The env part is exact for envs with ``snapshot()`` /
    ``load_snapshot()`` (such as :class:`~torchrl_sail.tabular.TabularEnv`,
    also inside a ``TransformedEnv``); other envs resume from fresh episodes.

    Examples:
        >>> from torchrl_sail.modules import make_tabular_actor
        >>> from torchrl_sail.tabular import TabularEnv, random_mdp
        >>> from torchrl_sail.trainer import ResumableCollector
        >>> mdp, _ = random_mdp(4, 2, seed=0)
        >>> collector = ResumableCollector(TabularEnv(mdp, num_envs=2, seed=0), make_tabular_actor(4, 2),
        ...                                frames_per_batch=6, total_frames=-1)
        >>> sorted(collector.state_dict())[:2]
        ['carrier', 'collector']
        >>> collector.shutdown()
    """

    def __init__(self, *args, **kwargs) -> None:
        # TorchRL warns when a module policy runs in an env without ``InitTracker`` (from 0.15 it appends
        # one); this package's policies carry no recurrent state, so nothing is appended by default. Pass
        # ``auto_register_policy_transforms=True`` for a recurrent policy.
        kwargs.setdefault("auto_register_policy_transforms", False)
        super().__init__(*args, **kwargs)

    def _snapshot_env(self):
        env = self.env
        base = getattr(env, "base_env", env)
        return base if hasattr(base, "snapshot") and hasattr(base, "load_snapshot") else None

    def state_dict(self) -> dict:
        env = self._snapshot_env()
        return {
            "collector": super().state_dict(),
            "carrier": tensordict_state(self._carrier),
            "env": None if env is None else env.snapshot(),
        }

    def load_state_dict(self, state: dict, **kwargs) -> None:
        super().load_state_dict(state["collector"], **kwargs)
        carrier = tensordict_from_state(state["carrier"])
        if carrier is not None:
            if carrier.batch_size != self._carrier.batch_size:
                raise ValueError(f"the checkpoint's collector ran {list(carrier.batch_size)} envs, "
                                 f"this one runs {list(self._carrier.batch_size)}")
            self._carrier.update(carrier)
        env = self._snapshot_env()
        if env is not None and state["env"] is not None:
            env.load_snapshot(state["env"])
