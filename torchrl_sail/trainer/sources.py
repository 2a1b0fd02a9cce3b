"""Where an iteration's transitions come from: the on-policy collector stream, or episode replay.

A source yields, for one iteration of Algorithm 1, one or more :class:`Transitions`
parts (so the TD update of a part can run while the collector prepares the
next); the trainer applies the TD update to each and refreshes ``mu`` from
their states. Sources hold the stream's state (held-back transitions,
unfinished episodes, the replay buffer) and expose it through ``state_dict``.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key

from ..data.episode_buffer import EpisodeAssembler, EpisodeReplayBuffer
from ..data.episodes import RestartLinker
from ..data.segment_replay import SegmentReplayBuffer

__all__ = ["Transitions", "OnPolicySource", "EpisodeReplaySource", "SegmentReplaySource", "GroupedSource",
           "FIRST_STATE_RULES"]

#: How an episode's first state gets a predecessor: "restart" links each terminating
#: transition to the reset state that follows it (the restart chain d^pi is defined on);
#: "none" leaves first states without one (degenerate on the racetrack; for comparison).
FIRST_STATE_RULES = ("restart", "none")


def check_first_state(rule: str) -> str:
    if rule not in FIRST_STATE_RULES:
        raise ValueError(f"first_state must be one of {FIRST_STATE_RULES}, got {rule!r}")
    return rule


@dataclass
class Transitions:
    """One part of an iteration's data.

    Attributes:
        transitions: flat ``[M]`` transitions in collection order for the TD update.
        states: flat states whose (weighted) mean of ``f_w`` estimates ``mu``.
        weights: importance weights of ``states`` (None: on-policy).
        episodes: episodes that finished in this part (new data only).
        frames: environment frames collected for this part.
        group: which estimate of ``f_w`` the part trains (0; a split-half step has two:
            :class:`~torchrl_sail.trainer.SplitHalfSAILStep`).
        metrics: the source's own measurements of the part (e.g. the importance weights'
            mean and effective sample size), added to the iteration's metrics; tensors are
            read only when logged.
    """

    transitions: TensorDictBase
    states: TensorDictBase
    weights: torch.Tensor | None
    episodes: int
    frames: int
    group: int = 0
    metrics: dict = field(default_factory=dict)


def _flatten_workers(batch: TensorDictBase) -> TensorDictBase:
    # a multi-process collector stacks its workers: [W, N, T] -> [W * N, T]
    return batch.reshape(-1, batch.shape[-1]) if batch.ndim > 2 else batch


class _CollectorStream:
    """The collector's batches, one at a time, across iterations (``[W, N, T]`` flattened to ``[W*N, T]``);
    the collector's weight updates, shutdown and state (None when it has none or runs in other processes)."""

    collector = None
    _stream = None

    def _next_batch(self) -> TensorDictBase:
        if self._stream is None:
            self._stream = iter(self.collector)
        return _flatten_workers(next(self._stream))

    def policy_updated(self) -> None:
        """Send the new policy weights to the collector (a no-op when it shares them)."""
        if self.collector is not None:
            self.collector.update_policy_weights_()

    def shutdown(self) -> None:
        if self.collector is not None:
            self.collector.shutdown()

    def _collector_state(self):
        c = self.collector
        if c is None or not hasattr(c, "state_dict") or _is_multiprocess(c):
            return None  # a busy multi-process collector can block: not saved
        return c.state_dict()

    def _load_collector_state(self, state) -> None:
        if state is not None and self.collector is not None and not _is_multiprocess(self.collector):
            self.collector.load_state_dict(state)
        self._stream = None


def _is_multiprocess(collector) -> bool:
    from torchrl.collectors import MultiCollector

    return isinstance(collector, MultiCollector)


class OnPolicySource(_CollectorStream):
    """Batches of the current policy from a TorchRL collector, restart-linked.

    Each iteration pulls ``[N, T]`` batches until ``episodes_per_iteration``
    episodes have finished (None: one batch per iteration). Episodes run on
    across iterations, so the stream of transitions is the policy's own, with
    no bias toward short episodes. With ``first_state="restart"`` each
    terminating transition is linked to the reset state that follows it
    (:class:`~torchrl_sail.data.RestartLinker`). ``mu`` is estimated from the
    batches' root observations.

    Args:
        collector: any TorchRL collector in frames mode (``[N, T]`` batches, or
            ``[W, N, T]`` from a multi-process collector). Its state is
            checkpointed when it has ``state_dict`` and runs in this process;
            :class:`~torchrl_sail.trainer.ResumableCollector` makes that exact.

    Keyword Args:
        episodes_per_iteration (int, optional): finished episodes that end an iteration.
        first_state (str): ``"restart"`` or ``"none"``.
        observation_keys: the keys ``f_w`` reads.
        transition_keys (sequence of NestedKey, optional): the keys the TD update reads (for
            example ``td_loss.in_keys``); only these, and the done and terminated flags the
            restart link needs, are kept in the transitions, which makes linking a batch
            cheaper (the racetrack collector writes 14 leaves, the TD reads 3). A key the
            batch lacks is an error. None (default) keeps every key.

    Examples:
        >>> from torchrl.collectors import Collector
        >>> from torchrl_sail.modules import make_tabular_actor
        >>> from torchrl_sail.tabular import TabularEnv, random_mdp
        >>> from torchrl_sail.trainer import OnPolicySource
        >>> mdp, logits = random_mdp(5, 2, seed=0)
        >>> actor = make_tabular_actor(5, 2, logits.float())
        >>> collector = Collector(TabularEnv(mdp, num_envs=4), actor, frames_per_batch=40, total_frames=-1)
        >>> source = OnPolicySource(collector)  # one collector batch per iteration
        >>> part, = source.iteration()
        >>> part.transitions.shape, part.frames, part.weights is None  # on-policy: no weights
        (torch.Size([40]), 40, True)
        >>> source.shutdown()
    """

    def __init__(self, collector, *, episodes_per_iteration: int | None = None, first_state: str = "restart",
                 observation_keys: tuple[NestedKey, ...] = ("observation",),
                 transition_keys: Sequence[NestedKey] | None = None) -> None:
        if episodes_per_iteration is not None and episodes_per_iteration < 1:
            raise ValueError(f"episodes_per_iteration must be >= 1 or None, got {episodes_per_iteration}")
        self.collector = collector
        self.episodes_per_iteration = episodes_per_iteration
        self.first_state = check_first_state(first_state)
        self.observation_keys = tuple(observation_keys)
        self.linker = RestartLinker(self.observation_keys)
        if transition_keys is None:
            self.transition_keys = None
        else:
            keep = [unravel_key(k) for k in transition_keys]
            keep += [unravel_key(k) for k in self.observation_keys] + [("next", unravel_key(k)) for k in self.observation_keys]
            keep += [("next", "done"), ("next", self.linker.terminated_key)]
            self.transition_keys = list(dict.fromkeys(keep))
        self._stream = None

    def _select(self, batch: TensorDictBase) -> TensorDictBase:
        if self.transition_keys is None:
            return batch
        try:
            return batch.select(*self.transition_keys)
        except KeyError:
            missing = [k for k in self.transition_keys if k not in batch.keys(True)]
            raise KeyError(f"OnPolicySource: the collector's batch has no {missing} (transition_keys); it has "
                           f"{sorted(map(str, batch.keys(True, True)))}") from None

    def iteration(self) -> Iterator[Transitions]:
        """The parts of one iteration: one per collector batch."""
        episodes = 0
        while True:
            batch = self._select(self._next_batch())
            n = int(batch.get(("next", "done")).sum())
            episodes += n
            linked = self.linker(batch) if self.first_state == "restart" else batch.reshape(-1)
            yield Transitions(linked, batch.select(*self.observation_keys).reshape(-1), None, n,
                              batch.batch_size.numel())
            if self.episodes_per_iteration is None or episodes >= self.episodes_per_iteration:
                return

    def state_dict(self) -> dict:
        return {"linker": self.linker.state_dict(), "collector": self._collector_state()}

    def load_state_dict(self, state: dict) -> None:
        self.linker.load_state_dict(state["linker"])
        self._load_collector_state(state["collector"])


class EpisodeReplaySource(_CollectorStream):
    """Off-policy SAIL (paper 4.1.2): TD on whole episodes sampled from a replay buffer.

    Each iteration first adds ``new_episodes`` finished episodes of the current
    policy from ``collector`` (cut from its stream by
    :class:`~torchrl_sail.data.EpisodeAssembler`; ``new_episodes=0`` or no
    collector: a fixed set), then samples ``sample_episodes`` stored episodes;
    the buffer's transform (e.g. :class:`~torchrl_sail.data.OffPolicyWeights`)
    writes their importance weights under ``weight_key``, which weigh both the
    TD update (set the loss's weight key to match) and the estimate of ``mu``.
    ``mu`` puts each transition's weight ``w_t`` on its NEXT state: ``w_t``
    makes ``(s_t, a_t)`` distributed like ``d^pi pi``, so ``s_{t+1}`` is
    distributed like ``d^pi``. Measured against the exact gradient
    (``benchmarks/offpolicy_mu_weighting.py``), this centring's error in
    ``mu`` was 2-5x smaller than weighting the current state by ``w_t``, which
    truncating ``rho_t`` at ``c`` biases.

    Args:
        replay: an :class:`~torchrl_sail.data.EpisodeReplayBuffer` (episodes are
            restart-linked when stored).

    Keyword Args:
        collector: a TorchRL collector of the current policy, or None.
        new_episodes (int): finished episodes to add per iteration.
        sample_episodes (int): episodes sampled per TD update.
        weight_key (NestedKey, optional): where the transform writes the weights
            (default: the transform's ``out_key``; None: unweighted).
        observation_keys: the keys ``f_w`` reads.

    Examples:
        A fixed set of episodes (no collector), unweighted:

        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.data import EpisodeReplayBuffer
        >>> from torchrl_sail.trainer import EpisodeReplaySource
        >>> ep = TensorDict({"observation": torch.tensor([0, 1]), "action": torch.tensor([1, 1]),
        ...                  "next": {"observation": torch.tensor([1, 2]), "done": torch.tensor([[False], [True]]),
        ...                           "terminated": torch.tensor([[False], [True]])}}, [2])
        >>> replay = EpisodeReplayBuffer(capacity=10, max_steps=4)
        >>> replay.extend([ep, ep, ep])
        >>> source = EpisodeReplaySource(replay, new_episodes=0, sample_episodes=2, weight_key=None)
        >>> part, = source.iteration()
        >>> part.transitions.shape, part.episodes  # two sampled episodes of 2 steps; nothing new collected
        (torch.Size([4]), 0)
    """

    def __init__(self, replay: EpisodeReplayBuffer, *, collector=None, new_episodes: int = 1,
                 sample_episodes: int = 20, weight_key: NestedKey | None = "auto",
                 observation_keys: tuple[NestedKey, ...] = ("observation",)) -> None:
        if new_episodes < 0 or sample_episodes < 1:
            raise ValueError(f"new_episodes must be >= 0 and sample_episodes >= 1, got {new_episodes}, {sample_episodes}")
        if new_episodes and collector is None:
            raise ValueError("EpisodeReplaySource: new_episodes > 0 needs a collector")
        self.replay, self.collector = replay, collector
        self.new_episodes, self.sample_episodes = int(new_episodes), int(sample_episodes)
        if weight_key == "auto":
            weight_key = getattr(replay.transform, "out_key", None)
        self.weight_key = weight_key
        self.observation_keys = tuple(observation_keys)
        self.assembler = EpisodeAssembler()
        self._stream = None

    def iteration(self) -> Iterator[Transitions]:
        new, frames = [], 0
        while len(new) < self.new_episodes:
            batch = self._next_batch()
            frames += batch.batch_size.numel()
            new.extend(self.assembler(batch))
        self.replay.extend(new)
        sample = self.replay.transitions(self.replay.sample(self.sample_episodes))
        weights = None if self.weight_key is None else sample.get(self.weight_key)
        states = sample.get("next").select(*self.observation_keys)  # see the class docstring
        yield Transitions(sample, states, weights, len(new), frames)

    def state_dict(self) -> dict:
        return {"replay": self.replay.state_dict(), "assembler": self.assembler.state_dict(),
                "collector": self._collector_state()}

    def load_state_dict(self, state: dict) -> None:
        self.replay.load_state_dict(state["replay"])
        self.assembler.load_state_dict(state["assembler"])
        self._load_collector_state(state["collector"])


def weight_metrics(weights: torch.Tensor) -> dict:
    """Importance weights' mean, largest value and effective-sample-size fraction
    ``(sum w)^2 / (n sum w^2)`` (1: all equal), as 0-d tensors (no host sync)."""
    w = weights.detach().reshape(-1).float()
    return {"weight_mean": w.mean(), "weight_max": w.max(),
            "weight_ess": w.sum().square() / (w.numel() * w.square().sum()).clamp_min(1e-30)}


class SegmentReplaySource(_CollectorStream):
    """Off-policy SAIL with a neural ``f_w``: TD on rows of recent frames replayed from a buffer.

    Each iteration adds ``new_batches`` collector batches ``[N, T]`` of the current (exploration)
    policy to a :class:`~torchrl_sail.data.SegmentReplayBuffer`, then samples
    ``round(replay_ratio * frames / T)`` stored rows uniformly with replacement, so the TD update
    takes ``replay_ratio`` transitions per new frame on average (fewer by the few steps still awaiting
    their restart link). The rows keep their frames in time order and the TD minibatches run through
    them in that order, as on-policy SAIL's do. The buffer's transform
    (:class:`~torchrl_sail.data.OffPolicyWeights`) writes each transition's weight from the
    behaviour log-probability stored at collection time and the current policy's, recomputed at
    sample time; the weights scale the TD update (set the loss's weight key to match) and the
    estimate of ``mu``, which puts each weight on its transition's next state (as
    :class:`EpisodeReplaySource` does).

    Args:
        replay: the buffer (its ``transform`` writes the weights).
        collector: a TorchRL collector of the current policy in frames mode, writing the behaviour
            log-probabilities the transform reads.

    Keyword Args:
        replay_ratio (float): TD transitions per new frame.
        new_batches (int): collector batches per iteration.
        weight_key (NestedKey, optional): where the transform writes the weights (default: its
            ``out_key``; None: unweighted).
        observation_keys: the keys ``f_w`` reads.

    Examples:
        >>> from torchrl.collectors import Collector
        >>> from torchrl_sail.data import OffPolicyWeights, SegmentReplayBuffer
        >>> from torchrl_sail.modules import make_tabular_actor
        >>> from torchrl_sail.tabular import TabularEnv, random_mdp
        >>> from torchrl_sail.trainer import SegmentReplaySource
        >>> mdp, logits = random_mdp(5, 2, seed=0)
        >>> actor = make_tabular_actor(5, 2, logits.float())  # writes the behaviour's action_log_prob
        >>> collector = Collector(TabularEnv(mdp, num_envs=4), actor, frames_per_batch=32, total_frames=-1)
        >>> replay = SegmentReplayBuffer(200, transform=OffPolicyWeights(actor))  # rows of 8 frames
        >>> source = SegmentReplaySource(replay, collector, replay_ratio=2.0)
        >>> part, = source.iteration()
        >>> part.frames, part.transitions.shape, part.weights.shape  # 2 TD transitions per new frame
        (32, torch.Size([64]), torch.Size([64]))
        >>> source.shutdown()
    """

    def __init__(self, replay: SegmentReplayBuffer, collector, *, replay_ratio: float = 4.0, new_batches: int = 1,
                 weight_key: NestedKey | None = "auto",
                 observation_keys: tuple[NestedKey, ...] = ("observation",)) -> None:
        if not replay_ratio > 0 or new_batches < 1:
            raise ValueError(f"SegmentReplaySource: replay_ratio must be > 0 and new_batches >= 1, "
                             f"got {replay_ratio} and {new_batches}")
        self.replay, self.collector = replay, collector
        self.replay_ratio, self.new_batches = float(replay_ratio), int(new_batches)
        if weight_key == "auto":
            weight_key = getattr(replay.transform, "out_key", None)
        self.weight_key = weight_key
        self.observation_keys = tuple(observation_keys)
        self._stream = None

    def iteration(self) -> Iterator[Transitions]:
        frames = episodes = 0
        for _ in range(self.new_batches):
            batch = self._next_batch()
            frames += batch.batch_size.numel()
            episodes += int(batch.get(("next", "done")).sum())
            self.replay.extend(batch)
        rows = max(1, round(self.replay_ratio * frames / self.replay.segment_len))
        sample = self.replay.transitions(self.replay.sample(rows))
        weights = None if self.weight_key is None else sample.get(self.weight_key)
        states = sample.get("next").select(*self.observation_keys)
        metrics = {"replay_frames": self.replay.frames}
        if weights is not None:
            metrics.update(weight_metrics(weights))
        yield Transitions(sample, states, weights, episodes, frames, metrics=metrics)

    def state_dict(self) -> dict:
        return {"replay": self.replay.state_dict(), "collector": self._collector_state()}

    def load_state_dict(self, state: dict) -> None:
        self.replay.load_state_dict(state["replay"])
        self._load_collector_state(state["collector"])


class GroupedSource:
    """Several sources as one: each iteration yields every source's parts, those of source ``k`` with
    ``group=k`` (e.g. the two halves of a fixed sample set for a split-half step).

    Args:
        sources: the sources (each an :class:`EpisodeReplaySource` or :class:`OnPolicySource`).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.data import EpisodeReplayBuffer
        >>> from torchrl_sail.trainer import EpisodeReplaySource, GroupedSource
        >>> ep = TensorDict({"observation": torch.tensor([0, 1]), "action": torch.tensor([1, 1]),
        ...                  "next": {"observation": torch.tensor([1, 2]), "done": torch.tensor([[False], [True]]),
        ...                           "terminated": torch.tensor([[False], [True]])}}, [2])
        >>> halves = []
        >>> for _ in range(2):
        ...     replay = EpisodeReplayBuffer(capacity=4, max_steps=4)
        ...     replay.extend([ep, ep])
        ...     halves.append(EpisodeReplaySource(replay, new_episodes=0, sample_episodes=1, weight_key=None))
        >>> [part.group for part in GroupedSource(halves).iteration()]
        [0, 1]
    """

    def __init__(self, sources) -> None:
        self.sources = list(sources)
        if not self.sources:
            raise ValueError("GroupedSource: no sources")

    def iteration(self) -> Iterator[Transitions]:
        for k, source in enumerate(self.sources):
            for part in source.iteration():
                yield dataclasses.replace(part, group=k)

    def policy_updated(self) -> None:
        for source in self.sources:
            source.policy_updated()

    def shutdown(self) -> None:
        for source in self.sources:
            source.shutdown()

    def state_dict(self) -> dict:
        return {"sources": [source.state_dict() for source in self.sources]}

    def load_state_dict(self, state: dict) -> None:
        if len(state["sources"]) != len(self.sources):
            raise ValueError(f"GroupedSource: a state of {len(state['sources'])} sources for {len(self.sources)}")
        for source, st in zip(self.sources, state["sources"]):
            source.load_state_dict(st)

