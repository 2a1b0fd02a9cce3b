"""Any gymnasium environment as a batched TorchRL env (``domain=gym``)."""
from __future__ import annotations

__all__ = ["make_gym_env"]


def make_gym_env(env_id: str, num_envs: int = 1, seed: int | None = None, *, step_counter: bool = True):
    """``GymWrapper`` over a gymnasium ``SyncVectorEnv`` (autoreset off; TorchRL resets single envs).

    Discrete action spaces use integer (categorical) actions, as SAIL's demos do. Float64
    observations (MuJoCo's) are cast to float32 (``DoubleToFloat``), the dtype of the policies
    and of the demonstrations, unless torch's default dtype is float64.

    Examples:
        >>> from torchrl_sail.envs import make_gym_env
        >>> env = make_gym_env("Pendulum-v1", num_envs=2, seed=0)
        >>> env.rollout(3)["action"].shape
        torch.Size([2, 3, 1])
    """
    import gymnasium
    import torch
    from torchrl.envs import DoubleToFloat, GymWrapper, StepCounter, TransformedEnv

    if int(num_envs) < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    try:
        gymnasium.spec(env_id)
    except gymnasium.error.Error as err:
        raise ValueError(f"domain.env_id={env_id!r} is not a registered gymnasium env: {err}") from None
    venv = gymnasium.vector.SyncVectorEnv(
        [lambda: gymnasium.make(env_id) for _ in range(int(num_envs))],
        autoreset_mode=gymnasium.vector.AutoresetMode.DISABLED,
    )
    env = GymWrapper(venv, categorical_action_encoding=True)
    env = TransformedEnv(env, StepCounter()) if step_counter else TransformedEnv(env)
    doubles = [key for key, spec in env.observation_spec.items(True, True) if spec.dtype == torch.float64]
    if doubles and torch.get_default_dtype() != torch.float64:
        env.append_transform(DoubleToFloat(in_keys=doubles))
    if seed is not None:
        env.set_seed(int(seed))
    return env
