"""Any gymnasium env with a demonstration file: ``domain=gym``.

Continuous actions: the paper's Gaussian MLP policy with a fixed exploration std;
discrete actions: an MLP-logits Categorical policy. ``f_w`` is an MLP trained with
RMSprop on minibatches of transitions. The policy starts from behaviour cloning
(Algorithm 1, line 2); policies are evaluated by their mean undiscounted return
(:func:`evaluate_return`).

A run writes ``bc_policy.pt`` and ``<algo>_policy.pt`` (:func:`save_gym_policy`; read them back
with :func:`load_gym_policy`) and ``curve.png``, the evaluation return against the training
iterations. ``mode=eval`` evaluates the policy files named by ``domain.checkpoints.<name>=PATH``.
"""
from __future__ import annotations

import logging
import math
import os

import torch
from torchrl.data import Categorical
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ..config import ConfigError
from ..data import DemonstrationError, DemoStateDistance, load_demonstrations
from ..envs import make_gym_env
from ..utils.io import atomic_torch_save, atomic_write_bytes, load_format_file
from .base import Domain

log = logging.getLogger(__name__)

__all__ = ["GymDomain", "GymPolicyError", "deterministic_episodes", "evaluate_return", "return_statistics",
           "load_gym_policy", "save_gym_policy", "plot_curve"]

POLICY_FORMAT = "torchrl_sail.gym_policy/1"
#: Student's t 97.5% quantiles by degrees of freedom (the normal's 1.96 beyond the table).
_T975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262, 10: 2.228,
         11: 2.201, 12: 2.179, 13: 2.160, 14: 2.145, 15: 2.131, 16: 2.120, 17: 2.110, 18: 2.101, 19: 2.093,
         20: 2.086, 25: 2.060, 30: 2.042, 40: 2.021, 60: 2.000, 120: 1.980}

#: Episodes per evaluation during training (at most ``eval.episodes``).
TRAIN_EVAL_EPISODES = 5


@torch.no_grad()
def deterministic_episodes(env, actor, episodes: int, seed: int) -> list:
    """``episodes`` rollouts of the deterministic policy (one TensorDict each); ``env`` is a one-env batch and
    episode ``k`` is seeded ``seed + k``."""
    rolls = []
    for k in range(episodes):
        env.set_seed(seed + k)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            rolls.append(env.rollout(100_000, actor))
    return rolls


def evaluate_return(env, actor, episodes: int, seed: int) -> dict:
    """Mean undiscounted return of the deterministic policy over ``episodes`` episodes.

    ``env`` is a one-env batch; episode ``k`` is seeded ``seed + k``.
    ``return_ci95`` is the 95% confidence interval of the mean (Student's t over the episodes).
    """
    return return_statistics(deterministic_episodes(env, actor, episodes, seed))


def return_statistics(rolls: list) -> dict:
    """The mean undiscounted return of rollouts, its spread and its 95% interval (Student's t over them)."""
    returns = [float(roll.get(("next", "reward")).sum()) for roll in rolls]
    t = torch.tensor(returns, dtype=torch.float64)
    mean, n = float(t.mean()), len(returns)
    half = float("nan")
    if n > 1:
        df = n - 1
        q = _T975.get(df) or next((v for d, v in sorted(_T975.items()) if d >= df), 1.96)
        half = q * float(t.std(unbiased=True)) / math.sqrt(n)
    return {"return_mean": mean, "return_std": float(t.std(unbiased=False)), "return_ci95": [mean - half, mean + half],
            "episodes": n}


class GymPolicyError(ValueError):
    """A gym policy file is missing, unreadable, not a gym policy, or for another env."""


def _policy_net(actor):
    """The network inside a gym actor: a :class:`~torchrl_sail.modules.GaussianMLP` or the logits MLP."""
    from ..modules import GaussianMLP

    for m in actor.modules():
        if isinstance(m, GaussianMLP):
            return "gaussian", m
    return "categorical", actor.module[0].module


def save_gym_policy(actor, path: str, *, env_id: str, **meta) -> None:
    """Write a ``domain=gym`` actor (Gaussian or Categorical MLP) and how to rebuild it to ``path``, atomically.

    Examples:
        >>> import os, tempfile, torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_gaussian_actor
        >>> from torchrl_sail.domains.gym import load_gym_policy, save_gym_policy
        >>> path = os.path.join(tempfile.mkdtemp(), "sail_policy.pt")
        >>> save_gym_policy(make_gaussian_actor(8, 2, (16,), std=0.3), path, env_id="LunarLanderContinuous-v3")
        >>> actor, meta = load_gym_policy(path)
        >>> meta["env_id"], actor(TensorDict({"observation": torch.zeros(1, 8)}, [1]))["action"].shape
        ('LunarLanderContinuous-v3', torch.Size([1, 2]))
    """
    kind, net = _policy_net(actor)
    mlp = net.net if kind == "gaussian" else net
    linears = [m for m in mlp if isinstance(m, torch.nn.Linear)]
    ck = {"format": POLICY_FORMAT, "env_id": str(env_id), "kind": kind, "in_features": linears[0].in_features,
          "out_features": linears[-1].out_features, "hidden": [m.out_features for m in linears[:-1]],
          "activation": "tanh" if any(isinstance(m, torch.nn.Tanh) for m in mlp) else "relu",
          "state_dict": {k: v.detach().cpu() for k, v in net.state_dict().items()}, "meta": meta}
    if kind == "gaussian":
        ck.update(std=float(net.log_std.detach().exp()[0]), learn_std=bool(net.learn_std))
    atomic_torch_save(ck, path)


def load_gym_policy(path: str, env_id: str | None = None):
    """Rebuild an actor saved by :func:`save_gym_policy`; returns ``(actor, meta)`` (``meta["env_id"]``: its env).

    With ``env_id``, a policy trained on another env is a :class:`GymPolicyError`. The actor is a TorchRL
    ``ProbabilisticActor``: under ``ExplorationType.DETERMINISTIC`` it acts with its mean (or most likely) action.
    """
    from ..modules import make_categorical_mlp_actor, make_gaussian_actor

    ck = load_format_file(os.fspath(path), POLICY_FORMAT, GymPolicyError, "gym policy")
    if env_id is not None and ck["env_id"] != env_id:
        raise GymPolicyError(f"{path} is a policy for {ck['env_id']}, not for domain.env_id={env_id}")
    if ck["kind"] == "gaussian":
        actor = make_gaussian_actor(ck["in_features"], ck["out_features"], tuple(ck["hidden"]),
                                    activation=ck["activation"], std=ck["std"], learn_std=ck["learn_std"])
    else:
        actor = make_categorical_mlp_actor(ck["in_features"], ck["out_features"], tuple(ck["hidden"]),
                                           activation=ck["activation"])
    try:
        _policy_net(actor)[1].load_state_dict(ck["state_dict"])
    except RuntimeError as err:
        raise GymPolicyError(f"{path} does not match its own architecture: {str(err).splitlines()[0]}") from None
    return actor, {"env_id": ck["env_id"], **ck.get("meta", {})}


def plot_curve(results: dict, path: str) -> None:
    """The learning curve: evaluation return against training iterations, the BC start and the final policy."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    pols = results.get("policies") or {}
    algo = str(results.get("algo", "sail"))
    bc = pols.get("supervised")
    if bc is not None:
        ax.axhline(bc["return_mean"], color="C1", ls="--",
                   label=f"BC: {bc['return_mean']:.1f} over {bc['episodes']} episodes (band: 95% CI)")
        if "return_ci95" in bc:
            ax.axhspan(*bc["return_ci95"], color="C1", alpha=0.12)
    history = [h for h in results.get("history") or [] if "return_mean" in h]
    if history:
        ax.plot([h["iteration"] for h in history], [h["return_mean"] for h in history], "o-", color="C0", ms=3,
                label=f"{algo} during training ({history[-1].get('episodes_evaluated', '?')} episodes a point)")
    final = pols.get(algo)
    if final is not None and algo != "supervised":
        x = history[-1]["iteration"] if history else (results.get("timings") or {}).get("iterations", 0)
        lo, hi = final.get("return_ci95", [float("nan")] * 2)
        ax.errorbar([x], [final["return_mean"]], yerr=[[final["return_mean"] - lo], [hi - final["return_mean"]]],
                    fmt="*", color="C0", ms=12, capsize=4,
                    label=f"{algo} final: {final['return_mean']:.1f} over {final['episodes']} (95% CI)")
    frames = (results.get("timings") or {}).get("frames")
    ax.set_xlabel("iterations" + (f" ({frames} frames)" if frames else ""))
    ax.set_ylabel("return (deterministic policy)")
    ax.set_title(f"{results.get('env_id', 'gym')}: {algo}", fontsize=9)
    ax.legend(fontsize=7)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


class GymDomain(Domain):
    """A gymnasium env for the algorithms: BC start, MLP ``f_w``, mean-return evaluation."""

    name = "gym"
    tabular = False
    baseline_key = "supervised"
    figure = "curve.png"
    #: ``domain.checkpoints`` entries, in the order ``mode=eval`` evaluates them.
    policy_names = ("bc", "sail", "sail_reuse", "gail", "sqil")
    selection_metrics = ("state_distance", "demo_coverage", "demo_fidelity")
    sets_training_eval_episodes = True

    def __init__(self, cfg, run_dir: str) -> None:
        super().__init__(cfg, run_dir)
        if cfg.mode == "train" and not cfg.demos.path:
            raise ConfigError(f"domain={self.name} needs demos.path=DIR (record one with: python -m torchrl_sail.demos "
                              "--env ENV_ID --expert EXPERT --out DIR)")
        import gymnasium

        self.env_id = str(self.opts.env_id)
        try:
            gymnasium.spec(self.env_id)
        except gymnasium.error.Error as err:
            raise ConfigError(f"domain.env_id={self.env_id!r} is not a registered gymnasium env: {err}") from None
        self._eval_env = None
        self._state_distance = None  # read with the demonstrations

    @property
    def eval_env(self):
        """One env: the evaluation's, and where the policy's input and action specs are read."""
        if self._eval_env is None:
            self._eval_env = make_gym_env(self.env_id, 1)
        return self._eval_env

    @property
    def obs_dim(self) -> int:
        return self.eval_env.observation_spec["observation"].shape[-1]

    # --------------------------------------------------------------- data
    def demonstrations(self):
        env = self.eval_env
        demos = load_demonstrations(self.cfg.demos.path, action_spec=env.action_spec,
                                    observation_shapes={"observation": (self.obs_dim,)})
        # the transitions' successors stay where the dataset has them (SQIL reads them; BC and SAIL do not)
        demos = demos.select("observation", "action", ("next", "observation"), ("next", "terminated"), strict=False)
        if not demos.get("observation").is_floating_point():
            raise DemonstrationError("demonstrations key 'observation' must hold float observations for a gym env")
        # the env's observations are float32 (make_gym_env casts float64 ones): so are the demonstrations'
        demos.set("observation", demos.get("observation").float())
        if ("next", "observation") in demos.keys(True):
            demos.set(("next", "observation"), demos.get(("next", "observation")).float())
        if demos.get("action").is_floating_point():
            demos.set("action", demos.get("action").float())
        obs = demos.get("observation")  # the training evaluation measures how far the policy's states are from these
        self._state_distance = DemoStateDistance(obs.reshape(-1, obs.shape[-1]))
        return demos

    def describe(self, demos) -> dict:
        return {"domain": self.name, "env_id": self.env_id, "demonstrations": str(self.cfg.demos.path),
                "demo_steps": int(demos.batch_size.numel())}

    # ------------------------------------------------ supervised and start
    def _actor(self):
        from ..modules import make_categorical_mlp_actor, make_gaussian_actor

        spec, hidden = self.eval_env.action_spec, tuple(self.opts.hidden)
        std = float(self.opts.policy_std)
        if isinstance(spec, Categorical):
            return make_categorical_mlp_actor(self.obs_dim, spec.space.n, hidden)
        return make_gaussian_actor(self.obs_dim, spec.shape[-1], hidden, std=std)

    def supervised(self, demos):
        """Behaviour cloning: the supervised baseline and SAIL's start."""
        from ..baselines import behaviour_cloning
        from ..baselines.bc import bc_record, tuned_bc_kwargs

        o = self.opts
        actor = self._actor()
        losses = behaviour_cloning(actor, demos, epochs=int(o.bc_epochs), lr=float(o.bc_lr), seed=self.seed,
                                   progress=self.progress, **tuned_bc_kwargs(o))
        self.save_policy(actor, name="bc", bc_epochs=int(o.bc_epochs), bc_lr=float(o.bc_lr))
        return actor, {"bc_final_loss": losses[-1], **bc_record(losses)}

    def sail_start(self, demos, supervised_policy):
        return supervised_policy

    def fresh_actor(self, demos):
        return self._actor()

    # ------------------------------------------------------- the peers' pieces
    def make_value_net(self, demos):
        from ..modules import make_mlp_value

        return make_mlp_value(self.obs_dim, tuple(self.opts.value_hidden), demonstrations=demos)

    def make_discriminator(self, demos):
        from ..modules import make_mlp_discriminator

        spec = self.eval_env.action_spec
        if isinstance(spec, Categorical):
            raise ConfigError(f"algo=gail on domain=gym needs continuous actions; {self.env_id} has discrete ones")
        return make_mlp_discriminator(self.obs_dim, spec.shape[-1], tuple(self.opts.disc_hidden),
                                      demonstrations=demos)

    def make_qvalue_net(self, demos):
        from ..modules import make_mlp_qvalue, spec_action_bounds

        spec = self.eval_env.action_spec
        if isinstance(spec, Categorical):
            raise ConfigError(f"algo=sqil on domain=gym needs continuous actions; {self.env_id} has discrete ones")
        # Q reads the action as the bounded env executes it
        return make_mlp_qvalue(self.obs_dim, spec.shape[-1], tuple(self.opts.qvalue_hidden), demonstrations=demos,
                               action_bounds=spec_action_bounds(spec))

    # ------------------------------------------------------- SAIL's pieces
    def make_grad_net(self, actor):
        from ..modules import make_mlp_grad_net
        from ..scores import num_parameters

        return make_mlp_grad_net(self.obs_dim, num_parameters(actor), tuple(self.opts.f_hidden))

    def make_collector(self, actor, *, num_envs: int | None = None, **devices):
        from ..trainer import ResumableCollector

        n = int(self.opts.num_envs if num_envs is None else num_envs)
        env = make_gym_env(self.env_id, n, seed=self.seed)
        return ResumableCollector(env, actor, frames_per_batch=n * int(self.opts.steps_per_batch), total_frames=-1,
                                  **devices)

    def training_eval(self, actor, *, name: str = "sail"):
        """The mean return of ``trainer.eval_episodes`` deterministic episodes (null: a few) and, with the
        demonstrations read, how far their states are from the demonstrated ones, averaged over the episodes
        (:meth:`~torchrl_sail.data.DemoStateDistance.over_episodes`: reward-free, what
        ``trainer.select_by=state_distance`` selects by)."""
        chosen = self.cfg.trainer.eval_episodes
        n = min(int(self.cfg.eval.episodes), TRAIN_EVAL_EPISODES) if chosen is None else int(chosen)
        measure = self._state_distance

        def fn(iteration: int) -> dict:
            rolls = deterministic_episodes(self.eval_env, actor, n, self.seed + 10_000)
            out = {"return_mean": return_statistics(rolls)["return_mean"], "episodes_evaluated": n}
            if measure is not None:  # each episode on its own, then the mean: an early end counts in full
                out.update(measure.over_episodes(
                    [roll.get("observation").reshape(-1, roll.get("observation").shape[-1]).float() for roll in rolls]))
            return out

        return fn

    def save_policy(self, policy, *, name: str, **meta) -> None:
        save_gym_policy(policy, os.path.join(self.run_dir, f"{name}_policy.pt"), env_id=self.env_id,
                        seed=self.seed, **meta)

    # ---------------------------------------------------------- evaluation
    def evaluate(self, policy) -> dict:
        return evaluate_return(self.eval_env, policy, int(self.cfg.eval.episodes), self.eval_seed())

    def eval_checkpoint_paths(self) -> dict[str, str]:
        """``{name: path}`` of the policy files ``mode=eval`` evaluates: those ``domain.checkpoints.<name>`` names."""
        ck = self.opts.checkpoints
        paths = {name: str(getattr(ck, name) or "") for name in self.policy_names}
        return {name: path for name, path in paths.items() if path}

    def evaluate_checkpoints(self) -> dict:
        """``mode=eval``: the mean return (95% CI) of every policy file :meth:`eval_checkpoint_paths` names."""
        given = self.eval_checkpoint_paths()
        if not given:
            raise ConfigError(f"mode=eval on domain={self.name} needs a policy file: domain.checkpoints.sail=RUN_DIR/"
                              f"sail_policy.pt (any of: {', '.join(self.policy_names)})")
        n = int(self.cfg.eval.episodes)
        results = {"domain": self.name, "mode": "eval", "env_id": self.env_id, "checkpoints": given, "policies": {}}
        for name, path in given.items():
            policy, _ = load_gym_policy(path, env_id=self.env_id)
            log.info("evaluating %s (%s) on %d episodes of %s", name, path, n, self.env_id)
            res = dict(self.evaluate(policy), eval_seed=self.eval_seed())
            results["policies"][name] = res
            lo, hi = res["return_ci95"]
            log.info("%s: return %.1f (95%% CI %.1f to %.1f, %d episodes)", name, res["return_mean"], lo, hi,
                     res["episodes"])  # the run's closing table prints every policy's row
        return results

    def plot(self, results: dict, path: str) -> None:
        plot_curve(results, path)
