"""Record demonstrations for ``domain=gym`` from any gymnasium env and any expert.

    python -m torchrl_sail.demos --env LunarLanderContinuous-v3 \\
        --expert gymnasium.envs.box2d.lunar_lander:heuristic --episodes 20 --out demos/lander

The expert (``--expert``) is one of:

* a policy file of this package: a run's ``bc_policy.pt`` / ``sail_policy.pt`` (``domain=gym``
  or ``domain=walker``);
* a TorchRL module: a ``TensorDictModule`` saved whole with ``torch.save(module, "expert.pt")``,
  or ``package.module:factory``, a callable without arguments that returns one; it reads
  ``"observation"`` and writes ``"action"`` (run under ``ExplorationType.DETERMINISTIC``);
* a Stable-Baselines3 model ``model.zip`` (``pip install 'torchrl-sail[sb3]'``; the algorithm is
  read from the file; it acts with ``predict(obs, deterministic=True)``);
* ``package.module:function``, a heuristic ``function(env, obs) -> action`` with the gymnasium env
  (for example ``gymnasium.envs.box2d.lunar_lander:heuristic``);
* ``minari:DATASET_ID``, a local Minari dataset: its episodes are converted, no env is stepped.

An expert file is code (unpickling a module runs what it names): use only files you trust.
Demonstration files themselves are data and are never unpickled (:mod:`torchrl_sail.data`).

Episode ``k`` is seeded ``seed + k`` as TorchRL seeds an env (``env.reset(seed=seed + k)``, then the
episode runs from the next ``env.reset()``, as ``env.set_seed`` then ``env.rollout`` do), so it starts
where the package's evaluation episode seeded ``seed + k`` starts (``domain=gym`` evaluates from
seed + 10000 by default: demonstrations from seeds 0.. are other episodes). Box actions are clipped to the action
space's bounds, and the clipped action (the one the env executes) is recorded. With
``--min-return`` only episodes whose return reaches it are kept, until ``--episodes`` are kept
(at most ten times as many are tried). The output is the package's demonstration format
(``docs/guide/demonstrations.md``), written with :func:`~torchrl_sail.data.save_demonstrations`.
"""
from __future__ import annotations

import argparse
import importlib
import inspect
import os
import sys
from collections.abc import Callable

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from .data import DemonstrationError, save_demonstrations

__all__ = ["ExpertError", "load_expert", "record_demonstrations", "pendulum_swingup", "main"]

#: Steps after which an episode of an env without a time limit is cut (recorded as truncated).
MAX_EPISODE_STEPS = 100_000
#: With ``min_return``, at most this many times ``episodes`` episodes are tried.
MAX_TRIES_FACTOR = 10


class ExpertError(ValueError):
    """The expert cannot be loaded or does not fit the env; the message is one line naming the problem."""


def pendulum_swingup(env, obs) -> np.ndarray:
    """A scripted Pendulum-v1 expert: energy shaping to swing up, a PD controller near the top.

    Examples:
        >>> import numpy as np
        >>> pendulum_swingup(None, np.array([1.0, 0.0, 0.0], dtype=np.float32))  # upright, at rest
        array([-0.], dtype=float32)
    """
    obs = np.asarray(obs, dtype=np.float32)
    cos, sin, omega = obs[..., 0], obs[..., 1], obs[..., 2]
    theta = np.arctan2(sin, cos)
    # theta'' = 15 sin(theta) + 3 u, so E = omega^2 / 2 + 15 (cos(theta) - 1) is 0 upright and dE/dt = 3 u omega
    energy = 0.5 * omega**2 + 15.0 * (cos - 1.0)
    swing = np.clip(-1.0 * energy * omega, -2, 2)
    swing = np.where(np.abs(omega) < 0.05, 2.0, swing)  # kick off from rest
    pd = np.clip(-12.0 * theta - 3.0 * omega, -2, 2)
    return np.where(cos > 0.85, pd, swing)[..., None].astype(np.float32)


# ------------------------------------------------------------------ experts
def _torchrl_expert(module, what: str) -> Callable:
    from tensordict.nn import TensorDictModuleBase
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    if not isinstance(module, TensorDictModuleBase):
        raise ExpertError(f"{what} is a {type(module).__name__}, not a TorchRL module (a TensorDictModule reading "
                          "'observation' and writing 'action')")
    module = module.eval()

    @torch.no_grad()
    def act(env, obs):
        td = TensorDict({"observation": torch.as_tensor(np.asarray(obs)).float().unsqueeze(0)}, [1])
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            out = module(td)
        if "action" not in out.keys():
            raise ExpertError(f"{what} wrote no 'action' key (it wrote: {sorted(map(str, out.keys()))})")
        return out.get("action")[0].numpy()

    return act


def _policy_file_expert(path: str) -> Callable:
    from .data.demonstrations import UnsafeFileError, safe_torch_load

    try:
        obj = safe_torch_load(path)
    except UnsafeFileError:  # a whole pickled module: the user named it as the expert to run
        try:
            obj = torch.load(path, map_location="cpu", weights_only=False)
        except Exception as err:  # noqa: BLE001
            raise ExpertError(f"--expert {path!r}: cannot unpickle it: {str(err).splitlines()[0]}") from None
        return _torchrl_expert(obj, f"--expert {path!r}")
    except Exception as err:  # noqa: BLE001 - not a torch.save file
        raise ExpertError(f"--expert {path!r} is not a torch.save file: {str(err).splitlines()[0]}") from None
    fmt = obj.get("format") if isinstance(obj, dict) else None
    if fmt == "torchrl_sail.gym_policy/1":
        from .domains.gym import load_gym_policy

        actor, _ = load_gym_policy(path)
    elif fmt == "torchrl_sail.walker_policy/1":
        from .domains.walker import load_walker_policy

        actor, _ = load_walker_policy(path)
    else:
        raise ExpertError(f"--expert {path!r} holds no policy this package wrote (format {fmt!r}) and no pickled "
                          "TorchRL module")
    return _torchrl_expert(actor, f"--expert {path!r}")


def _sb3_expert(path: str) -> Callable:
    import json
    import zipfile

    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        raise ExpertError(f"--expert {path!r} is a Stable-Baselines3 model: pip install 'torchrl-sail[sb3]'") from None
    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data"))
        module = data["policy_class"]["__module__"]  # e.g. stable_baselines3.sac.policies
    except Exception as err:  # noqa: BLE001 - not an SB3 zip
        raise ExpertError(f"--expert {path!r} is not a Stable-Baselines3 model zip: {err}") from None
    package, _, algo = module.partition(".")
    algo = algo.split(".")[0]
    try:
        cls = next(getattr(importlib.import_module(package), name) for name in dir(importlib.import_module(package))
                   if name.lower() == algo)
    except (ImportError, StopIteration):
        raise ExpertError(f"--expert {path!r}: no algorithm {algo!r} in {package} (its policy is {module})") from None
    model = cls.load(path, device="cpu")

    def act(env, obs):
        action, _ = model.predict(obs, deterministic=True)
        return action

    return act


def _import_expert(spec: str) -> Callable:
    module_name, _, attr = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as err:  # noqa: BLE001 - ImportError or an error while importing it
        raise ExpertError(f"--expert {spec!r}: cannot import {module_name!r}: {err}") from None
    obj = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ExpertError(f"--expert {spec!r}: {module_name!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    from tensordict.nn import TensorDictModuleBase

    if isinstance(obj, TensorDictModuleBase):
        return _torchrl_expert(obj, f"--expert {spec!r}")
    if not callable(obj):
        raise ExpertError(f"--expert {spec!r} is a {type(obj).__name__}, not a callable or a TorchRL module")
    try:
        params = [p for p in inspect.signature(obj).parameters.values()
                  if p.default is p.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    except (TypeError, ValueError):
        params = [None, None]
    if not params:  # a factory of a TorchRL module
        return _torchrl_expert(obj(), f"--expert {spec!r} (called)")
    if len(params) != 2:
        raise ExpertError(f"--expert {spec!r} takes {len(params)} argument(s): a heuristic takes (env, obs), "
                          "a module factory none")
    return obj


def load_expert(spec: str) -> Callable:
    """The expert ``spec`` names, as ``act(env, obs) -> action`` (see the module's docstring for the kinds).

    Raises :class:`ExpertError` with a one-line message when ``spec`` names nothing usable.

    Examples:
        >>> act = load_expert("torchrl_sail.demos:pendulum_swingup")
        >>> act(None, [1.0, 0.0, 0.0]).shape
        (1,)
    """
    spec = str(spec)
    if spec.endswith(".zip"):
        if not os.path.isfile(spec):
            raise ExpertError(f"--expert {spec!r}: no such file")
        return _sb3_expert(spec)
    if os.path.isfile(spec):
        return _policy_file_expert(spec)
    if ":" in spec and not spec.startswith("minari:"):
        return _import_expert(spec)
    if spec.endswith((".pt", ".pth")):
        raise ExpertError(f"--expert {spec!r}: no such file")
    raise ExpertError(f"--expert {spec!r} is not a policy file (.pt), a Stable-Baselines3 .zip, "
                      "package.module:callable or minari:DATASET_ID")


# ---------------------------------------------------------------- recording
def _space_value(space, value, what: str, env_id: str):
    """``value`` as ``space`` holds it (float32 Box, int64 Discrete); ExpertError when it cannot fit."""
    import gymnasium.spaces as spaces

    arr = np.asarray(value.detach().cpu().numpy() if isinstance(value, torch.Tensor) else value)
    if isinstance(space, spaces.Discrete):
        if arr.size != 1 or not np.issubdtype(arr.dtype, np.integer):
            raise ExpertError(f"the expert's {what} has shape {arr.shape} and dtype {arr.dtype}, but {env_id}'s "
                              f"{what} space {space} wants one integer")
        v = int(arr.reshape(-1)[0]) - int(space.start)
        if not 0 <= v < int(space.n):
            raise ExpertError(f"the expert's {what} {v + int(space.start)} is outside {env_id}'s {what} space {space}")
        return np.int64(v + int(space.start))
    if isinstance(space, spaces.Box):
        if arr.shape != space.shape:
            raise ExpertError(f"the expert's {what} has shape {arr.shape}, but {env_id}'s {what} space {space} "
                              f"wants {space.shape}")
        arr = arr.astype(np.float32)
        return np.clip(arr, space.low, space.high) if what == "action" else arr
    raise ExpertError(f"{env_id}'s {what} space {space} is not supported: only Box and Discrete spaces")


def _episode(observations, actions, rewards, terminated, truncated, k: int) -> TensorDict:
    T = len(actions)
    obs = torch.as_tensor(np.stack(observations))
    term = torch.zeros(T, 1, dtype=torch.bool)
    trunc = torch.zeros(T, 1, dtype=torch.bool)
    term[-1], trunc[-1] = bool(terminated), bool(truncated)
    return TensorDict({
        "observation": obs[:-1], "action": torch.as_tensor(np.stack(actions)),
        "episode": torch.full((T,), k, dtype=torch.int64),
        "next": {"observation": obs[1:], "reward": torch.as_tensor(rewards, dtype=torch.float32).reshape(T, 1),
                 "terminated": term, "truncated": trunc, "done": term | trunc},
    }, [T])


def _check_env(env_id: str):
    import gymnasium

    try:
        gymnasium.spec(env_id)
    except gymnasium.error.Error as err:
        raise ExpertError(f"--env {env_id!r} is not a registered gymnasium env: {str(err).splitlines()[0]}") from None
    return gymnasium.make(env_id)


def _episodes_of(demos: TensorDictBase) -> list[TensorDictBase]:
    ids = demos.get("episode")
    starts = [0] + (torch.nonzero(ids[1:] != ids[:-1]).squeeze(-1) + 1).tolist() + [len(ids)]
    return [demos[a:b] for a, b in zip(starts[:-1], starts[1:])]


def _from_minari(dataset_id: str, env_id: str | None, episodes: int, min_return: float | None):
    from .data.demonstrations import _read_minari

    eps = _episodes_of(_read_minari(dataset_id))
    returns = [float(ep.get(("next", "reward")).sum()) for ep in eps]
    kept = [(ep, r) for ep, r in zip(eps, returns) if min_return is None or r >= min_return][:episodes]
    if not kept:
        raise ExpertError(f"Minari dataset {dataset_id!r}: none of its {len(eps)} episodes has a return >= {min_return}")
    if env_id is not None:
        env = _check_env(env_id)
        first = kept[0][0]
        _space_value(env.observation_space, first.get("observation")[0].numpy(), "observation", env_id)
        _space_value(env.action_space, first.get("action")[0].numpy(), "action", env_id)
    parts = []
    for k, (ep, _) in enumerate(kept):
        ep = ep.clone()
        ep.set("episode", torch.full_like(ep.get("episode"), k))
        parts.append(ep)
    return torch.cat(parts), [r for _, r in kept], len(eps)


def record_demonstrations(env_id: str | None, expert: str | Callable, episodes: int = 10, seed: int = 0,
                          min_return: float | None = None):
    """Episodes of ``expert`` on ``env_id``: ``(demos, returns, tried)``.

    ``demos`` is a flat TensorDict ``[N]`` in the package's demonstration format (observation,
    action, episode, next: observation, reward, terminated, truncated, done); ``returns`` the kept
    episodes' undiscounted returns; ``tried`` how many episodes were run. ``expert`` is a spec for
    :func:`load_expert`, ``"minari:DATASET_ID"`` (``env_id`` may then be None), or a callable
    ``act(env, obs) -> action``.

    Examples:
        >>> demos, returns, tried = record_demonstrations("Pendulum-v1", "torchrl_sail.demos:pendulum_swingup",
        ...                                               episodes=1)
        >>> demos.batch_size, demos["action"].dtype, demos["next", "done"].sum().item()
        (torch.Size([200]), torch.float32, 1)
    """
    if int(episodes) < 1:
        raise ExpertError(f"--episodes must be >= 1, got {episodes}")
    if isinstance(expert, str) and expert.startswith("minari:"):
        return _from_minari(expert[len("minari:"):], env_id, int(episodes), min_return)
    if env_id is None:
        raise ExpertError("--env is required (only a minari: expert brings its own episodes)")
    env = _check_env(env_id)
    act = load_expert(expert) if isinstance(expert, str) else expert
    env.action_space.seed(int(seed))
    kept, returns, tried = [], [], 0
    limit = int(episodes) * (MAX_TRIES_FACTOR if min_return is not None else 1)
    while len(kept) < int(episodes) and tried < limit:
        # seeded as TorchRL's env.set_seed(s) then a rollout: the episode the package's evaluation seeds s
        env.reset(seed=int(seed) + tried)
        obs, _ = env.reset()
        observations, actions, rewards = [_space_value(env.observation_space, obs, "observation", env_id)], [], []
        terminated = truncated = False
        while not (terminated or truncated):
            try:
                raw = act(env, obs)
            except ExpertError:
                raise
            except Exception as err:  # noqa: BLE001 - e.g. a heuristic written for another env
                raise ExpertError(f"the expert failed on {env_id} (step {len(actions)} of episode {tried}): "
                                  f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}") from err
            action = _space_value(env.action_space, raw, "action", env_id)
            obs, reward, terminated, truncated, _ = env.step(action)
            observations.append(_space_value(env.observation_space, obs, "observation", env_id))
            actions.append(action)
            rewards.append(float(reward))
            truncated = truncated or len(actions) >= MAX_EPISODE_STEPS
        tried += 1
        ret = float(sum(rewards))
        if min_return is None or ret >= min_return:
            kept.append(_episode(observations, actions, rewards, terminated, truncated, len(kept)))
            returns.append(ret)
    env.close()
    if len(kept) < int(episodes):
        raise ExpertError(f"only {len(kept)} of {tried} episodes reached --min-return {min_return} "
                          f"(wanted {episodes}): lower it or use a better expert")
    return torch.cat(kept), returns, tried


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_sail.demos",
        description="Record expert demonstrations of a gymnasium env for `sail domain=gym demos.path=OUT`.",
        epilog="example: python -m torchrl_sail.demos --env LunarLanderContinuous-v3 "
               "--expert gymnasium.envs.box2d.lunar_lander:heuristic --episodes 20 --out demos/lander",
    )
    parser.add_argument("--env", help="a registered gymnasium env id, e.g. LunarLanderContinuous-v3 "
                                      "(optional with a minari: expert: then its spaces are checked)")
    parser.add_argument("--expert", required=True,
                        help="who acts: a policy file of this package (RUN_DIR/sail_policy.pt), a torch.save'd "
                             "TorchRL module (.pt), a Stable-Baselines3 model (.zip, needs the [sb3] extra), "
                             "package.module:callable (a heuristic callable(env, obs) -> action, or a factory "
                             "returning a TorchRL module), or minari:DATASET_ID (a local Minari dataset)")
    parser.add_argument("--episodes", type=int, default=10, help="episodes to keep (default: 10)")
    parser.add_argument("--seed", type=int, default=0, help="episode k is seeded SEED + k, as TorchRL's "
                                                            "env.set_seed seeds it (default: 0)")
    parser.add_argument("--out", required=True, help="the demonstration directory to write (a TensorDict memmap "
                                                     "directory; replaced if it exists)")
    parser.add_argument("--min-return", type=float, default=None,
                        help="keep only episodes whose return is at least this (tries up to "
                             f"{MAX_TRIES_FACTOR}x --episodes episodes); default: keep every episode")
    return parser


def main(argv=None) -> None:
    """``python -m torchrl_sail.demos``: a bad option prints one line ``error: ...`` and exits with status 2."""
    from .domains.gym import GymPolicyError
    from .domains.walker import WalkerCheckpointError

    args = _parser().parse_args(argv)
    torch.set_num_threads(1)
    try:
        demos, returns, tried = record_demonstrations(args.env, args.expert, args.episodes, args.seed,
                                                      args.min_return)
        save_demonstrations(demos, args.out)
    except (ExpertError, DemonstrationError, GymPolicyError, WalkerCheckpointError) as err:
        print(f"error: {str(err).splitlines()[0] if str(err) else type(err).__name__}", file=sys.stderr)
        raise SystemExit(2) from None
    r = torch.tensor(returns)
    kept = f"{len(returns)} of {tried} episodes" if tried != len(returns) else f"{len(returns)} episodes"
    print(f"{kept}, {demos.batch_size.numel()} steps, return mean {r.mean():.1f} (min {r.min():.1f}, "
          f"max {r.max():.1f}) -> {args.out}")


if __name__ == "__main__":
    main()
