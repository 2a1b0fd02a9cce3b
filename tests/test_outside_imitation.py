"""The bridge to the outside `imitation` baseline (studies/mujoco/outside_imitation.py), the parts that run in the
package's own venv: our demonstrations to imitation's per-episode arrays, and imitation's exported policy to a
policy file whose mean action is imitation's."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "studies" / "mujoco" / "outside_imitation.py"
HOPPER_1 = ROOT / "torchrl_sail" / "assets" / "mujoco" / "hopper" / "demos_1"


def run(*args):
    proc = subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=300)
    return proc


def test_export_writes_each_episode_with_its_last_next_observation(tmp_path):
    from torchrl_sail.data import load_demonstrations

    out = tmp_path / "hopper_1.npz"
    proc = run("export", "--demos", str(HOPPER_1), "--out", str(out))
    assert proc.returncode == 0, proc.stderr[-2000:]
    z = np.load(out)
    td = load_demonstrations(str(HOPPER_1))
    assert int(z["episodes"]) == 1
    assert z["obs_0"].shape == (1001, 11) and z["acts_0"].shape == (1000, 3)
    np.testing.assert_array_equal(z["obs_0"][:-1], td["observation"].numpy())
    np.testing.assert_array_equal(z["obs_0"][-1], td["next", "observation"][-1].numpy())
    np.testing.assert_array_equal(z["acts_0"], td["action"].numpy())
    assert bool(z["terminal_0"]) is False  # the expert's 1000 steps end by the time limit


def _imitation_like_policy(path, *, hidden=(32, 32), activation="tanh", seed=0, tamper=False):
    """An .npz as `train` exports it, from a torch model of imitation's policy (RunningNorm, MLP, action head)."""
    g = torch.Generator().manual_seed(seed)
    sizes = [11, *hidden, 3]
    ws = [torch.randn(o, i, generator=g) / i ** 0.5 for i, o in zip(sizes[:-1], sizes[1:])]
    bs = [torch.randn(o, generator=g) * 0.1 for o in sizes[1:]]
    mean, var, eps = torch.randn(11, generator=g), torch.rand(11, generator=g) + 0.01, 1e-5
    act = torch.tanh if activation == "tanh" else torch.relu
    x = torch.randn(16, 11, generator=g) * var.sqrt() + mean
    h = (x - mean) / torch.sqrt(var + eps)
    for i, (w, b) in enumerate(zip(ws, bs)):
        h = h @ w.T + b
        if i < len(ws) - 1:
            h = act(h)
    arrays = {"mean": mean.numpy(), "var": var.numpy(), "eps": np.array(eps), "log_std": np.full(3, -0.5, np.float32),
              "layers": np.array(len(ws)), "activation": np.array(activation), "check_x": x.numpy(),
              "check_mean_action": (h + (1.0 if tamper else 0.0)).numpy()}
    for i, (w, b) in enumerate(zip(ws, bs)):
        arrays[f"w{i}"], arrays[f"b{i}"] = w.numpy(), b.numpy()
    meta = {"algo": "gail", "library": "imitation 1.0.1", "env_id": "Hopper-v4", "seed": 0, "frames": 4096}
    np.savez(path, meta=np.array(json.dumps(meta)), **arrays)
    return x, h


@pytest.mark.parametrize("hidden, activation", [((32, 32), "tanh"), ((64, 64), "relu")])
def test_to_policy_gives_imitations_mean_action(tmp_path, hidden, activation):
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_sail.domains.gym import load_gym_policy

    x, expected = _imitation_like_policy(tmp_path / "policy.npz", hidden=hidden, activation=activation)
    out = tmp_path / "gail_policy.pt"
    proc = run("to-policy", "--npz", str(tmp_path / "policy.npz"), "--out", str(out))
    assert proc.returncode == 0, proc.stderr[-2000:]
    actor, meta = load_gym_policy(str(out), env_id="Hopper-v4")
    assert meta["source"] == "imitation 1.0.1" and meta["algo"] == "gail" and meta["frames"] == 4096
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        action = actor(TensorDict({"observation": x}, [16]))["action"]
    torch.testing.assert_close(action, expected, rtol=1e-5, atol=1e-5)


def test_to_policy_refuses_a_conversion_that_changes_the_action(tmp_path):
    _imitation_like_policy(tmp_path / "policy.npz", tamper=True)
    proc = run("to-policy", "--npz", str(tmp_path / "policy.npz"), "--out", str(tmp_path / "p.pt"))
    assert proc.returncode == 1 and "mean action differs from imitation's" in proc.stderr
    assert not (tmp_path / "p.pt").exists()
