"""Per-sample score functions ``g(s, a) = grad_theta log pi_theta(a|s)``.

A score function maps a batch TensorDict ``[*B]`` holding the actor's inputs
and the action to a ``[*B, |theta|]`` tensor whose columns follow
``torch.nn.utils.parameters_to_vector(actor.parameters())``.

* :class:`FuncScore`: any TorchRL probabilistic actor (Normal, TanhNormal,
  Categorical, ...), by ``torch.func.vmap(torch.func.grad(log_prob))``.
* :class:`TabularSoftmaxScore`: closed form ``e_s (x) (e_a - pi(.|s))``, also
  in block form (only block ``s`` of ``theta`` is non-zero).
* :class:`GaussianMLPScore`: closed-form per-sample back-propagation through a
  :class:`~torchrl_sail.modules.GaussianMLP` (batched outer products).

:func:`make_score_function` picks the closed form when the actor allows it.
"""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import nn

from .modules.policies import GaussianMLP, TabularSoftmaxPolicy

__all__ = [
    "ScoreFunction",
    "FuncScore",
    "TabularSoftmaxScore",
    "GaussianMLPScore",
    "make_score_function",
    "num_parameters",
]


def num_parameters(module: nn.Module) -> int:
    """``|theta|``: the number of trainable entries of ``module``."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


def _only_params_of(actor: nn.Module, cls: type) -> nn.Module | None:
    inner = [m for m in actor.modules() if isinstance(m, cls)]
    if len(inner) != 1:
        return None
    own = {id(p) for p in inner[0].parameters()}
    if any(id(p) not in own for p in actor.parameters()):
        return None
    return inner[0]


class ScoreFunction:
    """Base class: ``score(td) -> [*B, num_params]``, no gradient attached.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_tabular_actor
        >>> from torchrl_sail.scores import make_score_function
        >>> score = make_score_function(make_tabular_actor(3, 2))  # a ScoreFunction subclass
        >>> score(TensorDict({"observation": torch.tensor([[0, 2]]), "action": torch.tensor([[1, 1]])}, [1, 2])).shape
        torch.Size([1, 2, 6])
    """

    num_params: int

    def __init__(self, actor: nn.Module, action_key: NestedKey = "action"):
        self.actor = actor
        self.action_key = action_key
        self.num_params = num_parameters(actor)
        self._inputs = [k for k in getattr(actor, "in_keys", []) if k != action_key]

    @property
    def in_keys(self) -> list:
        """The keys a call reads: the actor's inputs and the action (``action_key`` may be changed)."""
        return [*self._inputs, self.action_key]

    def __call__(self, tensordict: TensorDictBase, *, out: torch.Tensor | None = None) -> torch.Tensor:
        """The scores of ``tensordict``'s rows, ``[*B, num_params]``.

        ``out``: a ``[N, num_params]`` tensor (``N`` the number of rows) to write them into and return
        (reshaped to ``[*B, num_params]``) instead of a new one: a caller that scores a large batch every call
        (a TD updater) keeps one buffer instead of mapping fresh memory each time.
        """
        batch = tensordict.batch_size
        flat = tensordict.reshape(-1) if len(batch) != 1 else tensordict
        if flat.get(self.action_key, default=None) is None:
            raise KeyError(f"score function: input is missing the action key {self.action_key!r}")
        if out is not None and tuple(out.shape) != (flat.batch_size.numel(), self.num_params):
            raise ValueError(f"score function: out must have shape [{flat.batch_size.numel()}, {self.num_params}], "
                             f"got {list(out.shape)}")
        with torch.no_grad():
            res = self._flat(flat, out=out)
            if out is not None and res is not out:
                out.copy_(res)
                res = out
        return res.reshape(*batch, self.num_params)

    def _flat(self, td: TensorDictBase, out: torch.Tensor | None = None) -> torch.Tensor:  # pragma: no cover
        """The scores of the flat batch ``td``; a subclass may write them into ``out`` (else the caller copies)."""
        raise NotImplementedError


class FuncScore(ScoreFunction):
    """Generic ``vmap(grad(log pi))`` over any actor exposing ``get_dist``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_gaussian_actor
        >>> from torchrl_sail.scores import FuncScore
        >>> actor = make_gaussian_actor(3, 2, hidden=(8,))
        >>> td = TensorDict({"observation": torch.randn(5, 3), "action": torch.randn(5, 2)}, [5])
        >>> FuncScore(actor)(td).shape
        torch.Size([5, 50])
    """

    def __init__(self, actor: nn.Module, action_key: NestedKey = "action", chunk_size: int | None = None):
        super().__init__(actor, action_key)
        self.chunk_size = chunk_size
        actor_ref = actor
        key = action_key  # the action's key inside the one-row TensorDict built here
        in_keys = self._inputs

        def log_prob(params, action, *inputs):
            td = TensorDict({k: x.unsqueeze(0) for k, x in zip(in_keys, inputs)}, batch_size=[1])
            td.set(key, action.unsqueeze(0))
            with TensorDict(params).unflatten_keys(".").to_module(actor_ref, preserve_module_state=False):
                dist = actor_ref.get_dist(td)
                lp = dist.log_prob(td.get(key))
            return lp.sum()

        self._grad = torch.func.grad(log_prob)

    def _flat(self, td: TensorDictBase, out: torch.Tensor | None = None) -> torch.Tensor:
        names = [n for n, p in self.actor.named_parameters() if p.requires_grad]
        params = {n: p.detach() for n, p in self.actor.named_parameters() if p.requires_grad}
        inputs = [td.get(k) for k in self._inputs]
        vm = torch.func.vmap(self._grad, in_dims=(None, 0, *([0] * len(inputs))), chunk_size=self.chunk_size)
        grads = vm(params, td.get(self.action_key), *inputs)
        B = td.shape[0]
        return torch.cat([grads[n].reshape(B, -1) for n in names], -1)


class TabularSoftmaxScore(ScoreFunction):
    """Closed form for a :class:`~torchrl_sail.modules.TabularSoftmaxPolicy` actor.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_tabular_actor
        >>> from torchrl_sail.scores import TabularSoftmaxScore
        >>> score = TabularSoftmaxScore(make_tabular_actor(4, 3))
        >>> td = TensorDict({"observation": torch.tensor([0, 2]), "action": torch.tensor([1, 0])}, [2])
        >>> score(td)[0, :3]
        tensor([-0.3333,  0.6667, -0.3333])
    """

    def __init__(self, actor: nn.Module, action_key: NestedKey = "action", observation_key: NestedKey | None = None):
        super().__init__(actor, action_key)
        policy = _only_params_of(actor, TabularSoftmaxPolicy)
        if policy is None:
            raise TypeError("TabularSoftmaxScore needs an actor whose only parameters are a TabularSoftmaxPolicy")
        self.policy = policy
        self.observation_key = observation_key or self._inputs[0]
        self._inputs = [self.observation_key]

    def blocks(self, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """``(s [B], values [B, A])``: ``g`` is ``values`` in columns ``s*A .. s*A+A-1``."""
        for key in (self.observation_key, self.action_key):
            if td.get(key, default=None) is None:
                raise KeyError(f"score function: input is missing the key {key!r}")
        logits = self.policy.logits
        s = td.get(self.observation_key).reshape(-1).long().to(logits.device)
        a = td.get(self.action_key).reshape(-1).long().to(logits.device)
        with torch.no_grad():
            vals = -torch.softmax(logits[s], -1)
            vals[torch.arange(s.numel(), device=vals.device), a] += 1.0
        return s, vals

    def _flat(self, td: TensorDictBase, out: torch.Tensor | None = None) -> torch.Tensor:
        s, vals = self.blocks(td)
        A = self.policy.num_actions
        if out is None or out.dtype != vals.dtype or out.device != vals.device:
            out = torch.zeros(s.numel(), self.num_params, dtype=vals.dtype, device=vals.device)
        else:
            out.zero_()
        cols = s[:, None] * A + torch.arange(A, device=s.device)
        out.scatter_(1, cols, vals)
        return out


class GaussianMLPScore(ScoreFunction):
    """Closed form for a :class:`~torchrl_sail.modules.GaussianMLP` actor.

    ``d log N / d loc = (a - loc) / sigma^2`` is back-propagated layer by layer
    with per-sample outer products written straight into the output buffer.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_gaussian_actor
        >>> from torchrl_sail.scores import FuncScore, GaussianMLPScore
        >>> actor = make_gaussian_actor(3, 2, hidden=(8,))
        >>> td = TensorDict({"observation": torch.randn(5, 3), "action": torch.randn(5, 2)}, [5])
        >>> torch.allclose(GaussianMLPScore(actor)(td), FuncScore(actor)(td), atol=1e-5)
        True
    """

    def __init__(self, actor: nn.Module, action_key: NestedKey = "action"):
        super().__init__(actor, action_key)
        net = _only_params_of(actor, GaussianMLP)
        if net is None:
            raise TypeError("GaussianMLPScore needs an actor whose only parameters are a GaussianMLP")
        for layer in net.net:
            if not isinstance(layer, (nn.Linear, nn.Tanh, nn.ReLU, nn.Identity)):
                raise TypeError(f"GaussianMLPScore supports Linear/Tanh/ReLU layers, found {type(layer).__name__}")
        self.gmlp = net
        self.observation_key = self._inputs[0]
        self._inputs = [self.observation_key]

    def _columns(self) -> dict[int, int]:
        """Column offset of every trainable parameter, in ``parameters()`` order (cached per layout)."""
        layout = tuple((id(p), p.numel()) for p in self.actor.parameters() if p.requires_grad)
        if layout != getattr(self, "_layout", None):
            col, off = {}, 0
            for pid, n in layout:
                col[pid] = off
                off += n
            self._layout, self._col = layout, col
        return self._col

    def _flat(self, td: TensorDictBase, out: torch.Tensor | None = None) -> torch.Tensor:
        x = self.gmlp.standardize(td.get(self.observation_key))
        a = td.get(self.action_key)
        B = x.shape[0]
        layers = list(self.gmlp.net)
        # forward, keeping each Linear's input and each activation's output
        acts: list[torch.Tensor] = []
        h = x
        for layer in layers:
            acts.append(h)
            h = layer(h)
        loc = h
        inv_var = torch.exp(-2 * self.gmlp.log_std)
        z = a - loc
        if out is None or out.dtype != loc.dtype or out.device != loc.device or not out.is_contiguous():
            out = torch.empty(B, self.num_params, dtype=loc.dtype, device=loc.device)
        col = self._columns()
        compiling = torch.compiler.is_compiling()
        delta = z * inv_var  # d logp / d loc
        for i in range(len(layers) - 1, -1, -1):
            layer = layers[i]
            if isinstance(layer, nn.Linear):
                # frozen (requires_grad=False) parameters have no column
                w = layer.weight
                o = col.get(id(w))
                if o is not None:
                    dest = out.narrow(1, o, w.numel())
                    if compiling:  # Dynamo cannot trace out= into a strided view; the copy fuses away there
                        dest.copy_((delta.unsqueeze(2) * acts[i].unsqueeze(1)).reshape(B, -1))
                    else:
                        torch.mul(delta.unsqueeze(2), acts[i].unsqueeze(1), out=dest.view(B, *w.shape))
                b = layer.bias
                if b is not None:
                    o = col.get(id(b))
                    if o is not None:
                        out.narrow(1, o, b.numel()).copy_(delta)
                if i > 0:
                    delta = delta @ w
            elif isinstance(layer, nn.Tanh):
                delta = delta * (1 - acts[i + 1] ** 2) if i + 1 < len(acts) else delta * (1 - loc**2)
            elif isinstance(layer, nn.ReLU):
                delta = delta * (acts[i] > 0)
        if self.gmlp.learn_std:
            o = col.get(id(self.gmlp.log_std))
            if o is not None:
                out.narrow(1, o, z.shape[-1]).copy_(z * z * inv_var - 1)
        return out


def make_score_function(actor: nn.Module, method: str = "auto", action_key: NestedKey = "action") -> ScoreFunction:
    """The score function of ``actor``: ``method`` is ``"auto"``, ``"func"`` or ``"closed_form"``."""
    if method not in ("auto", "func", "closed_form"):
        raise ValueError(f"method must be 'auto', 'func' or 'closed_form', got {method!r}")
    if method != "func":
        if _only_params_of(actor, TabularSoftmaxPolicy) is not None:
            return TabularSoftmaxScore(actor, action_key)
        if _only_params_of(actor, GaussianMLP) is not None:
            return GaussianMLPScore(actor, action_key)
        if method == "closed_form":
            raise TypeError("no closed-form score for this actor: use method='func'")
    return FuncScore(actor, action_key)
