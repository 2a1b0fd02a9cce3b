"""MuJoCo locomotion (``domain=mujoco``): the gym domain with shipped data and the normalised return.

Everything the gym domain does (:mod:`torchrl_sail.domains.gym`: the Gaussian MLP policy, BC start,
MLP ``f_w``, the peers' networks, policy files, ``mode=eval``), plus:

* shipped demonstrations: ``demos=hopper_1`` (``hopper_4``, ``hopper_25``; ``walker2d_1``,
  ``walker2d_4``, ``walker2d_25`` for Walker2d-v5; ``halfcheetah_1``, ``halfcheetah_4``, ``halfcheetah_25``
  for HalfCheetah-v5; ``conf/demos/``) sets ``demos.path`` to that directory of the package's assets
  (``torchrl_sail/assets/mujoco/hopper/``, ``.../walker2d/``, ``.../halfcheetah/``); any other
  ``demos.path`` is read as the gym domain reads it;
* observation standardisation (``domain.obs_norm``): the policy's and ``f_w``'s input is the state
  standardised by the demonstrated states' mean and std (stored in the policy file);
* the normalised return ``(return - random) / (expert - random)`` of every evaluated policy, with the
  expert's and the uniform-random returns of the shipped expert's evaluation of ``domain.env_id``
  (``assets/mujoco/<env>/eval.json``), or ``domain.expert_return`` and ``domain.random_return``.

Needs the ``mujoco`` extra (``pip install "torchrl-sail[mujoco]"``).
"""
from __future__ import annotations

import importlib.util
import json
import logging
import math
import os

from ..config import ConfigError
from .gym import GymDomain

log = logging.getLogger(__name__)

__all__ = ["MujocoDomain", "ASSETS", "REFERENCES", "SHIPPED_POLICIES", "normalised_return", "reference_returns",
           "shipped_policies"]

#: The package's MuJoCo assets (demonstrations, the experts' evaluations).
ASSETS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "assets", "mujoco")
#: ``domain.env_id`` -> its shipped expert's evaluation (relative to :data:`ASSETS`).
REFERENCES = {"Hopper-v5": "hopper/eval.json", "Walker2d-v5": "walker2d/eval.json",
              "HalfCheetah-v5": "halfcheetah/eval.json"}
#: ``domain.env_id`` -> the directory of its shipped policies (``<name>_policy.pt``, and ``policies.json``: how
#: each was trained), relative to :data:`ASSETS`; ``mode=eval`` with no ``domain.checkpoints.*`` evaluates them.
SHIPPED_POLICIES = {"Hopper-v5": "hopper/policies", "Walker2d-v5": "walker2d/policies"}


def shipped_policies(env_id: str) -> dict[str, str]:
    """``{name: path}`` of the policies shipped for ``env_id`` (empty when there are none)."""
    rel = SHIPPED_POLICIES.get(env_id)
    if rel is None:
        return {}
    folder = os.path.join(ASSETS, rel)
    if not os.path.isdir(folder):
        return {}
    names = sorted(f[: -len("_policy.pt")] for f in os.listdir(folder) if f.endswith("_policy.pt"))
    return {name: os.path.join(folder, f"{name}_policy.pt") for name in names}


def reference_returns(env_id: str, expert: float | None = None, random: float | None = None) -> dict | None:
    """The expert's and the uniform-random returns of ``env_id`` (the given ones first, then the shipped
    evaluation's); ``None`` when either is unknown."""
    source = "domain.expert_return and domain.random_return"
    if expert is None or random is None:
        given = [f"domain.{k}" for k, v in (("expert_return", expert), ("random_return", random)) if v is not None]
        rel = REFERENCES.get(env_id)
        if rel is None:
            return None
        with open(os.path.join(ASSETS, rel)) as fh:
            ev = json.load(fh)
        if expert is None:
            expert = float(ev["return_mean"])
        if random is None:
            random = float(ev["random_return_mean"])
        source = ", ".join([f"torchrl_sail/assets/mujoco/{rel}", *given])
    if not float(expert) > float(random):
        raise ConfigError(f"the normalised return needs expert_return > random_return, got {expert} and {random}")
    return {"expert_return": float(expert), "random_return": float(random), "source": source}


def normalised_return(value: float, expert: float, random: float) -> float:
    """``(value - random) / (expert - random)``: 0 for the uniform-random policy, 1 for the expert.

    Examples:
        >>> normalised_return(1820.0, expert=3620.0, random=20.0)
        0.5
    """
    return (float(value) - float(random)) / (float(expert) - float(random))


class MujocoDomain(GymDomain):
    """A MuJoCo env: the gym domain's pieces, standardised inputs and the normalised return."""

    name = "mujoco"

    def __init__(self, cfg, run_dir: str) -> None:
        if importlib.util.find_spec("mujoco") is None:
            raise ConfigError('domain=mujoco needs MuJoCo: pip install "torchrl-sail[mujoco]"')
        if cfg.mode == "train" and not cfg.demos.path:
            raise ConfigError("domain=mujoco needs demonstrations: demos=hopper_1 (hopper_4, hopper_25: the shipped "
                              "Hopper-v5 sets; walker2d_1, walker2d_4, walker2d_25: Walker2d-v5's; "
                              "halfcheetah_1, halfcheetah_4, halfcheetah_25: HalfCheetah-v5's) or demos.path=DIR")
        super().__init__(cfg, run_dir)
        self._obs_demos = None
        self._reference = False  # not read yet

    # --------------------------------------------------------------- data
    def demonstrations(self):
        demos = super().demonstrations()
        self._obs_demos = demos.get("observation")
        return demos

    def describe(self, demos) -> dict:
        out = super().describe(demos)
        ref = self.reference()
        if ref is not None:
            out["normalisation"] = ref
        return out

    # ------------------------------------------------------------- networks
    def _actor(self):
        actor = super()._actor()
        if bool(self.opts.obs_norm) and self._obs_demos is not None:
            from ..modules import GaussianMLP

            for m in actor.modules():
                if isinstance(m, GaussianMLP):
                    m.input_norm.fit_(self._obs_demos)
        return actor

    def make_grad_net(self, actor):
        from ..modules import GaussianMLP, make_mlp_grad_net
        from ..scores import num_parameters

        norm = next((m.input_norm for m in actor.modules() if isinstance(m, GaussianMLP)), None)
        f = make_mlp_grad_net(self.obs_dim, num_parameters(actor), tuple(self.opts.f_hidden),
                              input_norm=norm is not None)
        if norm is not None:  # f_w sees the states standardised as the policy does
            f.module[0].set_(norm.loc.clone(), norm.scale.clone())
        return f

    # ----------------------------------------------------------- evaluation
    def reference(self) -> dict | None:
        """The expert's and the random returns of the normalised return (None: unknown for this env)."""
        if self._reference is False:
            self._reference = reference_returns(self.env_id, self.opts.expert_return, self.opts.random_return)
            if self._reference is None:
                log.warning("no expert and random returns for %s: no normalised return (set domain.expert_return "
                            "and domain.random_return)", self.env_id)
        return self._reference

    def _normalise(self, res: dict) -> dict:
        ref = self.reference()
        if ref is None:
            return res
        e, r = ref["expert_return"], ref["random_return"]
        out = dict(res, normalised_return=normalised_return(res["return_mean"], e, r))
        if "return_ci95" in res:
            out["normalised_return_ci95"] = [normalised_return(v, e, r) if not math.isnan(v) else float("nan")
                                             for v in res["return_ci95"]]
        return out

    def training_eval(self, actor, *, name: str = "sail"):
        fn = super().training_eval(actor, name=name)
        return lambda iteration: self._normalise(fn(iteration))

    def evaluate(self, policy) -> dict:
        return self._normalise(dict(super().evaluate(policy), eval_seed=self.eval_seed()))

    def eval_checkpoint_paths(self) -> dict[str, str]:
        """The policy files ``domain.checkpoints.<name>`` names; with none named, the ones shipped for
        ``domain.env_id`` (:data:`SHIPPED_POLICIES`)."""
        given = super().eval_checkpoint_paths()
        if given:
            return given
        shipped = shipped_policies(self.env_id)
        if shipped:
            log.info("no domain.checkpoints.* given: evaluating the policies shipped for %s (%s)", self.env_id,
                     ", ".join(shipped))
        return shipped

    def evaluate_checkpoints(self) -> dict:
        results = super().evaluate_checkpoints()
        ref = self.reference()
        if ref is not None:
            results["normalisation"] = ref
        return results
