"""A fixed-shape, in-place update step replayed as a CUDA graph.

Many tiny sequential steps (the walker's TD minibatches of 16) cost the GPU
little and the host a lot: each step launches a few dozen kernels. A CUDA graph
records the step's kernels once and replays them with one launch.
:class:`CapturedStep` holds the step's inputs in static buffers, copies each
call's inputs into them, and

* on a CUDA device: runs the first ``warmup`` calls eagerly on a side stream
  (they are real steps), records the next call into a ``torch.cuda.CUDAGraph``
  and replays it at once (so it is a real step too), then replays the graph for
  every later call;
* on any other device: calls the step on the static buffers, without capture.
  The arithmetic and the buffer handling are the same, which is how the path is
  tested on machines without a GPU; it brings no speed there.

The step must read only its arguments and tensors that stay in place (an
updater's flat weight and optimiser buffers, a 0-d learning-rate tensor updated
with ``fill_``), write its effects in place, contain no host synchronisation,
and return a tensor, which a graph replay overwrites: copy it before the next
call. Python side effects of the step (counters, floats) happen at capture
only; keep them outside.

Written with ``torch.cuda.graph`` directly rather than
``tensordict.nn.CudaGraphModule``: the latter, built once, removes TensorDict
from PyTree process-wide, which library code must not do.
"""
from __future__ import annotations

from typing import Callable, Sequence

import torch

__all__ = ["CapturedStep"]


class CapturedStep:
    """Call ``step(*inputs)`` through static input buffers, replayed as a CUDA graph on a CUDA device.

    Args:
        step: the in-place step; called as ``step(*static_inputs)``, returns a tensor.
        example_inputs: tensors with the shapes, dtypes and device of every call's
            inputs (``None`` for an argument that is always ``None``).

    Keyword Args:
        warmup (int): eager calls before the capture (CUDA only). Default 2.

    Examples:
        >>> import torch
        >>> from torchrl_sail.updaters.captured_step import CapturedStep
        >>> w = torch.zeros(3)
        >>> def step(x):
        ...     w.add_(x)
        ...     return w * 2
        >>> captured = CapturedStep(step, [torch.empty(3)])
        >>> captured(torch.ones(3)).tolist(), captured(torch.ones(3)).tolist()
        ([2.0, 2.0, 2.0], [4.0, 4.0, 4.0])
        >>> captured.captured  # no CUDA device here: the step ran without capture
        False
    """

    def __init__(self, step: Callable[..., torch.Tensor], example_inputs: Sequence[torch.Tensor | None], *,
                 warmup: int = 2) -> None:
        if warmup < 1:
            raise ValueError(f"CapturedStep: warmup must be >= 1, got {warmup}")
        devices = {t.device for t in example_inputs if t is not None}
        if len(devices) != 1:
            raise ValueError(f"CapturedStep: the inputs must share one device, got {sorted(map(str, devices))}")
        self.device = devices.pop()
        self.step = step
        self.warmup = int(warmup)
        self.static = [None if t is None else torch.empty_like(t, memory_format=torch.contiguous_format)
                       for t in example_inputs]
        self.calls = 0
        self._graph = None
        self._out: torch.Tensor | None = None
        self._stream = torch.cuda.Stream(self.device) if self.device.type == "cuda" else None

    @property
    def captured(self) -> bool:
        """Whether later calls replay a recorded graph."""
        return self._graph is not None

    def _load(self, inputs: Sequence[torch.Tensor | None]) -> None:
        if len(inputs) != len(self.static):
            raise TypeError(f"CapturedStep: expected {len(self.static)} inputs, got {len(inputs)}")
        for i, (buf, x) in enumerate(zip(self.static, inputs)):
            if (buf is None) != (x is None):
                raise ValueError(f"CapturedStep: input {i} was {'None' if buf is None else 'a tensor'} when the "
                                 f"step was built and is {'None' if x is None else 'a tensor'} now")
            if buf is None:
                continue
            if x.shape != buf.shape or x.dtype != buf.dtype or x.device != buf.device:
                raise ValueError(f"CapturedStep: input {i} has shape {list(x.shape)}, {x.dtype} on {x.device}; the "
                                 f"step was built for {list(buf.shape)}, {buf.dtype} on {buf.device}")
            buf.copy_(x)

    def __call__(self, *inputs: torch.Tensor | None) -> torch.Tensor:
        self._load(inputs)
        self.calls += 1
        if self._stream is None:
            return self.step(*self.static)
        if self._graph is not None:
            self._graph.replay()
            return self._out
        current = torch.cuda.current_stream(self.device)
        if self.calls <= self.warmup:
            self._stream.wait_stream(current)
            with torch.cuda.stream(self._stream):
                out = self.step(*self.static)
            current.wait_stream(self._stream)
            return out
        graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(graph, stream=self._stream):
            self._out = self.step(*self.static)
        self._graph = graph
        graph.replay()  # capturing records the kernels without running them: this call's step
        return self._out
