"""The minibatch TD update of an MLP ``f_w`` with RMSprop, written by hand on flat buffers.

:class:`MinibatchTD` with ``torch.optim.RMSprop`` spends most of a walker TD step
in Python, autograd and allocator overhead: the arithmetic of one step at
minibatch 16 (two forwards, one backward, one optimiser pass) is about 1.5 ms on a
2 GHz core, the autograd step several times that. :class:`FlatMLPTD` computes the
same update with a fixed, short list of tensor operations:

* ``f``'s weights, their gradients and RMSprop's running averages each live in one
  flat buffer (``f``'s parameters become views of it), so the optimiser is four
  in-place operations over all weights;
* the forwards of ``s`` and ``s'`` are one stacked forward; the backward is
  written out (one GEMM per weight matrix, one per hidden layer's input
  gradient) and only the ``s'`` half is back-propagated, as the semi-gradient
  rule asks;
* the scores ``g(s, a)`` and the per-transition weights of a whole call are
  computed once (the policy does not change inside a TD phase), the minibatches
  are views of pre-arranged inputs, and nothing synchronises with the host until
  :meth:`FlatMLPTD.end_iteration`.

It supports the networks :func:`~torchrl_sail.modules.make_mlp_grad_net` builds
(an optional :class:`~torchrl_sail.modules.Standardize`, then ``Linear`` layers
with ``ReLU``/``Tanh`` between them); :func:`flat_mlp_support` says why another
network is not supported, and :func:`make_minibatch_td` falls back to
:class:`MinibatchTD` for it.
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import nn

from .._validation import next_key, require_key
from ..modules.mlp_layout import mlp_layout
from .mlp_semi_gradient import activate_, activation_backward, mlp_forward, semi_gradient_backward
from ..optim.flat_rmsprop import rmsprop_update_
from .captured_step import CapturedStep
from .divergence import check_iteration
from .minibatch_td import MinibatchTD

__all__ = ["FlatMLPTD", "flat_mlp_support", "make_minibatch_td"]


def flat_mlp_support(td_loss) -> str | None:
    """None when :class:`FlatMLPTD` can run ``td_loss``, else the reason it cannot.

    Examples:
        >>> from torchrl_sail.modules import make_gaussian_actor, make_mlp_grad_net
        >>> from torchrl_sail.objectives import StateDistGradLoss
        >>> from torchrl_sail.scores import num_parameters
        >>> from torchrl_sail.updaters import flat_mlp_support
        >>> actor = make_gaussian_actor(3, 1, hidden=(8,), std=0.3)
        >>> f = make_mlp_grad_net(3, num_parameters(actor), hidden=(8,))
        >>> flat_mlp_support(StateDistGradLoss(f, actor)) is None
        True
        >>> flat_mlp_support(StateDistGradLoss(f, actor, reduction="none"))
        "reduction 'none' (an optimiser step needs 'mean' or 'sum')"
    """
    if td_loss.reduction not in ("mean", "sum"):
        return f"reduction {td_loss.reduction!r} (an optimiser step needs 'mean' or 'sum')"
    _, why = mlp_layout(td_loss.grad_net)
    if why:
        return why
    params = [p for p in td_loss.grad_net_params.values(True, True) if isinstance(p, nn.Parameter)]
    if any(not p.requires_grad for p in params):
        return "f has frozen parameters"
    if len({(p.dtype, p.device) for p in params}) != 1:
        return "f's parameters do not share one dtype and device"
    return None


class FlatMLPTD:
    """:class:`MinibatchTD` with ``torch.optim.RMSprop`` for an MLP ``f_w``, at the machine's floor.

    The update is the one ``MinibatchTD(td_loss, torch.optim.RMSprop(td_loss.parameters(), lr,
    alpha=alpha, eps=eps), minibatch=minibatch, lr_decay=lr_decay)`` makes: sequential
    minibatches in collection order, the semi-gradient loss of
    :class:`~torchrl_sail.objectives.StateDistGradLoss` (its ``gamma``, ``weight``,
    ``mask`` and ``reduction``), RMSprop without momentum. ``tests/test_flat_mlp_td.py``
    checks the two agree at float64 precision; ``benchmarks/bench_td_neural.py``
    measures both against the floor of the step's arithmetic.

    ``f``'s parameters become views of one flat buffer when this is built (their
    values do not change). Build it after ``f`` is on its device; moving ``f``
    afterwards, or replacing its parameters, unlinks them and the next call
    raises. ``state_dict`` has the layout of ``torch.optim.RMSprop``'s, so a
    checkpoint of either updater resumes the other.

    Args:
        td_loss: a :class:`~torchrl_sail.objectives.StateDistGradLoss` whose ``f``
            :func:`flat_mlp_support` accepts.

    Keyword Args:
        lr (float): RMSprop's learning rate.
        alpha (float): RMSprop's smoothing constant. Default 0.99 (torch's).
        eps (float): RMSprop's epsilon. Default 1e-8 (torch's).
        minibatch (int, optional): transitions per step (None: one step per call).
        lr_decay (float): multiplies ``lr`` after every iteration.
        compile (bool): run each full minibatch's step as one ``torch.compile``-d
            graph (``fullgraph=True, dynamic=False``): the element-wise work and the
            optimiser fuse into a few loops. It needs a C++ compiler on the CPU,
            takes seconds to compile once per process, and agrees with the eager
            step to rounding (not bit for bit: fused arithmetic rounds differently).
            Default False.
        cuda_graph (bool): on a CUDA device, record each full minibatch's step once
            as a CUDA graph and replay it (:class:`~torchrl_sail.updaters.captured_step.CapturedStep`):
            one launch per step instead of a few dozen kernels, and no host work per
            step beyond copying the minibatch into the graph's input buffers. The
            learning rate is read from a device tensor, so it agrees with the eager step
            to rounding. On a CPU device the same static-buffer step runs without capture
            (no speed-up; this is how it is tested without a GPU). Not with ``compile``.
            Default False.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_gaussian_actor, make_mlp_grad_net
        >>> from torchrl_sail.objectives import StateDistGradLoss
        >>> from torchrl_sail.updaters import FlatMLPTD
        >>> actor = make_gaussian_actor(3, 2, hidden=(8,))
        >>> loss = StateDistGradLoss(make_mlp_grad_net(3, 50, (16,)), actor)
        >>> td = FlatMLPTD(loss, lr=1e-3, minibatch=4)
        >>> batch = TensorDict({"observation": torch.randn(10, 3), "action": torch.randn(10, 2),
        ...                     "next": {"observation": torch.randn(10, 3)}}, [10])
        >>> td(batch)["td_steps"]  # 4 + 4 + 2
        3
        >>> sorted(td.end_iteration())
        ['td_error']
    """

    def __init__(self, td_loss, *, lr: float, alpha: float = 0.99, eps: float = 1e-8,
                 minibatch: int | None = None, lr_decay: float = 1.0, compile: bool = False,
                 cuda_graph: bool = False) -> None:
        why = flat_mlp_support(td_loss)
        if why:
            raise TypeError(f"FlatMLPTD cannot run this TD loss: {why}; use MinibatchTD")
        if minibatch is not None and minibatch < 1:
            raise ValueError(f"minibatch must be >= 1 or None, got {minibatch}")
        if lr <= 0 or lr_decay <= 0 or not 0.0 <= alpha < 1.0 or eps < 0:
            raise ValueError(f"FlatMLPTD needs lr > 0, lr_decay > 0, 0 <= alpha < 1, eps >= 0; got "
                             f"lr={lr}, lr_decay={lr_decay}, alpha={alpha}, eps={eps}")
        if compile and cuda_graph:
            raise ValueError("FlatMLPTD: compile and cuda_graph are two ways of fusing the step; choose one")
        self.td_loss = td_loss
        self.lr, self.alpha, self.eps = float(lr), float(alpha), float(eps)
        self.minibatch, self.lr_decay = minibatch, float(lr_decay)
        self.steps = 0
        params = td_loss.grad_net_params
        layout, _ = mlp_layout(td_loss.grad_net)
        # (loc, scale) tensors of f's Standardize, and (weight, bias, activation) per layer
        self._standardize = None if layout.standardize is None else tuple(params.get(k) for k in layout.standardize)
        self._layers: list[tuple[torch.Tensor, torch.Tensor, type | None]] = [
            (params.get(w), params.get(b), act) for w, b, act in layout.layers]
        # the order of td_loss.parameters(): the optimiser-state layout torch.optim.RMSprop would use
        self._params = [p for p in td_loss.parameters()]
        first = self._params[0]
        self._flat = torch.empty(sum(p.numel() for p in self._params), dtype=first.dtype, device=first.device)
        self._grad = torch.zeros_like(self._flat)
        self._square_avg = torch.zeros_like(self._flat)
        self._denom = torch.empty_like(self._flat)
        self._grads: dict[int, torch.Tensor] = {}
        offset = 0
        with torch.no_grad():
            for p in self._params:
                n = p.numel()
                view = self._flat[offset:offset + n].view_as(p)
                view.copy_(p)
                p.data = view  # same Parameter object, now backed by the flat buffer
                self._grads[id(p)] = self._grad[offset:offset + n].view_as(p)
                offset += n
        self._ptrs = [p.data_ptr() for p in self._params]
        self._weight_grads = [(self._grads[id(w)], self._grads[id(b)]) for w, b, _ in self._layers]
        self._buffers: dict[int, list[torch.Tensor]] = {}
        self._scores: torch.Tensor | None = None  # the kept buffer of a call's scores (_score_buffer)
        self._errors: list[torch.Tensor] = []
        self._inputs: list[TensorDictBase] = []
        self.compile, self.cuda_graph = bool(compile), bool(cuda_graph)
        self._compiled = None
        self._captured: dict[int, CapturedStep] = {}  # one recorded step per minibatch size
        self._lr_tensor = None  # the learning rate on the device, for the compiled or recorded step
        if self.compile or self.cuda_graph:
            self._lr_tensor = torch.tensor(self.lr, dtype=self._flat.dtype, device=self._flat.device)
        if self.compile:
            self._compiled = torch.compile(self._functional_step, fullgraph=True, dynamic=False)

    # ---------------------------------------------------------------- helpers
    def _check_linked(self) -> None:
        if any(p.data_ptr() != q for p, q in zip(self._params, self._ptrs)):
            raise RuntimeError("FlatMLPTD: f's parameters were moved or replaced after the updater was built; "
                               "build the updater again after moving f")

    def _activations(self, rows: int) -> list[torch.Tensor]:
        """Preallocated outputs of every layer for a stacked batch of ``rows`` (``[s; s']``)."""
        bufs = self._buffers.get(rows)
        if bufs is None:
            ref = self._flat
            bufs = [torch.empty(rows, w.shape[0], dtype=ref.dtype, device=ref.device) for w, _, _ in self._layers]
            self._buffers[rows] = bufs
        return bufs

    def _score_buffer(self, rows: int) -> torch.Tensor:
        """``[rows, |theta|]`` rows of one kept buffer for a call's scores: a fresh buffer of a large call (Hopper's
        2,048 x 5,123 floats, 42 MB) is mapped and page-faulted anew by the allocator on every call."""
        buf = self._scores
        if buf is None or buf.shape[0] < rows:
            ref = self._flat
            buf = torch.empty(rows, self.td_loss.num_params, dtype=ref.dtype, device=ref.device)
            self._scores = buf
        return buf[:rows]

    def _scales(self, flat: TensorDictBase, n: int, mb: int) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """Per-transition factors of d loss / d f(s') (None: 1/b of each minibatch) and the td_error mask."""
        loss = self.td_loss
        owner = type(self).__name__
        w = None if loss.tensor_keys.weight is None else require_key(flat, loss.tensor_keys.weight, owner)
        m = None if loss.tensor_keys.mask is None else require_key(flat, loss.tensor_keys.mask, owner)
        if w is None and m is None:
            return None, None
        dtype = self._flat.dtype
        w = None if w is None else w.reshape(n).to(dtype)
        m = None if m is None else m.reshape(n).to(dtype)
        c = w if m is None else (m if w is None else w * m)
        if loss.reduction == "mean":  # divide by each minibatch's count of (valid) transitions
            full = (n // mb) * mb
            c = c.clone()
            if m is None:  # the counts are the minibatch sizes
                c[:full] /= mb
                c[full:] /= max(n - full, 1)
            else:
                c[:full] /= m[:full].reshape(-1, mb).sum(1, keepdim=True).clamp_min(1.0).expand(-1, mb).reshape(-1)
                c[full:] /= m[full:].sum().clamp_min(1.0)
        return c, m

    # ------------------------------------------------------------------ update
    def __call__(self, transitions: TensorDictBase) -> dict:
        flat = transitions.reshape(-1)
        n = flat.batch_size.numel()
        if n == 0:
            return {"td_steps": 0}
        self._check_linked()
        loss, owner = self.td_loss, type(self).__name__
        key = loss.grad_net.in_keys[0]
        ref = self._flat
        x = require_key(flat, key, owner).to(ref.dtype)
        xn = require_key(flat, next_key(key), owner, "a transition needs its ('next', ...) state").to(ref.dtype)
        in_features = self._layers[0][0].shape[1]
        if x.shape != (n, in_features) or xn.shape != (n, in_features):
            raise ValueError(f"{owner}: {key!r} and its next state must have shape [{n}, {in_features}], "
                             f"got {list(x.shape)} and {list(xn.shape)}")
        g = loss.scores(flat, out=self._score_buffer(n)).to(ref.dtype)
        if self._standardize is not None:
            loc, scale = self._standardize
            x, xn = (x - loc) / scale, (xn - loc) / scale
        mb = min(self.minibatch or n, n)
        c, m = self._scales(flat, n, mb)
        full = n // mb
        errs = torch.empty(n, dtype=ref.dtype, device=ref.device)
        if full:
            stacked = torch.stack([x[:full * mb].reshape(full, mb, -1), xn[:full * mb].reshape(full, mb, -1)], 1)
            stacked = stacked.view(full, 2 * mb, -1)
            step = self._run_compiled if self.compile else (self._run_captured if self.cuda_graph else self._step)
            for k in range(full):
                a = k * mb
                step(stacked[k], g[a:a + mb], None if c is None else c[a:a + mb], errs[a:a + mb], mb)
        if full * mb < n:  # the short last minibatch runs eagerly
            a = full * mb
            self._step(torch.cat([x[a:], xn[a:]]), g[a:], None if c is None else c[a:], errs[a:], n - a)
        self.steps += full + int(full * mb < n)
        # the per-minibatch mean TD-error norm, as MinibatchTD reports it
        if m is None:
            means = [errs[:full * mb].reshape(full, mb).mean(1)] if full else []
            if full * mb < n:
                means.append(errs[full * mb:].mean().reshape(1))
        else:
            em = errs * m
            means = []
            if full:
                means.append(em[:full * mb].reshape(full, mb).sum(1) / m[:full * mb].reshape(full, mb).sum(1))
            if full * mb < n:
                means.append((em[full * mb:].sum() / m[full * mb:].sum()).reshape(1))
        self._errors.extend(means)
        self._inputs.append(flat)
        return {"td_steps": full + int(full * mb < n)}

    @torch.no_grad()
    def _step(self, stacked: torch.Tensor, g: torch.Tensor, c: torch.Tensor | None, err_out: torch.Tensor,
              b: int, lr: torch.Tensor | None = None) -> None:
        """One RMSprop step on the minibatch whose ``[s; s']`` inputs are ``stacked`` (``2b`` rows).

        ``lr``: a 0-d tensor to read the learning rate from (the recorded step), else ``self.lr``.
        """
        acts = self._activations(2 * b)
        h = stacked
        for (w, bias, act), out in zip(self._layers, acts):
            h = activate_(torch.addmm(bias, h, w.t(), out=out), act)
        # d loss / d f(s') = c * (f(s') - gamma f(s) - g), c = w / b (mean) or w (sum)
        d = torch.sub(h[b:], h[:b], alpha=self.td_loss.gamma)
        d.sub_(g)
        torch.linalg.vector_norm(d, dim=1, out=err_out)
        if c is None:
            d.mul_(1.0 / b if self.td_loss.reduction == "mean" else 1.0)
        else:
            d.mul_(c.unsqueeze(1))
        for i in range(len(self._layers) - 1, -1, -1):
            w, _, _ = self._layers[i]
            gw, gb = self._weight_grads[i]
            below = stacked[b:] if i == 0 else acts[i - 1][b:]
            torch.mm(d.t(), below, out=gw)
            torch.sum(d, 0, out=gb)
            if i:
                d = activation_backward(d @ w, below, self._layers[i - 1][2])
        # RMSprop (torch.optim.RMSprop's arithmetic, in the same order)
        rmsprop_update_(self._flat, self._grad, self._square_avg, self._denom, lr=self.lr if lr is None else lr,
                        alpha=self.alpha, eps=self.eps)

    def _functional_step(self, stacked: torch.Tensor, g: torch.Tensor, c: torch.Tensor | None, flat: torch.Tensor,
                         square_avg: torch.Tensor, lr: torch.Tensor, b: int) -> torch.Tensor:
        """:meth:`_step` as one traceable function (for ``torch.compile``); returns the TD-error norms."""
        views, offset = [], 0
        for p in self._params:
            views.append(flat.narrow(0, offset, p.numel()).view(p.shape))
            offset += p.numel()
        index = {id(p): i for i, p in enumerate(self._params)}
        layer_tensors = [t for w, bias, _ in self._layers for t in (w, bias)]  # W0, b0, W1, b1, ...
        weights = [views[index[id(t)]] for t in layer_tensors]
        activations = [act for _, _, act in self._layers]
        outs = mlp_forward(stacked, weights, activations)
        d = torch.sub(outs[-1][b:], outs[-1][:b], alpha=self.td_loss.gamma) - g
        err = torch.linalg.vector_norm(d, dim=1)
        d = d * (1.0 / b if self.td_loss.reduction == "mean" else 1.0) if c is None else d * c.unsqueeze(1)
        flat_grads = semi_gradient_backward(d, [t[b:] for t in [stacked, *outs[:-1]]], weights[0::2], activations)
        grads = {id(t): gr for t, gr in zip(layer_tensors, flat_grads)}
        grad = torch.cat([grads[id(p)].reshape(-1) for p in self._params])
        square_avg.mul_(self.alpha).addcmul_(grad, grad, value=1.0 - self.alpha)
        flat.sub_(lr * grad / (square_avg.sqrt() + self.eps))
        return err

    def _run_compiled(self, stacked, g, c, err_out, b) -> None:
        err_out.copy_(self._compiled(stacked, g, c, self._flat, self._square_avg, self._lr_tensor, b))

    def _run_captured(self, stacked, g, c, err_out, b) -> None:
        captured = self._captured.get(b)
        if captured is None:
            errs = torch.empty(b, dtype=self._flat.dtype, device=self._flat.device)

            def step(stacked_, g_, c_):
                self._step(stacked_, g_, c_, errs, b, lr=self._lr_tensor)
                return errs

            captured = self._captured[b] = CapturedStep(step, [stacked, g, c])
        err_out.copy_(captured(stacked, g, c))

    def end_iteration(self) -> dict:
        """One host sync: check the iteration's TD errors, decay the learning rate."""
        metrics = {}
        if self._errors:
            errors, inputs, self._errors, self._inputs = self._errors, self._inputs, [], []
            metrics["td_error"] = check_iteration(type(self).__name__, self.td_loss, errors, inputs)
        self.lr *= self.lr_decay
        if self._lr_tensor is not None:
            self._lr_tensor.fill_(self.lr)
        return metrics

    # ------------------------------------------------------------------- state
    def state_dict(self) -> dict:
        """RMSprop's state in ``torch.optim.RMSprop.state_dict()``'s layout."""
        state, offset = {}, 0
        for i, p in enumerate(self._params):
            n = p.numel()
            state[i] = {"step": torch.tensor(float(self.steps)),
                        "square_avg": self._square_avg[offset:offset + n].view_as(p).clone()}
            offset += n
        group = {"lr": self.lr, "alpha": self.alpha, "eps": self.eps, "weight_decay": 0, "momentum": 0,
                 "centered": False, "params": list(range(len(self._params)))}
        return {"optimizer": {"state": state, "param_groups": [group]}}

    def load_state_dict(self, state: dict) -> None:
        opt = state["optimizer"]
        group = opt["param_groups"][0]
        if len(opt["param_groups"]) != 1 or len(group["params"]) != len(self._params):
            raise ValueError(f"FlatMLPTD.load_state_dict: the saved optimiser has {len(group['params'])} "
                             f"parameters in {len(opt['param_groups'])} group(s), this f has {len(self._params)} in 1")
        for name in ("momentum", "weight_decay"):
            if group.get(name, 0):
                raise ValueError(f"FlatMLPTD.load_state_dict: the saved RMSprop uses {name}={group[name]}")
        if group.get("centered", False):
            raise ValueError("FlatMLPTD.load_state_dict: the saved RMSprop is centered")
        recorded = any(step.captured for step in self._captured.values())
        if (float(group["alpha"]), float(group["eps"])) != (self.alpha, self.eps) and recorded:
            raise ValueError("FlatMLPTD.load_state_dict: alpha and eps are part of the recorded CUDA-graph step; "
                             "load the state before the first update")
        self.lr, self.alpha, self.eps = float(group["lr"]), float(group["alpha"]), float(group["eps"])
        if self._lr_tensor is not None:
            self._lr_tensor.fill_(self.lr)
        offset, steps = 0, 0
        with torch.no_grad():
            for i, p in enumerate(self._params):
                n = p.numel()
                s = opt["state"].get(i)
                view = self._square_avg[offset:offset + n]
                if s is None:
                    view.zero_()
                else:
                    view.copy_(s["square_avg"].reshape(-1))
                    steps = int(float(s["step"]))
                offset += n
        self.steps = steps


def make_minibatch_td(td_loss, *, lr: float, minibatch: int | None = None, lr_decay: float = 1.0,
                      implementation: str = "auto", compile: bool = False, cuda_graph: bool = False):
    """The RMSprop TD updater of a neural ``f``: :class:`FlatMLPTD` where it applies, else :class:`MinibatchTD`.

    ``implementation``: ``"auto"`` (flat where supported), ``"flat"`` (an error
    naming the reason where not) or ``"autograd"`` (``MinibatchTD`` with
    ``torch.optim.RMSprop``). ``compile`` and ``cuda_graph`` are :class:`FlatMLPTD`'s
    options (an error with ``"autograd"``).

    Examples:
        >>> from torchrl_sail.modules import make_gaussian_actor, make_mlp_grad_net
        >>> from torchrl_sail.objectives import StateDistGradLoss
        >>> from torchrl_sail.scores import num_parameters
        >>> from torchrl_sail.updaters import make_minibatch_td
        >>> actor = make_gaussian_actor(3, 1, hidden=(8,), std=0.3)
        >>> td_loss = StateDistGradLoss(make_mlp_grad_net(3, num_parameters(actor), hidden=(8,)), actor)
        >>> type(make_minibatch_td(td_loss, lr=1e-4, minibatch=16)).__name__  # an MLP f: the flat step
        'FlatMLPTD'
        >>> type(make_minibatch_td(td_loss, lr=1e-4, minibatch=16, implementation="autograd")).__name__
        'MinibatchTD'
    """
    if implementation not in ("auto", "flat", "autograd"):
        raise ValueError(f"implementation must be 'auto', 'flat' or 'autograd', got {implementation!r}")
    if implementation == "flat" or (implementation == "auto" and flat_mlp_support(td_loss) is None):
        return FlatMLPTD(td_loss, lr=lr, minibatch=minibatch, lr_decay=lr_decay, compile=compile, cuda_graph=cuda_graph)
    for name, on in (("compile", compile), ("cuda_graph", cuda_graph)):
        if on:
            raise ValueError(f"{name}=True needs the flat implementation; this TD loss runs on autograd "
                             f"({flat_mlp_support(td_loss) or 'implementation=autograd'})")
    return MinibatchTD(td_loss, torch.optim.RMSprop(td_loss.parameters(), lr=lr), minibatch=minibatch,
                       lr_decay=lr_decay)
