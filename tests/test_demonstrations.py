"""The validating demonstration loader names every problem it finds."""
import os
import re

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical

from torchrl_sail.baselines import tabular_supervised_logits, tabular_supervised_policy
from torchrl_sail.data import DemonstrationError, load_demonstrations, save_demonstrations


def demos(n=5):
    return TensorDict({"observation": torch.arange(n), "action": torch.arange(n) % 3,
                       "next": {"observation": torch.arange(n) + 1}}, [n])


def test_roundtrip_memmap_and_torch_save(tmp_path):
    d = demos()
    save_demonstrations(d, tmp_path / "dir")
    save_demonstrations(d, tmp_path / "dir")  # overwriting keeps a valid dataset
    assert torch.equal(load_demonstrations(tmp_path / "dir", action_spec=Categorical(3))["action"], d["action"])
    torch.save(d, tmp_path / "td.pt")
    assert torch.equal(load_demonstrations(tmp_path / "td.pt")["observation"], d["observation"])
    torch.save(d.to_dict(), tmp_path / "dict.pt")
    assert load_demonstrations(tmp_path / "dict.pt").batch_size == torch.Size([5])
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".tmp")]


def _globals_granted():
    return {repr(g) for g in torch.serialization.get_safe_globals()}


@pytest.mark.parametrize("lock", [False, True])
def test_tensordict_pt_loads_with_weights_only(tmp_path, lock):
    d = demos()
    torch.save(d.clone().lock_() if lock else d, tmp_path / "td.pt")
    granted = _globals_granted()
    with pytest.raises(Exception, match="Weights only load failed"):  # torch alone refuses it
        torch.load(tmp_path / "td.pt", weights_only=True)
    out = load_demonstrations(tmp_path / "td.pt", action_spec=Categorical(3))
    assert out.batch_size == torch.Size([5])
    assert (out == d).all()
    assert torch.equal(out["next", "observation"], d["next", "observation"])
    assert _globals_granted() == granted  # the tensordict globals were granted only during the load


def test_dict_pt_loads(tmp_path):
    d = demos()
    torch.save(d.to_dict(), tmp_path / "dict.pt")
    out = load_demonstrations(tmp_path / "dict.pt")
    assert out.batch_size == torch.Size([5])
    assert torch.equal(out["action"], d["action"]) and torch.equal(out["next", "observation"], d["next", "observation"])


class _Payload:
    """Pickles as a call that creates ``marker``: what a hostile .pt file would do."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_pickled_callable_is_refused_and_not_run(tmp_path):
    marker = tmp_path / "ran"
    torch.save({"observation": torch.arange(3), "action": torch.arange(3), "x": _Payload(marker)}, tmp_path / "evil.pt")
    with pytest.raises(DemonstrationError) as info:
        load_demonstrations(tmp_path / "evil.pt")
    message = str(info.value)
    assert "\n" not in message
    assert re.search(r"holds objects other than tensors \(\w+\.open\)", message)  # names what it refused
    assert "not loaded for safety" in message and "weights_only" in message
    assert not marker.exists()
    torch.load(tmp_path / "evil.pt", weights_only=False)  # control: the payload is live when trusted
    assert marker.exists()


def test_pickled_function_is_refused(tmp_path):
    torch.save({"observation": torch.arange(3), "action": os.system}, tmp_path / "fn.pt")
    with pytest.raises(DemonstrationError, match=r"holds objects other than tensors \(\w+\.system\).*weights_only"):
        load_demonstrations(tmp_path / "fn.pt")
    # a memory-mapped TensorDict pickles builtins.getattr: refused as well (save it with save_demonstrations)
    torch.save(demos().memmap_(tmp_path / "mm"), tmp_path / "mm.pt")
    with pytest.raises(DemonstrationError, match="getattr"):
        load_demonstrations(tmp_path / "mm.pt")


def test_trajectory_shaped_demos_are_flattened():
    d = TensorDict({"observation": torch.zeros(2, 3, 4), "action": torch.zeros(2, 3, 1)}, [2, 3])
    out = load_demonstrations(d, action_spec=Bounded(-1, 1, (1,)), observation_shapes={"observation": (4,)})
    assert out.batch_size == torch.Size([6])


@pytest.mark.parametrize(
    "data, checks, message",
    [
        (TensorDict({"observation": torch.arange(3)}, [3]), {}, "missing key 'action'"),
        (TensorDict({"action": torch.arange(3)}, [3]), {}, "missing key 'observation'"),
        (TensorDict({"observation": torch.zeros(0), "action": torch.zeros(0)}, [0]), {}, "empty"),
        (TensorDict({"observation": torch.tensor([0.0, float("nan")]), "action": torch.tensor([0, 1])}, [2]), {}, "NaN"),
        (TensorDict({"observation": torch.arange(3), "action": torch.tensor([0, 1, 5])}, [3]),
         {"action_spec": Categorical(3)}, "outside the action spec"),
        (TensorDict({"observation": torch.arange(3), "action": torch.tensor([0.0, 1.0, 2.0])}, [3]),
         {"action_spec": Categorical(3)}, "integer actions"),
        (TensorDict({"observation": torch.zeros(3, 4), "action": torch.zeros(3, 2)}, [3]),
         {"action_spec": Bounded(-1, 1, (4,))}, "shape"),
        (TensorDict({"observation": torch.zeros(3, 4), "action": torch.full((3, 4), 2.0)}, [3]),
         {"action_spec": Bounded(-1, 1, (4,))}, "bounds"),
        (TensorDict({"observation": torch.zeros(3, 5), "action": torch.zeros(3, 4)}, [3]),
         {"observation_shapes": {"observation": (24,)}}, "per-step shape"),
        (TensorDict({"observation": torch.zeros(3), "action": torch.zeros(3)}, []), {}, "no batch dimension"),
    ],
)
def test_bad_demonstrations_named(data, checks, message):
    with pytest.raises(DemonstrationError, match=message):
        load_demonstrations(data, **checks)


def test_bad_paths_named(tmp_path):
    with pytest.raises(DemonstrationError, match="no demonstrations at"):
        load_demonstrations(tmp_path / "nope")
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(DemonstrationError, match="cannot read"):
        load_demonstrations(tmp_path / "junk.pt")
    torch.save([1, 2], tmp_path / "list.pt")
    with pytest.raises(DemonstrationError, match="holds a list"):
        load_demonstrations(tmp_path / "list.pt")


def test_tabular_supervised_baseline():
    d = TensorDict({"observation": torch.tensor([0, 0, 0, 2]), "action": torch.tensor([1, 1, 0, 2])}, [4])
    probs, seen = tabular_supervised_policy(d, 4, 3)
    assert seen.tolist() == [True, False, True, False]
    assert probs[0].tolist() == [0.0, 1.0, 0.0]  # majority action
    assert probs[2].tolist() == [0.0, 0.0, 1.0]
    assert torch.allclose(probs[1], torch.full((3,), 1 / 3))
    logits = tabular_supervised_logits(d, 4, 3, logit_scale=7.0)
    assert logits[0].tolist() == [0.0, 7.0, 0.0] and logits[3].tolist() == [0.0, 0.0, 0.0]


def test_replay_buffer_dump(tmp_path):
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    rb.extend(demos(4))
    rb.dumps(tmp_path / "rb")
    out = load_demonstrations(tmp_path / "rb", action_spec=Categorical(3))
    assert out.batch_size == torch.Size([4])
    assert torch.equal(out["action"], demos(4)["action"])


@pytest.mark.filterwarnings("ignore::UserWarning")  # minari asks for author and description metadata
def test_minari_dataset(tmp_path, monkeypatch):
    minari = pytest.importorskip("minari")
    import gymnasium
    import numpy as np
    from minari.data_collector.episode_buffer import EpisodeBuffer
    from torchrl.data import Bounded

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    rng = np.random.default_rng(0)
    episodes = [EpisodeBuffer(id=k, observations=rng.normal(size=(6, 3)).astype(np.float32),
                              actions=rng.uniform(-2, 2, (5, 1)).astype(np.float32), rewards=rng.normal(size=5),
                              terminations=np.array([False] * 4 + [True]), truncations=np.zeros(5, bool), infos={})
                for k in range(3)]
    minari.create_dataset_from_buffers("test/pendulum-v0", episodes, env=gymnasium.make("Pendulum-v1"),
                                       algorithm_name="random")
    out = load_demonstrations("minari:test/pendulum-v0", action_spec=Bounded(-2, 2, (1,)),
                              observation_shapes={"observation": (3,)})
    assert out.batch_size == torch.Size([15])
    assert torch.allclose(out["next", "observation"][:5], torch.as_tensor(episodes[0].observations[1:]))
    assert out["next", "done"].squeeze(-1).nonzero().squeeze(-1).tolist() == [4, 9, 14]
    with pytest.raises(DemonstrationError, match="cannot load the Minari dataset"):
        load_demonstrations("minari:test/nothing-v0")
